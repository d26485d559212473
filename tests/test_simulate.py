"""Closed-loop simulation: exactness, agreement with solve_ivp, steady state, scaling."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import two_rooted_graphs
from hypothesis import example, given, settings
from hypothesis import strategies as st

import lapform
from lapform import FormationSystem, InputError, LapformWarning, simulate


@pytest.fixture(scope="module", params=["paper-five", "paper-six"])
def paper(request):
    s = lapform.load_scenario(request.param)
    return s, lapform.design(s)


def run(s, system, **kw):
    kw.setdefault("timepts", np.linspace(0, 20, 2001))
    kw.setdefault("leader_velocity", s.leader_velocity)
    return simulate(system, s.initial_positions, **kw)


class TestLinear:
    def test_exact_methods_agree_with_solve_ivp(self, paper):
        s, system = paper
        # ZOH and Taylor are exact to roundoff; the reference is the inexact side, so it is
        # run tight (DOP853, rtol 1e-12) and the tolerance is relative to the positions'
        # size, a hundred times the reference's own tolerance over the 2000 samples
        ref = run(s, system, method="solve_ivp", rtol=1e-12, atol=1e-14)
        scale = max(1.0, float(np.abs(ref.positions).max()))
        for m in ("zoh", "taylor"):
            tr = run(s, system, method=m)
            assert tr.method == m
            assert np.abs(tr.positions - ref.positions).max() < 1e-10 * scale
        zoh, tay = run(s, system, method="zoh"), run(s, system, method="taylor")
        assert np.abs(zoh.positions - tay.positions).max() < 1e-10

    def test_steady_state_is_eq_12_13(self, paper):
        """After convergence: p = (c1 + V0 t)·1 + c2·ξ with c1, c2 from the leaders."""
        s, system = paper
        tr = run(s, system, timepts=np.linspace(0, 60, 601))
        p_end = tr.positions[-1]
        lead = list(system.leaders)
        expected = s.formation.place(p_end[lead], system.leaders)
        assert np.abs(p_end - expected).max() < 1e-6
        # the leaders moved exactly with V0
        np.testing.assert_allclose(p_end[lead], s.initial_positions[lead] + 60 * s.leader_velocity)
        # followers' velocity estimates reached V0
        assert np.abs(tr.velocities[-1] - s.leader_velocity).max() < 1e-6
        assert tr.formation_error()[-1] < 1e-6

    def test_inputs_are_the_position_rates(self, paper):
        s, system = paper
        tr = run(s, system, timepts=np.linspace(0, 5, 5001))
        rate = np.gradient(tr.positions, tr.timepts, axis=0)
        assert np.abs(rate[5:-5] - tr.inputs[5:-5]).max() < 1e-4 * np.abs(tr.inputs).max()

    def test_piecewise_velocity_needs_no_restart(self, paper):
        s, system = paper
        sched = ([0.0, 3.00041, 9.0], [0.5 + 0.5j, 1j, [0.2, -0.3j]])
        exact = run(s, system, leader_velocity=sched, method="zoh")
        tay = run(s, system, leader_velocity=sched, method="taylor")
        ode = run(s, system, leader_velocity=sched, method="solve_ivp", rtol=1e-11, atol=1e-13)
        assert np.abs(exact.positions - tay.positions).max() < 1e-10
        assert np.abs(exact.positions - ode.positions).max() < 1e-7
        # leader 0 integrates its schedule exactly, the off-grid break included
        np.testing.assert_allclose(
            exact.positions[-1, 0],
            s.initial_positions[0] + 3.00041 * (0.5 + 0.5j) + (9 - 3.00041) * 1j + 11 * 0.2,
            atol=1e-12,
        )

    def test_callable_velocity(self, paper):
        s, system = paper
        tr = run(s, system, leader_velocity=lambda t: s.leader_velocity, atol=1e-13)
        assert tr.method == "solve_ivp"
        assert np.abs(tr.positions - run(s, system).positions).max() < 1e-7
        turning = run(s, system, leader_velocity=lambda t: 0.3 * np.exp(0.1j * t))
        # the leaders follow the callable exactly: p_0(t) = p_0(0) + 3j (1 − e^{0.1jt})
        t = turning.timepts
        np.testing.assert_allclose(
            turning.positions[:, 0],
            s.initial_positions[0] + 3j * (1 - np.exp(0.1j * t)),
            atol=1e-8,
        )

    def test_unpacks_like_python_control(self, paper):
        s, system = paper
        t, p = run(s, system)
        assert t.shape == (2001,) and p.shape == (2001, s.n)


class TestScaling:
    def test_distance_and_scale_converge(self, paper):
        s, system = paper
        xi = s.formation.points
        r = 2.5 * abs(xi[0] - xi[1])
        tr = run(s, system, timepts=np.linspace(0, 60, 1201), leader_distance=r, scaling_gain=0.5)
        assert tr.leader_gap()[-1] == pytest.approx(r, rel=1e-6)
        assert tr.scale()[-1] == pytest.approx(r / abs(xi[0] - xi[1]), rel=1e-6)
        assert tr.formation_error()[-1] < 1e-5

    def test_shrink_then_restore(self, paper):
        s, system = paper
        xi = s.formation.points
        big = 2 * abs(xi[0] - xi[1])
        sched = ([0.0, 20.0, 40.0], [big, big / 2, big])
        tr = run(
            s, system, timepts=np.linspace(0, 100, 2001), leader_distance=sched, scaling_gain=1.0
        )
        gap = tr.leader_gap()
        t = tr.timepts
        assert gap[np.searchsorted(t, 19.9)] == pytest.approx(big, rel=1e-4)
        assert gap[np.searchsorted(t, 39.9)] == pytest.approx(big / 2, rel=1e-4)
        assert gap[-1] == pytest.approx(big, rel=1e-4)
        assert tr.formation_error()[-1] < 1e-5
        np.testing.assert_allclose(tr.leader_distance[np.searchsorted(t, 30)], big / 2)

    def test_both_schedules_changing_at_once(self, paper):
        s, system = paper
        xi = s.formation.points
        big = 2 * abs(xi[0] - xi[1])
        tr = run(
            s,
            system,
            timepts=np.linspace(0, 40, 801),
            leader_velocity=([0.0, 10.0], [s.leader_velocity, 0.1 + 0.3j]),
            leader_distance=([0.0, 10.0], [big, big / 2]),
            scaling_gain=1.0,
        )
        assert tr.leader_gap()[-1] == pytest.approx(big / 2, rel=1e-3)


class TestErrors:
    def test_bad_inputs(self, paper):
        s, system = paper
        with pytest.raises(InputError, match="expected"):
            simulate(system, s.initial_positions[:-1], timepts=[0, 1])
        p = s.initial_positions.copy()
        p[2] = np.nan
        with pytest.raises(InputError, match="not finite"):
            simulate(system, p, timepts=[0, 1])
        p = s.initial_positions.copy()
        p[1] = p[0]
        with pytest.raises(InputError, match="same point"):
            simulate(system, p, timepts=[0, 1])
        with pytest.raises(InputError, match="positive"):
            simulate(
                system, s.initial_positions, timepts=[0, 1], leader_distance=-1.0, scaling_gain=1.0
            )
        with pytest.raises(InputError, match="go together"):
            simulate(system, s.initial_positions, timepts=[0, 1], leader_distance=1.0)
        with pytest.raises(InputError, match="increasing"):
            simulate(system, s.initial_positions, timepts=[0, 1, 1])

    def test_unstable_is_refused_then_warned(self, paper):
        s, system = paper
        d = system.d.copy()
        d[system.followers] *= -1
        bad = FormationSystem(system.laplacian, d, system.H)
        with pytest.raises(InputError, match="NOT stable"):
            run(s, bad)
        with pytest.warns(LapformWarning, match="NOT stable"):
            tr = run(s, bad, allow_unstable=True, timepts=np.linspace(0, 2, 21))
        assert np.all(np.isfinite(tr.positions))


# a Ballantine design with margin 1.3e-4: it converges, over 3e5 s
_SLOW_EDGES = "86 84 87 89 26 64 61 60 67 41 40 49 43 14 10 17 15 13 04 01 75 94 93 56 54 50 53 37"
SLOW_DESIGN = (10, [(int(e[0]), int(e[1])) for e in _SLOW_EDGES.split()], (8, 2))


@settings(max_examples=30)
@given(two_rooted_graphs(max_n=10), st.integers(0, 2**32 - 1))
@example(SLOW_DESIGN, 1)
def test_random_certified_designs_converge_to_the_shape(case, seed):
    n, edges, roots = case
    rng = np.random.default_rng(seed)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    try:
        lap = lapform.design_weights(edges, shape, leaders=roots)
    except lapform.DegenerateDesignError:
        return
    gains = lapform.design_gains(lap, method="ballantine", bound=5.0)
    system = FormationSystem(lap, gains, edges)
    rate = min(system.formation_margin(), system.velocity_margin())
    # 40 time constants of the slowest mode, however slow: the samples are exact
    horizon = 40.0 / rate
    p0 = rng.normal(size=n) * 3 + 1j * rng.normal(size=n) * 3
    if abs(p0[roots[0]] - p0[roots[1]]) < 1e-3:
        return
    tr = simulate(system, p0, timepts=np.linspace(0, horizon, 401), leader_velocity=0.2 - 0.1j)
    scale = np.abs(tr.positions[-1]).max() + 1
    assert tr.formation_error()[-1] < 1e-6 * scale * n
    fit = tr.fit()
    assert abs(fit.c2[-1]) > 0  # a proper similar formation, not a collapse
