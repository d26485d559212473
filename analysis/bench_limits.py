"""Benchmark ``lapform.deployment_limits`` against the textbook computation a user would write.

Run from the repository root::

    python analysis/bench_limits.py                  # paper team, n = 30, 60, 120, 3000
                                                     # (about a minute on 2 cores)
    python analysis/bench_limits.py --quick          # paper team, n = 30, 60, 2500
                                                     # (about 30 s)
    python analysis/bench_limits.py --seed 7         # other random graphs and shapes
    python analysis/bench_limits.py --sizes 30 1000  # other team sizes

``deployment_limits(L, gains)`` returns, for M = D_f L_ff, four spectral numbers (delay
margin min (π/2 − |arg λ|)/|λ|, max sample period min 2 Re λ/|λ|², damping
max |Im λ|/Re λ, max |λ|) and the transient: peak max_t ‖exp(−Mt)‖₂ and path
∫₀^∞ ‖M exp(−Mt)‖₂ dt (skipped by default above TRANSIENT_MAX_FOLLOWERS = 200).

Problems:

  paper-six    the paper's six robots, ``load_scenario("paper-six").position_laplacian``
               with gains [1, 1, -4j, -2, -2j, 1]; known answers delay margin 0.0115 s,
               max sample period 0.023 s, transient peak 1.794, path 16.89.
  random n     sizes with n - 2 <= 200 followers: the seeded random teams of
               ``bench_gains.make_problem(n, seed)`` (two-rooted graph with extra=n,
               random shape, least-norm weights) with gains ``design_gains(L, bound=10,
               seed=0, effort=300)`` -- a modest effort keeps the script fast; how good
               the gains are does not matter here, only that the loop is stable.
  sparse n     sizes with more than 200 followers: ``random_two_rooted(n, extra=n // 30)``
               with least-norm weights as in make_problem, gains 10·conj(l_ii)/|l_ii| for
               the followers (1 for the leaders) when that is stable, else
               ``design_gains(..., effort=50)``. Spectral numbers only (the default
               skips the transient there). extra = n // 30 rather than n // 100: at the
               default seed and n = 3000, n // 100 closes no cycle at all, so every
               eigenvalue is exactly 10 and the row tests nothing; n // 30 leaves the
               followers mostly acyclic with a few small strongly connected blocks.
               The dense baseline is cheap here too: numpy's eigvals (LAPACK zgeev)
               balances first, and its permutation peels the acyclic part off (at n =
               3000, seed 0, 161 rows are left for the QR iteration), so it takes about
               a second rather than the ~30 s of an unstructured 3000 x 3000 matrix.

Contenders, side by side in one run (ratio = baseline time / lapform time):

  lapform    ``deployment_limits(L, gains)`` with the defaults, best of 3 when under 1 s.
  baseline   ``numpy.linalg.eigvals`` of the whole dense M = d_f[:, None] * L_ff (the
             dense follower block is given; densifying it is not timed) and the four
             formulas; then ``scipy.linalg.expm(-M t)`` at every point of the uniform
             grid ``np.linspace(0, 40/margin, N)`` and ``np.linalg.norm(., 2)`` of
             expm(−Mt) and of M·expm(−Mt); peak = the grid maximum, path =
             ``np.trapezoid``. N rule: N = 201, 401, 801, ... (200·2^j + 1 points, so each
             grid holds the previous one and no point is computed twice) until the path
             is within 2e-4 (lapform's documented path accuracy) of the reference,
             capped at N = 25601 and at BASELINE_BUDGET seconds of transient work per
             problem. The time reported is that of one run on the final grid (the sum
             over its points; best of 3 when under 1 s), which is also all the search
             cost. 2e-4 is what lapform documents, not what it reaches here (~1e-8), so
             the ratio flatters the baseline: with the error ~1/N², matching lapform's
             actual path error would take 100x more points or more.
  reference  lapform's own ``_transient`` with ``TRANSIENT_STEPS`` set to 1024 steps per
             segment (16x the default 64; restored afterwards). Accuracy only; its
             time is printed for information. It shares lapform's algorithm, so the
             baseline's errors, falling by 4x per doubling of N towards it, are the
             independent evidence that it is right.

Checks (exit status 1 if any fails): lapform's four spectral numbers equal the
baseline's to rel 1e-9 (the damping, a dimensionless slope, to 1e-9·max(1, damping), so
that a real spectrum's rounding-size slopes compare equal); lapform's transient path
within rel 2e-4 and peak within rel 1e-6 of the reference (the accuracy documented in
``_transient``); the paper team's known answers to 3 significant digits. BLAS runs on
one thread for every contender (OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=1 unless set).
"""

from __future__ import annotations

import os

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import _common  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.linalg  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from bench_gains import BOUND, ROOTS, make_problem  # noqa: E402

import lapform  # noqa: E402
from lapform.gains import _region  # noqa: E402
from lapform.gains._spectrum import block_eigvals  # noqa: E402
from lapform.graph import strong_blocks  # noqa: E402

SIZES = (30, 60, 120, 3000)
QUICK_SIZES = (30, 60, 2500)  # 2500: above DENSE_SPECTRUM_MAX, so block by block
DESIGN_EFFORT = 300  # gains of the random teams
SPARSE_EFFORT = 50  # gains of a sparse team when 10·conj(l_ii)/|l_ii| is unstable
SPARSE_EXTRA = 30  # sparse teams: extra = n // SPARSE_EXTRA edges
PAPER_GAINS = (1, 1, -4j, -2, -2j, 1)
PAPER_KNOWN = {
    "delay_margin": 0.0115,
    "max_sample_period": 0.023,
    "transient_peak": 1.794,
    "transient_path": 16.89,
}
SPECTRAL = ("delay_margin", "max_sample_period", "damping", "max_modulus")
SPEC_RTOL = 1e-9
PATH_RTOL = 2e-4  # documented in lapform.gains._region._transient
PEAK_RTOL = 1e-6
REFERENCE_STEPS = 1024
N_START = 200  # intervals of the baseline's first grid
N_MAX = 200 * 2**7  # intervals of its finest grid (25601 points)
BASELINE_BUDGET = 120.0  # s of baseline transient work per problem before it is capped


# ------------------------------------------------------------------------------ problems


@dataclass
class Case:
    label: str
    n: int
    lap: object  # what lapform gets: a ComplexLaplacian or the dense matrix
    gains: object  # what lapform gets: a GainDesign or n gains
    l_ff: np.ndarray  # dense follower block, what the baseline gets
    d_f: np.ndarray  # the followers' gains
    transient: bool  # whether the default computes the transient (k <= 200)
    blocks: str = ""  # strongly connected blocks of the follower graph
    notes: list[str] = field(default_factory=list)

    @property
    def k(self) -> int:
        return self.d_f.size


def block_summary(m) -> str:
    singles, _, blocks = strong_blocks(m)
    sizes = sorted((len(b) for b in blocks), reverse=True)
    parts = ([f"{len(singles)}x1"] if len(singles) else []) + [str(s) for s in sizes]
    return " + ".join(parts)


def paper_case() -> Case:
    lap = np.asarray(lapform.load_scenario("paper-six").position_laplacian, dtype=complex)
    f = np.setdiff1d(np.arange(lap.shape[0]), ROOTS)
    d = np.asarray(PAPER_GAINS, dtype=complex)
    case = Case("paper-six", 6, lap, list(PAPER_GAINS), lap[np.ix_(f, f)], d[f], True)
    case.blocks = block_summary(case.d_f[:, None] * case.l_ff)
    return case


def random_case(n: int, seed: int) -> Case:
    prob = make_problem(n, seed)
    g = lapform.design_gains(prob.lap, bound=BOUND, seed=0, effort=DESIGN_EFFORT)
    case = Case(f"random n={n}", n, prob.lap, g, prob.l_ff, g.d[prob.followers], True)
    case.blocks = block_summary(case.d_f[:, None] * case.l_ff)
    case.notes.append(f"gains {g.method}, margin {g.margin:.3g}")
    return case


def sparse_case(n: int, seed: int) -> Case:
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n // SPARSE_EXTRA, seed=rng)
    xi = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    lap = lapform.design_weights(edges, xi, leaders=ROOTS)
    ff = sp.csr_array(lap.blocks(sparse=True)[0], dtype=complex)
    f = lap.followers
    diag = ff.diagonal()
    d = np.ones(n, dtype=complex)
    d[f] = BOUND * np.conj(diag) / np.abs(diag)
    if block_eigvals(sp.csr_array(ff.multiply(d[f][:, None]))).real.min() > 0:
        gains, how = d, "10·conj(l_ii)/|l_ii|"
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", lapform.LapformWarning)
            g = lapform.design_gains(lap, bound=BOUND, seed=0, effort=SPARSE_EFFORT)
        gains, d, how = g, g.d, f"design_gains effort {SPARSE_EFFORT} ({g.method})"
    m = sp.csr_array(ff.multiply(d[f][:, None]))
    case = Case(f"sparse n={n}", n, lap, gains, ff.toarray(), d[f], False)
    case.blocks = block_summary(m)
    case.notes.append(f"{len(edges)} edges, gains {how}")
    return case


# ------------------------------------------------------------------------------ contenders


def baseline_spectral(l_ff: np.ndarray, d_f: np.ndarray) -> tuple[np.ndarray, dict]:
    """The textbook spectral numbers: eigvals of the whole dense M and the formulas."""
    m = d_f[:, None] * l_ff
    lam = np.linalg.eigvals(m)
    r = np.abs(lam)
    return m, {
        "margin": float(lam.real.min()),
        "delay_margin": float(np.min((math.pi / 2 - np.abs(np.angle(lam))) / r)),
        "max_sample_period": float(np.min(2 * lam.real / r**2)),
        "damping": float(np.max(np.abs(lam.imag) / lam.real)),
        "max_modulus": float(r.max()),
    }


def expm_norms(m: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """‖expm(−M t)‖₂ and ‖M expm(−M t)‖₂ at each t, and the seconds they took."""
    a = np.empty(ts.size)
    b = np.empty(ts.size)
    t0 = time.perf_counter()
    for i, t in enumerate(ts):
        e = scipy.linalg.expm(-m * t)
        a[i] = np.linalg.norm(e, 2)
        b[i] = np.linalg.norm(m @ e, 2)
    return a, b, time.perf_counter() - t0


trapezoid = np.trapezoid if hasattr(np, "trapezoid") else np.trapz  # noqa: NPY201 (numpy < 2)


@dataclass
class Baseline:
    peak: float
    path: float
    points: int
    seconds: float
    status: str  # "ok", "cap N" or "cap time"


def baseline_transient(m: np.ndarray, margin: float, ref_path: float) -> Baseline:
    """The uniform-grid transient, N doubled from 201 until the path is within
    PATH_RTOL of the reference (nested grids: each point is computed once)."""
    t_end = 40.0 / margin
    intervals = N_START
    ts = np.linspace(0.0, t_end, intervals + 1)
    a, b, seconds = expm_norms(m, ts)
    while True:
        path = float(trapezoid(b, ts))
        if abs(path - ref_path) <= PATH_RTOL * abs(ref_path):
            status = "ok"
            break
        if 2 * intervals > N_MAX:
            status = "cap N"
            break
        if 2 * seconds > BASELINE_BUDGET:  # the doubled grid costs about twice as much
            status = "cap time"
            break
        intervals *= 2
        ts = np.linspace(0.0, t_end, intervals + 1)
        a_new, b_new, more = expm_norms(m, ts[1::2])
        a2 = np.empty(ts.size)
        b2 = np.empty(ts.size)
        a2[::2], a2[1::2] = a, a_new
        b2[::2], b2[1::2] = b, b_new
        a, b, seconds = a2, b2, seconds + more
    if seconds < 1.0:  # as lapform: best of 3 when a run is under a second
        seconds = min(seconds, _common.timed(lambda: expm_norms(m, ts))[0])
    return Baseline(float(a.max()), path, ts.size, seconds, status)


def reference_transient(m: np.ndarray, margin: float, rho: float) -> tuple[float, float]:
    """lapform's ``_transient`` on 1024 steps per segment instead of 64."""
    old = _region.TRANSIENT_STEPS
    _region.TRANSIENT_STEPS = REFERENCE_STEPS
    try:
        return _region._transient(m, margin, rho)
    finally:
        _region.TRANSIENT_STEPS = old


def warm_up() -> float:
    """One call of each contender on the paper team (imports, first-call costs)."""
    t0 = time.perf_counter()
    case = paper_case()
    lim = lapform.deployment_limits(case.lap, case.gains)
    m, _ = baseline_spectral(case.l_ff, case.d_f)
    expm_norms(m, np.linspace(0.0, 1.0, 5))
    reference_transient(m, lim.margin, lim.max_modulus)
    return time.perf_counter() - t0


# ------------------------------------------------------------------------------ output


def rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / abs(b)


def spectral_diff(lim, base: dict) -> float:
    """Largest relative difference of the four numbers (damping: to max(1, damping))."""
    out = 0.0
    for key in SPECTRAL:
        a, b = getattr(lim, key), base[key]
        scale = max(1.0, abs(b)) if key == "damping" else abs(b)
        out = max(out, 0.0 if a == b else abs(a - b) / scale)
    return out


def known_ok(value: float, known: float) -> bool:
    """``value`` equals ``known`` to 3 significant digits (half a unit of the third)."""
    unit = 10.0 ** (math.floor(math.log10(abs(known))) - 2)
    return abs(value - known) <= 0.5 * unit


def fmt_e(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1e}"


def fmt_g(x: float | None, digits: int = 7) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


# ------------------------------------------------------------------------------ main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="paper team, n = 30, 60 and a sparse n = 2500"
    )
    parser.add_argument("--seed", type=int, default=0, help="graph and shape seed (default 0)")
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        help="team sizes n (default 30 60 120 3000); n - 2 > 200 followers: a sparse team, "
        "spectral numbers only",
    )
    args = parser.parse_args(argv)
    sizes = _common.team_sizes(parser, args.sizes, SIZES, QUICK_SIZES, args.quick)
    k_max = _region.TRANSIENT_MAX_FOLLOWERS

    print("lapform deployment-limits benchmark")
    print(
        f"lapform {lapform.__version__}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}"
    )
    print(
        f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; "
        f"seed {args.seed}, random teams' gains design_gains(bound={BOUND:g}, seed=0, "
        f"effort={DESIGN_EFFORT})"
    )
    _common.print_machine(THREAD_VARS)
    print(f"warm-up (each contender once on the paper team): {warm_up():.2f} s")
    print(flush=True)

    t_start = time.perf_counter()
    main_rows: list[list[str]] = []
    spec_rows: list[list[str]] = []
    checks: list[tuple[str, str, bool]] = []
    notes: list[str] = []
    for n in [None, *sizes]:
        t_case = time.perf_counter()
        if n is None:
            case = paper_case()
        elif n - 2 <= k_max:
            case = random_case(n, args.seed)
        else:
            case = sparse_case(n, args.seed)
        label, k = case.label, case.k

        # lapform, default call
        try:
            t_lap, lim = _common.timed(lambda c=case: lapform.deployment_limits(c.lap, c.gains))
        except lapform.LapformError as err:
            checks.append((f"{label}: deployment_limits runs", f"{type(err).__name__}", False))
            notes.append(f"{label}: lapform raised {type(err).__name__}: {err}")
            continue
        if case.transient != (lim.transient_norm is not None):
            notes.append(f"{label}: transient_norm {lim.transient_norm!r} (expected otherwise)")

        # baseline, spectral part
        t_spec, (m, base) = _common.timed(lambda c=case: baseline_spectral(c.l_ff, c.d_f))
        diff = spectral_diff(lim, base)
        checks.append(
            (
                f"{label}: four spectral numbers = baseline's (rel {SPEC_RTOL:g})",
                fmt_e(diff),
                diff <= SPEC_RTOL,
            )
        )
        spec_rows.append(
            [
                label,
                str(k),
                case.blocks,
                fmt_g(lim.margin, 6),
                fmt_g(lim.delay_margin, 6),
                fmt_g(lim.max_sample_period, 6),
                fmt_g(lim.damping, 6),
                fmt_g(lim.max_modulus, 6),
                fmt_e(rel(lim.margin, base["margin"])),
                fmt_e(diff),
                "ok" if diff <= SPEC_RTOL else "FAIL",
            ]
        )

        def add(who, seconds, notes, ratio="-", cells=("-",) * 5, head=(label, str(k))):
            # cells: peak, path, their errors against the reference, grid
            main_rows.append([*head, who, _common.fmt_t(seconds), ratio, *cells, notes])

        if lim.transient_norm is None:
            add("lapform", t_lap, f"transient skipped (k > {k_max}); " + "; ".join(case.notes))
            add(
                "baseline",
                t_spec,
                "dense eigvals of the whole M only",
                ratio=_common.fmt_r(t_spec / t_lap),
            )
        else:
            t0 = time.perf_counter()
            ref_peak, ref_path = reference_transient(m, lim.margin, lim.max_modulus)
            t_ref = time.perf_counter() - t0
            bl = baseline_transient(m, base["margin"], ref_path)
            t_base = t_spec + bl.seconds
            e_peak, e_path = rel(lim.transient_peak, ref_peak), rel(lim.transient_path, ref_path)
            checks.append(
                (
                    f"{label}: lapform path within rel {PATH_RTOL:g} of the reference",
                    fmt_e(e_path),
                    e_path <= PATH_RTOL,
                )
            )
            checks.append(
                (
                    f"{label}: lapform peak within rel {PEAK_RTOL:g} of the reference",
                    fmt_e(e_peak),
                    e_peak <= PEAK_RTOL,
                )
            )
            add(
                "lapform",
                t_lap,
                "; ".join(case.notes),
                cells=(
                    fmt_g(lim.transient_peak),
                    fmt_g(lim.transient_path),
                    fmt_e(e_peak),
                    fmt_e(e_path),
                    f"{_region.TRANSIENT_STEPS}/seg",
                ),
            )
            cap = (
                "" if bl.status == "ok" else f"{bl.status.upper()}: path not within {PATH_RTOL:g}; "
            )
            add(
                "baseline",
                t_base,
                f"{cap}eigvals {_common.fmt_t(t_spec)} s + expm grid {_common.fmt_t(bl.seconds)} s",
                ratio=_common.fmt_r(t_base / t_lap),
                cells=(
                    fmt_g(bl.peak),
                    fmt_g(bl.path),
                    fmt_e(rel(bl.peak, ref_peak)),
                    fmt_e(rel(bl.path, ref_path)),
                    str(bl.points),
                ),
            )
            add(
                "reference",
                t_ref,
                "accuracy only",
                cells=(fmt_g(ref_peak), fmt_g(ref_path), "-", "-", f"{REFERENCE_STEPS}/seg"),
            )
            if case.label == "paper-six":
                for key, known in PAPER_KNOWN.items():
                    value = getattr(lim, key)
                    checks.append(
                        (
                            f"paper-six: {key} = {known:g} to 3 digits",
                            f"{value:.5g}",
                            known_ok(value, known),
                        )
                    )
        print(f"  {label} done ({time.perf_counter() - t_case:.1f} s)", file=sys.stderr, flush=True)
    total = time.perf_counter() - t_start

    print(
        "Time and transient (ratio = baseline time / lapform time; errors relative to the "
        "reference)"
    )
    header = [
        "problem",
        "k",
        "contender",
        "time [s]",
        "ratio",
        "peak",
        "path",
        "peak err",
        "path err",
        "N",
        "notes",
    ]
    print(_common.table(header, main_rows, left=(0, 2, 10)))
    print()
    print("Spectral numbers (lapform's; diffs relative to the baseline's dense eigvals)")
    header = [
        "problem",
        "k",
        "SCC blocks",
        "margin",
        "delay [s]",
        "max h [s]",
        "damping",
        "max |λ|",
        "margin diff",
        "max diff",
        "check",
    ]
    print(_common.table(header, spec_rows, left=(0, 2)))
    print()
    footnotes = [
        "N        = points of the grid: the baseline's uniform grid over [0, 40/margin]; for",
        "           lapform and the reference, steps per doubling segment",
        "max diff = largest relative difference of delay margin, max sample period, max |λ| and",
        "           damping (the last to max(1, damping)) between lapform and the baseline",
        "SCC blocks = sizes of the strongly connected blocks of the follower graph (n x1: singles)",
    ]
    print("\n".join(footnotes))
    print(
        f"total benchmark time (after warm-up): {total:.1f} s; load average at end: "
        f"{os.getloadavg()[0]:.2f}; speed probe at end: {_common.speed_probe():.1f} ms"
    )
    if notes:
        print()
        print("\n".join(notes))
    print()
    print("checks")
    for text, value, ok in checks:
        print(f"  {text:<62} {value:>10}  {'PASS' if ok else 'FAIL'}")
    return 0 if all(ok for _, _, ok in checks) else 1


if __name__ == "__main__":
    raise SystemExit(main())
