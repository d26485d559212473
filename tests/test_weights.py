"""Complex weight design and verification: paper matrices, properties, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import two_rooted_edges, two_rooted_graphs
from hypothesis import given
from hypothesis import strategies as st

import lapform
from lapform import (
    DegenerateDesignError,
    Formation,
    GraphConditionError,
    InfeasibleError,
    InputError,
    LapformWarning,
    NotTwoRootedError,
    design_weights,
    laplacian_from_matrix,
    laplacian_from_weights,
    velocity_laplacian,
)
from lapform.weights import DENSE_MAX


def random_shape(rng, n):
    return rng.normal(size=n) + 1j * rng.normal(size=n)


def assert_kernel_is_similar_formations(lap, atol=1e-9):
    """ker L = S_ξ: L·1 = 0, L·ξ = 0 and exactly two zero singular values."""
    mat = lap.dense()
    xi = lap.formation.points
    scale = max(1.0, np.abs(mat).max())
    assert np.abs(mat @ np.ones(lap.n)).max() < atol * scale
    assert np.abs(mat @ xi).max() < atol * scale * max(1.0, np.abs(xi).max())
    sv = np.linalg.svd(mat, compute_uv=False)
    assert sv[lap.n - 3] > 1e-8 * sv[0]
    assert sv[lap.n - 2] < 1e-9 * sv[0]


class TestPaperMatrices:
    def test_six_robots(self, paper_six):
        lap = laplacian_from_matrix(paper_six.position_laplacian, paper_six.formation)
        chk = lap.verify()
        assert chk.ok and chk.rank == 4 and chk.rank_method == "svd"
        assert_kernel_is_similar_formations(lap)
        ex = lap.verify(exact=True)
        assert ex.ok and ex.exact and ex.rank == 4 and ex.max_shape_residual == 0.0

    def test_five_robots_kernel_gives_the_shape(self, paper_five):
        lap = laplacian_from_matrix(paper_five.position_laplacian)
        assert lap.formation_from_kernel
        # ker L1 is the paper's ξ = [0, 1, 0.5, 0.5+0.5j, 0.5+1j] up to similarity
        assert paper_five.formation.fit(lap.formation.points).residual < 1e-12
        ex = lap.verify(exact=True)
        assert ex.ok
        assert ex.details["formation"] == ["0", "1", "1/2", "1/2 + 1/2j", "1/2 + 1j"]

    def test_six_robot_kernel_exact(self, paper_six):
        ex = laplacian_from_matrix(paper_six.position_laplacian).verify(exact=True)
        assert ex.ok
        assert ex.details["formation"][2:] == ["-1/4", "-1/4 - 5/4j", "-5/4 - 7/4j", "3/4 - 2j"]

    def test_perturbed_weight_fails_both_checks(self, paper_six):
        bad = paper_six.position_laplacian.copy()
        bad[3, 4] += 1e-3
        bad[3, 3] -= 1e-3
        lap = laplacian_from_matrix(bad, paper_six.formation)
        num = lap.verify()
        assert not num.ok and any("L·ξ = 0 fails at row 3" in p for p in num.problems)
        ex = lap.verify(exact=True)
        assert not ex.ok and any("row 3" in p for p in ex.problems)

    def test_matrix_errors(self, paper_six):
        mat = paper_six.position_laplacian.copy()
        with pytest.raises(InputError, match="row 0 of the Laplacian is nonzero"):
            laplacian_from_matrix(np.roll(mat, 2, axis=0))
        bad = mat.copy()
        bad[2, 2] += 1
        with pytest.raises(InputError, match="row 2 of L does not sum to zero: the diagonal"):
            laplacian_from_matrix(bad)
        with pytest.raises(InputError, match="square"):
            laplacian_from_matrix(mat[:, :5])

    def test_weights_triples_equal_matrix(self, paper_six):
        lap = laplacian_from_matrix(paper_six.position_laplacian)
        again = laplacian_from_weights(lap.weights, n=6)
        np.testing.assert_allclose(again.dense(), lap.dense())

    @pytest.mark.parametrize("weights", [None, 5, [(0, 1)], {(0,): 1.0}])
    def test_weights_that_are_not_triples_are_named(self, weights):
        with pytest.raises(InputError, match=r"\(j, i, w_ij\) triples or .* got "):
            laplacian_from_weights(weights, n=3)


class TestDesign:
    def test_paper_six_graph(self, paper_six):
        lap = design_weights(paper_six.position_graph, paper_six.formation)
        assert_kernel_is_similar_formations(lap)
        w = lap.weights
        # each follower's weights sum to one and cancel the shape offsets
        xi = paper_six.formation.points
        for i in range(2, 6):
            row = {j: v for (j, t), v in w.items() if t == i}
            assert sum(row.values()) == pytest.approx(1)
            assert abs(sum(v * (xi[j] - xi[i]) for j, v in row.items())) < 1e-12
        assert lap.verify(exact=True).ok

    def test_least_norm_is_optimal(self, paper_six):
        """Against the pseudo-inverse solution of each follower's constraint system."""
        lap = design_weights(paper_six.position_graph, paper_six.formation)
        xi = paper_six.formation.points
        g = lap.edge_list
        for i in range(2, 6):
            sel = np.flatnonzero(g.targets == i)
            a = xi[g.sources[sel]] - xi[i]
            c = np.vstack([a, np.ones_like(a)])
            w_star = np.linalg.pinv(c) @ np.array([0, 1])
            np.testing.assert_allclose(lap.values[sel], w_star, atol=1e-12)

    def test_socp_matches_closed_form(self, paper_six):
        a = design_weights(paper_six.position_graph, paper_six.formation)
        b = design_weights(paper_six.position_graph, paper_six.formation, method="socp")
        np.testing.assert_allclose(a.values, b.values, atol=1e-6)
        assert b.stats.solver == "CLARABEL" and b.stats.status == "optimal"

    def test_socp_bound_holds(self, paper_six):
        # every follower hears everyone, so the bound has room to bite
        edges = [(j, i) for i in range(2, 6) for j in range(6) if j != i]
        free = design_weights(edges, paper_six.formation)
        cap = 0.9 * np.abs(free.values).max()
        lap = design_weights(edges, paper_six.formation, method="socp", bound=cap)
        assert np.abs(lap.values).max() <= cap * (1 + 1e-6)
        assert lap.verify().ok
        assert np.sum(np.abs(lap.values) ** 2) >= np.sum(np.abs(free.values) ** 2) - 1e-9

    def test_socp_infeasible_bound_names_follower(self, paper_six):
        with pytest.raises(InfeasibleError, match=r"follower \d needs at least"):
            design_weights(paper_six.position_graph, paper_six.formation, method="socp", bound=0.1)

    def test_zero_edges(self):
        edges = [(0, 2), (1, 2), (3, 2), (0, 3), (1, 3), (2, 3)]
        shape = [0, 1, 0.5 + 1j, 0.2 - 1j]
        lap = design_weights(edges, shape, method="socp", zero_edges=[(3, 2)])
        assert (3, 2) not in lap.weights and lap.verify().ok
        with pytest.raises(NotTwoRootedError):
            design_weights(edges, shape, zero_edges=[(0, 2), (3, 2)])
        with pytest.raises(InputError, match="not a weighted edge"):
            design_weights(edges, shape, zero_edges=[(2, 0)])

    def test_follower_with_one_in_neighbour(self):
        with pytest.raises(NotTwoRootedError, match=r"follower 3 has only 1 in-neighbour \(2\)"):
            design_weights([(0, 2), (1, 2), (2, 3)], [0, 1, 1j, 2j])

    def test_not_two_rooted_carries_witness(self):
        edges = [(0, 2), (1, 2), (2, 3), (2, 4), (3, 4), (4, 3)]
        with pytest.raises(NotTwoRootedError, match="cut off when agent 2") as err:
            design_weights(edges, [0, 1, 1j, 2j, 3j + 1])
        assert err.value.result.witness == lapform.Witness(3, 2)

    def test_degenerate_pair_is_named(self):
        # found by search on integer shapes: w_23·w_32 = 1, so L_ff is singular
        edges = [(3, 2), (0, 2), (2, 3), (0, 3), (1, 3)]
        shape = [1j, -2j, -1 - 2j, -1 + 1j]
        with pytest.raises(DegenerateDesignError, match="rank L = 1 < n − 2 = 2"):
            design_weights(edges, shape)
        lap = design_weights(edges, shape, check=False)
        ex = lap.verify(exact=True)
        assert not ex.ok and ex.rank < 2 and any("exactly singular" in p for p in ex.problems)

    def test_edges_into_leaders_are_ignored_with_warning(self):
        edges = [(0, 2), (1, 2), (0, 3), (2, 3), (2, 0)]
        with pytest.warns(LapformWarning, match="point into a leader"):
            lap = design_weights(edges, [0, 1, 1j, 2j + 1])
        assert (2, 0) not in lap.weights

    def test_input_errors(self):
        edges = [(0, 2), (1, 2)]
        with pytest.raises(InputError, match=r"names agent 3, but there are only 3 agents"):
            design_weights([*edges, (0, 3), (1, 3)], [0, 1, 1j], leaders=(0, 1))
        with pytest.raises(InputError, match="n=3 but the graph has 4 nodes"):
            design_weights(lapform.EdgeList(4, np.array([0, 1]), np.array([2, 2])), [0, 1, 1j])
        with pytest.raises(InputError, match="listed twice"):
            design_weights([*edges, (0, 2)], [0, 1, 1j])
        with pytest.raises(InputError, match="method must be"):
            design_weights(edges, [0, 1, 1j], method="magic")
        with pytest.raises(InputError, match="need method='socp'"):
            design_weights(edges, [0, 1, 1j], bound=2.0)

    def test_large_team_is_sparse(self):
        rng = np.random.default_rng(3)
        n = DENSE_MAX + 100
        edges = two_rooted_edges(rng, n, extra=n)
        lap = design_weights(edges, random_shape(rng, n))
        assert sp.issparse(lap.matrix) and lap.matrix.shape == (n, n)
        chk = lap.verify()
        assert chk.ok and chk.rank_method == "lu" and chk.rank == n - 2


class TestProperties:
    @given(two_rooted_graphs(max_n=14), st.integers(0, 2**32 - 1))
    def test_designed_laplacian_has_kernel_s_xi(self, case, seed):
        n, edges, roots = case
        rng = np.random.default_rng(seed)
        shape = random_shape(rng, n)
        try:
            lap = design_weights(edges, shape, leaders=roots)
        except DegenerateDesignError:
            # allowed only if the pair really is degenerate: the unchecked design is singular
            lap = design_weights(edges, shape, leaders=roots, check=False)
            ff, _ = lap.blocks()
            assert np.linalg.cond(ff) > 1e9
            return
        assert_kernel_is_similar_formations(lap)
        chk = lap.verify()
        assert chk.ok and chk.rank == n - 2

    @given(
        two_rooted_graphs(max_n=12),
        st.integers(0, 2**32 - 1),
        st.complex_numbers(max_magnitude=50, allow_nan=False, allow_infinity=False),
        st.complex_numbers(
            min_magnitude=0.05, max_magnitude=50, allow_nan=False, allow_infinity=False
        ),
    )
    def test_weights_invariant_under_similarity(self, case, seed, c1, c2):
        n, edges, roots = case
        shape = random_shape(np.random.default_rng(seed), n)
        a = design_weights(edges, shape, leaders=roots, check=False)
        b = design_weights(edges, c1 + c2 * shape, leaders=roots, check=False)
        np.testing.assert_allclose(a.values, b.values, atol=1e-7 * (1 + np.abs(a.values).max()))

    @given(two_rooted_graphs(max_n=8), st.integers(0, 2**32 - 1))
    def test_exact_verdict_agrees_with_numeric(self, case, seed):
        n, edges, roots = case
        rng = np.random.default_rng(seed)
        shape = rng.integers(-6, 7, size=n) + 1j * rng.integers(-6, 7, size=n)
        try:
            Formation(shape)
        except lapform.InvalidFormationError:
            return
        lap = design_weights(edges, shape, leaders=roots, check=False)
        num, ex = lap.verify(), lap.verify(exact=True)
        assert ex.exact and ex.max_row_sum == 0.0 and ex.max_shape_residual == 0.0
        assert ex.details["max_weight_deviation"] < 1e-9
        if num.sigma_ratio > 1e-6:  # clear numerical verdicts must match the proof
            assert num.ok == ex.ok


class TestVelocityLaplacian:
    def test_matches_paper_h2(self, paper_six):
        h = velocity_laplacian(paper_six.velocity_graph, n=6)
        np.testing.assert_array_equal(h, paper_six.velocity_laplacian)

    def test_paper_h1(self, paper_five):
        h = velocity_laplacian(paper_five.velocity_graph, n=5)
        np.testing.assert_array_equal(h, paper_five.velocity_laplacian)

    def test_unreached_follower(self):
        with pytest.raises(GraphConditionError, match="follower 3 is not reached"):
            velocity_laplacian([(0, 2), (1, 2)], n=4)

    def test_bad_weights(self):
        with pytest.raises(InputError, match="must be positive"):
            velocity_laplacian([(0, 2), (1, 2)], weights=[1.0, -1.0])


def test_to_dict_is_json_safe(paper_six):
    import json

    lap = design_weights(paper_six.position_graph, paper_six.formation)
    d = json.loads(json.dumps(lap.to_dict()))
    assert d["n"] == 6 and len(d["weights"]) == len(d["edges"]) == 9
    json.dumps(lap.verify().to_dict())
    json.dumps(lap.verify(exact=True).to_dict())


def test_no_warnings_on_clean_design(paper_six):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        design_weights(paper_six.position_graph, paper_six.formation).verify()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sparsity": float("nan")}, "sparsity"),
        ({"sparsity": "0.1"}, "sparsity"),
        ({"sparsity": -1.0}, "sparsity"),
        ({"bound": "4"}, "bound"),
        ({"bound": 0.0}, "bound"),
    ],
)
def test_socp_options_are_checked_before_cvxpy(kwargs, match):
    s = lapform.load_scenario("paper-six")
    with pytest.raises(lapform.InputError, match=match):
        lapform.design_weights(
            s.position_graph, s.formation, leaders=s.leaders, method="socp", **kwargs
        )


# --------------------------------------------------------------------------- rank at scale


def test_ill_conditioned_is_not_singular():
    """A large DAG team whose L_ff is badly conditioned keeps rank n − 2, proven by blocks."""
    n = 450  # above DENSE_MAX: the sparse LU path
    rng = np.random.default_rng(0)
    edges = lapform.random_two_rooted(n, extra=0, seed=rng)
    lap = lapform.design_weights(edges, rng.normal(size=n) + 1j * rng.normal(size=n))
    # a rank tolerance no condition estimate passes: only the structural proof can
    chk = lap.verify(rank_tol=0.5)
    assert chk.ok and chk.rank == n - 2
    assert "block-triangular over 448 strongly connected blocks" in chk.rank_method
    assert "ill-conditioned" in chk.details["note"] and chk.details["condition_estimate"] > 2
    assert "ill-conditioned" in chk.summary()


def test_blockwise_rank_proof_finds_real_singularity():
    from lapform.weights import EXACT_BLOCK, _blockwise_nonsingular

    tri = sp.csc_array(np.array([[2.0, 0, 0], [-1, 1, 0], [0, -3, 3]], dtype=complex))
    assert "3 one-follower blocks" in _blockwise_nonsingular(tri, 1e-10)
    zero_diag = sp.csc_array(np.array([[1.0, 0], [-1, 0]], dtype=complex))
    assert _blockwise_nonsingular(zero_diag, 1e-10) is None
    # a 2-cycle whose block is exactly singular, below a nonsingular one
    cyc = sp.csc_array(np.array([[1, -1, 0], [-1, 1, 0], [0, -1, 2]], dtype=complex))
    assert _blockwise_nonsingular(cyc, 1e-10) is None
    cyc_ok = sp.csc_array(np.array([[2, -1, 0], [-1, 2, 0], [0, -1, 2]], dtype=complex))
    assert "1 blocks with an exact nonzero determinant" in _blockwise_nonsingular(cyc_ok, 1e-10)
    # a strongly connected block too big for the exact determinant: singular values
    k = EXACT_BLOCK + 5
    ring = 2 * np.eye(k) - np.roll(np.eye(k), 1, axis=1)
    assert "1 blocks numerically nonsingular" in _blockwise_nonsingular(
        sp.csc_array(ring + 0j), 1e-10
    )
    ring_singular = np.eye(k) - np.roll(np.eye(k), 1, axis=1)
    assert _blockwise_nonsingular(sp.csc_array(ring_singular + 0j), 1e-10) is None


def test_an_ill_conditioned_large_team_is_refused_quickly_naming_the_cause():
    # 10^4 robots, one strongly connected block, the two leaders side by side in the
    # middle: L_ff is numerically singular (condition ~1e10) without a zero pivot; the
    # block is judged by its sparse LU's condition estimate (a dense SVD took minutes)
    from scipy.spatial import cKDTree

    n, k = 10_000, 6
    rng = np.random.default_rng([0, n])
    side = np.sqrt(n)
    z = rng.uniform(0, side, n) + 1j * rng.uniform(0, side, n)
    z = z[np.argsort(np.abs(z - complex(side / 2, side / 2)))]
    pts = np.column_stack([z.real, z.imag])
    tree = cKDTree(pts)
    _, near = tree.query(pts, k + 1)
    _, cand = tree.query(pts, 64)
    earlier = cand < np.arange(n)[:, None]
    assert np.all(earlier[2:].sum(axis=1) >= 2)
    two = np.take_along_axis(cand, np.argsort(~earlier, axis=1, kind="stable")[:, :2], 1)
    src = np.concatenate([near[2:, 1:].ravel(), two[2:].ravel()])
    dst = np.concatenate([np.repeat(np.arange(2, n), k), np.repeat(np.arange(2, n), 2)])
    key = np.unique(src * n + dst)
    edges = np.column_stack([key // n, key % n])
    with pytest.raises(lapform.DegenerateDesignError, match=r"ill-conditioned .*farther apart"):
        lapform.design_weights(edges, z)
    # the same team with its leaders on opposite sides is fine
    edges, xi = lapform.random_swarm(n, seed=0)
    assert lapform.design_weights(edges, xi).verify().ok
