"""Benchmark the robust gain designs against the nominal one and the baselines, side by side.

Run from the repository root::

    python analysis/bench_robust.py                    # n = 30, 60, 120; graph seeds 0, 1, 2
    python analysis/bench_robust.py --quick            # n = 30, seed 0, 20 draws (smoke check)
    python analysis/bench_robust.py --sizes 30 60 --seeds 0 --draws 50

Problems: the seeded random teams of ``bench_gains.py`` (``make_problem(n, seed)``:
two-rooted sensing graph from the roots (0, 1) with cycles among the followers, random
generic shape, least-norm weights), bound |d_i| <= 10. The full run takes 10-25 minutes
on 2 cores.

Contenders (design seed 0):

  nominal      ``relative_error=0, min_scaling=1``: maximises the margin min Re λ(D_f L_ff)
  robust       ``relative_error=1e-2, min_scaling=1``: the worst first-order margin at
               |δ_i| <= 1e-2
  robust+sat   ``design_gains(lap, bound=10)``, the default (``relative_error=1e-2,
               min_scaling=0.1``): also stable under per-robot saturation scalings s_i
               in [0.1, 1]
  robust+sat xF  with ``--effort-factor F``: the default with F times the default
               evaluations (``effort``) and random starts (``starts``)
  ballantine   ``method="ballantine"``: the constructive baseline
  uniform      D = 10·I (``np.full(n, 10+0j)``), the baseline without any design

Every design is evaluated by ``robust_margin`` at ε = 1e-2 and at ε = 5e-2, both with
min_scaling 0.1, modes 4, iterations 20, ``--draws`` random draws (default 200), the
graph seed as the seed of the draws and certify_scaling=False (the diagonal-Lyapunov SDP
is too slow at 60 followers and more). "worst" is the least margin an admissible error
was seen to give (an upper bound on the true worst case), "kept" = worst / margin, "lower"
a rigorous lower bound at ε = 1e-2, "scaled" the least margin found over constant
scalings in [0.1, 1] (the lesser of the two evaluations), c_k the largest structured
condition number. Design times are the wall time of ``design_gains`` (for the robust
designs this includes their own built-in ``robust_margin`` check with default counts);
eval times are those of the two evaluations here.

Targets (per seed): (1) robust keeps >= 80 % at 1e-2 and its worst@1e-2 is >= 1.25x the
nominal design's; (2) robust+sat is stable under the scalings, its scaled worst is at
least the baselines', it keeps >= 80 % at 1e-2 and >= 60 % at 5e-2, and its margin is
>= 1.5x the better baseline; (3) the nominal design takes <= 10 s at n = 60 and <= 30 s
at n = 120, with a margin >= 2.5x the better baseline at n = 30 and 60 and >= 2x at
n = 120; a robust design plus its evaluation at 1e-2 takes <= 10 s at n = 60 and
<= 30 s at n = 120. A baseline that is unstable (or fails) counts as margin 0 and scaled
worst −inf. A study, not a test: it reports numbers and asserts nothing.
"""

from __future__ import annotations

import os

# Single-threaded BLAS/OpenMP unless the caller set these, as in bench_gains.py: on a
# small shared machine BLAS worker threads stall the many small eigen-solves here.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common  # noqa: E402
import bench_gains  # noqa: E402

import lapform  # noqa: E402

BOUND = 10.0
SIZES = (30, 60, 120)
SEEDS = (0, 1, 2)
DRAWS = 200
QUICK = {"sizes": (30,), "seeds": (0,), "draws": 20}
DESIGN_SEED = 0
EPS_SMALL = 1e-2
EPS_LARGE = 5e-2
MIN_SCALING = 0.1
MODES = 4
ITERATIONS = 20
#: contender -> design_gains keywords (None: the uniform D = 10·I, no design)
CONTENDERS = {
    "nominal": {"relative_error": 0.0, "min_scaling": 1.0},
    "robust": {"relative_error": EPS_SMALL, "min_scaling": 1.0},
    "robust+sat": {},
    "ballantine": {"method": "ballantine"},
    "uniform": None,
}
#: The extra contender of ``--effort-factor F``: the default with F times the evaluations
#: and random starts.
EFFORT_NAME = "robust+sat xF"
BASELINES = ("ballantine", "uniform")
KEPT_SMALL = 0.80  # kept at 1e-2
KEPT_LARGE = 0.60  # kept at 5e-2 (robust+sat)
ROBUST_GAIN = 1.25  # robust worst@1e-2 / nominal worst@1e-2
SAT_MARGIN = 1.5  # robust+sat margin / better baseline
NOMINAL_MARGIN = {30: 2.5, 60: 2.5, 120: 2.0}  # n: nominal margin / better baseline
TIME_LIMIT = {60: 10.0, 120: 30.0}  # n: seconds
LOWER_METHODS = {
    "relative Bauer-Fike": "B-F",
    "Lyapunov": "Lyap",
    "Riccati": "Ric",
    "exact (single followers)": "exact",
    "none (unstable)": "none",
}


# ------------------------------------------------------------------------------ rows


@dataclass
class Row:
    n: int
    seed: int
    contender: str
    margin: float | None = None
    worst1: float | None = None
    kept1: float | None = None
    worst5: float | None = None
    kept5: float | None = None
    lower1: float | None = None
    lower_method: str = ""
    scaled: float | None = None
    cond: float | None = None
    t_design: float | None = None
    t_eval1: float | None = None
    t_eval5: float | None = None
    fragile: bool | None = None
    rm_fragile: bool | None = None
    error: str = ""
    message: str = ""

    @property
    def ok(self) -> bool:
        return not self.error and self.margin is not None

    @property
    def baseline_margin(self) -> float:
        """The margin as a baseline counts it: 0 where unstable or failed."""
        return self.margin if self.ok and self.margin > 0 else 0.0

    @property
    def baseline_scaled(self) -> float:
        """The scaled worst as a baseline counts it: −inf where unstable or failed."""
        if not self.ok or not self.margin > 0 or self.scaled is None:
            return -math.inf
        return self.scaled


def design(prob, name: str, factor: float = 1.0):
    """``(gains, seconds, fragile)`` of one contender; raises LapformError."""
    from lapform.gains._design import default_effort, default_starts

    if name == EFFORT_NAME:
        k = prob.n - 2
        opts = {
            "effort": int(factor * default_effort(k)),
            "starts": int(factor * default_starts(k)),
        }
    else:
        opts = CONTENDERS[name]
    t0 = time.perf_counter()
    if opts is None:
        gains = np.full(prob.n, BOUND + 0j)
        return gains, time.perf_counter() - t0, None
    g = lapform.design_gains(prob.lap, bound=BOUND, seed=DESIGN_SEED, **opts)
    return g, time.perf_counter() - t0, bool(g.fragile)


def evaluate(prob, gains, eps: float, draws: int, seed: int):
    """``(RobustMargin, seconds)`` at relative error ``eps``, min_scaling 0.1."""
    t0 = time.perf_counter()
    r = lapform.robust_margin(
        prob.lap,
        gains,
        relative_error=eps,
        min_scaling=MIN_SCALING,
        modes=MODES,
        iterations=ITERATIONS,
        draws=draws,
        seed=seed,
        certify_scaling=False,
    )
    return r, time.perf_counter() - t0


def run_contender(prob, seed: int, name: str, draws: int, factor: float = 1.0) -> Row:
    row = Row(prob.n, seed, name)
    t0 = time.perf_counter()
    try:
        gains, row.t_design, row.fragile = design(prob, name, factor)
    except lapform.LapformError as err:
        row.t_design = time.perf_counter() - t0
        row.error, row.message = type(err).__name__, str(err)
        return row
    try:
        r1, row.t_eval1 = evaluate(prob, gains, EPS_SMALL, draws, seed)
        r5, row.t_eval5 = evaluate(prob, gains, EPS_LARGE, draws, seed)
    except lapform.LapformError as err:
        row.error, row.message = f"{type(err).__name__} (robust_margin)", str(err)
        return row
    row.margin = r1.margin
    row.worst1, row.kept1 = r1.worst, r1.kept
    row.worst5, row.kept5 = r5.worst, r5.kept
    row.lower1 = r1.lower_bound
    row.lower_method = LOWER_METHODS.get(r1.lower_method, r1.lower_method)
    row.scaled = min(r1.scaled_worst, r5.scaled_worst)
    row.cond = r1.max_structured_condition
    row.rm_fragile = bool(r1.fragile)
    if row.fragile is None:  # the uniform vector: robust_margin's flag at 1e-2
        row.fragile = bool(r1.fragile)
    return row


def warm_up() -> float:
    """One design per kind and one evaluation on a small team (imports, set-up)."""
    prob = bench_gains.make_problem(8, 12345)
    t0 = time.perf_counter()
    for name in CONTENDERS:
        try:
            run_contender(prob, 0, name, 2)
        except lapform.LapformError:
            pass
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------ output


def fmt_num(v: float | None) -> str:
    if v is None:
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def fmt_pct(v: float | None) -> str:
    if v is None:
        return "-"
    if math.isinf(v):
        return "-inf" if v < 0 else "inf"
    return f"{100 * v:.1f}"


def fmt_time(t: float | None) -> str:
    return "-" if t is None else f"{t:.2f}"


def fmt_ratio(r: float) -> str:
    if math.isnan(r):
        return "n/a"
    if math.isinf(r):
        return "inf" if r > 0 else "-inf"
    return f"{r:.2f}"


def ratio(a: float, b: float) -> float:
    """a / b for b > 0; inf when only a is positive, nan when neither is."""
    if b > 0:
        return a / b
    return math.inf if a > 0 else math.nan


def table_lines(rows: list[Row]) -> list[list[str]]:
    out = []
    for r in rows:
        if r.error:
            cells = ["-"] * 11 + [fmt_time(r.t_design), "-", "-"]
            out.append([str(r.seed), r.contender, *cells, "ERROR " + r.error])
            continue
        out.append(
            [
                str(r.seed),
                r.contender,
                fmt_num(r.margin),
                fmt_num(r.worst1),
                fmt_pct(r.kept1),
                fmt_num(r.worst5),
                fmt_pct(r.kept5),
                fmt_num(r.lower1),
                r.lower_method,
                fmt_num(r.scaled),
                fmt_num(r.cond),
                "yes" if r.fragile else "no",
                "yes" if r.rm_fragile else "no",
                fmt_time(r.t_design),
                fmt_time(r.t_eval1),
                fmt_time(r.t_eval5),
                "",
            ]
        )
    return out


HEADER = [
    "seed",
    "contender",
    "margin",
    "worst@1e-2",
    "kept@1e-2 %",
    "worst@5e-2",
    "kept@5e-2 %",
    "lower@1e-2",
    "by",
    "scaled",
    "max c_k",
    "fragile",
    "rm fragile",
    "design [s]",
    "eval@1e-2 [s]",
    "eval@5e-2 [s]",
    "notes",
]


class Verdicts:
    """PASS/FAIL lines and their tally."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.tally: dict[str, list[int]] = {}

    def add(self, key: str, label: str, value: str, ok: bool) -> None:
        self.lines.append(f"    {label:<62} {value:>22}  {'PASS' if ok else 'FAIL'}")
        passed = self.tally.setdefault(key, [0, 0])
        passed[0 if ok else 1] += 1


def target_block(n: int, by_seed: dict[int, dict[str, Row]], verdicts: Verdicts) -> None:
    for seed, rows in by_seed.items():
        verdicts.lines.append(f"  seed {seed}")
        nom, rob, sat = rows["nominal"], rows["robust"], rows["robust+sat"]
        best_margin = max(rows[b].baseline_margin for b in BASELINES)
        best_scaled = max(rows[b].baseline_scaled for b in BASELINES)

        # 1. robust
        if rob.ok:
            verdicts.add(
                "1 robust kept@1e-2",
                f"1 robust: kept@1e-2 >= {100 * KEPT_SMALL:.0f} %",
                f"{100 * rob.kept1:.2f} %",
                rob.kept1 >= KEPT_SMALL,
            )
        else:
            verdicts.add("1 robust kept@1e-2", "1 robust: kept@1e-2 >= 80 %", "error", False)
        if rob.ok and nom.ok:
            r = ratio(rob.worst1, nom.worst1)
            verdicts.add(
                "1 robust / nominal worst@1e-2",
                f"1 robust worst@1e-2 / nominal worst@1e-2 >= {ROBUST_GAIN:g}",
                f"{fmt_ratio(r)} ({rob.worst1:.4g} / {nom.worst1:.4g})",
                not math.isnan(r) and r >= ROBUST_GAIN,
            )
        else:
            verdicts.add(
                "1 robust / nominal worst@1e-2",
                f"1 robust worst@1e-2 / nominal worst@1e-2 >= {ROBUST_GAIN:g}",
                "error",
                False,
            )

        # 2. robust+sat
        label_sat = "2 robust+sat: stable under scalings (scaled worst > 0)"
        label_base = "2 robust+sat: scaled worst >= max(ballantine, uniform) scaled"
        label_k1 = f"2 robust+sat: kept@1e-2 >= {100 * KEPT_SMALL:.0f} %"
        label_k5 = f"2 robust+sat: kept@5e-2 >= {100 * KEPT_LARGE:.0f} %"
        label_m = f"2 robust+sat: margin / max(ballantine, uniform) margin >= {SAT_MARGIN:g}"
        if sat.ok:
            verdicts.add("2 sat stable", label_sat, f"{sat.scaled:.4g}", sat.scaled > 0)
            verdicts.add(
                "2 sat scaled >= baselines",
                label_base,
                f"{sat.scaled:.4g} vs {fmt_num(best_scaled)}",
                sat.scaled >= best_scaled,
            )
            verdicts.add(
                "2 sat kept@1e-2", label_k1, f"{100 * sat.kept1:.2f} %", sat.kept1 >= KEPT_SMALL
            )
            verdicts.add(
                "2 sat kept@5e-2", label_k5, f"{100 * sat.kept5:.2f} %", sat.kept5 >= KEPT_LARGE
            )
            r = ratio(sat.margin, best_margin)
            verdicts.add(
                "2 sat margin / baselines",
                label_m,
                f"{fmt_ratio(r)} ({sat.margin:.4g} / {best_margin:.4g})",
                not math.isnan(r) and r >= SAT_MARGIN,
            )
        else:
            for key, label in (
                ("2 sat stable", label_sat),
                ("2 sat scaled >= baselines", label_base),
                ("2 sat kept@1e-2", label_k1),
                ("2 sat kept@5e-2", label_k5),
                ("2 sat margin / baselines", label_m),
            ):
                verdicts.add(key, label, "error", False)

        # 3. time and nominal margin
        limit = TIME_LIMIT.get(n)
        if limit is not None:
            t = nom.t_design
            verdicts.add(
                "3 nominal time",
                f"3 nominal design time <= {limit:g} s at n={n}",
                "error" if t is None else f"{t:.2f} s",
                t is not None and nom.ok and t <= limit,
            )
        need = NOMINAL_MARGIN.get(n)
        if need is not None:
            label = f"3 nominal margin / max(ballantine, uniform) margin >= {need:g} at n={n}"
            if nom.ok:
                r = ratio(nom.margin, best_margin)
                verdicts.add(
                    "3 nominal margin / baselines",
                    label,
                    f"{fmt_ratio(r)} ({nom.margin:.4g} / {best_margin:.4g})",
                    not math.isnan(r) and r >= need,
                )
            else:
                verdicts.add("3 nominal margin / baselines", label, "error", False)
        if limit is not None:
            for row in (rob, sat):
                label = f"3 {row.contender} design + eval@1e-2 <= {limit:g} s at n={n}"
                if row.ok:
                    t = row.t_design + row.t_eval1
                    verdicts.add(
                        f"3 {row.contender} time",
                        label,
                        f"{t:.2f} s (design {row.t_design:.2f})",
                        t <= limit,
                    )
                else:
                    verdicts.add(f"3 {row.contender} time", label, "error", False)


def source_state() -> str:
    """The git commit of the checkout and whether lapform/ differs from it (the numbers
    belong to the code as it was when the modules were imported)."""
    root = Path(__file__).resolve().parent.parent

    def git(*cmd: str) -> str:
        return subprocess.run(
            ["git", *cmd], cwd=root, capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--", "lapform")
    except (OSError, subprocess.SubprocessError):
        return "git commit unknown"
    return f"git {commit}" + (" + uncommitted changes in lapform/" if dirty else "")


# ------------------------------------------------------------------------------ main


LARGE_EPS = 1e-3
LARGE_TIME = {300: 30.0, 1000: 120.0}


def large_teams(sizes, seed: int = 0) -> None:
    """``--large``: the robust design at ε = 1e-3 (min_scaling 1) of big teams and the
    rigorous lower bound its own ``robust`` check reports, against the nominal design."""
    rows = []
    for n in sizes:
        prob = bench_gains.make_problem(n, seed)
        for name, opts in (
            ("nominal", {"relative_error": 0.0, "min_scaling": 1.0}),
            ("robust 1e-3", {"relative_error": LARGE_EPS, "min_scaling": 1.0}),
        ):
            t0 = time.perf_counter()
            try:
                g = lapform.design_gains(prob.lap, bound=BOUND, seed=DESIGN_SEED, **opts)
            except lapform.LapformError as err:
                rows.append([str(n), name] + ["-"] * 5 + [f"{type(err).__name__}: {err}"])
                continue
            t_design = time.perf_counter() - t0
            t0 = time.perf_counter()
            r = lapform.robust_margin(
                prob.lap, g, relative_error=LARGE_EPS, min_scaling=1.0, seed=seed
            )
            t_eval = time.perf_counter() - t0
            limit = LARGE_TIME.get(n)
            verdict = ""
            if name != "nominal":
                ok = r.lower_bound > 0 and (limit is None or t_design <= limit)
                verdict = ("PASS" if ok else "FAIL") + (
                    f" (lower > 0, design <= {limit:g} s)" if limit else " (lower > 0)"
                )
            rows.append(
                [
                    str(n),
                    name,
                    fmt_num(r.margin),
                    fmt_num(r.worst),
                    fmt_num(r.lower_bound),
                    LOWER_METHODS.get(r.lower_method, r.lower_method),
                    f"{fmt_time(t_design)} / {fmt_time(t_eval)}",
                    verdict,
                ]
            )
            print(f"  n={n} {name} done", file=sys.stderr, flush=True)
    head = ["n", "design", "margin", "worst@1e-3", "lower@1e-3", "by", "design / eval [s]", ""]
    print(f"large teams (graph seed {seed}, ε = {LARGE_EPS:g}, min_scaling 1)")
    print(_common.table(head, rows, left=(1, 5, 7)))
    print()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", help="team sizes n (default 30 60 120)")
    parser.add_argument("--seeds", type=int, nargs="+", help="graph seeds (default 0 1 2)")
    parser.add_argument(
        "--draws", type=int, help=f"random draws per robust evaluation (default {DRAWS})"
    )
    parser.add_argument(
        "--quick", action="store_true", help="n = 30, seed 0, 20 draws (a smoke check)"
    )
    parser.add_argument(
        "--large",
        type=int,
        nargs="*",
        help="only the big teams (default 300 1000): rigorous bound at 1e-3 and design time",
    )
    parser.add_argument(
        "--effort-factor",
        type=float,
        default=0.0,
        help="also design the default with this many times its evaluations and starts",
    )
    args = parser.parse_args(argv)
    sizes = sorted(set(args.sizes or (QUICK["sizes"] if args.quick else SIZES)))
    seeds = list(dict.fromkeys(args.seeds or (QUICK["seeds"] if args.quick else SEEDS)))
    draws = args.draws if args.draws is not None else (QUICK["draws"] if args.quick else DRAWS)
    if sizes[0] < 4:
        parser.error("sizes must be at least 4 (two leaders and two followers)")
    warnings.simplefilter("ignore", lapform.LapformWarning)

    print("lapform robust gain design benchmark")
    print(
        f"{os.cpu_count()} CPUs, load average at start {os.getloadavg()[0]:.2f}; "
        f"lapform {lapform.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}; {source_state()}"
    )
    print(
        "times depend on the machine's load; margins depend only on the counts (effort, "
        "starts, draws, seeds), not on time"
    )
    print(
        f"bound {BOUND:g}, design seed {DESIGN_SEED}; robust_margin: eps {EPS_SMALL:g} and "
        f"{EPS_LARGE:g}, min_scaling {MIN_SCALING:g}, modes {MODES}, iterations {ITERATIONS}, "
        f"draws {draws}, seed = graph seed, certify_scaling=False"
    )
    _common.print_machine(THREAD_VARS)
    if args.large is not None:
        large_teams(args.large or (300, 1000))
        return 0
    print(f"warm-up (every contender and its evaluation on n=8): {warm_up():.2f} s")
    print(flush=True)

    t_start = time.perf_counter()
    results: dict[int, dict[int, dict[str, Row]]] = {}
    verdicts = Verdicts()
    for n in sizes:
        by_seed: dict[int, dict[str, Row]] = {}
        edges = {}
        for seed in seeds:
            prob = bench_gains.make_problem(n, seed)
            edges[seed] = prob.edges
            by_seed[seed] = {}
            names = list(CONTENDERS) + ([EFFORT_NAME] if args.effort_factor else [])
            for name in names:
                by_seed[seed][name] = run_contender(prob, seed, name, draws, args.effort_factor)
                print(
                    f"  n={n} seed={seed} {name} done ({time.perf_counter() - t_start:.1f} s)",
                    file=sys.stderr,
                    flush=True,
                )
        results[n] = by_seed
        rows = [row for seed in seeds for row in by_seed[seed].values()]
        counts = ", ".join(f"seed {s}: {e}" for s, e in edges.items())
        print(f"n = {n} ({n - 2} followers; edges {counts})")
        print(_common.table(HEADER, table_lines(rows), left=(1, 8, 16)))
        print()
        print(f"targets at n={n}")
        start = len(verdicts.lines)
        target_block(n, by_seed, verdicts)
        print("\n".join(verdicts.lines[start:]))
        print(flush=True)
    total = time.perf_counter() - t_start

    print(
        "margin = min Re λ(D_f L_ff); worst@ε = least margin found over errors |δ_i| <= ε "
        "(iteration, uniform error, random draws);"
    )
    print(
        "kept = worst / margin; lower@1e-2 = rigorous lower bound (by: B-F relative "
        "Bauer-Fike, Lyap Lyapunov, Ric Riccati, exact single followers);"
    )
    print(
        f"scaled = least margin found over constant scalings in [{MIN_SCALING:g}, 1] (the "
        "lesser of the two evaluations); max c_k = largest structured condition number;"
    )
    print(
        "fragile = design.fragile (for uniform: robust_margin's flag at 1e-2); design [s] "
        "includes a robust design's own built-in robust_margin check"
    )
    print(
        "  (nominal and ballantine designs carry no robust check, so their flag is always "
        "no); rm fragile = robust_margin at 1e-2 here"
    )
    print(
        "  finds the design fragile (unstable at an error or scaling found, or a margin below "
        "the rounding floor)."
    )
    print()
    all_rows = [r for s in results.values() for d in s.values() for r in d.values()]
    flagged = [r for r in all_rows if r.fragile]
    designed = [r for r in all_rows if not r.error]
    print(f"designs flagged fragile: {len(flagged)} of {len(designed)}")
    for r in flagged:
        print(f"  n={r.n}, seed={r.seed}, {r.contender}")
    by_rm = [r for r in designed if r.rm_fragile]
    names = ", ".join(f"{r.n}/{r.seed} {r.contender}" for r in by_rm)
    print(
        f"robust_margin at 1e-2 (draws as above) finds fragile: {len(by_rm)} of "
        f"{len(designed)}" + (f" ({names})" if names else "")
    )
    errors = [r for r in all_rows if r.error]
    if errors:
        print("lapform raised:")
        for r in errors:
            opts = CONTENDERS.get(r.contender, {"effort factor": args.effort_factor})
            print(f"  n={r.n}, seed={r.seed}, {r.contender} {opts}: {r.error}: {r.message}")
    print()
    print("targets tally (PASS / FAIL over the seeds and sizes)")
    for key, (passed, failed) in verdicts.tally.items():
        print(f"  {key:<36} {passed:>3} / {failed}")
    print()
    print(
        f"total time (after warm-up): {total:.1f} s; load average at end: "
        f"{os.getloadavg()[0]:.2f}; speed probe at end: {_common.speed_probe():.1f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
