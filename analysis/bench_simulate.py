"""Benchmark lapform.simulate against scipy's solve_ivp at the accuracy lapform gives.

Run from the repository root::

    python analysis/bench_simulate.py           # n = 10, 100, 1000
    python analysis/bench_simulate.py --quick   # n = 10, 100

Each team is a seeded random two-rooted graph (every follower hears two earlier agents,
plus n/10 random extra edges that close cycles), least-norm weights for a random shape,
gains from Ballantine (n <= 100) or unit gains on the acyclic part (n = 1000, where
L_ff is triangular with unit diagonal), unit velocity weights. The run: leaders move
with a constant velocity, 10^4 output samples over 20 s, initial positions random.

Contenders, on the same run:

- ``lapform.simulate`` with ``method="auto"`` (dense ZOH for small teams, compiled
  sparse Taylor stepping for large ones), and each method forced;
- the baseline: ``scipy.integrate.solve_ivp(method="DOP853", rtol=1e-12, atol=1e-12)``
  on the real/imaginary split of the same linear system, with ``t_eval`` at the samples.

Reported: wall time, the ratio to the baseline, and the maximum difference of the
positions from the most accurate contender (ZOH where it runs, else Taylor). Also a
200-second run of the six-robot paper system with the scaling term (shrink at 50 s,
restore at 120 s), which must take under 0.5 s.

Large teams (``--scale``, part of the full run): acyclic random teams of 10^4 and 10^5
robots held as sparse systems (``FormationSystem(..., sparse=True)``), 10^3 output
samples over 20 s, with the peak memory the run allocates (tracemalloc) beside the wall
time; the baseline is solve_ivp at the same 1e-12 tolerances (at 1e-6 above
``--baseline-max``, to save time).
Target: 10^5 robots in <= 30 s and <= 4 GiB.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

import lapform
from lapform._simulate import _linear_model


def team(n: int, seed: int):
    rng = np.random.default_rng(seed + n)
    acyclic = n > 200
    edges = lapform.random_two_rooted(n, extra=0 if acyclic else n // 10, seed=rng)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    lap = lapform.design_weights(edges, shape)
    if acyclic:
        gains = np.ones(n)
    else:
        gains = lapform.design_gains(lap, method="ballantine", bound=3.0)
    system = lapform.FormationSystem(lap, gains, edges, sparse=n > 2000)
    p0 = rng.normal(size=n) * 3 + 1j * rng.normal(size=n) * 3
    return system, p0


def baseline(system, p0, timepts, velocity, tol=1e-12):
    """solve_ivp DOP853 at rtol = atol = ``tol`` on the real split of ẋ = A x + B u."""
    a, b = _linear_model(system)
    size = a.shape[0]
    ar = sp.bmat([[a.real, -a.imag], [a.imag, a.real]]).tocsr()
    u = np.full(2, velocity, dtype=complex)
    bu = b @ u
    c = np.concatenate([bu.real, bu.imag])
    x0 = np.concatenate([p0, np.zeros(size - system.n)])

    def rhs(t, y):
        return ar @ y + c

    sol = solve_ivp(
        rhs,
        (timepts[0], timepts[-1]),
        np.concatenate([x0.real, x0.imag]),
        method="DOP853",
        t_eval=timepts,
        rtol=tol,
        atol=tol,
    )
    return (sol.y[:size].T + 1j * sol.y[size:].T)[:, : system.n]


def timed(fn, repeats=1):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def traced(fn):
    """(seconds, peak bytes allocated while fn runs, result)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return seconds, peak, out


def scale_rows(sizes, baseline_max: int, seed: int) -> list[str]:
    """Sparse teams of 10^4-10^5 robots, 10^3 samples: time and peak memory."""
    timepts = np.linspace(0.0, 20.0, 1001)
    velocity = 0.3 + 0.1j
    head = (
        f"{'n':>7}  {'contender':<26}  {'build s':>7}  {'time s':>7}  {'peak GiB':>8}  "
        f"{'/solve_ivp':>10}  {'max |dp|':>9}"
    )
    lines = [head, "-" * len(head)]
    verdicts = []
    for n in sizes:
        t_build, system, p0 = _build(n, seed)
        t_l, m_l, traj = traced(
            lambda system=system, p0=p0: lapform.simulate(
                system, p0, timepts=timepts, leader_velocity=velocity
            )
        )
        tol = 1e-12 if n <= baseline_max else 1e-6
        t_b, m_b, p_b = traced(
            lambda system=system, p0=p0, tol=tol: baseline(system, p0, timepts, velocity, tol)
        )
        diff = float(np.abs(p_b - traj.positions).max())
        gib = 2.0**30
        lines.append(
            f"{n:>7}  {'lapform auto (' + traj.method + ')':<26}  {t_build:7.2f}  {t_l:7.2f}  "
            f"{m_l / gib:8.2f}  {t_l / t_b:10.3f}  {'':>9}"
        )
        lines.append(
            f"{n:>7}  {f'solve_ivp DOP853 {tol:.0e}':<26}  {'':>7}  {t_b:7.2f}  "
            f"{m_b / gib:8.2f}  {1.0:10.3f}  {diff:9.1e}"
        )
        verdicts.append((n, t_l, m_l / gib))
        del traj, p_b
    return lines, verdicts


def _build(n: int, seed: int):
    t0 = time.perf_counter()
    system, p0 = team(n, seed)
    return time.perf_counter() - t0, system, p0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--scale", action="store_true", help="only the large-team rows (10^4, 10^5 robots)"
    )
    parser.add_argument(
        "--baseline-max",
        type=int,
        default=100_000,
        help="largest team the baseline runs at 1e-12 (above: 1e-6, to save time)",
    )
    args = parser.parse_args(argv)
    if args.scale:
        _print_scale(args)
        return
    sizes = (10, 100) if args.quick else (10, 100, 1000)
    timepts = np.linspace(0.0, 20.0, 10_001)
    velocity = 0.3 + 0.1j

    warm, p_warm = team(10, args.seed)
    for m in ("zoh", "taylor"):  # imports, compiled-kernel load
        lapform.simulate(warm, p_warm, timepts=timepts[:50], leader_velocity=velocity, method=m)

    print(f"lapform {lapform.__version__}; 10^4 samples over 20 s; seed {args.seed}")
    print()
    head = f"{'n':>5}  {'contender':<24}  {'time s':>8}  {'/solve_ivp':>10}  {'max |dp|':>9}"
    print(head)
    print("-" * len(head))
    verdicts = []
    for n in sizes:
        system, p0 = team(n, args.seed)
        system.margins()  # stability check cached: not part of any contender's time
        rows = []
        methods = ["auto", "zoh", "taylor"] if n <= 200 else ["auto", "taylor"]
        results = {}
        for m in methods:
            t_m, traj = timed(
                lambda m=m, system=system, p0=p0: lapform.simulate(
                    system, p0, timepts=timepts, leader_velocity=velocity, method=m
                ),
                repeats=3 if n <= 100 else 1,
            )
            results[m] = (t_m, traj.positions, traj.method)
        t_b, p_b = timed(lambda system=system, p0=p0: baseline(system, p0, timepts, velocity))
        ref = results["zoh"][1] if "zoh" in results else results["taylor"][1]
        for m, (t_m, pos, used) in results.items():
            label = f"lapform {m}" + (f" ({used})" if m == "auto" else "")
            rows.append((label, t_m, np.abs(pos - ref).max()))
        rows.append(("solve_ivp DOP853 1e-12", t_b, np.abs(p_b - ref).max()))
        for label, t_m, diff in rows:
            print(f"{n:>5}  {label:<24}  {t_m:8.3f}  {t_m / t_b:10.2f}  {diff:9.1e}")
        t_auto = results["auto"][0]
        agree = np.abs(p_b - results["auto"][1]).max() / np.abs(ref).max()
        verdicts.append((n, t_auto, t_b, agree))
    print()
    print("max |dp| = largest position difference from the reference (ZOH, or Taylor where")
    print("ZOH is not run), over all agents and samples.")

    s = lapform.load_scenario("paper-six")
    sys6 = lapform.design(s)
    t200 = np.linspace(0.0, 200.0, 2001)
    lapform.simulate(
        sys6,
        s.initial_positions,
        timepts=t200[:20],
        leader_velocity=0.25,
        leader_distance=4.0,
        scaling_gain=0.5,
    )
    t_sc, traj = timed(
        lambda: lapform.simulate(
            sys6,
            s.initial_positions,
            timepts=t200,
            leader_velocity=s.leader_velocity,
            leader_distance=([0.0, 50.0, 120.0], [4.0, 2.0, 4.0]),
            scaling_gain=0.5,
        ),
        repeats=3,
    )
    print()
    print(
        f"scaling run, paper-six, 200 s, 2001 samples: {t_sc:.3f} s, final formation error "
        f"{traj.formation_error()[-1]:.2e}, final leader distance {traj.leader_gap()[-1]:.6f}"
    )
    print()
    print("targets")
    for n, t_auto, t_b, agree in verdicts:
        if n >= 100:
            print(
                f"  n={n}: lapform {t_auto:.3f} s vs solve_ivp {t_b:.3f} s  "
                f"{'PASS' if t_auto <= t_b else 'FAIL'} (not slower)"
            )
        print(
            f"  n={n}: agreement with solve_ivp {agree:.1e}  {'PASS' if agree < 1e-9 else 'FAIL'}"
        )
    print(f"  scaling run under 0.5 s: {t_sc:.3f} s  {'PASS' if t_sc < 0.5 else 'FAIL'}")
    if not args.quick:
        print()
        _print_scale(args)


def _print_scale(args) -> None:
    lines, verdicts = scale_rows((10_000, 100_000), args.baseline_max, args.seed)
    print("large teams: sparse systems, 10^3 samples over 20 s, peak memory by tracemalloc")
    print("\n".join(lines))
    print("max |dp| = largest position difference between solve_ivp and lapform.")
    for n, t_l, gib in verdicts:
        if n >= 100_000:
            ok = t_l <= 30 and gib <= 4
            print(
                f"  n={n}: {t_l:.2f} s, {gib:.2f} GiB  {'PASS' if ok else 'FAIL'} "
                f"(<= 30 s and <= 4 GiB)"
            )


if __name__ == "__main__":
    main()
