"""Benchmark region-aware gain design against designing without the region, then scaling.

Run from the repository root::

    python analysis/bench_region.py                # n = 10, 30, 60 (about two minutes)
    python analysis/bench_region.py --quick        # n = 10, 30
    python analysis/bench_region.py --seed 3 --sizes 20 40

Problems: the seeded random teams of ``bench_gains.py`` (two-rooted sensing graph with
cycles among the followers, random generic shape, least-norm weights), bound 10.

For each team, U is the default design without a region (``method="auto"``, seed 0).
The regions are set from U's own limits so that each one binds: a delay twice U's delay
margin, a sample period twice U's largest one, a speed limit half U's largest |λ|, and a
damping sector 0.7 times U's damping, and the narrow sectors 0.1 and 0.01 times it (which
no scaling of U can reach, and which the search alone often missed: only the
real-spectrum construction guarantees a start in them). A sector 1.2 times U's damping
(which U already meets, so it binds nothing) checks that a region that does not bind
costs little.
No sector is set when U's spectrum is real (a team of single followers).
``--sectors`` adds sectors of given slopes c to every team (``--sectors 1 0.6 0.3
--sizes 120 --seed 0 1 2 3 4 5`` gives the 120-robot table of the concepts guide);
those that U leaves and the design does not reach are counted as refused, apart from
the failures.

Contenders:

  U scaled     the baseline a user has without region-aware design: U's gains scaled by
               the largest s <= 1 that puts its spectrum in the region
               (``Region.scale_factor``), margin s·m(U). A damping sector is not
               changed by scaling: U counts there only if it already lies in the sector.
  region       ``design_gains(..., delay=/sample_period=/max_modulus=/damping=)`` with
               the default counts: the margin kept inside the region is maximised.

ratio = region / U scaled. check = the region design's spectrum, recomputed with
numpy.linalg.eigvals, is stable, inside the region (``Region.violations``) and has the
reported margin; the bound holds.
"""

from __future__ import annotations

import os

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import _common  # noqa: E402
import numpy as np  # noqa: E402
from bench_gains import BOUND, fmt_margin, make_problem  # noqa: E402

import lapform  # noqa: E402
from lapform.gains import Region  # noqa: E402

SIZES = (10, 30, 60)
QUICK_SIZES = (10, 30)
MARGIN_RTOL = 1e-9
#: U's damping below which its spectrum counts as real: no sector is set from it (a
#: slope of rounding size, e.g. 3e-32 for a team of single followers, is unreachable)
REAL_SPECTRUM = 1e-9


def regions_from(u: lapform.GainDesign) -> list[tuple[str, Region]]:
    """The regions of one team, each set from U's limits so that it binds (but one)."""
    slack = 0.1
    return [
        (
            f"delay 2x U ({2 * u.delay_margin / (1 + slack):.3g} s)",
            Region(delay=2 * u.delay_margin / (1 + slack), slack=slack),
        ),
        (
            f"sample 2x U ({2 * u.max_sample_period / (1 + slack):.3g} s)",
            Region(sample_period=2 * u.max_sample_period / (1 + slack), slack=slack),
        ),
        (
            f"speed 0.5x U (|λ| <= {0.5 * u.max_modulus:.3g})",
            Region(max_modulus=0.5 * u.max_modulus),
        ),
    ] + (
        []
        if u.damping < REAL_SPECTRUM
        else [
            (f"damping 0.7x U (c = {0.7 * u.damping:.3g})", Region(damping=0.7 * u.damping)),
            (f"damping 0.1x U (c = {0.1 * u.damping:.3g})", Region(damping=0.1 * u.damping)),
            (f"damping 0.01x U (c = {0.01 * u.damping:.3g})", Region(damping=0.01 * u.damping)),
            (
                f"damping 1.2x U (c = {1.2 * u.damping:.3g}, U inside)",
                Region(damping=1.2 * u.damping),
            ),
        ]
    )


def scaled_baseline(u: lapform.GainDesign, region: Region) -> float | None:
    """s·m(U) with s the largest factor <= 1 putting U's spectrum in the region."""
    s = region.scale_factor(u.eigenvalues)
    return None if s is None else s * u.margin


def check(prob, g: lapform.GainDesign, region: Region) -> str:
    d_f = g.d[prob.followers]
    lam = np.linalg.eigvals(d_f[:, None] * prob.l_ff)
    m = float(lam.real.min())
    fine = (
        abs(m - g.margin) <= MARGIN_RTOL * max(1.0, abs(m))
        and m > 0
        and not region.violations(lam)
        and float(np.abs(d_f).max()) <= BOUND * (1 + 1e-9)
    )
    return "ok" if fine else "FAIL"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="n = 10, 30 only")
    parser.add_argument(
        "--seed", type=int, nargs="+", default=[0], help="graph and shape seeds (default 0)"
    )
    parser.add_argument(
        "--sectors", type=float, nargs="+", default=[], help="damping sector slopes c to add"
    )
    parser.add_argument("--sizes", type=int, nargs="+", help="team sizes n (default 10 30 60)")
    args = parser.parse_args(argv)
    sizes = _common.team_sizes(parser, args.sizes, SIZES, QUICK_SIZES, args.quick)

    print("lapform region-aware gain design benchmark")
    print(
        f"lapform {lapform.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}, {platform.machine()}; "
        f"seed {' '.join(map(str, args.seed))}, "
        f"bound {BOUND:g}, default counts, nlp seed 0"
    )
    _common.print_machine()
    lapform.design_gains(make_problem(8, 12345).lap, effort=50, starts=1, delay=0.01)  # warm-up
    print(flush=True)

    rows = []
    ratios = []
    fails = 0
    refused = []  # (team, c) of the --sectors the design did not reach
    teams = [(n, seed) for seed in args.seed for n in sizes]
    for n, seed in teams:
        team = f"{n}/{seed}"
        prob = make_problem(n, seed)
        t0 = time.perf_counter()
        u = lapform.design_gains(prob.lap, bound=BOUND, seed=0)
        t_u = time.perf_counter() - t0
        rows.append([team, "none (U)", "-", f"{u.margin:.5g}", "-", _common.fmt_t(t_u), "ok"])
        extra = [(f"damping c = {c:g}", Region(damping=c)) for c in args.sectors]
        for label, region in regions_from(u) + extra:
            base = scaled_baseline(u, region)
            t0 = time.perf_counter()
            try:
                g = lapform.design_gains(prob.lap, bound=BOUND, seed=0, region=region)
            except lapform.LapformError as err:
                t = time.perf_counter() - t0
                given = (label, region) in extra
                word = "refused" if given else type(err).__name__
                rows.append([team, label, fmt_margin(base), "ERR", "-", _common.fmt_t(t), word])
                if given:
                    refused.append((team, region.damping))
                else:
                    fails += 1
                print(f"  {team}: {label}: {word} in {t:.2f} s", flush=True)
                continue
            t = time.perf_counter() - t0
            ok = check(prob, g, region)
            fails += ok != "ok"
            ratio = None if not base else g.margin / base
            if ratio is not None:
                ratios.append(ratio)
            rows.append(
                [
                    team,
                    label,
                    fmt_margin(base),
                    f"{g.margin:.5g}",
                    _common.fmt_r(ratio),
                    _common.fmt_t(t),
                    ok,
                ]
            )
            print(f"  {team}: {label}: {g.margin:.5g} in {t:.2f} s", flush=True)
    print()
    header = ["team", "region", "U scaled", "region design", "ratio", "time s", "check"]
    print(_common.table(header, rows, left=(1,)))
    print()
    if ratios:
        print(
            f"region design / U scaled: geometric mean {np.exp(np.mean(np.log(ratios))):.2f}x, "
            f"min {min(ratios):.2f}x over {len(ratios)} regions"
        )
    if args.sectors:
        asked = len(teams) * len(args.sectors)
        print(f"given sectors refused: {len(refused)} of {asked}", end="")
        print(f" ({', '.join(f'{t} c={c:g}' for t, c in refused)})" if refused else "")
    print(f"checks failed or designs refused: {fails}")
    return 1 if fails else 0


if __name__ == "__main__":
    raise SystemExit(main())
