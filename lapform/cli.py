"""The ``lapform`` command.

Exit codes: 0 the design is verified; 1 it fails verification (not two-rooted,
degenerate, unstable), with the reason; 2 bad input (missing file, TOML error, schema
error). User errors are printed without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import numpy as np

from .exceptions import GraphConditionError, InputError, LapformError, LapformWarning

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _fmt(z: complex) -> str:
    z = complex(z)
    re = 0.0 if abs(z.real) < 5e-13 else z.real
    im = 0.0 if abs(z.imag) < 5e-13 else z.imag
    return f"{re:+.4f}{im:+.4f}j"


def _analyse(scenario):
    """Graph check and weights for a scenario: (report dict, human lines, ok)."""
    from .graph import check_two_rooted
    from .weights import design_weights, laplacian_from_matrix, velocity_laplacian

    lines = [f"scenario {scenario.name}: {scenario.n} agents, leaders {scenario.leaders}"]
    if scenario.description:
        lines.append(f"  {scenario.description}")
    report: dict = {"scenario": scenario.name, "n": scenario.n, "leaders": list(scenario.leaders)}

    t0 = time.perf_counter()
    tr = check_two_rooted(scenario.position_graph, scenario.leaders)
    report["two_rooted"] = tr.to_dict()
    lines += ["", "position graph", "  " + tr.summary()]
    if not tr:
        report["ok"] = False
        return report, lines, False
    certs = {}
    for v in (f for f in range(scenario.n) if f not in scenario.leaders):
        p1, p2 = tr.paths(v)
        certs[v] = [p1, p2]
        lines.append(
            f"  follower {v}: {' -> '.join(map(str, p1))}   |   {' -> '.join(map(str, p2))}"
        )
    report["two_rooted"]["paths"] = {str(k): v for k, v in certs.items()}
    report["two_rooted"]["seconds"] = time.perf_counter() - t0

    ok = True
    laps = {}
    if scenario.position_laplacian is not None:
        laps["given"] = laplacian_from_matrix(
            scenario.position_laplacian, scenario.formation, leaders=scenario.leaders
        )
    opts = dict(scenario.weight_options)
    laps["designed"] = design_weights(
        scenario.position_graph, scenario.formation, leaders=scenario.leaders, **opts
    )
    report["weights"] = {}
    for label, lap in laps.items():
        num = lap.verify()
        exact = lap.verify(exact=True)
        ok = ok and num.ok and exact.ok
        title = (
            "given Laplacian (scenario)" if label == "given" else f"designed weights ({lap.method})"
        )
        lines += ["", title]
        g = lap.edge_list
        order = np.lexsort((g.sources, g.targets))
        for k in order[:30]:
            lines.append(f"  w[{int(g.targets[k])},{int(g.sources[k])}] = {_fmt(lap.values[k])}")
        if g.m > 30:
            lines.append(f"  ... {g.m - 30} more")
        lines.append("  numeric: " + num.summary().replace("\n", "\n  "))
        lines.append("  exact:   " + exact.summary().replace("\n", "\n  "))
        report["weights"][label] = {
            "laplacian": lap.to_dict(),
            "numeric": num.to_dict(),
            "exact": exact.to_dict(),
        }
    h = velocity_laplacian(
        scenario.velocity_graph
        if scenario.velocity_laplacian is None
        else scenario.velocity_laplacian,
        n=scenario.n,
        leaders=scenario.leaders,
    )
    f = laps["designed"].followers
    hff = np.asarray(h)[np.ix_(f, f)] if not hasattr(h, "tocsr") else h[f][:, f].toarray()
    eig_h = np.linalg.eigvals(hff)
    hmin = float(eig_h.real.min())
    lines += [
        "",
        "velocity graph",
        f"  every follower reached from a leader; min Re λ(H_ff) = {hmin:.4f}"
        + (" (stable)" if hmin > 0 else " (NOT stable)"),
    ]
    ok = ok and hmin > 0
    report["velocity"] = {"min_re_eig_hff": hmin}

    lap = laps.get("given", laps["designed"])
    gain_report, gain_lines, gains_ok = _gains_section(scenario, lap)
    report["gains"] = gain_report
    lines += gain_lines
    ok = ok and gains_ok

    cert = _certificate_section(scenario, lap, h)
    report["certificate"] = cert.to_dict()
    lines += [
        "",
        "certificate (the scenario's own design)"
        if scenario.gains is not None
        else "certificate (designed gains)",
    ]
    lines += ["  " + line for line in cert.summary().splitlines()]
    ok = ok and bool(cert)
    report["ok"] = ok
    return report, lines, ok


def _certificate_section(scenario, lap, h):
    """Numeric and exact certificate of the scenario's system."""
    from .certify import certify
    from .system import FormationSystem, design

    if scenario.gains is not None:
        system = FormationSystem(
            lap, scenario.gains, np.asarray(h.toarray() if hasattr(h, "toarray") else h)
        )
    else:
        system = design(scenario)
    return certify(system, exact=True)


def _gains_section(scenario, lap):
    """Designed gains beside the scenario's own (e.g. the paper's D2)."""
    from .gains import design_gains, formation_margin

    opts = dict(scenario.gain_options)
    title = "given Laplacian" if lap.method == "matrix" else "designed weights"
    lines = ["", f"gains D (for the {title})"]
    report: dict = {}
    if scenario.gains is not None:
        given = formation_margin(lap, scenario.gains)
        bound = float(opts.pop("bound", np.abs(scenario.gains).max()))
        lines.append(
            f"  scenario's D: min Re λ(D_f L_ff) = {given:.4f}"
            + (" (stable)" if given > 0 else " (NOT stable)")
            + f", max|d| = {np.abs(scenario.gains).max():g}"
        )
        report["given"] = {"margin": given, "d": [[z.real, z.imag] for z in scenario.gains]}
    else:
        bound = float(opts.pop("bound", 10.0))
        given = None
    design = design_gains(lap, bound=bound, **opts)
    lines.append(
        f"  designed D ({design.method}, |d| <= {bound:g}): min Re λ(D_f L_ff) = "
        f"{design.margin:.4f}" + (f", {design.margin / given:.2f}x the scenario's" if given else "")
    )
    for i in range(scenario.n):
        if i in scenario.leaders:
            continue
        mine = _fmt(design.d[i])
        theirs = f"   (scenario {_fmt(scenario.gains[i])})" if scenario.gains is not None else ""
        lines.append(f"    d[{i}] = {mine}{theirs}")
    lines.append(
        "  candidates: "
        + ", ".join(f"{k} {v:.4f}" for k, v in design.candidates.items())
        + f"  ({design.stats.solve_time:.1f} s)"
    )
    lines.extend(f"  note: {n}" for n in design.notes)
    report["designed"] = design.to_dict()
    ok = design.margin > 0 and (given is None or given > 0)
    return report, lines, ok


def _cmd_check(args) -> int:
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario)
    report, lines, ok = _analyse(scenario)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print("\n".join(lines))
        print("\nverdict: " + ("VERIFIED" if ok else "FAILED"))
    return EXIT_OK if ok else EXIT_FAILED


def _cmd_demo(args) -> int:
    from .scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario("paper-six")
    _report, lines, ok = _analyse(scenario)
    print("\n".join(lines))
    print(f"\nverdict: {'VERIFIED' if ok else 'FAILED'} ({time.perf_counter() - t0:.2f} s)")
    return EXIT_OK if ok else EXIT_FAILED


def _cmd_scenarios(args) -> int:
    from .scenario import builtin_scenarios

    for name, desc in builtin_scenarios().items():
        print(f"{name:12s} {desc}")
    return EXIT_OK


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(
        prog="lapform",
        description="Formation control design with the complex Laplacian.",
    )
    p.add_argument("--version", action="version", version=f"lapform {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser(
        "demo",
        help="run the built-in six-robot paper scenario",
        description="Check and design the built-in six-robot paper scenario.",
    )
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser(
        "check",
        help="check a scenario's graph and weights",
        description="Two-rootedness, weight design and verification of a scenario.",
    )
    c.add_argument(
        "scenario", help="a scenario TOML file or a built-in name (see 'lapform scenarios')"
    )
    c.add_argument("--json", action="store_true", help="print the full result as JSON")
    c.set_defaults(func=_cmd_check)

    s = sub.add_parser(
        "scenarios", help="list the built-in scenarios", description="List the built-in scenarios."
    )
    s.set_defaults(func=_cmd_scenarios)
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
    except (GraphConditionError, LapformError) as err:
        print(f"lapform: design fails verification: {err}", file=sys.stderr)
        return EXIT_FAILED


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"lapform: warning: {message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
