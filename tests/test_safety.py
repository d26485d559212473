"""The safety filter: barriers kept at and between samples, the least-squares projection,
the QP solvers agreeing, walls, stopping (not raising) when nothing is safe."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import InputError, SafetyFilter

#: The speed limit enters the QP as the octagon inscribed in the disk |u| <= v_max.
OCTAGON = np.exp(1j * np.pi / 4 * np.arange(4))


def pairs_of(z):
    i, j = np.triu_indices(z.size, 1)
    return i, j


def closest_on_segments(p, q) -> float:
    """Smallest distance between two robots moving on straight segments p → q.

    For a pair the difference moves linearly, δ(t) = δ0 + t(δ1 − δ0), t in [0, 1]; its
    smallest modulus is at the clipped vertex of the quadratic |δ(t)|².
    """
    i, j = pairs_of(p)
    d0, d1 = p[i] - p[j], q[i] - q[j]
    dd = d1 - d0
    a = np.abs(dd) ** 2
    t = np.where(a > 0, -np.real(d0 * np.conj(dd)) / np.where(a > 0, a, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return float(np.abs(d0 + t * dd).min())


def capped(u, vmax):
    """The nominal command scaled into the disk |u_i| <= v_max (direction kept)."""
    s = np.abs(u)
    return np.where(s > vmax, u * (vmax / np.where(s > 0, s, 1.0)), u)


def in_octagon(u, vmax):
    """The command scaled into the speed octagon inscribed in |u_i| <= v_max: the target
    of the filter's QP."""
    gauge = np.abs(np.real(np.conj(OCTAGON)[:, None] * u[None, :])).max(axis=0)
    cap = vmax * math.cos(math.pi / 8)
    return np.where(gauge > cap, u * (cap / np.where(gauge > 0, gauge, 1.0)), u)


# --------------------------------------------------------------------------- crossing


def cross(n: int, *, jitter: float, steps: int, ds=0.4, vmax=0.5, dt=0.05, radius=2.0):
    """n robots on a circle, each driving to the antipodal point at constant speed."""
    rng = np.random.default_rng(n)
    angle = 2 * np.pi * np.arange(n) / n + jitter * rng.normal(size=n)
    p = radius * np.exp(1j * angle)
    goal = -p
    fil = SafetyFilter(ds, max_speed=vmax)
    statuses, closest = [], np.inf
    for _ in range(steps):
        e = goal - p
        dist = np.abs(e)
        if dist.max() < 1e-9:
            break
        # straight at the goal at v_max, slowing to land on it (collides at the centre)
        nominal = np.where(dist > 0, e / np.maximum(dist, 1e-300), 0) * np.minimum(vmax, dist / dt)
        u, info = fil.filter(p, nominal, dt=dt)
        statuses.append(info.status)
        assert np.all(np.abs(u) <= vmax * (1 + 1e-9))
        q = p + dt * u
        closest = min(closest, closest_on_segments(p, q))
        p = q
    return p, goal, statuses, closest


@pytest.mark.parametrize("n", [4, 6, 8])
def test_crossing_robots_never_come_closer_than_the_safety_distance(n):
    ds = 0.4
    p, goal, statuses, closest = cross(n, jitter=1e-3, steps=600, ds=ds)
    # between samples too (the barrier is convex in the command)
    assert closest >= ds * (1 - 1e-9)
    assert "stopped" not in statuses
    assert "solved" in statuses  # the nominal law collides: the filter had to act
    # a slightly asymmetric crossing resolves: everyone arrives
    assert np.abs(p - goal).max() < 1e-6


def test_symmetric_crossing_is_safe_without_stopping():
    """Exact symmetry is a deadlock of the barrier (every robot pushed back equally), but
    the filter still keeps the distance and never needs the emergency stop."""
    ds = 0.4
    _, _, statuses, closest = cross(6, jitter=0.0, steps=150, ds=ds)
    assert closest >= ds * (1 - 1e-9)
    assert "stopped" not in statuses


# --------------------------------------------------------------------------- the projection


def test_safe_nominal_passes_unchanged():
    fil = SafetyFilter(0.5, max_speed=1.0)
    p = np.array([0, 0.7, 3 + 3j, -4j])
    # 0 and 1 close but separating; 2 and 3 far; robot 2 too fast
    nominal = np.array([-0.5, 0.6 + 0.1j, 1.5 - 2j, 0.2j])
    u, info = fil.filter(p, nominal, dt=0.1)
    assert info.status == "inactive" and not info.active
    assert info.change == 0.0 and info.message == ""
    assert info.constraints == 1
    assert info.min_barrier == pytest.approx(0.7**2 - 0.25, rel=1e-12)
    np.testing.assert_array_equal(u, capped(nominal, 1.0))
    assert abs(u[2]) == pytest.approx(1.0, rel=1e-15)
    # nobody near anybody: nothing to check
    far = np.array([0, 10, 20j])
    u, info = fil.filter(far, np.array([1, -1, 1j]), dt=0.1)
    assert info.status == "inactive" and info.constraints == 0 and info.min_barrier == math.inf
    np.testing.assert_array_equal(u, [1, -1, 1j])


def active_case(seed: int, n: int = 6):
    """Robots on a tight jittered ring driving inwards: several barriers are active."""
    rng = np.random.default_rng(seed)
    p = 0.9 * np.exp(2j * np.pi * (np.arange(n) + 0.1 * rng.random(n)) / n)
    nominal = -p * rng.uniform(0.5, 2.0, n) + 0.3 * (rng.normal(size=n) + 1j * rng.normal(size=n))
    return p, nominal


def reference_qp(fil, p, nominal, dt):
    """The filter's QP written out with cvxpy: min Σ|u_i − u0_i|² over the barrier rows
    G x >= b and the speed octagon |Re(e^{−jkπ/4} u_i)| <= v_max cos(π/8) on every robot,
    for u0 the nominal command scaled into that octagon, solved tight (every robot here
    is coupled to the others by a pair row)."""
    import cvxpy as cp

    n = p.size
    gmat, b, _, _ = fil.constraints(p, dt)
    u0 = in_octagon(capped(nominal, fil.max_speed), fil.max_speed)
    x0 = np.concatenate([u0.real, u0.imag])
    x = cp.Variable(2 * n)
    cap = fil.max_speed * math.cos(math.pi / 8)
    cons = [gmat.toarray() @ x >= b]
    for c in OCTAGON:
        cons.append(cp.abs(c.real * x[:n] + c.imag * x[n:]) <= cap)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(x - x0)), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == "optimal"
    return x.value[:n] + 1j * x.value[n:], gmat, b, u0


def solver_tolerance(solver, u0, best) -> float:
    """How far a solver's answer may be from the exact projection (m/s).

    OSQP's answer is polished (an exact solve on the active set) of the QP with b
    tightened by 1e-7: 1e-5 covers both. ProxQP stops at primal and dual residuals of
    1e-9 (absolute), so on the 1-strongly convex QP its distance to the optimum of the
    tightened QP is of that order: 1e-5 covers it and the tightening. Clarabel stops at a
    duality gap of 1e-8·(1 + |f|) for f = ½|x|² − x0·x; the QP is 1-strongly convex, so
    the distance to the optimum is at most √(2·gap).
    """
    if solver in ("osqp", "proxqp"):
        return 1e-5
    f = 0.5 * np.sum(np.abs(best) ** 2) - np.sum(np.real(np.conj(u0) * best))
    return math.sqrt(2e-8 * (1 + abs(f))) + 1e-6


@pytest.mark.parametrize("solver", ["proxqp", "osqp", "clarabel"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_active_filter_is_the_least_squares_projection(seed, solver):
    fil = SafetyFilter(0.5, max_speed=1.0, solver=solver)
    p, nominal = active_case(seed)
    dt = 0.1
    u, info = fil.filter(p, nominal, dt=dt)
    assert info.status == "solved" and info.active
    best, gmat, b, u0 = reference_qp(fil, p, nominal, dt)
    tol = solver_tolerance(solver, u0, best)
    np.testing.assert_allclose(u, best, rtol=0, atol=tol)
    x = np.concatenate([u.real, u.imag])
    assert np.all(gmat @ x >= b - 1e-9)  # feasible, with the tightening to spare
    proj = np.abs(np.real(np.conj(OCTAGON)[:, None] * u[None, :]))
    assert np.all(proj <= fil.max_speed * math.cos(math.pi / 8) * (1 + 1e-6))
    # optimal: no feasible command is closer to the nominal one (to solver accuracy)
    assert np.sum(np.abs(u - u0) ** 2) <= np.sum(np.abs(best - u0) ** 2) + 2 * tol
    change = np.abs(u - capped(nominal, fil.max_speed)).max()  # from the speed-limited one
    assert info.change == pytest.approx(change, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_only_the_groups_with_a_broken_barrier_are_changed(seed):
    """The QP separates over the groups of robots its pair rows couple: a far group whose
    barriers all hold keeps its nominal commands exactly (even at full speed, outside the
    QP's speed octagon), and the other group gets the answer of its own QP."""
    fil = SafetyFilter(0.5, max_speed=1.0)
    p, nominal = active_case(seed)
    rng = np.random.default_rng(seed)
    far = 20 + 0.8 * np.arange(4) + 0.05j * rng.random(4)  # pair rows that all hold
    free = np.exp(1j * (np.pi / 4 + 0.01 * rng.random(4)))  # |u| = v_max along a face normal
    u, info = fil.filter(np.concatenate([p, far]), np.concatenate([nominal, free]), dt=0.1)
    assert info.status == "solved"
    np.testing.assert_array_equal(u[p.size :], free)
    best, _, _, u0 = reference_qp(fil, p, nominal, 0.1)
    np.testing.assert_allclose(u[: p.size], best, rtol=0, atol=solver_tolerance("osqp", u0, best))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("solver", ["proxqp", "osqp"])
def test_the_solvers_agree_with_clarabel(seed, solver):
    p, nominal = active_case(seed, n=8)
    a, ia = SafetyFilter(0.5, max_speed=1.0, solver=solver).filter(p, nominal, dt=0.1)
    b, ib = SafetyFilter(0.5, max_speed=1.0, solver="clarabel").filter(p, nominal, dt=0.1)
    assert ia.status == ib.status == "solved"
    u0 = capped(nominal, 1.0)
    tol = solver_tolerance(solver, u0, a) + solver_tolerance("clarabel", u0, a)
    np.testing.assert_allclose(a, b, rtol=0, atol=tol)


# --------------------------------------------------------------------------- walls


def wall_distance(gm, z) -> np.ndarray:
    """Exact distance from points to the union of the occupied cell squares."""
    rows, cols = np.nonzero(gm.occupied)
    centres = gm.origin + gm.resolution * (cols + 1j * rows)
    half = gm.resolution / 2
    z = np.atleast_1d(z)[:, None]
    dx = np.maximum(np.abs(z.real - centres.real) - half, 0)
    dy = np.maximum(np.abs(z.imag - centres.imag) - half, 0)
    return np.hypot(dx, dy).min(axis=1)


@pytest.mark.parametrize("solver", ["proxqp", "osqp", "clarabel"])
@pytest.mark.parametrize(
    "start, heading",
    [
        pytest.param(1 + 2j, 1 + 0j, id="head-on"),
        pytest.param(1 + 1j, 0.8 + 0.6j, id="into-the-corner"),
        pytest.param(1 + 2.5j, 1 + 0.15j, id="sliding-along"),
    ],
)
def test_robot_driven_at_a_wall_stops_short_of_it(start, heading, solver):
    # walls: x >= 4 and y >= 3 (an inside corner at (4, 3))
    gm = lapform.GridMap.from_shapes(6, 5, rectangles=[(4, 0, 6, 5), (0, 3, 6, 5)], resolution=0.1)
    wd, vmax, dt = 0.3, 0.5, 0.1
    fil = SafetyFilter(0.4, max_speed=vmax, grid_map=gm, wall_distance=wd, solver=solver)
    p = np.array([start])
    u0 = np.array([heading / abs(heading) * vmax])
    closest = np.inf
    for k in range(150):
        u, info = fil.filter(p, u0, dt=dt)
        assert info.status in ("inactive", "solved"), f"step {k} at {p[0]:.4f}: {info.message}"
        q = p + dt * u
        # at and between the samples
        closest = min(closest, wall_distance(gm, p + np.linspace(0, 1, 11) * (q - p)).min())
        p = q
    assert closest >= wd * (1 - 1e-9)
    # and it got there: the barrier covers each cell by a disk of half its diagonal, so
    # the robot ends within that much more than wd of the wall
    assert wall_distance(gm, p)[0] <= wd + gm.resolution / math.sqrt(2)


def test_robot_driven_at_the_map_border_stays_inside():
    """A GridMap counts everything outside it as occupied, so its border is a wall too."""
    gm = lapform.GridMap.from_shapes(6, 4, resolution=0.1)  # an empty room
    x0, x1, _, _ = gm.extent
    wd, vmax, dt = 0.3, 0.5, 0.1
    fil = SafetyFilter(0.4, max_speed=vmax, grid_map=gm, wall_distance=wd)
    p = np.array([3 + 2j])
    for _ in range(100):
        u, _ = fil.filter(p, np.array([vmax + 0j]), dt=dt)
        p = p + dt * u
    assert x0 + wd <= p[0].real <= x1 - wd, f"the robot left the room: x = {p[0].real:.3f}"


# --------------------------------------------------------------------------- stopping, errors


def test_no_safe_command_stops_the_team_and_says_why():
    fil = SafetyFilter(0.5, max_speed=1.0)
    # 0.1 m apart: h = −0.24 must grow by γ|h| = 0.072 in one step, but 2·dt·|δ|·|Δu| is
    # at most 2·0.1·0.1·2 = 0.04
    p = np.array([0, 0.1, 3 + 0j])
    u, info = fil.filter(p, np.array([1, -1, 0.5j]), dt=0.1)
    assert info.status == "stopped" and info.active
    np.testing.assert_array_equal(u, np.zeros(3))
    assert "infeasible" in info.message
    assert info.min_barrier == pytest.approx(0.01 - 0.25)
    assert info.change == pytest.approx(1.0)


@pytest.mark.parametrize("solver", ["proxqp", "osqp", "clarabel"])
def test_two_robots_at_one_point_stop_the_team_at_once(solver):
    # their barrier row is all zeros with a positive bound: no command keeps it. ProxQP
    # alone would iterate for about a minute before giving up; capped, the step stops
    # quickly and says why
    fil = SafetyFilter(0.5, max_speed=1.0, solver=solver)
    p = np.array([0, 0, 3 + 0j])
    t0 = time.perf_counter()
    u, info = fil.filter(p, np.array([1, -1, 0.5j]), dt=0.1)
    assert time.perf_counter() - t0 < 5.0
    assert info.status == "stopped" and "infeasible" in info.message
    np.testing.assert_array_equal(u, np.zeros(3))


def test_bad_filter_settings_are_refused():
    fil = SafetyFilter(0.5, max_speed=1.0, sensing_radius=0.6)
    p = np.array([0, 1, 2j])
    # d_s + 2·v_max·dt = 0.7 > 0.6: a pair could jump the barrier in one step
    with pytest.raises(InputError, match=r"sensing_radius 0\.6 m is too small .* 0\.7 m"):
        fil.filter(p, np.zeros(3), dt=0.1)
    assert fil.filter(p, np.zeros(3), dt=0.04)[1].status == "inactive"  # 0.6 is enough here
    for gamma in (0.0, -0.1, 1.0001, 2.0):
        with pytest.raises(InputError, match="gamma"):
            SafetyFilter(0.5, max_speed=1.0, gamma=gamma)
    for gamma in (math.nan, math.inf):
        with pytest.raises(InputError, match="gamma"):
            SafetyFilter(0.5, max_speed=1.0, gamma=gamma)
    SafetyFilter(0.5, max_speed=1.0, gamma=1.0)  # the bound itself is allowed
    with pytest.raises(InputError, match="safety_distance"):
        SafetyFilter(0.0, max_speed=1.0)
    with pytest.raises(InputError, match="max_speed"):
        SafetyFilter(0.5, max_speed=-1.0)
    with pytest.raises(InputError, match="solver"):
        SafetyFilter(0.5, max_speed=1.0, solver="gurobi")


@pytest.mark.parametrize(
    ("positions", "nominal", "dt", "match"),
    [
        ([0, 1, 2j], [1, np.nan, 0], 0.1, r"nominal: entry 1 .* not finite"),
        ([0, 1, 2j], [1, 0], 0.1, r"nominal: expected 3 commands"),
        ([0, np.nan, 2j], [0, 0, 0], 0.1, r"positions: entry 1 .* not finite"),
        ([0, 1, 2j], [0, 0, 0], 0.0, r"dt must be a positive number"),
        ([0, 1, 2j], [0, 0, 0], -0.1, r"dt must be a positive number"),
        ([0, 1, 2j], [0, 0, 0], math.nan, r"dt must be a finite number"),
        ([0, 1, 2j], [0, 0, 0], 1e308, r"dt = 1e\+308 s is too large"),
        ([0, 1, 2j], [0, 0, 0], "0.1", r"dt must be a number"),
    ],
)
def test_bad_data_is_refused_not_passed_as_inactive(positions, nominal, dt, match):
    # NaN commands came back unchanged as "inactive", a short command list was
    # returned short, dt = 0 or NaN gave the nominal command, and dt = 1e308 made the
    # QP solver raise its own error
    fil = SafetyFilter(0.5, max_speed=1.0)
    with pytest.raises(InputError, match=match):
        fil.filter(np.array(positions, dtype=complex), np.array(nominal, dtype=complex), dt=dt)


def test_the_barrier_rows_check_their_inputs_too():
    fil = SafetyFilter(0.5, max_speed=1.0)
    with pytest.raises(InputError, match="positions: entry 0"):
        fil.pairs(np.array([np.inf, 1.0]), dt=0.1)
    with pytest.raises(InputError, match="dt must be a positive number"):
        fil.constraints(np.array([0.0, 1.0]), dt=-1.0)


@pytest.mark.parametrize("count", [-3, 0, "x", 2.5, True])
def test_walls_per_robot_must_be_a_positive_count(count):
    with pytest.raises(InputError, match="walls_per_robot"):
        SafetyFilter(0.5, max_speed=1.0, walls_per_robot=count)


@pytest.mark.parametrize("solver", ["proxqp", "osqp", "clarabel"])
def test_a_solver_that_fails_stops_the_team_with_its_reason(solver, monkeypatch):
    from lapform import safety

    def broken(*args, **kwargs):
        raise RuntimeError("factorisation failed")

    monkeypatch.setattr(safety, "_run_proxqp", broken)
    monkeypatch.setattr(safety, "_run_osqp", broken)
    monkeypatch.setattr(safety, "_run_clarabel", broken)
    fil = SafetyFilter(0.5, max_speed=1.0, solver=solver)
    p = np.array([0.0, 0.8])
    u, info = fil.filter(p, np.array([1.0, -1.0]), dt=0.1)
    assert info.status == "stopped"
    np.testing.assert_array_equal(u, np.zeros(2))
    assert "failed (RuntimeError: factorisation failed)" in info.message


# --------------------------------------------------------------------------- property


@st.composite
def spaced_teams(draw):
    """Robots on a jittered, rotated grid with every pair at least d_s apart (some exactly),
    random nominal commands up to twice the speed limit."""
    n = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    slack = draw(st.sampled_from([0.0, 0.05, 0.3, 1.0]))
    gamma = draw(st.sampled_from([0.05, 0.3, 1.0]))
    rng = np.random.default_rng(seed)
    ds = 0.5
    side = math.ceil(math.sqrt(n)) + 1
    cells = rng.permutation(side * side)[:n]
    spacing = ds * (1 + slack)
    grid = spacing * (cells % side + 1j * (cells // side))
    # jitter of at most slack·d_s/2 each keeps every pair >= spacing − slack·d_s = d_s
    jitter = 0.5 * slack * ds * rng.random(n) * np.exp(2j * np.pi * rng.random(n))
    p = (grid + jitter) * np.exp(2j * np.pi * rng.random())
    nominal = 2 * rng.random(n) * np.exp(2j * np.pi * rng.random(n))
    return p, nominal, gamma


@settings(max_examples=40, deadline=None)
@given(spaced_teams(), st.sampled_from(["proxqp", "osqp", "clarabel"]))
def test_filtered_step_keeps_every_barrier(team, solver):
    p, nominal, gamma = team
    ds, vmax, dt = 0.5, 1.0, 0.1
    fil = SafetyFilter(ds, max_speed=vmax, gamma=gamma, solver=solver)
    u, info = fil.filter(p, nominal, dt=dt)
    assert info.status in ("inactive", "solved", "stopped")
    assert np.all(np.abs(u) <= vmax * (1 + 1e-9))
    q = p + dt * u
    i, j = pairs_of(p)
    # every pair, constrained or not (the sensing radius covers one step of both)
    assert np.abs(q[i] - q[j]).min() >= ds * (1 - 1e-9)
    assert closest_on_segments(p, q) >= ds * (1 - 1e-9)
    # the constrained pairs shrink their barrier by at most the factor 1 − γ
    pr = fil.pairs(p, dt)
    h = np.abs(p[pr[:, 0]] - p[pr[:, 1]]) ** 2 - ds**2
    h_next = np.abs(q[pr[:, 0]] - q[pr[:, 1]]) ** 2 - ds**2
    assert np.all(h_next >= (1 - gamma) * h - 1e-9 * ds**2)
    if info.status == "inactive":
        np.testing.assert_array_equal(u, capped(nominal, vmax))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1), st.floats(0.0, 3.0))
def test_the_filter_groups_are_the_connected_components(n, seed, density):
    """The filter's vectorised grouping labels every robot with the smallest robot of its
    connected component of the pair graph, as scipy's connected_components partitions it."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    from lapform.safety import _components

    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, n, size=(int(density * n), 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    label = _components(pairs, n)
    graph = sp.coo_array((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    count, ref = connected_components(graph, directed=False)
    smallest = np.full(count, n)
    np.minimum.at(smallest, ref, np.arange(n))
    np.testing.assert_array_equal(label, smallest[ref])
