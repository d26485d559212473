"""Sparse formation systems: the same loop as the dense one, without n × n arrays."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import lapform
from lapform import FormationSystem, InputError
from lapform.gains._spectrum import min_real_eig
from lapform.system import DENSE_SYSTEM_MAX
from lapform.weights import DENSE_MAX, _sparse_lu


def _team(n: int, extra: int, seed: int):
    rng = np.random.default_rng(seed)
    edges = lapform.random_two_rooted(n, extra=extra, seed=rng)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, method="ballantine", bound=3.0)
    return lap, gains, edges, rng


@pytest.fixture(scope="module")
def pair():
    lap, gains, edges, rng = _team(40, 12, 5)
    dense = FormationSystem(lap, gains, edges)
    sparse = FormationSystem(lap, gains, edges, sparse=True)
    return dense, sparse, rng


def test_sparse_system_holds_csr_and_the_same_matrices(pair):
    dense, sparse, _ = pair
    assert sparse.sparse and not dense.sparse
    assert sp.issparse(sparse.L) and sp.issparse(sparse.H)
    np.testing.assert_array_equal(sparse.L.toarray(), dense.L)
    np.testing.assert_array_equal(sparse.H.toarray(), dense.H)
    # the products d_i·L_ij differ at most by the rounding of one complex product
    eps = 4 * np.finfo(float).eps
    np.testing.assert_allclose(
        sparse.closed_loop_matrix().toarray(), dense.closed_loop_matrix(), rtol=eps, atol=0
    )
    (a_s, b_s), (a_d, b_d) = sparse.follower_matrices(), dense.follower_matrices()
    np.testing.assert_allclose(a_s.toarray(), a_d, rtol=eps, atol=0)
    np.testing.assert_allclose(b_s.toarray(), b_d, rtol=eps, atol=0)


def test_blocks_type_is_chosen_by_the_keyword(pair):
    dense, sparse, _ = pair
    for system in (dense, sparse):
        as_sparse = system.blocks(sparse=True)
        as_dense = system.blocks(sparse=False)
        for key in ("L_ff", "L_fl", "H_ff", "H_fl"):
            assert sp.issparse(as_sparse[key]) and isinstance(as_dense[key], np.ndarray)
            np.testing.assert_array_equal(as_sparse[key].toarray(), as_dense[key])
    assert sp.issparse(sparse.blocks()["L_ff"]) and isinstance(dense.blocks()["L_ff"], np.ndarray)


def test_margins_and_steady_state_agree(pair):
    dense, sparse, _ = pair
    fm, vm = dense.margins()
    # the block-wise spectrum is the dense one up to eigenvalue roundoff (cond · eps)
    assert sparse.formation_margin() == pytest.approx(fm, rel=1e-8, abs=1e-10)
    assert sparse.velocity_margin() == pytest.approx(vm, rel=1e-8, abs=1e-10)
    np.testing.assert_allclose(sparse.steady_state_map(), dense.steady_state_map(), atol=1e-10)


def test_simulation_and_certificate_agree(pair):
    dense, sparse, rng = pair
    p0 = rng.normal(size=dense.n) + 1j * rng.normal(size=dense.n)
    t = np.linspace(0.0, 10.0, 201)
    a = lapform.simulate(dense, p0, timepts=t, leader_velocity=0.2, method="taylor")
    b = lapform.simulate(sparse, p0, timepts=t, leader_velocity=0.2, method="taylor")
    np.testing.assert_allclose(
        b.positions, a.positions, rtol=0, atol=1e-9 * np.abs(a.positions).max()
    )
    ca, cb = lapform.certify(dense), lapform.certify(sparse)
    assert ca.stable and cb.stable
    assert cb.formation_margin == pytest.approx(ca.formation_margin, rel=1e-10)


def test_to_dict_writes_triplets(pair):
    dense, sparse, _ = pair
    out = sparse.to_dict()
    assert out["sparse"] is True and out["L"]["shape"] == [dense.n, dense.n]
    rebuilt = sp.coo_array(
        (
            [complex(*v) for v in out["L"]["value"]],
            (out["L"]["row"], out["L"]["col"]),
        ),
        shape=(dense.n, dense.n),
    ).toarray()
    np.testing.assert_array_equal(rebuilt, dense.L)
    assert dense.to_dict()["sparse"] is False


def test_dense_limit_and_bad_keyword():
    n = DENSE_SYSTEM_MAX + 3  # more than the limit of agents and of followers
    rng = np.random.default_rng(0)
    edges = lapform.random_two_rooted(n, extra=0, seed=rng)
    lap = lapform.design_weights(edges, rng.normal(size=n) + 1j * rng.normal(size=n))
    with pytest.raises(InputError, match="pass sparse=True"):
        FormationSystem(lap, np.ones(n), edges, sparse=False)
    sysm = FormationSystem(lap, np.ones(n), edges)  # sparse by size
    assert sysm.sparse and sp.issparse(sysm.L) and sp.issparse(sysm.H)
    assert FormationSystem(lap, np.ones(n), edges, sparse=True).sparse
    assert sp.issparse(lapform.velocity_laplacian(edges, n=n))
    assert sp.issparse(lap.blocks()[0])
    small = lapform.random_two_rooted(8, extra=2, seed=0)
    assert isinstance(lapform.velocity_laplacian(small, n=8), np.ndarray)  # dense by size
    # acyclic: the spectrum is the diagonal of L_ff, which least-norm weights make 1
    diag = lap.blocks(sparse=True)[0].diagonal()
    assert sysm.formation_margin() == pytest.approx(diag.real.min(), rel=1e-12)
    with pytest.raises(InputError, match="sparse must be True or False"):
        FormationSystem(lap, np.ones(n), edges, sparse="yes")
    with pytest.raises(InputError, match="dense"):
        lapform.certify(sysm)


def test_sparse_matrix_input_is_validated():
    lap, gains, edges, _ = _team(12, 4, 1)
    mat = lap.sparse()
    sysm = FormationSystem(mat, gains, edges, sparse=True)
    assert sysm.laplacian is None and sysm.formation_margin() > 0
    bad = mat.tolil()
    bad[0, 3] = 1.0
    with pytest.raises(InputError, match="row 0 of L is nonzero"):
        FormationSystem(sp.csr_array(bad), gains, edges, sparse=True)
    h = lapform.velocity_laplacian(edges, n=12, sparse=True).tolil()
    h[4, 4] += 1.0
    with pytest.raises(InputError, match="does not sum to zero"):
        FormationSystem(mat, gains, sp.csr_array(h), sparse=True)


def test_block_spectrum_is_the_dense_spectrum():
    # block lower-triangular with three strongly connected blocks and singletons
    rng = np.random.default_rng(7)
    k = 30
    m = np.tril(rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k)))
    for lo, hi in ((3, 9), (12, 20), (22, 27)):
        m[lo:hi, lo:hi] = rng.normal(size=(hi - lo,) * 2) + 3 * np.eye(hi - lo)
    perm = rng.permutation(k)
    m = m[np.ix_(perm, perm)]
    want = np.linalg.eigvals(m).real.min()
    assert min_real_eig(m) == pytest.approx(want, abs=1e-10)
    assert min_real_eig(m, dense_block=4) == pytest.approx(want, abs=1e-6)


def test_velocity_laplacian_and_blocks_types():
    lap, _, edges, _ = _team(10, 3, 2)
    assert isinstance(lapform.velocity_laplacian(edges, n=10), np.ndarray)
    assert sp.issparse(lapform.velocity_laplacian(edges, n=10, sparse=True))
    assert sp.issparse(lap.matrix)
    ff, fl = lap.blocks()
    assert isinstance(ff, np.ndarray) and isinstance(fl, np.ndarray)
    ff_s, _ = lap.blocks(sparse=True)
    np.testing.assert_array_equal(ff_s.toarray(), ff)


def test_acyclic_lu_has_no_fill_and_the_same_answer():
    rng = np.random.default_rng(4)
    n = DENSE_MAX + 200
    edges = lapform.random_two_rooted(n, extra=0, seed=rng)
    lap = lapform.design_weights(edges, rng.normal(size=n) + 1j * rng.normal(size=n))
    ff, _ = lap.blocks(sparse=True)
    lu = _sparse_lu(ff)
    assert lu.L.nnz + lu.U.nnz == ff.nnz + ff.shape[0]  # L holds the unit diagonal
    b = rng.normal(size=ff.shape[0]) + 0j
    x = lu.solve(b)
    np.testing.assert_allclose(ff @ x, b, atol=1e-8 * np.abs(b).max())
    assert lap.verify().rank == n - 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_large_z_matrix_blocks_get_their_least_eigenvalue_by_shift_invert(seed):
    # a grounded directed Laplacian (a velocity loop's block) above the dense block size
    rng = np.random.default_rng(seed)
    n = 400
    a = sp.random(n, n, density=0.01, random_state=seed, format="csr")
    a.setdiag(0)
    a.eliminate_zeros()
    ground = np.where(np.arange(n) < 3, 0.5, 0.0) + rng.uniform(0, 0.01, n)
    h = sp.diags(np.asarray(a.sum(axis=1)).ravel() + ground) - a
    exact = np.linalg.eigvals(h.toarray()).real.min()
    got = min_real_eig(h, dense_block=10)
    assert got is not None
    assert abs(got - exact) <= 1e-8 * max(1.0, abs(h).max())


def test_an_undirected_velocity_chain_is_checked_before_a_large_simulation():
    # H_ff of an undirected chain is one strongly connected block of n − 2 followers
    n = 6000
    src = np.concatenate([np.arange(0, n - 2), np.arange(1, n - 1)])
    dst = np.concatenate([np.arange(2, n), np.arange(2, n)])
    edges = np.column_stack([src, dst])
    back = edges[edges[:, 0] >= 2][:, ::-1]
    xi = np.arange(n) + 0.3j * np.sin(np.arange(n))
    lap = lapform.design_weights(edges, xi)
    system = lapform.FormationSystem(lap, np.ones(n), np.vstack([edges, back]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", lapform.LapformWarning)
        traj = lapform.simulate(system, xi + 0.1, timepts=np.linspace(0, 1, 11))
    assert np.all(np.isfinite(traj.positions))


def test_formation_margin_above_the_dense_limit_stays_sparse(monkeypatch):
    import lapform.gains._spectrum as spectrum

    edges, xi = lapform.random_swarm(300, seed=0)
    lap = lapform.design_weights(edges, xi)
    d = np.full(300, 10.0 + 0j)
    ff, _ = lap.blocks()
    exact = np.linalg.eigvals(10.0 * ff).real.min()
    monkeypatch.setattr(spectrum, "DENSE_SPECTRUM_MAX", 50)
    got = lapform.formation_margin(lap, d)
    assert got == pytest.approx(exact, rel=1e-9, abs=1e-12)
    # a search that cannot conclude says so instead of densifying
    monkeypatch.setattr(spectrum, "min_real_eig", lambda mat: None)
    with pytest.raises(lapform.NumericalError, match=r"298 followers\) did not converge"):
        lapform.formation_margin(lap, d)


def test_check_beside_given_gains_skips_a_design_beyond_the_dense_reach(monkeypatch):
    import lapform.gains as gains_mod

    monkeypatch.setattr(gains_mod, "DENSE_WARN_FOLLOWERS", 2)
    s = lapform.load_scenario("paper-six")
    analysis = lapform.pipeline.analyse(s, run_simulation=False, exact=False)
    assert analysis.gains is None
    assert any("no design beside the scenario's gains" in note for note in analysis.notes)
    assert analysis.given_margin == pytest.approx(
        lapform.formation_margin(s.position_laplacian, s.gains)
    )
