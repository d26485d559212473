"""The closed-loop formation system and its python-control state space."""

from __future__ import annotations

import control
import numpy as np
import pytest

import lapform
from lapform import FormationSystem, InputError, design, realify


@pytest.fixture(scope="module")
def six():
    return design("paper-six")


def test_design_uses_the_scenarios_matrices(six):
    s = lapform.load_scenario("paper-six")
    np.testing.assert_allclose(six.L, s.position_laplacian, atol=1e-14)
    np.testing.assert_array_equal(six.d, s.gains)
    np.testing.assert_array_equal(six.H, s.velocity_laplacian)
    assert six.formation_margin() == pytest.approx(1.0571, abs=1e-4)
    assert six.velocity_margin() > 0


def test_closed_loop_is_eq_11(six):
    a = six.closed_loop_matrix()
    n = six.n
    np.testing.assert_allclose(a[:n, :n], -np.diag(six.d) @ six.L)
    np.testing.assert_array_equal(a[:n, n:], np.eye(n))
    np.testing.assert_array_equal(a[n:, n:], -six.H)


def test_realify_acts_like_the_complex_matrix():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3))
    z = rng.normal(size=3) + 1j * rng.normal(size=3)
    out = realify(m) @ np.concatenate([z.real, z.imag])
    np.testing.assert_allclose(out[:3] + 1j * out[3:], m @ z)
    for bad in (z, "M", [["a", "b"], ["c", "d"]]):
        with pytest.raises(InputError, match="realify needs a numeric 2-D matrix"):
            realify(bad)


def test_statespace_matches_complex_dynamics(six):
    ss = six.to_statespace()
    assert isinstance(ss, control.StateSpace)
    k = six.followers.size
    assert ss.nstates == 4 * k and ss.ninputs == 8 and ss.noutputs == 2 * k
    a, _ = six.follower_matrices()
    lam_c = np.sort_complex(np.concatenate([np.linalg.eigvals(a), np.conj(np.linalg.eigvals(a))]))
    np.testing.assert_allclose(np.sort_complex(control.poles(ss)), lam_c, atol=1e-9)
    assert ss.input_labels[0] == "Re p0" and ss.output_labels[0] == "Re p2"


def test_dc_gain_lands_on_the_similar_formation(six):
    """Leaders at c1 + c2·ξ_l: the followers settle at c1 + c2·ξ_f."""
    xi = six.formation.points
    c1, c2 = 2 - 1j, 0.5 + 0.5j
    p_l = c1 + c2 * xi[[0, 1]]
    gain = np.asarray(control.dcgain(six.to_statespace()))
    u = np.array([p_l.real[0], p_l.real[1], 0, 0, p_l.imag[0], p_l.imag[1], 0, 0])
    y = gain @ u
    k = six.followers.size
    np.testing.assert_allclose(y[:k] + 1j * y[k:], c1 + c2 * xi[2:], atol=1e-9)


def test_error_output_is_zero_at_steady_state(six):
    ss = six.to_statespace(output="error")
    gain = np.asarray(control.dcgain(ss))
    np.testing.assert_allclose(gain[:, [0, 1, 4, 5]], 0, atol=1e-9)


def test_inputs_validated(six):
    with pytest.raises(InputError, match="gain of leader 0"):
        FormationSystem(six.L, [2] + [1] * 5, six.H)
    with pytest.raises(InputError, match="expected 6 gains"):
        FormationSystem(six.L, [1] * 4, six.H)
    with pytest.raises(InputError, match="does not sum to zero"):
        FormationSystem(six.L, six.d, six.H + np.eye(6) * np.r_[0, 0, 1, 0, 0, 0])
    with pytest.raises(InputError, match="output must be"):
        six.to_statespace(output="speed")


def test_velocity_graph_instead_of_matrix(six):
    s = lapform.load_scenario("paper-six")
    sys2 = FormationSystem(six.laplacian, six.d, s.velocity_graph)
    np.testing.assert_array_equal(sys2.H, six.H)


def test_design_fills_in_missing_parts(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        'name = "square"\n[formation]\npoints = [[0, 0], [1, 0], [1, 1], [0, 1]]\n'
        "[graph]\nposition = [[0, 2], [1, 2], [0, 3], [1, 3], [2, 3]]\n"
        '[gains]\nmethod = "ballantine"\nbound = 3.0\n'
    )
    sysm = design(str(p))
    assert sysm.laplacian.method == "least-norm"
    assert sysm.gain_design is not None and sysm.gain_design.method == "ballantine"
    assert np.abs(sysm.d).max() <= 3 + 1e-9 and sysm.formation_margin() > 0


def test_shape_from_the_kernel_of_a_bare_matrix():
    s = lapform.load_scenario("paper-six")
    bare = lapform.FormationSystem(np.asarray(s.position_laplacian), s.gains, s.velocity_laplacian)
    assert bare.formation is None
    known = s.formation.points
    for exact in (False, True):
        xi = bare.shape(exact=exact).points
        # the kernel gives ξ with ξ_0 = 0, ξ_1 = 1: the known shape up to similarity
        assert xi[0] == 0 and xi[1] == 1
        np.testing.assert_allclose(xi, (known - known[0]) / (known[1] - known[0]), atol=1e-12)
    # simulate measures the formation error against it
    traj = lapform.simulate(
        bare, s.initial_positions, timepts=np.linspace(0, 30, 31), leader_velocity=0.1
    )
    assert traj.formation_error()[-1] < 1e-6


def test_a_singular_follower_block_has_no_shape():
    # followers 2 and 3 hear only the same leader 0 with the same weight: L_ff is singular
    lap = np.array([[0, 0, 0, 0], [0, 0, 0, 0], [-1, 0, 2, -1], [-1, 0, -1, 2]], dtype=complex)
    lap[2] = [-1, 0, 1, 0]
    lap[3] = [-2, 0, 2, 0]
    system = lapform.FormationSystem(lap, [1, 1, 1, 1], np.zeros((4, 4)))
    with pytest.raises(lapform.DegenerateDesignError):
        system.shape()
