"""The whole pipeline on large random teams with follower cycles: gains, certificate, run.

Each team is ``lapform.random_two_rooted(n, extra=n)`` (about one extra follower edge
per robot, so the followers form one large strongly connected block plus single
followers), least-norm weights for a random shape, bound 10, default settings. With
that many cycles D = bound·I is unstable on every seed tried (30 at n = 300, 8 at
n = 1000), so teams with one extra edge per ten robots (``extra = n/10``,
``--sparse-seeds``), where it can be stable, are added for the "x uniform" target; for
those the 10x-effort reference shows what 1.5x would need. Per team:

- the margin of the uniform gains D = bound·I, the baseline a user would try first;
- ``design_gains``: wall time, margin, its ratio to the uniform margin when that is
  stable, the method that won and the process's peak resident memory so far (GiB);
- the same design under ``time_budget=CAP`` (default 30 s): the wall time it took
  against the cap (the cap must hold within 10 %);
- numeric ``certify`` of the designed system: time and verdict;
- ``simulate`` of 10^3 samples over 20 s.

Targets (issue "large teams"): n = 300 designed in <= 30 s with >= 1.5x the uniform
margin where that is stable; n = 1000 stabilised in <= 120 s where the uniform D is not;
certify n = 300 in <= 5 s and n = 1000 in <= 60 s; the time cap respected within 10 %.

Run ``python analysis/bench_scale.py`` (about 8 minutes on 2 cores); ``--sizes 300``
for one size, ``--cap 0`` to skip the time-cap runs.

``--swarm [N ...]`` (default 1000 3000 10000) runs swarm-like teams instead
(``lapform.random_swarm``: nearest-neighbour graphs, two-rooted by construction, one
strongly connected block of almost every follower) and times every stage with the
process's peak RSS: the team, the two-rooted check, the weights, the conjugate-phase
gains d_i = bound·conj(l_ii)/|l_ii| with their six slowest modes by shift-invert (and
every eigenvalue densely up to 3000 robots, to confirm them), ``design_gains`` under
``time_budget=--cap`` in a child process stopped at twice the cap, a 1000-sample
simulation (and whether its stability check concluded), and ``certify`` up to 1000.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import warnings

import numpy as np

import lapform
from lapform.gains import default_effort
from lapform.graph import strong_blocks

BOUND = 10.0


def team(n: int, seed: int, extra: int | None = None):
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n if extra is None else extra, seed=rng)
    shape = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    lap = lapform.design_weights(edges, shape, leaders=(0, 1))
    p0 = 3 * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
    return edges, lap, p0


def structure(lap) -> str:
    ff, _ = lap.blocks()
    singles, _, blocks = strong_blocks(ff)
    sizes = sorted((b.size for b in blocks), reverse=True)
    return f"{singles.size} single + {'/'.join(map(str, sizes)) or '-'}"


def row(n: int, seed: int, cap: float, extra: int) -> dict:
    edges, lap, p0 = team(n, seed, extra)
    out = {"n": n, "seed": seed, "extra": extra, "blocks": structure(lap)}
    uniform = lapform.formation_margin(lap, np.full(n, BOUND))
    out["uniform"] = uniform
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", lapform.LapformWarning)
        t0 = time.perf_counter()
        try:
            g = lapform.design_gains(lap, bound=BOUND, seed=0)
        except lapform.LapformError as err:
            g = None
            out["error"] = str(err)[:120]
        out["gains_s"] = time.perf_counter() - t0
        # the process's peak resident memory so far (tracemalloc would slow the design)
        out["gains_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        if cap > 0:
            t0 = time.perf_counter()
            try:
                lapform.design_gains(lap, bound=BOUND, seed=0, time_budget=cap)
            except lapform.LapformError:
                pass
            out["capped_s"] = time.perf_counter() - t0
    if g is None:
        return out
    out["margin"] = g.margin
    out["method"] = g.method
    out["fragile"] = any(note.startswith("numerically fragile") for note in g.notes)
    out["ratio"] = g.margin / uniform if uniform > 0 else None
    if uniform > 0 and n <= 300:  # is 1.5x reachable at all? the 10x-effort reference
        ff, _ = lap.blocks()
        _, _, blocks = strong_blocks(ff)
        effort = 10 * sum(default_effort(b.size) for b in blocks)
        ref = lapform.design_gains(lap, bound=BOUND, seed=0, effort=effort, starts=60)
        out["reference"] = ref.margin
    system = lapform.FormationSystem(lap, g, edges)
    t0 = time.perf_counter()
    cert = lapform.certify(system)
    out["certify_s"] = time.perf_counter() - t0
    out["certified"] = bool(cert.stable)
    t0 = time.perf_counter()
    lapform.simulate(system, p0, timepts=np.linspace(0.0, 20.0, 1001))
    out["simulate_s"] = time.perf_counter() - t0
    return out


def swarm_row(n: int, seed: int, cap: float) -> dict:
    """The swarm-like team of n robots (``lapform.random_swarm``): every stage timed, the
    process's peak RSS after each, and the conjugate-phase gains beside the design."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import eigs

    out = {"n": n, "seed": seed}

    def timed(name, fn):
        t0 = time.perf_counter()
        try:
            value = fn()
        except lapform.LapformError as err:
            value = None
            out[name + "_error"] = f"{type(err).__name__}: {str(err)[:110]}"
        out[name + "_s"] = time.perf_counter() - t0
        out[name + "_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        return value

    edges, xi = timed("team", lambda: lapform.random_swarm(n, seed=seed))
    out["check"] = bool(timed("check", lambda: lapform.check_two_rooted(edges, (0, 1))))
    lap = timed("weights", lambda: lapform.design_weights(edges, xi))
    ff = sp.csc_array(lap.blocks(sparse=True)[0])
    _, _, blocks = strong_blocks(ff)
    out["block"] = max((b.size for b in blocks), default=1)
    # the conjugate-phase rule d_i = bound·conj(l_ii)/|l_ii|: its slowest modes by
    # shift-invert at 0 (one sparse LU), and every eigenvalue densely where that runs
    diag = ff.diagonal()
    d_f = BOUND * np.conj(diag) / np.abs(diag)
    mat = sp.csc_array(sp.diags(d_f) @ ff)
    slow = timed(
        "modes",
        lambda: eigs(mat, k=6, sigma=0, which="LM", tol=1e-12, return_eigenvectors=False),
    )
    out["phase_margin"] = float(slow.real.min())
    if n <= 3000:
        t0 = time.perf_counter()
        out["dense_margin"] = float(np.linalg.eigvals(mat.toarray()).real.min())
        out["dense_s"] = time.perf_counter() - t0
    # the design in a child process, stopped at twice its time_budget: it can overrun
    t0 = time.perf_counter()
    g, why = _design_in_child(lap, cap, hard=2 * cap + 10)
    out["gains_s"] = time.perf_counter() - t0
    if g is None:
        out["gains_error"] = why
    else:
        out["margin"], out["method"] = g.margin, g.method
        out["capped"] = bool(g.stats.time_capped)
    d = np.ones(n, dtype=complex)
    d[2:] = d_f
    system = timed("system", lambda: lapform.FormationSystem(lap, d if g is None else g, edges))
    p0 = xi + 0.5 * np.exp(2j * np.pi * np.random.default_rng([seed, n]).random(n))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", lapform.LapformWarning)
        timed("simulate", lambda: lapform.simulate(system, p0, timepts=np.linspace(0, 20, 1001)))
    out["simulate_checked"] = not any("not checked" in str(w.message) for w in caught)
    if n <= 1000:
        cert = timed("certify", lambda: lapform.certify(system))
        out["certified"] = None if cert is None else bool(cert.stable)
    return out


def _design(lap, cap, queue):
    warnings.simplefilter("ignore", lapform.LapformWarning)
    try:
        queue.put((lapform.design_gains(lap, bound=BOUND, seed=0, time_budget=cap), None))
    except lapform.LapformError as err:
        queue.put((None, f"{type(err).__name__}: {str(err)[:110]}"))


def _design_in_child(lap, cap: float, hard: float):
    """design_gains(lap, bound, seed=0, time_budget=cap) in a spawned process, killed
    after ``hard`` seconds: (design or None, why not)."""
    import multiprocessing as mp
    import queue as queues

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    proc = ctx.Process(target=_design, args=(lap, cap, q))
    proc.start()
    try:
        return q.get(timeout=hard)
    except queues.Empty:
        return None, f"still running after {hard:g} s (time_budget {cap:g} s): stopped"
    finally:
        proc.kill()
        proc.join()


def swarm_table(sizes, seed: int, cap: float) -> None:
    head = (
        f"{'n':>6} {'block':>6}  {'team s':>6} {'check s':>7} {'weights s':>9}  "
        f"{'phase margin':>12} {'modes s':>7} {'dense':>10}  {'gains s':>9} {'margin':>9} "
        f"{'method':<16} {'simulate s':>10} {'checked':>7}  {'certify s':>9}  {'peak GiB':>8}"
    )
    print(head)
    print("-" * len(head), flush=True)
    for n in sizes:
        r = swarm_row(n, seed, cap)
        gains = f"{r['gains_s']:.1f}" + ("*" if r.get("capped") or "gains_error" in r else "")
        dense = f"{r['dense_margin']:.3g}" if "dense_margin" in r else "-"
        peak = max(v for k, v in r.items() if k.endswith("_gib"))
        print(
            f"{r['n']:>6} {r['block']:>6}  {r['team_s']:6.2f} {r['check_s']:7.2f} "
            f"{r['weights_s']:9.2f}  {r['phase_margin']:12.3g} {r['modes_s']:7.2f} {dense:>10}  "
            f"{gains:>9} {fmt(r.get('margin'), '9.3g')} {r.get('method', 'FAILED'):<16} "
            f"{r['simulate_s']:10.2f} {'yes' if r['simulate_checked'] else 'no':>7}  "
            f"{fmt(r.get('certify_s'), '9.1f')}  {peak:8.2f}"
        )
        for key in ("weights_error", "gains_error", "certify_error"):
            if key in r:
                print(f"      {key[:-6]}: {r[key]}")
        sys.stdout.flush()
    print(
        "  * the design hit its time_budget or failed. phase margin: min Re λ of the "
        "conjugate-phase gains' six slowest modes (shift-invert at 0); dense: min Re of "
        "every eigenvalue of the same gains (n <= 3000)"
    )


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[300, 1000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument(
        "--sparse-seeds", type=int, nargs="*", default=[0, 1, 2], help="seeds of extra = n/10"
    )
    ap.add_argument("--cap", type=float, default=30.0, help="time_budget of the cap runs (s)")
    ap.add_argument(
        "--swarm",
        type=int,
        nargs="*",
        default=None,
        help="swarm-like teams (lapform.random_swarm) of these sizes instead "
        "(default 1000 3000 10000): every stage timed",
    )
    args = ap.parse_args(argv)
    if args.swarm is not None:
        swarm_table(args.swarm or [1000, 3000, 10000], 0, args.cap)
        return 0
    cases = [(n, s, n) for n in args.sizes for s in args.seeds]
    cases += [(n, s, n // 10) for n in args.sizes for s in args.sparse_seeds]
    rows = [row(n, s, args.cap, extra) for n, s, extra in cases]
    head = (
        f"{'n':>5} {'extra':>5} {'seed':>4}  {'SCC structure':<18} {'uniform D':>9}  "
        f"{'gains s':>7} {'margin':>9} {'x uniform':>9} {'method':<18} {'RSS GiB':>7}  "
        f"{'cap s':>11}  {'certify s':>9} {'verdict':<8} {'simulate s':>10}"
    )
    print(head)
    print("-" * len(head))
    verdicts = []
    for r in rows:
        cap = f"{r['capped_s']:.1f}/{args.cap:g}" if "capped_s" in r else "-"
        margin = r.get("margin")
        print(
            f"{r['n']:>5} {r['extra']:>5} {r['seed']:>4}  {r['blocks']:<18} {r['uniform']:9.3g}  "
            f"{r['gains_s']:7.1f} {fmt(margin, '9.3g')} {fmt(r.get('ratio'), '9.2f')} "
            f"{(r.get('method', 'FAILED') + (' (fragile)' if r.get('fragile') else '')):<18} "
            f"{r['gains_gib']:7.2f}  {cap:>11}  {fmt(r.get('certify_s'), '9.2f')} "
            f"{('stable' if r.get('certified') else 'UNSTABLE') if margin else '-':<8} "
            f"{fmt(r.get('simulate_s'), '10.2f')}"
        )
        if "error" in r:
            print(f"      error: {r['error']}")
        if "reference" in r:
            print(
                f"      reference (10x effort, 60 starts): margin {r['reference']:.4g} = "
                f"{r['reference'] / r['uniform']:.2f}x uniform; default reaches "
                f"{r['margin'] / r['reference']:.1%} of it"
            )
        ok = margin is not None and margin > 0
        name = f"n={r['n']} extra {r['extra']} seed {r['seed']}"
        if r["n"] <= 300:
            if r["uniform"] > 0:
                good = ok and r["ratio"] >= 1.5 and r["gains_s"] <= 30
                verdicts.append((f"{name}: >= 1.5x uniform in <= 30 s", good))
            else:
                verdicts.append((f"{name}: stabilised in <= 30 s", ok and r["gains_s"] <= 30))
        if r["n"] >= 1000 and r["uniform"] <= 0:
            good = ok and r["gains_s"] <= 120
            verdicts.append((f"{name}: stabilised in <= 120 s", good))
        if "certify_s" in r:
            limit = 5.0 if r["n"] <= 300 else 60.0
            verdicts.append((f"{name}: certify <= {limit:g} s", r["certify_s"] <= limit))
        if "capped_s" in r:
            verdicts.append(
                (
                    f"{name}: time_budget {args.cap:g} s held within 10 %",
                    r["capped_s"] <= 1.1 * args.cap,
                )
            )
    print()
    for text, good in verdicts:
        print(f"  {text:<60} {'PASS' if good else 'FAIL'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
