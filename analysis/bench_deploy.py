"""Benchmark the deployed controller: per-step cost against the all-pairs barrier QP robot
simulators ship, and seeded random starts of a unicycle team in a walled arena.

Run from the repository root::

    python analysis/bench_deploy.py            # N = 10, 30, 100, 300; 50 starts (~2.5 min, 2 cores)
    python analysis/bench_deploy.py --quick    # N = 10, 30, 100; 10 starts
    python analysis/bench_deploy.py --jobs 1   # the random starts one after the other
    python analysis/bench_deploy.py --diagnose # and re-run the unconverged starts

Part 1: per-step time
---------------------
For each N a seeded random team (``random_two_rooted(N, extra=N // 10)``, least-norm
weights for a random shape, Ballantine gains with |d_i| <= 1, unit velocity weights) on
a jittered square grid. Single integrators, dt = 0.033 s (the Robotarium's step), v_max =
0.2 m/s, safety distance d_s = 0.3 m. Contenders, each timed as the median of
``--reps`` calls after one warm-up call:

  controller   ``Controller.step`` without a filter: the law, saturation, governor;
  proxqp       ``SafetyFilter.filter`` with its default ``solver="proxqp"`` (pairs from a
               k-d tree within the sensing radius, the QP solved only for the groups of
               robots a broken barrier couples);
  osqp         the same with ``solver="osqp"``;
  clarabel     the same with ``solver="clarabel"``;
  all-pairs    the baseline: the Robotarium's ``create_single_integrator_barrier_certificate``
               (rps/utilities/barrier_certificates.py of robotarium_python_simulator),
               re-implemented operation for operation: a Python loop over all N(N−1)/2
               pairs fills a dense A with rows −2(x_i − x_j)ᵀ(u_i − u_j) <= γ h_ij³,
               h = |x_i − x_j|² − d_s², γ = 100 (its default barrier_gain); the nominal
               is scaled to the magnitude limit (the QP's answer is not limited, as
               there); ``cvxopt.solvers.qp`` with H = 2I
               (cvxopt sparse), f = −2 u_nom, and the solver options that module sets on
               import (show_progress off, reltol = feastol = 1e-2, maxiters = 50: looser
               and so faster than cvxopt's defaults). The whole call is timed, as a user
               pays it; the QP's own share is printed next to it.

The scenario makes the QP bind. The grid is spaced 1.1·d_s (±0.03·d_s jitter per
coordinate), and every robot drives at v_max along ((−1)^col, (−1)^row)/√2, so each robot
closes head-on on one horizontal and one vertical neighbour. Not the ~1.5·d_s one might
guess: lapform's sampled barrier h[k+1] >= (1 − γ) h[k] with γ = 0.3 binds a pair
closing at speed c only when 2·dt·r·c > γ (r² − d_s²), which for c = 2·v_max and dt =
0.033 s means r < 1.16·d_s; at 1.5·d_s the filter only checks and returns ("inactive"),
and timing that would flatter it. The script prints the status of every filter call
(it must be "solved") and, for every contender's answer, the smallest pair distance after
the step, |x_i + dt·u_i − x_j − dt·u_j|, the number of binding rows and the mean speed
left to the robots, so the times are of equally safe answers. The two barriers are
different (lapform's discrete one with γ = 0.3, the Robotarium's continuous one with a
cubic class-K function, far more conservative near d_s), so the answers differ; the
comparison is the time to a safe command for the same step. BLAS threads are left at
their defaults (cvxopt's dense algebra may use both cores; OSQP and Clarabel use one).
A contender whose ``--reps`` calls would take longer than ``--budget`` seconds (5) gets
fewer (the table gives the count), down to the warm-up call alone (the all-pairs QP at
N = 300, ~40 s). Each filter's own answer is checked: the script counts the QPs that
lapform re-solved with Clarabel (after a solver failure or an answer failing the
barrier check) inside the time measured.

The budget is for the loop a robot runs, not one call: from the same crowd, 60
steps of ``Controller.step`` with its own filter (``safety=SafetyFilter(d_s,
v_max)``), every robot advanced by what it sends, so the QP keeps binding as the crowd
presses on; and the same with the filter called beside the controller on the crowd's
closing commands. Budget: the median ``Controller.step`` with the filter <= 5 ms at
N = 100.

Part 2: random starts
---------------------
The paper's six-robot team (scenario "paper-six": its L2 wrapped with
``laplacian_from_matrix``, H2, gains from ``design_gains(lap, bound=1.0, seed=0,
sample_period=0.033)``) as unicycles, ``Unicycle(0.05, max_speed=0.2,
max_turn_rate=3.6)``, dt = 0.033 s, v_max = 0.2 m/s, d_s = 0.3 m between robot centres
(body radius ~0.1 m plus clearance; the controller's filter keeps d_s + 2·0.05 = 0.4 m
between the look-ahead points, which keeps d_s between the centres), in a 6 m × 4 m
GridMap (resolution 0.05 m) with 0.1 m walls drawn along its border, as a map of a
real arena holds them (the filter also treats the outside of the map as a wall, which
here lies behind the drawn walls).

Where the formation ends up. With no leader velocity the leaders hold the reference
they start at, and the shape is then fixed by the two leaders alone: follower i's place
is p_0 + (p_1 − p_0)·ξ_i / ξ_1. Leaders dropped at random would ask for a formation of
random size and orientation, mostly crossing the walls, and the run could never converge
for reasons that are not the controller's. So the leaders start on the placement
``fit_to_arena`` returns (the largest in the walls' interior with 0.3 m kept from them,
closest pair >= 0.4 m), or on its half-turn about the arena's centre (which fits equally),
with random headings, and the four followers start anywhere at random. There is little
else to choose: the shape's closest pair is 0.088 of its extent, so a 0.4 m closest pair
needs an extent of 4.6 m, and the arena allows at most 4.9 m; the placement is unique up
to the half-turn and a few per cent of scale. The leader velocity is zero: the arena is
closed, and a moving formation would drive into a wall.

Starts (seeded, ``default_rng([seed, k])``): the followers' look-ahead points uniform in
the interior less 0.3 m, redrawn until every pair of look-ahead points is >= 0.45 m apart;
headings uniform. Each start runs ``--duration`` simulated seconds (default 120 s: the
farthest start is ~5 m from its place, 25 s at v_max) and is classified, in this order:

  collided    the centres came closer than d_s − 1 mm, or a centre closer to a wall face
              than the body radius 0.1 m;
  converged   formation error at the end < 2 cm (``DeployRun.converged(0.02)``): the
              error is the distance from the nearest similar formation over all six
              look-ahead points, and 2 cm is 5 % of the formation's closest pair (0.43 m)
              and a fifth of a body radius. Once the filter lets go the sampled loop
              contracts geometrically, so converged runs end orders of magnitude below
              this; the table prints the largest final error of a converged run and the
              smallest of the others, to show the threshold separates them;
  deadlocked  ``DeployRun.deadlocked(tol=0.02, window=5, speed=1e-3)``: every point
              slower than 1 mm/s over the last 5 s with the filter active, and the QP
              solved: the barriers hold the robots;
  stopped     ``DeployRun.halted(window=5)``: the filter stopped the team (status
              "stopped": no solver's answer passed the filter's own check, or the QP was
              infeasible) on every step of the last 5 s; the cause and the cure differ
              from a deadlock;
  other       none of these (still moving at the end).

For every start that does not converge the script prints what holds it at the end: the
pairs at their barrier (with the cosine between each robot's nominal command and the
direction to the other: +1 is head-on), robots at a wall, how far the leaders were pushed
off their references, and the filter's first stop message. ``--diagnose`` runs those
starts again with the Clarabel QP and with leader gains 1/s and 10/s (the controller's
default is min(5, 0.5/dt) = 5/s here): a leader pushed by a follower yields until its
tracking command k_l·offset matches the follower's saturated push, v_max / k_l = 0.2 m at
k_l = 1 (0.04 m at the default), and that shrinks the formation the leaders define. Here the
closest pair of the placement, 0.43 m, has 0.03 m to spare over the 0.4 m the filter
keeps, and it is leader 0 and follower 2, which sit on the leaders'
line (ξ = 0, −1 next to ξ_1 = 4): a follower arriving in its place and pushing leader 0
towards leader 1 by more than 0.12 m puts its own place inside the barrier, and the two
end pressing head-on. ``--solver`` and ``--leader-gain`` change them for all starts.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from math import comb
from multiprocessing import get_context

import _common
import numpy as np
import robot_sim
from scipy.spatial.distance import pdist

import lapform
from lapform.deploy import Controller, Unicycle, fit_to_arena
from lapform.safety import SafetyFilter
from lapform.weights import laplacian_from_matrix

# ------------------------------------------------------------------------------ settings

SIZES = (10, 30, 100, 300)
QUICK_SIZES = (10, 30, 100)
STARTS, QUICK_STARTS = 50, 10
DT = 0.033  # s
VMAX = 0.2  # m/s
DS = 0.3  # m, centre to centre
GRID_SPACING = 1.1  # × d_s
GRID_JITTER = 0.03  # × d_s, per coordinate
BARRIER_GAIN = 100.0  # the Robotarium's default
BUDGET_N, BUDGET_MS = 100, 5.0
SOLVERS = ("proxqp", "osqp", "clarabel")  # the filter's QP solvers, default first
LOOP_STEPS = 60  # steps of the deployed loop timed at BUDGET_N

LOOKAHEAD, TURN_RATE = 0.05, 4.0  # l·ω_max = 0.2 m/s: the point speed needs it
ARENA_W, ARENA_H, WALL, RESOLUTION = 6.0, 4.0, 0.1, 0.05
MARGIN = 0.3  # kept between the formation (and the starts) and the wall faces
BODY_RADIUS = 0.1
START_GAP = 0.05  # look-ahead points start >= d_s + 2l + this apart
CONVERGED_TOL = 0.02
COLLISION_TOL = 1e-3
DEADLOCK = {"tol": CONVERGED_TOL, "window": 5.0, "speed": 1e-3}
OUTCOMES = {
    "converged": f"formation error < {100 * CONVERGED_TOL:g} cm at the end",
    "deadlocked": "DeployRun.deadlocked(), the QP solved: the robots hold each other",
    "stopped": "DeployRun.halted(): the filter stopped the team for the last 5 s",
    "collided": f"centres < d_s − {1e3 * COLLISION_TOL:g} mm or a body in a wall",
    "other": "none of these (still moving)",
}


# ------------------------------------------------------------------------------ part 1


def team(n: int, seed: int):
    """A random controllable team of n robots (a random shape; timing does not need it)."""
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n // 10, seed=rng)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, method="ballantine", bound=1.0)
    return lapform.FormationSystem(lap, gains, edges)


def crowd(n: int, seed: int):
    """A jittered grid spaced 1.1·d_s and commands that close on the neighbours."""
    rng = np.random.default_rng([seed, n, 1])
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    row, col = k // side, k % side
    jitter = rng.uniform(-1, 1, n) + 1j * rng.uniform(-1, 1, n)
    z = GRID_SPACING * DS * (col + 1j * row) + GRID_JITTER * DS * jitter
    u = VMAX * (np.where(col % 2 == 0, 1.0, -1.0) + 1j * np.where(row % 2 == 0, 1.0, -1.0))
    return z, u / math.sqrt(2)


def all_pairs_certificate(barrier_gain=BARRIER_GAIN, safety_radius=DS, magnitude_limit=VMAX):
    """The Robotarium's single-integrator barrier certificate: (dxi, x) -> safe dxi.

    ``dxi`` and ``x`` are (2, N) arrays, as in the Robotarium. The returned function also
    records the QP's own time of every call in ``qp_times`` and the last call's status
    and rows in ``last``.
    """
    from cvxopt import matrix, solvers, sparse

    # what rps.utilities.barrier_certificates sets when it is imported
    solvers.options.update(show_progress=False, reltol=1e-2, feastol=1e-2, maxiters=50)

    def certificate(dxi, x):
        n = dxi.shape[1]
        a = np.zeros((comb(n, 2), 2 * n))
        b = np.zeros(comb(n, 2))
        hess = sparse(matrix(2 * np.identity(2 * n)))
        row = 0
        for i in range(n - 1):
            for j in range(i + 1, n):
                err = x[:, i] - x[:, j]
                h = err[0] * err[0] + err[1] * err[1] - safety_radius**2
                a[row, (2 * i, 2 * i + 1)] = -2 * err
                a[row, (2 * j, 2 * j + 1)] = 2 * err
                b[row] = barrier_gain * h**3
                row += 1
        dxi = dxi.copy()
        norms = np.linalg.norm(dxi, 2, 0)
        over = norms > magnitude_limit
        dxi[:, over] *= magnitude_limit / norms[over]
        f = -2 * np.reshape(dxi, 2 * n, order="F")
        t0 = time.perf_counter()
        sol = solvers.qp(hess, matrix(f), matrix(a), matrix(b))
        certificate.qp_times.append(time.perf_counter() - t0)
        certificate.last = {
            "status": sol["status"],
            "iterations": sol["iterations"],
            "a": a,
            "b": b,
        }
        return np.reshape(np.array(sol["x"]), (2, n), order="F")

    certificate.last, certificate.qp_times = {}, []
    return certificate


def median_time(fn, reps: int, budget: float):
    """(median seconds, calls, result): one warm-up call, then up to ``reps`` timed calls,
    fewer when ``reps`` would take longer than ``budget`` seconds; when even one more call
    would, the warm-up call is the only sample."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    calls = min(reps, int(budget / max(first, 1e-9)))
    if calls < 1:
        return first, 1, out
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), calls, out


def solver_alone(filt, z, u0) -> str:
    """Whether the filter's solver answered by itself (lapform re-solves with Clarabel when
    it fails or its answer fails the barrier check, inside the time measured). Counts the
    Clarabel calls of one filter call; says so when lapform's private helpers moved."""
    from lapform import safety

    try:
        original = safety._SOLVERS["clarabel"]
    except (AttributeError, KeyError) as err:
        return f"{filt.solver}: not checked (lapform's private QP helpers changed: {err})"
    calls = []

    def counted(*args):
        calls.append(1)
        return original(*args)

    safety._SOLVERS["clarabel"], saved = counted, safety._solve_clarabel
    safety._solve_clarabel = counted
    try:
        filt.filter(z, u0, dt=DT)
    finally:
        safety._SOLVERS["clarabel"], safety._solve_clarabel = original, saved
    if calls:
        return f"{filt.solver}: Clarabel re-solved {len(calls)} QP(s); its time is included"
    return f"{filt.solver}'s own answer passed the check (no Clarabel in its time)"


def loop_times(system, n: int, seed: int, steps: int, solver: str = "proxqp") -> dict:
    """Per-step times of the deployed loop at N robots, ``steps`` steps from the crowd.

    ``crowd``: ``Controller.step`` (no filter) plus ``SafetyFilter.filter`` of the crowd's
    closing commands, every robot advanced by its filtered command, so the QP keeps binding
    as the robots press on. ``controller``: ``Controller.step`` with its own filter
    (``safety=d_s``), advancing by what it sends: the law's commands from the crowd.
    """
    out = {}
    z0, u0 = crowd(n, seed)
    ctl = Controller(system, dt=DT, max_speed=VMAX)
    filt = SafetyFilter(DS, max_speed=VMAX, solver=solver)
    z, times, status = z0.copy(), [], []
    ctl.step(z)  # warm-up: imports, first factorisations
    filt.filter(z, u0, dt=DT)
    for _ in range(steps):
        t0 = time.perf_counter()
        ctl.step(z)
        u, info = filt.filter(z, u0, dt=DT)
        times.append(time.perf_counter() - t0)
        status.append(info.status)
        z = z + DT * u
    out["crowd"] = (times, status)
    ctl = Controller(system, dt=DT, max_speed=VMAX, safety=SafetyFilter(DS, VMAX, solver=solver))
    z, times, status = z0.copy(), [], []
    ctl.step(z)  # warm-up, then back to the start state
    ctl.reset()
    for _ in range(steps):
        t0 = time.perf_counter()
        u = ctl.step(z)
        times.append(time.perf_counter() - t0)
        status.append(ctl.last["safety"].status)
        z = z + DT * u
    out["controller"] = (times, status)
    return out


@dataclass
class Answer:
    """A contender's command, judged on the same step."""

    status: str
    min_next: float  # smallest pair distance after the step (m)
    binding: int  # barrier rows holding with equality (to 1e-6 relative)
    mean_speed: float
    max_speed: float


def judge(z, u, status, rows=None) -> Answer:
    zn = z + DT * u
    nxt = float(pdist(np.column_stack([zn.real, zn.imag])).min())
    binding = -1
    if rows is not None:
        lhs, rhs = rows
        binding = int(np.sum(np.abs(lhs - rhs) <= 1e-6 * max(1.0, float(np.abs(rhs).max()))))
    speed = np.abs(u)
    return Answer(status, nxt, binding, float(speed.mean()), float(speed.max()))


def part_one(sizes, reps: int, budget: float, seed: int, baseline_max: int, steps: int):
    certificate = all_pairs_certificate()
    rows, quality, notes, loops = [], [], [], []
    budget_ms = None
    for n in sizes:
        system = team(n, seed)
        z, u0 = crowd(n, seed)
        ctl = Controller(system, dt=DT, max_speed=VMAX)
        t_ctl, _, _ = median_time(lambda ctl=ctl, z=z: ctl.step(z), reps, budget)
        res = {}
        for solver in SOLVERS:
            filt = SafetyFilter(DS, max_speed=VMAX, solver=solver)
            t, _, (u, info) = median_time(
                lambda filt=filt, z=z, u0=u0: filt.filter(z, u0, dt=DT), reps, budget
            )
            g, b, _, _ = filt.constraints(z, DT)
            x = np.concatenate([u.real, u.imag])
            res[solver] = (t, info, judge(z, u, info.status, (g @ x, b)))
            if solver != "clarabel":
                notes.append(f"N={n}: {solver_alone(filt, z, u0)}")
        ours = res["proxqp"][1].constraints
        filt = SafetyFilter(DS, max_speed=VMAX)
        t_rows, _, _ = median_time(lambda filt=filt, z=z: filt.constraints(z, DT), reps, budget)
        if n == BUDGET_N:
            notes.append(
                f"N={n}: of the ProxQP filter's {1e3 * res['proxqp'][0]:.2f} ms, the barrier "
                f"rows (constraints()) take {1e3 * t_rows:.2f} ms; the rest is grouping, the "
                "QP and the check"
            )
            loop = loop_times(system, n, seed, steps)
            for name, (times, status) in loop.items():
                ms = 1e3 * np.asarray(times)
                counts = ", ".join(f"{k} {status.count(k)}" for k in sorted(set(status)))
                loops.append(
                    [
                        str(n),
                        name,
                        str(len(times)),
                        f"{np.median(ms):.2f}",
                        f"{np.percentile(ms, 95):.2f}",
                        f"{ms.max():.2f}",
                        counts,
                    ]
                )
            budget_ms = 1e3 * float(np.median(loop["controller"][0]))
        if n <= baseline_max:
            x2 = np.vstack([z.real, z.imag])
            d2 = np.vstack([u0.real, u0.imag])
            certificate.qp_times.clear()
            t_b, calls_b, out = median_time(lambda x2=x2, d2=d2: certificate(d2, x2), reps, budget)
            last = certificate.last
            qp = certificate.qp_times[1:] or certificate.qp_times  # not the warm-up call
            ub = out[0] + 1j * out[1]
            flat = np.reshape(out, 2 * n, order="F")
            ans_b = judge(z, ub, last["status"], (last["a"] @ flat, last["b"]))
            qp_share = statistics.median(qp) / t_b
        else:
            t_b, calls_b, ans_b, qp_share = None, 0, None, None
        t_p, t_o, t_c = (res[k][0] for k in SOLVERS)
        base_cell = "-" if t_b is None else f"{1e3 * t_b:.1f}"
        if t_b is not None and calls_b < reps:
            base_cell += f" ({calls_b} call{'s' if calls_b > 1 else ''})"
        rows.append(
            [
                str(n),
                str(ours),
                str(comb(n, 2)),
                f"{1e3 * t_ctl:.3f}",
                f"{1e3 * t_p:.2f}",
                f"{1e3 * t_o:.2f}",
                f"{1e3 * t_c:.2f}",
                base_cell,
                "-" if qp_share is None else f"{100 * qp_share:.0f} %",
                "-" if t_b is None else _common.fmt_r(t_b / t_p),
                _common.fmt_r(t_o / t_p),
                f"{1e3 * (t_ctl + t_p):.2f}",
            ]
        )
        answers = [(k, res[k][2]) for k in SOLVERS]
        if ans_b is not None:
            answers.append(("all-pairs cvxopt", ans_b))
        for name, a in answers:
            quality.append(
                [
                    str(n),
                    name,
                    a.status,
                    f"{a.min_next:.4f}",
                    f"{a.min_next / DS:.4f}",
                    "yes" if a.min_next >= DS * (1 - 1e-9) else "NO",
                    str(a.binding),
                    f"{a.mean_speed:.4f}",
                    f"{a.max_speed:.4f}",
                ]
            )
            if name != "all-pairs cvxopt" and a.status != "solved":
                notes.append(f"N={n} {name}: status {a.status!r}, the QP was not solved")
        nominal = float(np.abs(u0).mean())
        notes.append(
            f"N={n}: start min distance {pdist(np.column_stack([z.real, z.imag])).min():.4f} m"
            f", nominal mean speed {nominal:.3f} m/s"
        )
        print(f"  part 1: N={n} done", flush=True)
    return rows, quality, notes, loops, budget_ms


# ------------------------------------------------------------------------------ part 2


def arena():
    """The walled 6 m × 4 m map and the walls' interior (x0, y0, x1, y1)."""
    walls = [
        [0, 0, ARENA_W, WALL],
        [0, ARENA_H - WALL, ARENA_W, ARENA_H],
        [0, 0, WALL, ARENA_H],
        [ARENA_W - WALL, 0, ARENA_W, ARENA_H],
    ]
    half = RESOLUTION / 2
    gm = lapform.GridMap.from_shapes(
        ARENA_W, ARENA_H, rectangles=walls, resolution=RESOLUTION, origin=complex(half, half)
    )
    return gm, (WALL, WALL, ARENA_W - WALL, ARENA_H - WALL)


def six_robots():
    s = lapform.load_scenario("paper-six")
    lap = laplacian_from_matrix(s.position_laplacian, s.formation, leaders=s.leaders)
    gains = lapform.design_gains(lap, bound=1.0, seed=0, sample_period=DT)
    return s, lapform.FormationSystem(lap, gains, s.velocity_laplacian), gains


_WORKER: dict = {}


def _setup(solver: str = "proxqp", leader_gain: float | None = None):
    """The arena, the placement and a controller (cached per process and settings)."""
    if "fit" not in _WORKER:
        s, system, _ = six_robots()
        gm, box = arena()
        fit = fit_to_arena(s.formation, box, safety_distance=DS + 2 * LOOKAHEAD, margin=MARGIN)
        _WORKER.update(system=system, gm=gm, fit=fit, box=box, leaders=s.leaders)
    key = (solver, leader_gain)
    if key not in _WORKER:
        uni = Unicycle(LOOKAHEAD, max_speed=VMAX, max_turn_rate=TURN_RATE)
        if solver == "proxqp" and leader_gain is None:
            # the controller as a user builds it: the filter from the distance alone
            safety = DS
        else:  # the same filter as Controller builds from DS, another solver
            safety = SafetyFilter(
                DS + 2 * LOOKAHEAD, max_speed=VMAX, grid_map=_WORKER["gm"], solver=solver
            )
        _WORKER[key] = Controller(
            _WORKER["system"],
            dt=DT,
            max_speed=VMAX,
            unicycle=uni,
            safety=safety,
            grid_map=_WORKER["gm"],
            leader_gain=leader_gain,
        )
    return _WORKER | {"ctl": _WORKER[key]}


def draw_start(k: int, seed: int):
    """Start k: leaders on the fitted placement (or its half-turn), followers anywhere."""
    w = _setup()
    fit, box, lead = w["fit"], w["box"], list(w["leaders"])
    rng = np.random.default_rng([seed, k])
    target = fit.positions
    if rng.random() < 0.5:
        target = 2 * fit.centre - target
    n = target.size
    follow = np.setdiff1d(np.arange(n), lead)
    gap = DS + 2 * LOOKAHEAD + START_GAP
    for _ in range(100_000):
        q = np.empty(n, dtype=complex)
        q[lead] = target[lead]
        q[follow] = rng.uniform(box[0] + MARGIN, box[2] - MARGIN, follow.size) + 1j * rng.uniform(
            box[1] + MARGIN, box[3] - MARGIN, follow.size
        )
        if pdist(np.column_stack([q.real, q.imag])).min() >= gap:
            break
    else:  # pragma: no cover - the arena has room for thousands of such starts
        raise RuntimeError(f"start {k}: no spaced start found")
    heading = rng.uniform(-np.pi, np.pi, n)
    return q - LOOKAHEAD * np.exp(1j * heading), heading


def one_start(job):
    k, seed, duration, solver, leader_gain = job
    w = _setup(solver, leader_gain)
    p0, th0 = draw_start(k, seed)
    t0 = time.perf_counter()
    run = w["ctl"].run(p0, headings=th0, duration=duration)
    wall = time.perf_counter() - t0
    err = run.formation_error()
    box = w["box"]
    pos = run.positions
    clearance = np.minimum.reduce(
        [pos.real - box[0], box[2] - pos.real, pos.imag - box[1], box[3] - pos.imag]
    ).min()
    centres = float(run.min_distance.min())
    points = min(float(pdist(np.column_stack([q.real, q.imag])).min()) for q in run.points)
    tail = max(1, round(DEADLOCK["window"] / DT))
    if centres < DS - COLLISION_TOL or clearance < BODY_RADIUS:
        verdict = "collided"
    elif run.converged(CONVERGED_TOL):
        verdict = "converged"
    elif run.halted(window=DEADLOCK["window"]):
        verdict = "stopped"
    elif run.deadlocked(**DEADLOCK):
        verdict = "deadlocked"
    else:
        verdict = "other"
    above = np.flatnonzero(err >= CONVERGED_TOL)
    settle = 0.0 if above.size == 0 else float(run.timepts[min(above[-1] + 1, err.size - 1)])
    why = "" if verdict == "converged" else stuck(run, w["leaders"], box)
    return {
        "k": k,
        "verdict": verdict,
        "error": float(err[-1]),
        "settle": settle,
        "centres": centres,
        "points": points,
        "clearance": float(clearance),
        "active": float(run.filter_active.mean()),
        "stops": sum(msg.startswith("safety filter stop") for _, _, msg in run.events),
        "tail_speed": float(np.abs(run.commands[-tail:]).max()),
        "wall": wall,
        "steps": run.timepts.size - 1,
        "why": why,
        "first_stop": next(((t, msg) for t, kind, msg in run.events if kind == "safety"), None),
    }


def _cos(v: complex, d: complex) -> float:
    """Cosine of the angle between the command v and the unit direction d."""
    return (v.real * d.real + v.imag * d.imag) / max(abs(v), 1e-12)


def stuck(run, leaders, box) -> str:
    """What holds a run that did not converge: the pairs and walls at their barriers at the
    end, whether the two robots' nominal commands point at each other, how far the
    leaders were pushed off their references (their start points: no leader velocity)."""
    q, nom = run.points[-1], run.nominal[-1]
    keep = DS + 2 * LOOKAHEAD
    parts = []
    n = q.size
    for i in range(n):
        for j in range(i + 1, n):
            gap = abs(q[i] - q[j])
            if gap > keep + 0.01:
                continue
            line = (q[j] - q[i]) / gap
            who = "-".join(f"{r}{'L' if r in leaders else ''}" for r in (i, j))
            parts.append(
                f"pair {who} at {gap:.3f} m, nominals along the line towards each other "
                f"cos {_cos(nom[i], line):+.2f} / {_cos(nom[j], -line):+.2f}"
            )
    wall = np.minimum.reduce([q.real - box[0], box[2] - q.real, q.imag - box[1], box[3] - q.imag])
    near = np.flatnonzero(wall < keep / 2 + RESOLUTION)
    if near.size:
        parts.append("near a wall: " + ", ".join(f"{r} ({wall[r]:.3f} m)" for r in near))
    off = np.abs(q[list(leaders)] - run.points[0][list(leaders)])
    parts.append("leaders off their references " + ", ".join(f"{d:.3f}" for d in off) + " m")
    return "; ".join(parts)


def part_two(ks, seed: int, duration: float, jobs: int, solver="proxqp", leader_gain=None):
    jobs_list = [(k, seed, duration, solver, leader_gain) for k in ks]
    t0 = time.perf_counter()
    if jobs > 1:
        # children of a spawn context re-import this file; one BLAS thread each
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(one_start, jobs_list))
    else:
        results = [one_start(job) for job in jobs_list]
    return results, time.perf_counter() - t0


# ------------------------------------------------------------------------------ part 3

#: The two declared robots of part 3 (the robot-in-the-loop harness, analysis/robot_sim.py).
ROBOTS, HARNESS_DURATION = robot_sim.ROBOTS, robot_sim.DURATION


def _harness_controller(name: str, mode: str):
    """(robot, controller, formation, leaders, placement) of a part-3 case, cached."""
    key = ("harness", name, mode)
    if key in _WORKER:
        return _WORKER[key]
    robot = lapform.Robot(**ROBOTS[name])
    s = lapform.load_scenario("paper-six")
    lap = laplacian_from_matrix(s.position_laplacian, s.formation, leaders=s.leaders)
    if mode == "declared":
        gains = lapform.design_gains(lap, robot=robot)
        system = lapform.FormationSystem(lap, gains, s.velocity_laplacian)
        ctl = Controller(system, robot=robot)
    else:  # what a user wrote before: the design for the period, the limits by hand
        gains = lapform.design_gains(lap, sample_period=robot.sample_period)
        system = lapform.FormationSystem(lap, gains, s.velocity_laplacian)
        uni = Unicycle(
            robot.lookahead, max_speed=robot.max_speed, max_turn_rate=robot.max_turn_rate
        )
        ctl = Controller(
            system,
            dt=robot.sample_period,
            max_speed=robot.speed,
            unicycle=uni,
            safety=robot.safety_distance,
            grid_map=_box_map(robot.arena),
            saturation="robot",
        )
    fit, margin = robot_sim.placement(robot, s.formation)
    _WORKER[key] = (robot, ctl, s.formation.points, s.leaders, fit, margin)
    return _WORKER[key]


def _box_map(box, resolution: float = 0.05):
    """An empty GridMap covering a box: its border is the filter's wall."""
    half = resolution / 2
    width, height = box[2] - box[0], box[3] - box[1]
    return lapform.GridMap.from_shapes(
        width, height, resolution=resolution, origin=complex(box[0] + half, box[1] + half)
    )


def harness_start(job):
    name, mode, k, seed = job
    robot, ctl, xi, leaders, fit, margin = _harness_controller(name, mode)
    rng = np.random.default_rng([seed, k])
    p0, th = robot_sim.seeded_start(robot, fit, leaders, margin, rng)
    t0 = time.perf_counter()
    out = robot_sim.run_start(ctl, robot, xi, p0, th, duration=HARNESS_DURATION[name], rng=rng)
    return name, mode, k, out, time.perf_counter() - t0


def part_three(starts: int, seed: int, jobs: int, names=("lab", "wheeled")):
    modes = ("today", "declared")
    jobs_list = [(n, m, k, seed) for n in names for m in modes for k in range(starts)]
    if jobs > 1:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(harness_start, jobs_list))
    else:
        results = [harness_start(job) for job in jobs_list]
    rows = []
    for name in names:
        robot = lapform.Robot(**ROBOTS[name])
        for mode in ("today", "declared"):
            mine = [r for r in results if r[0] == name and r[1] == mode]
            outs = [r[3] for r in mine]
            conv = [o for o in outs if o.converged]
            settle = sorted(o.settle for o in conv)
            rows.append(
                [
                    name,
                    mode,
                    f"{len(conv)}/{len(outs)}",
                    f"{statistics.median(settle):.1f}" if settle else "-",
                    f"{max(settle):.1f}" if settle else "-",
                    f"{min(o.closest for o in outs):.4f}",
                    f"{robot.safety_distance:g}",
                    f"{min(o.wall for o in outs):.4f}",
                    f"{robot.wall_distance:g}",
                    str(sum(o.contacts for o in outs)),
                    f"{max(o.frozen for o in outs):.1f}",
                    f"{statistics.mean(r[4] for r in mine):.1f}",
                ]
            )
    header = [
        "robot",
        "controller",
        "converged",
        "median s",
        "max s",
        "closest m",
        "d_s m",
        "wall m",
        "wall d m",
        "contacts",
        "frozen s",
        "wall time s",
    ]
    return header, rows, results


# ------------------------------------------------------------------------------ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="N = 10, 30, 100 and 10 starts")
    parser.add_argument("--seed", type=int, default=0, help="teams, grids and starts (default 0)")
    parser.add_argument("--reps", type=int, default=30, help="timed calls per contender")
    parser.add_argument(
        "--budget", type=float, default=5.0, help="seconds one contender's timed calls may take"
    )
    parser.add_argument(
        "--baseline-max", type=int, default=300, help="largest N the all-pairs QP is run at"
    )
    parser.add_argument("--starts", type=int, help="random starts (default 50, --quick 10)")
    parser.add_argument("--duration", type=float, default=120.0, help="simulated s per start")
    parser.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes for part 2"
    )
    parser.add_argument("--solver", choices=SOLVERS, default="proxqp", help="part 2's filter QP")
    parser.add_argument(
        "--leader-gain",
        type=float,
        default=None,
        help="part 2's k_l (default: the controller's, min(5, 0.5/dt))",
    )
    parser.add_argument(
        "--diagnose",
        action="store_true",
        help="run part 2's unconverged starts again with Clarabel and with leader_gain=1 / 10",
    )
    parser.add_argument(
        "--harness-only",
        action="store_true",
        help="run part 3 (the declared robots in the robot-in-the-loop harness) alone",
    )
    parser.add_argument(
        "--harness-starts", type=int, default=20, help="part 3's random starts per robot"
    )
    args = parser.parse_args(argv)
    if args.harness_only:
        return _part_three_main(args)
    sizes = QUICK_SIZES if args.quick else SIZES
    starts = args.starts or (QUICK_STARTS if args.quick else STARTS)

    import clarabel
    import cvxopt
    import osqp
    import proxsuite

    t_all = time.perf_counter()
    print("lapform deployment benchmark" + (" (--quick)" if args.quick else ""))
    print(
        f"lapform {lapform.__version__}, numpy {np.__version__}, proxsuite "
        f"{proxsuite.__version__}, osqp {osqp.__version__}, "
        f"clarabel {clarabel.__version__}, cvxopt {cvxopt.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}"
    )
    threads = ", ".join(f"{v}={os.environ.get(v, 'unset')}" for v in ("OPENBLAS_NUM_THREADS",))
    print(
        f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; seed "
        f"{args.seed}; {threads}"
    )
    print()
    print(
        f"PART 1: one step, single integrators, dt = {DT} s, v_max = {VMAX} m/s, d_s = {DS} m; "
        f"grid {GRID_SPACING}·d_s ± {GRID_JITTER}·d_s, median of {args.reps} calls",
        flush=True,
    )
    rows, quality, notes, loops, budget_ms = part_one(
        sizes, args.reps, args.budget, args.seed, args.baseline_max, LOOP_STEPS
    )
    print()
    header = [
        "N",
        "pairs ours",
        "pairs all",
        "controller ms",
        "proxqp ms",
        "osqp ms",
        "clarabel ms",
        "all-pairs ms",
        "of which qp",
        "all/proxqp",
        "osqp/proxqp",
        "ctl+proxqp ms",
    ]
    print(_common.table(header, rows))
    print()
    print("the answers (next-step distances are of the robot centres, m):")
    header = [
        "N",
        "contender",
        "status",
        "min next",
        "/ d_s",
        ">= d_s",
        "binding",
        "mean |u|",
        "max |u|",
    ]
    print(_common.table(header, quality, left=(1, 2)))
    print()
    for line in notes:
        print("  " + line)
    print(
        "  pairs ours = barrier rows lapform builds (pairs within the sensing radius "
        f"{SafetyFilter(DS, max_speed=VMAX).radius(DT):.3g} m); pairs all = N(N−1)/2"
    )
    print("  all/proxqp = baseline time / lapform filter time (> 1: lapform faster)")
    print("  binding = barrier rows at equality (speed rows not counted)")
    if loops:
        print()
        print(f"the deployed loop, {LOOP_STEPS} steps from the crowd (ms per step):")
        header = ["N", "loop", "steps", "median", "p95", "max", "filter status"]
        print(_common.table(header, loops, left=(1, 6)))
        print(
            "  crowd = Controller.step (no filter) + SafetyFilter.filter of the closing "
            "commands, robots advanced by the filtered ones; controller = Controller.step "
            "with its own filter (safety=d_s), robots advanced by what it sends"
        )
    if budget_ms is not None:
        verdict = "PASS" if budget_ms <= BUDGET_MS else "FAIL"
        print()
        print(
            f"budget: Controller.step with its safety filter at N = {BUDGET_N}, median of "
            f"{LOOP_STEPS} steps: {budget_ms:.2f} ms <= {BUDGET_MS:g} ms  {verdict}"
        )
    print()

    s, _, gains = six_robots()
    w = _setup()
    fit = w["fit"]
    print(
        f"PART 2: {starts} random starts of '{s.name}' (gains {gains.method}, margin "
        f"{gains.margin:.3g}) as unicycles (l = {LOOKAHEAD} m, |v| <= {VMAX} m/s, |ω| <= "
        f"{TURN_RATE} rad/s), dt = {DT} s, d_s = {DS} m between centres"
    )
    print(
        f"  arena {ARENA_W:g} m × {ARENA_H:g} m, {WALL:g} m walls, resolution {RESOLUTION:g} m; "
        f"formation placed by fit_to_arena (margin {MARGIN:g} m): {fit.summary()}"
    )
    print(
        f"  {args.duration:g} s simulated per start ({math.ceil(args.duration / DT - 1e-9)} "
        f"steps), leader velocity 0, filter QP {args.solver}, leader_gain "
        f"{'default' if args.leader_gain is None else f'{args.leader_gain:g}'}, "
        f"{args.jobs} process(es)",
        flush=True,
    )
    results, wall = part_two(
        range(starts), args.seed, args.duration, args.jobs, args.solver, args.leader_gain
    )
    counts = {v: sum(r["verdict"] == v for r in results) for v in OUTCOMES}
    print()
    print(
        _common.table(
            ["outcome", "runs", "fraction", "meaning"],
            [[v, str(counts[v]), f"{counts[v] / starts:.2f}", OUTCOMES[v]] for v in OUTCOMES],
            left=(0, 3),
        )
    )
    conv = [r for r in results if r["verdict"] == "converged"]
    rest = [r for r in results if r["verdict"] != "converged"]
    print()
    if conv:
        settle = sorted(r["settle"] for r in conv)
        print(
            f"  converged: final error max {max(r['error'] for r in conv):.2e} m; time to "
            f"stay below {100 * CONVERGED_TOL:g} cm median {statistics.median(settle):.1f} s,"
            f" max {settle[-1]:.1f} s"
        )
    if rest:
        print(f"  not converged: final error min {min(r['error'] for r in rest):.3g} m")
        for r in rest:
            print(
                f"    start {r['k']}: {r['verdict']}, final error {r['error']:.3g} m, speed over "
                f"the last 5 s <= {r['tail_speed']:.2g} m/s, filter active "
                f"{100 * r['active']:.0f} %, {r['stops']} stops"
            )
            if r["first_stop"] is not None:
                t, why = r["first_stop"]
                print(f"      first stop at {t:.2f} s: {why}")
            print(f"      at the end: {r['why']}")
    print(
        f"  closest centres {min(r['centres'] for r in results):.4f} m (d_s = {DS} m); closest "
        f"look-ahead points {min(r['points'] for r in results):.4f} m (filter keeps "
        f"{DS + 2 * LOOKAHEAD:g} m); closest centre to a wall face "
        f"{min(r['clearance'] for r in results):.4f} m (body radius {BODY_RADIUS} m)"
    )
    print(
        f"  filter active on {100 * statistics.mean(r['active'] for r in results):.1f} % of "
        f"steps on average; {sum(r['stops'] for r in results)} stops in all runs"
    )
    steps = sum(r["steps"] for r in results)
    per_run = statistics.mean(r["wall"] for r in results)
    print(
        f"  wall time: {wall:.1f} s for {starts} runs ({per_run:.2f} s per run, "
        f"{1e3 * per_run * starts / steps:.3f} ms per step, {args.jobs} process(es))"
    )
    if args.diagnose and rest:
        ks = [r["k"] for r in rest]
        print()
        print(f"diagnosis: the {len(ks)} starts that did not converge, run again with")
        table_rows = []
        for label, solver, gain in (
            ("solver='clarabel'", "clarabel", args.leader_gain),
            ("leader_gain=1", args.solver, 1.0),
            ("leader_gain=10", args.solver, 10.0),
        ):
            again, _ = part_two(ks, args.seed, args.duration, args.jobs, solver, gain)
            table_rows.append(
                [label] + [str(sum(r["verdict"] == v for r in again)) for v in OUTCOMES]
            )
        print(_common.table(["change", *OUTCOMES], table_rows, left=(0,)))
    print()
    print(
        f"total wall time {time.perf_counter() - t_all:.1f} s; load average at end: "
        f"{os.getloadavg()[0]:.2f}"
    )
    failed = counts["collided"] > 0 or (budget_ms is not None and budget_ms > BUDGET_MS)
    print()
    failed |= _part_three_main(args) != 0
    return 1 if failed else 0


def _part_three_main(args) -> int:
    print(
        f"PART 3: paper-six declared as a robot, {args.harness_starts} seeded starts each, in "
        "the robot-in-the-loop harness (forward-Euler unicycles, v/ω clipping and acceleration "
        "limits, one step of actuation delay, 5 mm position noise, box walls); 'today' = "
        "design_gains(sample_period=dt) + Controller(dt, max_speed, Unicycle, safety=d_s, "
        "walls from a map, per-robot saturation), 'declared' = design_gains(robot=) + "
        "Controller(robot=); converged = formation error of the true points < 2 cm at the end",
        flush=True,
    )
    for name, kw in ROBOTS.items():
        r = lapform.Robot(**kw)
        summary = r.summary().replace("\n", ";")
        print(f"  {name}: {HARNESS_DURATION[name]:g} s per start; {summary}")
    t0 = time.perf_counter()
    header, rows, results = part_three(args.harness_starts, args.seed, args.jobs)
    print(_common.table(header, rows, left=(0, 1)))
    print(
        "  closest: smallest true centre-to-centre distance over all starts (must be >= d_s); "
        "wall: smallest true centre-to-wall distance (>= wall d); frozen: the longest stretch "
        "(>= 5 s) the leaders' reference was held with no controller event announcing it"
    )
    print(f"  part 3 wall time {time.perf_counter() - t0:.1f} s")
    bad = [r for r in results if r[1] == "declared" and not r[3].converged]
    for name, _, k, o, _ in bad:
        print(f"  declared {name} start {k}: error {o.error:.3g} m at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
