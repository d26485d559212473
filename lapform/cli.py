"""The ``lapform`` command.

Exit codes: 0 the design is verified; 1 it fails verification (not two-rooted,
degenerate, unstable, a collision), with the reason; 2 bad input (missing file, TOML
error, schema error). User errors are printed without a traceback, and nothing is
written when a command fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

from .exceptions import InputError, LapformError, LapformWarning

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _fmt(z) -> str:
    z = complex(z)
    re = 0.0 if abs(z.real) < 5e-13 else z.real
    im = 0.0 if abs(z.imag) < 5e-13 else z.imag
    return f"{re:+.4f}{im:+.4f}j"


class _Progress:
    """Status lines on stderr for the pipeline's steps (quiet for instant ones)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled

    def __call__(self, step: str, done: bool, seconds: float) -> None:
        if not self.enabled:
            return
        if not done:
            print(f"lapform: {step} ...", file=sys.stderr, flush=True)
        elif seconds >= 0.05:
            print(f"lapform: {step} done in {seconds:.2f} s", file=sys.stderr, flush=True)


def _summary(analysis) -> list[str]:
    """The human-readable account of an analysis."""
    s = analysis.scenario
    lines = [f"scenario {s.name}: {s.n} agents, leaders {s.leaders[0]} and {s.leaders[1]}"]
    if s.description:
        lines.append(f"  {s.description}")
    tr = analysis.two_rooted
    lines += ["", "position graph", "  " + tr.summary()]
    for v, (p1, p2) in analysis.paths.items():
        lines.append(
            f"  follower {v}: {' -> '.join(map(str, p1))}   |   {' -> '.join(map(str, p2))}"
        )
    if analysis.laplacian is not None:
        for label, lap in (
            ("given Laplacian (scenario)", analysis.laplacian),
            ("designed weights (least-norm)", analysis.designed),
        ):
            if label.startswith("given") and lap.method != "matrix":
                continue
            lines += ["", label]
            g = lap.edge_list
            pairs = sorted(zip(g.targets.tolist(), g.sources.tolist(), lap.values, strict=True))
            for i, j, w in pairs[:30]:
                lines.append(f"  w[{i},{j}] = {_fmt(w)}")
            if g.m > 30:
                lines.append(f"  ... {g.m - 30} more")
            key = "given" if label.startswith("given") else "designed"
            for suffix, name in (("", "numeric"), (" exact", "exact  ")):
                chk = analysis.checks.get(key + suffix)
                if chk is not None:
                    lines.append(f"  {name}: " + chk.summary().replace("\n", "\n  "))
    sysm = analysis.system
    if sysm is not None:
        lines += [
            "",
            "velocity graph",
            f"  every follower reached from a leader; min Re λ(H_ff) = "
            f"{sysm.velocity_margin():.4f}",
        ]
        gd = analysis.gains
        lines += ["", "gains D"]
        if analysis.given_margin is not None:
            lines.append(
                f"  scenario's D: min Re λ(D_f L_ff) = {analysis.given_margin:.4f}"
                + (" (stable)" if analysis.given_margin > 0 else " (NOT stable)")
            )
        if gd is not None:
            ratio = (
                f", {gd.margin / analysis.given_margin:.2f}x the scenario's"
                if analysis.given_margin and analysis.given_margin > 0
                else ""
            )
            lines.append(
                f"  designed D ({gd.method}, |d| <= {gd.bound:g}): min Re λ(D_f L_ff) "
                f"= {gd.margin:.4f}{ratio}"
            )
            for i in range(s.n):
                if i in s.leaders:
                    continue
                theirs = f"   (scenario {_fmt(s.gains[i])})" if s.gains is not None else ""
                lines.append(f"    d[{i}] = {_fmt(gd.d[i])}{theirs}")
            lines.append(
                "  candidates: "
                + ", ".join(f"{k} {v:.4f}" for k, v in gd.candidates.items())
                + f"  ({gd.stats.solve_time:.1f} s)"
            )
            lines.extend(f"  note: {n}" for n in gd.notes)
    cert = analysis.certificate
    if cert is not None:
        which = "the scenario's gains" if s.gains is not None else "the designed gains"
        lines += ["", f"certificate ({which})"]
        lines += ["  " + line for line in cert.summary().splitlines()]
    tr = analysis.trajectory
    if tr is not None:
        err = tr.formation_error()
        lines += [
            "",
            "simulation",
            f"  {tr.timepts[-1]:g} s ({tr.method}): formation error {err[0]:.3g} -> {err[-1]:.3e}",
        ]
    nav = analysis.navigation
    if nav is not None and hasattr(nav, "summary"):
        lines += ["", "navigation"] + ["  " + ln for ln in nav.summary().splitlines()]
    return lines


def _finish(analysis, args, extra: list[str] = ()) -> int:
    if getattr(args, "json", False):
        print(json.dumps(analysis.to_dict(), indent=1))
    else:
        print("\n".join(_summary(analysis) + list(extra)))
        for note in analysis.notes:
            print(f"note: {note}")
        verdict = "VERIFIED" if analysis.ok else "FAILS VERIFICATION"
        print(f"\nverdict: {verdict}")
        for reason in analysis.failures:
            print(f"  - {reason}")
    return EXIT_OK if analysis.ok else EXIT_FAILED


def _analyse(args, **kw):
    from .pipeline import analyse
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    region = {
        key: getattr(args, key)
        for key in ("delay", "sample_period", "damping", "max_modulus")
        if getattr(args, key, None) is not None
    }
    if region:
        import dataclasses

        for key, value in region.items():
            if not value > 0:
                raise InputError(f"--{key.replace('_', '-')} must be positive, got {value}")
        scenario = dataclasses.replace(scenario, gain_options={**scenario.gain_options, **region})
    return analyse(scenario, progress=_Progress(not getattr(args, "json", False)), **kw)


def _region_options(parser) -> None:
    """The deployment-region options shared by design and certify."""
    group = parser.add_argument_group(
        "deployment region", "conditions on the eigenvalues of D_f L_ff (override [gains])"
    )
    group.add_argument("--delay", type=float, help="uniform feedback delay τ in seconds")
    group.add_argument(
        "--sample-period", dest="sample_period", type=float, help="loop period h in seconds"
    )
    group.add_argument("--damping", type=float, help="sector |Im λ| <= DAMPING · Re λ")
    group.add_argument(
        "--max-modulus", dest="max_modulus", type=float, help="speed limit |λ| <= MAX_MODULUS"
    )


def _cmd_check(args) -> int:
    analysis = _analyse(args, simulate=False, exact=None if not args.no_exact else False)
    return _finish(analysis, args)


def _cmd_design(args) -> int:
    from .scenario import scenario_to_toml

    out = Path(args.output)
    if out.suffix != ".toml":
        raise InputError(f"-o {args.output}: the output must be a .toml file")
    analysis = _analyse(args, simulate=False, exact=False, design_gains=True)
    if not analysis.ok or analysis.gains is None:
        return _finish(analysis, args)
    # the gains were designed for analysis.laplacian (the given one, or the least-norm
    # design): write that one, so the file is the team the gains stabilise
    text = scenario_to_toml(analysis.scenario, weights=analysis.laplacian, gains=analysis.gains.d)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out)
    return _finish(analysis, args, [f"\nwrote the designed scenario to {out}"])


def _cmd_certify(args) -> int:
    analysis = _analyse(args, simulate=False, exact=args.exact, design_gains=False)
    extra = []
    if args.output and analysis.certificate is not None:
        out = Path(args.output)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(analysis.certificate.to_dict(), indent=1), encoding="utf-8")
        tmp.replace(out)
        extra.append(f"\nwrote the certificate to {out}")
    return _finish(analysis, args, extra)


def _cmd_simulate(args) -> int:
    analysis = _analyse(args, simulate=True, exact=False, design_gains=False)
    extra = []
    if args.output and analysis.trajectory is not None:
        from . import plotting

        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        tr = analysis.trajectory
        (out / "trajectory.json").write_text(
            json.dumps(tr.to_dict(every=max(1, tr.timepts.size // 500)))
        )
        plotting.save_figure(plotting.plot_trajectories(tr).figure, out / "trajectories.png")
        plotting.save_figure(plotting.plot_formation_error(tr).figure, out / "formation_error.png")
        extra.append(f"\nwrote trajectory.json and figures to {out}")
    elif analysis.scenario.initial_positions is None:
        raise InputError(f"{analysis.scenario.source}: [initial] positions are needed to simulate")
    return _finish(analysis, args, extra)


def _cmd_navigate(args) -> int:
    from .planning import GridMap

    scenario_map = None
    if args.map:
        path = Path(args.map)
        if not path.is_file():
            raise InputError(f"{args.map}: map file not found")
        scenario_map = GridMap.from_ascii(path, resolution=args.resolution)
    analysis = _analyse(
        args, simulate=False, exact=False, design_gains=False, grid_map=scenario_map
    )
    if analysis.scenario.navigation is None:
        raise InputError(
            f"{analysis.scenario.source}: the scenario has no [navigation] table (start, goal, "
            f"radius, min_radius, speed, robot_radius)"
        )
    extra = []
    run = analysis.navigation
    if args.output and run is not None:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "navigation.json").write_text(json.dumps(run.to_dict(), indent=1))
        names = [p.name for p, _ in run.figures(out)]
        extra.append(f"\nwrote navigation.json and {', '.join(names)} to {out}")
    return _finish(analysis, args, extra)


def _report(args, scenario_name: str, out_default: str | None = None) -> int:
    from .pipeline import analyse
    from .report import build_report
    from .scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario(scenario_name)
    analysis = analyse(scenario, progress=_Progress(True))
    out = Path(args.output or out_default)
    path = build_report(analysis, out)
    code = _finish(analysis, args, [f"\nreport: {path}  ({time.perf_counter() - t0:.1f} s)"])
    return code


def _cmd_report(args) -> int:
    return _report(args, args.scenario)


def _cmd_demo(args) -> int:
    return _report(args, "paper-six", out_default=str(Path("reports") / "demo"))


def _cmd_scenarios(args) -> int:
    from .scenario import builtin_scenarios

    for name, desc in builtin_scenarios().items():
        print(f"{name:12s} {desc}")
    return EXIT_OK


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(
        prog="lapform", description="Formation control design with the complex Laplacian."
    )
    p.add_argument("--version", action="version", version=f"lapform {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    scen_help = "a scenario TOML file or a built-in name (see 'lapform scenarios')"

    def add(name, func, summary, description):
        c = sub.add_parser(name, help=summary, description=description)
        c.set_defaults(func=func)
        return c

    d = add(
        "demo",
        _cmd_demo,
        "the six-robot paper system, end to end, into a report",
        "Design, certify and simulate the built-in six-robot paper scenario and write "
        "its stability report (default folder reports/demo).",
    )
    d.add_argument("-o", "--output", help="report folder (default reports/demo)")

    c = add(
        "check",
        _cmd_check,
        "graph, weights, gains and certificate verdicts",
        "Two-rootedness, weight design and verification, gains and the certificate.",
    )
    c.add_argument("scenario", help=scen_help)
    c.add_argument("--json", action="store_true", help="print every result as JSON")
    c.add_argument("--no-exact", action="store_true", help="skip the exact proofs")

    g = add(
        "design",
        _cmd_design,
        "write the scenario with designed weights and gains",
        "Design the weights and gains and write the scenario with them filled in.",
    )
    g.add_argument("scenario", help=scen_help)
    g.add_argument("-o", "--output", required=True, help="the .toml file to write")
    _region_options(g)

    f = add(
        "certify",
        _cmd_certify,
        "certify the scenario's closed loop",
        "Numeric (python-control) and optionally exact certificate of the closed loop.",
    )
    f.add_argument("scenario", help=scen_help)
    f.add_argument(
        "--exact",
        action="store_true",
        help="prove it in rational arithmetic (with --sample-period / --delay: also the "
        "sampled and the delayed loop)",
    )
    f.add_argument("-o", "--output", help="write the certificate as JSON")
    _region_options(f)

    m = add(
        "simulate",
        _cmd_simulate,
        "simulate the scenario's motion",
        "Simulate the closed loop from the scenario's initial positions.",
    )
    m.add_argument("scenario", help=scen_help)
    m.add_argument("-o", "--output", help="folder for trajectory.json and figures")

    n = add(
        "navigate",
        _cmd_navigate,
        "drive the formation through a map",
        "Plan with A* for the formation's smallest radius, shrink in narrow passages and "
        "restore after them (Algorithm 2), and check every robot's clearance.",
    )
    n.add_argument("scenario", help=scen_help)
    n.add_argument(
        "--map", help="an ASCII map ('#' obstacle, '.' free) replacing the scenario's own"
    )
    n.add_argument(
        "--resolution", type=float, default=1.0, help="metres per cell of --map (default 1)"
    )
    n.add_argument("-o", "--output", help="folder for navigation.json and figures")

    r = add(
        "report",
        _cmd_report,
        "the whole pipeline into a stability report",
        "Design, certify and simulate a scenario and write report.html, report.json "
        "and the figures.",
    )
    r.add_argument("scenario", help=scen_help)
    r.add_argument("-o", "--output", required=True, help="report folder")

    add("scenarios", _cmd_scenarios, "list the built-in scenarios", "List the built-in scenarios.")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lapform`` command; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", LapformWarning)
            warnings.showwarning = _show_warning
            return args.func(args)
    except InputError as err:
        print(f"lapform: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except LapformError as err:
        print(f"lapform: design fails verification: {err}", file=sys.stderr)
        return EXIT_FAILED


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"lapform: warning: {message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
