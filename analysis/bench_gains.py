"""Benchmark lapform's stabilising-gain design methods against each other and baselines.

Run from the repository root::

    python analysis/bench_gains.py                 # full run (a few minutes on 2 cores)
    python analysis/bench_gains.py --quick         # n = 10, 30, no long-run reference
    python analysis/bench_gains.py --seed 7        # other random graphs and shapes
    python analysis/bench_gains.py --sizes 10 20   # other team sizes

Problems. For each n (default 10, 30, 60, 120) a seeded random two-rooted sensing graph
from the roots (0, 1) with cycles among the followers (``lapform.random_two_rooted(n,
extra=n)``), a random generic shape (complex standard normal points) and the least-norm
complex Laplacian. Every design maximises min Re λ(diag(d_f) L_ff) subject to
|d_i| <= 10.

Contenders (all with lapform's default counts, seed 0):

  ballantine        ``method="ballantine"``: the better of the plain and pivoted inductions
  plain ballantine  the textbook construction (natural order, e = 1 halved), from auto's
                    candidate list
  uniform           D = 10·I, from auto's candidate list
  sdp               ``method="sdp"`` (n <= --sdp-max only: its LMIs grow ~k^6)
  nlp (bfgs)        ``method="nlp"``: BFGS on the soft-min continuation, default effort
  nlp (ipopt)       ``method="nlp", nlp_solver="ipopt"``: CasADi/IPOPT on the soft-min
  auto              ``method="auto"``
  nelder-mead       ``scipy.optimize.minimize(method="Nelder-Mead")`` on the negative
                    margin from the Ballantine point, radial projection onto the bound,
                    maxfev set to take about as long as nlp (bfgs)
  reference         ``method="nlp"`` with 10x the effort and 10x the random starts;
                    with --reference-seeds R (default 3) also nlp seeds 1..R-1 at
                    n <= 60 ("reference s1", ...), to show how far 10x-effort runs
                    differ among themselves

B = the better of plain Ballantine and the uniform D (the baseline a user has without
optimisation); ratio = margin / B. check = the margin recomputed with
numpy.linalg.eigvals matches, is > 0 and the bound holds. BLAS runs on one thread inside
design_gains (threadpoolctl); the script also sets OPENBLAS_NUM_THREADS=1 for the
baselines. Targets (issue "gains a user can trust"): n = 60: auto >= 2.5x B within 10 s;
n = 120: auto >= 2x B within 30 s; auto within 3 % of the best reference run.
"""

from __future__ import annotations

import os

# Single-threaded BLAS/OpenMP unless the caller set these: on a small shared machine
# OpenBLAS's worker threads turn the many small eigen-solves here into stalls of up to a
# second each (seen on 2 cores with another job running), which swamps what is measured.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import _common  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

import lapform  # noqa: E402

ROOTS = (0, 1)
BOUND = 10.0
SIZES = (10, 30, 60, 120)
QUICK_SIZES = (10, 30)
METHODS = ("ballantine", "sdp", "nlp", "nlp-ipopt", "auto")
REFERENCE_FACTOR = 10
REFERENCE_SEEDS = 3  # nlp seeds of the reference at n <= REFERENCE_SEEDS_MAX_N
REFERENCE_SEEDS_MAX_N = 60  # above: seed 0 only (each run takes minutes)
SDP_MAX_N = 30  # largest n for method="sdp" unless --sdp-max says otherwise
NLP_SEED = 0
MARGIN_RTOL = 1e-9
BOUND_RTOL = 1e-9
NM_MIN_FEV = 200  # Nelder-Mead evaluations at least, however slow an evaluation is
TARGETS = {60: (2.5, 10.0), 120: (2.0, 30.0)}  # n: (auto margin / B, seconds)
TARGET_REFERENCE = 0.97  # auto / reference

# note prefixes lapform emits -> short forms (anything else is truncated)
NOTE_ABBREVIATIONS = (
    (r"Hermitian-part relaxation infeasible.*best γ = ([^)]*)\)", r"Herm-SDP infeasible (γ=\1)"),
    (r"Hermitian-part SDP ended (\S+);.*", r"Herm-SDP \1"),
    (r"Hermitian-part SDP failed \(([^)]*)\).*", r"Herm-SDP failed (\1)"),
    (r"Lyapunov step ended with status (\S+)", r"Lyap step \1"),
    (r"Lyapunov iteration stopped at the time budget", r"Lyap stopped at budget"),
    (r"(\w+) found no feasible point.*", r"\1 infeasible, Ballantine kept"),
)
NOTE_MAX = 40


# ------------------------------------------------------------------------------ problems


@dataclass
class Problem:
    n: int
    edges: int
    lap: lapform.ComplexLaplacian
    l_ff: np.ndarray  # dense follower block, sliced here from the dense L
    followers: np.ndarray


def make_problem(n: int, seed: int) -> Problem:
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    xi = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    lap = lapform.design_weights(edges, xi, leaders=ROOTS)
    f = np.setdiff1d(np.arange(n), ROOTS)
    l_ff = np.asarray(lap.dense())[np.ix_(f, f)]
    return Problem(n, len(edges), lap, l_ff, f)


def recomputed_margin(l_ff: np.ndarray, d_f: np.ndarray) -> float:
    return float(np.linalg.eigvals(d_f[:, None] * l_ff).real.min())


# ------------------------------------------------------------------------------ contenders


@dataclass
class Row:
    n: int
    method: str
    margin: float | None = None
    time: float | None = None
    d_f: np.ndarray | None = None
    notes: str = ""
    skipped: str = ""
    error: str = ""
    check: str = ""
    ratio: float | None = None


def abbreviate(note: str) -> str:
    for pattern, short in NOTE_ABBREVIATIONS:
        if re.fullmatch(pattern, note):
            return re.sub(pattern, short, note)
    return note if len(note) <= NOTE_MAX else note[: NOTE_MAX - 3] + "..."


def run_lapform(prob: Problem, method: str, **kwargs) -> tuple[Row, object]:
    row = Row(prob.n, method)
    opts = {"method": method, "bound": BOUND, "seed": NLP_SEED, **kwargs}
    if method == "nlp-ipopt":
        opts.update(method="nlp", nlp_solver="ipopt")
    if method.startswith("reference"):
        k = prob.n - 2
        opts.update(
            method="nlp",
            seed=int(method[len("reference s") :]) if method != "reference" else NLP_SEED,
            effort=REFERENCE_FACTOR * lapform.gains.default_effort(k),
            starts=REFERENCE_FACTOR * lapform.gains._nlp.DEFAULT_STARTS,
        )
    t0 = time.perf_counter()
    try:
        g = lapform.design_gains(prob.lap, **opts)
    except lapform.LapformError as err:
        row.time = time.perf_counter() - t0
        row.error = f"{type(err).__name__}: {err}"
        return row, None
    row.time = time.perf_counter() - t0
    row.margin = g.margin
    row.d_f = g.d[prob.followers]
    notes = [abbreviate(s) for s in g.notes]
    if method == "auto":
        notes.insert(0, f"won {g.method}")
    if g.stats.evaluations:
        notes.append(f"{g.stats.evaluations} evals")
    if g.stats.time_capped:
        notes.append("TIME CAP")
    row.notes = "; ".join(notes)
    return row, g


def candidate_row(prob: Problem, design, name: str, label: str) -> Row:
    row = Row(prob.n, label)
    if design is None or name not in design.candidates:
        row.skipped = "n/a"
        return row
    row.margin = design.candidates[name]
    row.time = 0.0
    row.notes = "candidate inside auto"
    return row


def nelder_mead(prob: Problem, d0: np.ndarray, seconds: float) -> Row:
    """Nelder-Mead from ``d0`` with maxfev chosen to take about ``seconds``."""
    a = prob.l_ff
    k = a.shape[0]

    def project(x: np.ndarray) -> np.ndarray:
        d = x[:k] + 1j * x[k:]
        mag = np.abs(d)
        return d * np.minimum(1.0, BOUND / np.maximum(mag, np.finfo(float).tiny))

    def objective(x: np.ndarray) -> float:
        lam = np.linalg.eigvals(project(x)[:, None] * a)
        return -float(lam.real.min()) if np.all(np.isfinite(lam)) else np.inf

    x0 = np.concatenate([d0.real, d0.imag])
    probe = 20
    t0 = time.perf_counter()
    for _ in range(probe):
        objective(x0)
    per_eval = (time.perf_counter() - t0) / probe
    maxfev = max(NM_MIN_FEV, int(seconds / per_eval))
    row = Row(prob.n, "nelder-mead")
    t0 = time.perf_counter()
    res = minimize(objective, x0, method="Nelder-Mead", options={"maxfev": maxfev})
    row.time = time.perf_counter() - t0
    row.d_f = project(res.x)
    row.margin = -float(res.fun)
    stop = "converged" if res.success else "maxfev"
    row.notes = f"{res.nfev} evals (maxfev {maxfev}), {stop}"
    return row


EVAL_REPEATS = 30  # timings per path in the evaluation table (median reported)


def evaluation_line(prob: Problem, design) -> list[str]:
    """One polish evaluation (V and its gradient, first polish temperature) at the auto
    design, on its largest strongly connected block: numpy's eig with the rows of X⁻¹
    (the textbook eigenvalue derivatives) against the chosen eigenvalues' own vectors."""
    import scipy.sparse as sp

    from lapform.gains import _bfgs
    from lapform.gains._region import Region
    from lapform.graph import strong_blocks

    _, _, blocks = strong_blocks(sp.csr_array(prob.l_ff))
    if not blocks or design is None:
        return [str(prob.n), "-", "-", "-", "-", "-", "no block of 2 or more followers"]
    b = max(blocks, key=len)
    a = prob.l_ff[np.ix_(b, b)]
    d = design.d[prob.followers][b]
    f = _bfgs.Objective(a, BOUND, Region(), max_evals=1, deadline=np.inf)
    x = f.x_of(d)
    rel = _bfgs.POLISH_TEMPERATURES[0]
    lam = np.linalg.eigvals(d[:, None] * a)
    f.rel, f.tau = rel, rel * float(np.median(np.abs(lam)))
    w = _bfgs._softmin(lam.real, f.tau)[1]
    weighted = int((w > _bfgs.SELECT_RTOL * w.max()).sum())  # the eigenvalues given vectors
    times = {False: [], True: []}
    for _ in range(EVAL_REPEATS):
        for selected in (False, True):  # interleaved: a slow spell hits both
            f.selected = selected
            t0 = time.perf_counter()
            f.evaluate(x)
            times[selected].append(time.perf_counter() - t0)
    plain, chosen = (1e3 * float(np.median(times[s])) for s in (False, True))
    used = "chosen" if b.size >= _bfgs.SELECTED_MIN_FOLLOWERS else "eig + X⁻¹"
    return [
        str(prob.n),
        str(b.size),
        str(weighted),
        f"{plain:.2f}",
        f"{chosen:.2f}",
        f"{plain / chosen:.2f}",
        f"design_gains uses {used}",
    ]


def check(prob: Problem, row: Row) -> str:
    """``"ok"`` when the margin recomputes, is positive and the bound holds."""
    if row.error:
        return "ERR"
    if row.d_f is None:
        return "-"
    m = recomputed_margin(prob.l_ff, row.d_f)
    fine = (
        abs(m - row.margin) <= MARGIN_RTOL * max(1.0, abs(m))
        and m > 0
        and float(np.abs(row.d_f).max()) <= BOUND * (1 + BOUND_RTOL)
    )
    return "ok" if fine else "FAIL"


def warm_up() -> float:
    """Call every method once on a small problem (imports, solver set-up)."""
    prob = make_problem(8, 12345)
    t0 = time.perf_counter()
    for method in METHODS:
        # the search counts only where the method uses them (others warn of them)
        short = {"effort": 50, "starts": 1} if method.startswith(("nlp", "auto")) else {}
        run_lapform(prob, method, **short)
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------ output


def fmt_margin(m: float | None) -> str:
    return "-" if m is None else f"{m:.5g}"


def fmt_time(t: float | None) -> str:
    if t is None:
        return "-"
    return f"{t:.3f}" if t < 10 else f"{t:.2f}"


def fmt_ratio(r: float | None) -> str:
    if r is None:
        return "-"
    return f"{r:.2f}" if r < 1e4 else f"{r:.3g}"


table = _common.table


def target_lines(results: dict[tuple[int, str], Row], base: dict[int, float]) -> list[str]:
    out = []

    def verdict(label: str, value: str, ok: bool | None) -> None:
        word = "not run" if ok is None else ("PASS" if ok else "FAIL")
        out.append(f"  {label:<52} {value:>16}  {word}")

    for n, (ratio, seconds) in TARGETS.items():
        row = results.get((n, "auto"))
        if row is None or row.margin is None or not base.get(n):
            verdict(f"auto >= {ratio:g}x B within {seconds:g} s at n={n}", "-", None)
            continue
        r = row.margin / base[n]
        ok = r >= ratio and row.time <= seconds
        verdict(
            f"auto >= {ratio:g}x B within {seconds:g} s at n={n}", f"{r:.2f}x, {row.time:.1f} s", ok
        )
    for n in sorted({n for n, _ in results}):
        refs = [
            row.margin
            for (m, method), row in results.items()
            if m == n and method.startswith("reference") and row.margin is not None
        ]
        auto = results.get((n, "auto"))
        if not refs or auto is None or auto.margin is None:
            continue
        r = auto.margin / max(refs)
        label = "the reference" if len(refs) == 1 else f"the best of {len(refs)} reference runs"
        verdict(
            f"auto within {100 * (1 - TARGET_REFERENCE):.0f} % of {label} at n={n}",
            f"{100 * r:.1f} %",
            r >= TARGET_REFERENCE,
        )
        if len(refs) > 1:
            spread = f"{min(refs):.4g}..{max(refs):.4g}"
            out.append(
                f"    (the reference runs themselves span {spread}: the worst is "
                f"{100 * min(refs) / max(refs):.1f} % of the best; auto is "
                f"{100 * auto.margin / float(np.median(refs)):.1f} % of their median)"
            )
    return out


# ------------------------------------------------------------------------------ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="n = 10, 30 and no long-run reference")
    parser.add_argument("--seed", type=int, default=0, help="graph and shape seed (default 0)")
    parser.add_argument("--sizes", type=int, nargs="+", help="team sizes n (default 10 30 60 120)")
    parser.add_argument(
        "--sdp-max",
        type=int,
        default=SDP_MAX_N,
        help=f"largest n for method='sdp' (default {SDP_MAX_N})",
    )
    parser.add_argument(
        "--reference-seeds",
        type=int,
        default=REFERENCE_SEEDS,
        help=f"nlp seeds of the reference at n <= {REFERENCE_SEEDS_MAX_N} (default "
        f"{REFERENCE_SEEDS}; above, seed 0 only)",
    )
    args = parser.parse_args(argv)
    sizes = _common.team_sizes(parser, args.sizes, SIZES, QUICK_SIZES, args.quick)

    import casadi
    import cvxpy

    print("lapform gain design benchmark")
    print(
        f"lapform {lapform.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"cvxpy {cvxpy.__version__}, casadi {casadi.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}"
    )
    print(
        f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
        f"seed {args.seed}, bound {BOUND:g}, default counts, nlp/auto seed {NLP_SEED}"
    )
    _common.print_machine(THREAD_VARS)
    print(f"warm-up (one call per method on n=8: imports, solver set-up): {warm_up():.2f} s")
    print(flush=True)

    results: dict[tuple[int, str], Row] = {}
    base: dict[int, float] = {}
    lines = []
    eval_lines = []
    errors = []
    t_start = time.perf_counter()
    for n in sizes:
        prob = make_problem(n, args.seed)
        k = n - 2
        rows = []
        auto_design = None
        for method in METHODS:
            if method == "sdp" and n > args.sdp_max:
                row = Row(n, method, skipped="skipped", notes=f"n > {args.sdp_max}")
            else:
                row, design = run_lapform(prob, method)
                if method == "auto":
                    auto_design = design
            rows.append(row)
        eval_lines.append(evaluation_line(prob, auto_design))
        rows.insert(1, candidate_row(prob, auto_design, "ballantine-plain", "plain ballantine"))
        rows.insert(2, candidate_row(prob, auto_design, "uniform", "uniform 10·I"))
        nlp = next(r for r in rows if r.method == "nlp")
        ball = rows[0]
        if ball.d_f is not None:
            rows.append(nelder_mead(prob, ball.d_f, nlp.time or 1.0))
        if not args.quick:
            rows.append(run_lapform(prob, "reference")[0])
            if n <= REFERENCE_SEEDS_MAX_N:
                rows += [
                    run_lapform(prob, f"reference s{s}")[0] for s in range(1, args.reference_seeds)
                ]
        base[n] = max(
            (r.margin for r in rows[1:3] if r.margin is not None and r.margin > 0), default=0
        )
        for row in rows:
            row.check = check(prob, row) if row.d_f is not None else (row.check or "-")
            if row.margin is not None and base[n]:
                row.ratio = row.margin / base[n]
            results[(n, row.method)] = row
            if row.error:
                errors.append((n, row))
            lines.append(
                [
                    str(n),
                    str(k),
                    str(prob.edges),
                    row.method,
                    fmt_margin(row.margin),
                    row.skipped or fmt_time(row.time),
                    fmt_ratio(row.ratio),
                    row.check or "-",
                    ("ERROR " + row.error[:60]) if row.error else row.notes,
                ]
            )
        print(f"  n={n} done ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr, flush=True)
    total = time.perf_counter() - t_start

    header = ["n", "k", "edges", "method", "margin", "time [s]", "ratio", "check", "notes"]
    print(table(header, lines, left=(3, 8)))
    print()
    footnotes = [
        "margin  = min Re eig(diag(d_f) L_ff) as the method reports it, bound |d_i| <= 10;",
        "ratio   = margin / B, B = the better of plain Ballantine and D = 10·I at the same n;",
        "check   = margin recomputed with numpy.linalg.eigvals matches (rel. 1e-9), > 0, bound",
        f"reference = method='nlp' with {REFERENCE_FACTOR}x the default effort and starts "
        f"(reference sK: nlp seed K).",
    ]
    print("\n".join(footnotes))
    print()
    print(
        "one polish evaluation (soft-min value and gradient, first polish temperature) at "
        "the auto design, largest block"
    )
    eval_header = ["n", "block", "weighted", "eig+X⁻¹ [ms]", "chosen [ms]", "ratio", "notes"]
    print(table(eval_header, eval_lines, left=(6,)))
    print(
        "eig+X⁻¹ = numpy.linalg.eig and the rows of its inverse eigenvector matrix; chosen ="
        " eigenvalues only, then vectors of the weighted ones (zhsein); median of "
        f"{EVAL_REPEATS}, interleaved"
    )
    print(
        f"total benchmark time (after warm-up): {total:.1f} s; load average at end: "
        f"{os.getloadavg()[0]:.2f}; speed probe at end: {_common.speed_probe():.1f} ms"
    )
    if errors:
        print()
        print("lapform raised:")
        for n, row in errors:
            print(
                f"  n={n}, seed={args.seed}, method={row.method!r}, bound={BOUND:g}, "
                f"nlp seed={NLP_SEED}: {row.error}"
            )
    print()
    print("targets" + (" (--quick: reduced time budget, informational)" if args.quick else ""))
    for line in target_lines(results, base):
        print(line)
    failed = any(r.check == "FAIL" for r in results.values())
    return 1 if failed or errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
