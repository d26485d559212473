"""Benchmark lapform's stabilising-gain design methods against each other and a baseline.

Run from the repository root::

    python analysis/bench_gains.py                 # full run (about 2 minutes on 2 cores)
    python analysis/bench_gains.py --quick         # n = 10, 30 with a 2 s time budget
    python analysis/bench_gains.py --seed 7        # other random graphs and shapes
    python analysis/bench_gains.py --sizes 10 20   # other team sizes

Problems. For each n (default 10, 30, 60, 120) a seeded random two-rooted sensing graph
from the roots (0, 1) with cycles among the followers (every node i >= 2 receives from
two distinct earlier nodes, plus n random extra edges, the construction of
``lapform.random_two_rooted``), a random generic shape (complex standard
normal points) and the least-norm complex Laplacian L from ``lapform.design_weights``.
The formation margin of gains d is min Re λ(diag(d_f) L_ff) over the k = n − 2
followers f; every design maximises it subject to |d_i| <= 10.

Contenders:

  ballantine, sdp, nlp, auto   ``lapform.design_gains(lap, method=..., bound=10, seed=0)``
                               with the default time budget (8 s); ``method="sdp"`` only
                               for n <= --sdp-max (default 30): its interior-point LMIs of
                               size 2k grow ~k^6 and cannot be stopped at the budget, so
                               larger n are skipped and their time is extrapolated;
  nelder-mead                  ``scipy.optimize.minimize(method="Nelder-Mead")`` on the
                               negative margin over (Re d_f, Im d_f), from the Ballantine
                               point, the bound enforced by radial projection inside the
                               objective; maxfev is set so that it runs about as long as
                               ``nlp`` did at the same n (from a timed batch of objective
                               evaluations), other options at scipy's defaults.

Columns: margin (as the method reports it), wall time of the call (time.perf_counter),
ratio = margin / Ballantine's margin, check = the margin recomputed independently with
``numpy.linalg.eigvals(d_f[:, None] * L_ff)`` (L_ff sliced from the dense L) agrees to
1e-9 relative, is positive, and max |d_f| <= bound; notes = the design's notes,
abbreviated, plus the winner of ``auto`` and non-optimal solver statuses.

BLAS and OpenMP run single-threaded (OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=1) unless
those variables are set: with OpenBLAS's own threads on a loaded 2-core machine a single
118 x 118 eigenvalue solve was seen to take 0.4-1 s instead of ~10 ms. Each method is
called once on a small problem before timing (the imports of cvxpy, CasADi and IPOPT
are reported on their own line). ``nlp``/``auto`` fill their budget with random starts,
so their results depend somewhat on the machine's speed and load. The script ends with
PASS/FAIL lines for the targets: ``nlp`` and ``auto`` finish within 10 s at n = 60 and
reach at least 3x Ballantine's margin at n = 30 and 60. The exit status is 1
when a check fails or lapform raises, else 0 (targets are informational).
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
import inspect  # noqa: E402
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
from lapform.gains import SDP_AUTO_MAX  # noqa: E402

ROOTS = (0, 1)
BOUND = 10.0
SIZES = (10, 30, 60, 120)
QUICK_SIZES = (10, 30)
QUICK_BUDGET = 2.0  # s, time_budget of nlp/auto/sdp with --quick (full run: lapform's 8 s)
METHODS = ("ballantine", "sdp", "nlp", "auto")
SDP_MAX_N = 30  # largest n for method="sdp" unless --sdp-max says otherwise
SDP_EXPONENT = 6  # the SDP's cost growth in k, as lapform.gains states, for extrapolation
NLP_SEED = 0
MARGIN_RTOL = 1e-9
BOUND_RTOL = 1e-9
NM_MIN_FEV = 200  # Nelder-Mead evaluations at least, however slow an evaluation is
TARGET_TIME = 10.0  # s, nlp/auto at n = 60
TARGET_TIME_N = 60
TARGET_RATIO = 3.0  # nlp/auto margin over Ballantine's at n = 30 and 60
TARGET_RATIO_N = (30, 60)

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


def run_lapform(prob: Problem, method: str, budget: float | None) -> Row:
    row = Row(prob.n, method)
    kwargs = {} if budget is None else {"time_budget": budget}
    t0 = time.perf_counter()
    try:
        g = lapform.design_gains(prob.lap, method=method, bound=BOUND, seed=NLP_SEED, **kwargs)
    except lapform.LapformError as err:
        row.time = time.perf_counter() - t0
        row.error = f"{type(err).__name__}: {err}"
        return row
    row.time = time.perf_counter() - t0
    row.margin = g.margin
    row.d_f = g.d[prob.followers]
    notes = [abbreviate(s) for s in g.notes]
    if method == "auto":
        notes.insert(0, f"won {g.method} of {'/'.join(g.candidates)}")
    if g.stats.status != "optimal":
        notes.append(f"status {g.stats.status}")
    row.notes = "; ".join(notes)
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
    """Call every method once on a small problem (imports, JIT, solver set-up)."""
    prob = make_problem(8, 12345)
    t0 = time.perf_counter()
    for method in METHODS:
        lapform.design_gains(prob.lap, method=method, bound=BOUND, seed=NLP_SEED, time_budget=1.0)
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------ output


def fmt_margin(m: float | None) -> str:
    return "-" if m is None else f"{m:.5g}"


def fmt_time(t: float | None) -> str:
    if t is None:
        return "-"
    return f"{t:.3f}" if t < 10 else f"{t:.2f}"


def fmt_estimate(t: float) -> str:
    return f"{t:.0f}" if t < 1e4 else f"{t:.1e}"


def fmt_ratio(r: float | None) -> str:
    if r is None:
        return "-"
    return f"{r:.2f}" if r < 1e4 else f"{r:.3g}"


table = _common.table


def target_lines(results: dict[tuple[int, str], Row]) -> list[str]:
    out = []

    def verdict(label: str, value: str, ok: bool | None) -> None:
        word = "not run" if ok is None else ("PASS" if ok else "FAIL")
        out.append(f"  {label:<46} {value:>10}  {word}")

    for method in ("nlp", "auto"):
        row = results.get((TARGET_TIME_N, method))
        ok = None if row is None else (not row.error and row.time <= TARGET_TIME)
        value = "-" if row is None else f"{row.time:.2f} s"
        verdict(f"{method} finishes within {TARGET_TIME:g} s at n={TARGET_TIME_N}", value, ok)
    for method in ("nlp", "auto"):
        for n in TARGET_RATIO_N:
            row = results.get((n, method))
            ok = None if row is None else (row.ratio is not None and row.ratio >= TARGET_RATIO)
            value = "-" if row is None or row.ratio is None else f"{row.ratio:.2f}x"
            verdict(f"{method} margin >= {TARGET_RATIO:g}x Ballantine at n={n}", value, ok)
    return out


# ------------------------------------------------------------------------------ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help=f"n = 10, 30 and a {QUICK_BUDGET:g} s time budget"
    )
    parser.add_argument("--seed", type=int, default=0, help="graph and shape seed (default 0)")
    parser.add_argument("--sizes", type=int, nargs="+", help="team sizes n (default 10 30 60 120)")
    parser.add_argument(
        "--sdp-max",
        type=int,
        default=SDP_MAX_N,
        help=f"largest n for method='sdp' (default {SDP_MAX_N})",
    )
    args = parser.parse_args(argv)
    sizes = sorted(set(args.sizes or (QUICK_SIZES if args.quick else SIZES)))
    if sizes[0] < 4:
        parser.error("sizes must be at least 4 (two leaders and two followers)")
    budget = QUICK_BUDGET if args.quick else None  # None: design_gains's default
    default_budget = inspect.signature(lapform.design_gains).parameters["time_budget"].default
    budget_s = budget or default_budget
    budget_text = f"{budget_s:g} s" + (" (--quick)" if args.quick else " (default)")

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
        f"seed {args.seed}, bound {BOUND:g}, time_budget {budget_text}, nlp/auto seed {NLP_SEED}"
    )
    threads = ", ".join(f"{v}={os.environ[v]}" for v in THREAD_VARS)
    print(f"threads: {threads} (the script's default is 1; set them to override)")
    print(f"warm-up (one call per method on n=8: imports, solver set-up): {warm_up():.2f} s")
    print(flush=True)

    results: dict[tuple[int, str], Row] = {}
    lines = []
    errors = []
    sdp_measured: tuple[int, float] | None = None  # (k, seconds) at the largest measured n
    t_start = time.perf_counter()
    for n in sizes:
        prob = make_problem(n, args.seed)
        k = n - 2
        rows = []
        for method in METHODS:
            if method == "sdp" and n > args.sdp_max:
                row = Row(n, method, skipped="skipped")
                row.notes = f"n > {args.sdp_max}: expected over budget"
                if sdp_measured is not None:
                    k0, t0 = sdp_measured
                    est = t0 * (k / k0) ** SDP_EXPONENT
                    row.notes += f" (k^{SDP_EXPONENT} est. ~{fmt_estimate(est)} s)"
            else:
                row = run_lapform(prob, method, budget)
                if method == "sdp" and not row.error:
                    sdp_measured = (k, row.time)
                if method != "ballantine" and row.time > 1.05 * budget_s:
                    row.notes = "; ".join(filter(None, ["over time budget", row.notes]))
            rows.append(row)
        nlp = next(r for r in rows if r.method == "nlp")
        ball = rows[0]
        if ball.d_f is not None:
            rows.append(nelder_mead(prob, ball.d_f, nlp.time))
        base = ball.margin
        for row in rows:
            row.check = check(prob, row)
            if row.margin is not None and base:
                row.ratio = row.margin / base
            results[(n, row.method)] = row
            if row.error:
                errors.append((n, row))
            cells = [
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
            lines.append(cells)
        print(f"  n={n} done ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr, flush=True)
    total = time.perf_counter() - t_start

    header = ["n", "k", "edges", "method", "margin", "time [s]", "ratio", "check", "notes"]
    print(table(header, lines, left=(3, 8)))
    print()
    footnotes = [
        "margin  = min Re eig(diag(d_f) L_ff) as the method reports it, bound |d_i| <= 10;",
        "ratio   = margin / Ballantine's margin at the same n;",
        "check   = margin recomputed with numpy.linalg.eigvals(d_f[:, None] * L_ff) matches",
        "          (rel. 1e-9), is > 0, and max |d_f| <= bound;",
        f"sdp     = method='sdp' run for n <= {args.sdp_max} only (--sdp-max): its LMI solves",
        "          are not stopped at the time budget. For larger n, 'est.' = its time at the",
        f"          largest measured n x (k / k_measured)^{SDP_EXPONENT}, the growth lapform's",
        "          docs state: a rough extrapolation (small-n times are mostly cvxpy set-up);",
        f"auto    = includes the SDP only for k <= SDP_AUTO_MAX = {SDP_AUTO_MAX};",
        "nelder-mead = scipy.optimize.minimize(method='Nelder-Mead') from the Ballantine point,",
        "          radial projection onto |d_i| <= bound inside the objective, maxfev set from",
        "          a timed batch of evaluations to take about as long as nlp at the same n.",
    ]
    print("\n".join(footnotes))
    print(
        f"total benchmark time (after warm-up): {total:.1f} s; load average at end: "
        f"{os.getloadavg()[0]:.2f}"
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
    for line in target_lines(results):
        print(line)
    failed = any(r.check == "FAIL" for r in results.values())
    return 1 if failed or errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
