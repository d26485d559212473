"""The ``lapform`` command.

Exit codes:

- 0: the design is verified.
- 1: it fails verification (not two-rooted, degenerate, unstable, a collision, a deployed
  run that does not converge), with the reason.
- 2: bad input: a missing or unreadable file, a TOML or schema error, an output location
  that cannot be written, or any other error reading or writing a file.
- 130: interrupted (Ctrl-C).
- 141: standard output was closed before everything was printed (``lapform check
  paper-six | head -1``); the rest is discarded. 141 = 128 + SIGPIPE is the status a
  shell reports for a process that signal ended, so ``set -o pipefail`` sees the cut.

Errors are printed as one line (``lapform: error: PATH: reason``), never as a traceback.
Arguments, input files and output locations are checked before any computation and
before numpy, scipy or a solver is imported, so a usage error is instant. Outputs are
written under a temporary name beside their destination and renamed into place, so a
command that fails or is interrupted leaves no temporary file and no half-written output;
with exit code 2 or 130 it writes nothing at all. A design that fails verification (exit
1) still gets the report, certificate or trajectory that records why; ``design`` writes
its scenario only for a verified design, ``deploy`` its controllers only for a deployed
run that converged. ``campaign`` is the one exception to "nothing at 130": its table
keeps every case that finished, one whole line each, so that running it again resumes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from .exceptions import InputError, LapformError, LapformWarning, ScenarioError

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: 128 + the signal number (SIGINT, SIGPIPE), as a shell reports a process they end.
EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 130, 141

#: A scenario argument ``load_scenario`` reads as a built-in name rather than a path.
_BUILTIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")

#: A Dask scheduler address (``lapform._campaign.ADDRESS``, kept here so that checking it
#: imports nothing): an optional protocol, a host, IPv4 or [IPv6] address, a port.
_ADDRESS = re.compile(
    r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):\d{1,5}"
)

#: The deployment-region options, as ``args`` attributes and ``[gains]`` keys.
_REGION = ("delay", "sample_period", "damping", "max_modulus")
#: gains._region.VALUE_RANGE and MAX_SLACK, here without importing numpy (a test checks)
_REGION_RANGE = (1e-12, 1e12)
_MAX_SLACK = 100.0
#: lapform.gains._bfgs.MAX_WORKERS, kept here so that an argument error loads no numerics
_MAX_WORKERS = 4
#: Formation error (m) under which the deployed run counts as converged (``lapform
#: deploy`` is VERIFIED only then): 2 cm, a tenth of a small robot's body.
DEPLOY_TOL = 0.02
#: Seconds `lapform deploy` runs on after the leaders' reference ends, for the team to settle.
DEPLOY_SETTLE = 30.0


def _fmt(z) -> str:
    z = complex(z)
    real = 0.0 if abs(z.real) < 5e-13 else z.real
    imag = 0.0 if abs(z.imag) < 5e-13 else z.imag
    return f"{real:+.4f}{imag:+.4f}j"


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


def _summary(analysis, robot_file: str | None = None) -> list[str]:
    """The human-readable account of an analysis (``robot_file``: the ``--robot`` file
    the scenario's robot came from, if any)."""
    s = analysis.scenario
    lines = [f"scenario {s.name}: {s.n} agents, leaders {s.leaders[0]} and {s.leaders[1]}"]
    if s.description:
        lines.append(f"  {s.description}")
    robot = getattr(s, "robot", None)
    if robot is not None:
        where = "the scenario's [robot]" if robot_file is None else f"--robot {robot_file}"
        first, *rest = robot.summary().splitlines()
        lines += ["", f"robot ({where})", "  " + first.removeprefix("robot: ")]
        lines += ["  " + line for line in rest]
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
        which = (
            "the scenario's gains" if analysis.system_gains == "scenario" else "the designed gains"
        )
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
        print("\n".join(_summary(analysis, getattr(args, "robot", None)) + list(extra)))
        for note in analysis.notes:
            print(f"note: {note}")
        verdict = "VERIFIED" if analysis.ok else "FAILS VERIFICATION"
        print(f"\nverdict: {verdict}")
        for reason in analysis.failures:
            print(f"  - {reason}")
    return EXIT_OK if analysis.ok else EXIT_FAILED


def _path_arg(value: str, what: str) -> Path:
    """``value`` as a Path, or an InputError when no file can have that name."""
    if value == "":
        raise InputError(f"{what}: the path is empty")
    if "\0" in value:
        raise InputError(f"{value!r}: a path cannot contain a NUL character")
    try:
        os.fsencode(value)
    except UnicodeEncodeError:
        raise InputError(f"{value!r}: not a valid file name on this system") from None
    return Path(value)


def _check_readable(value: str, what: str) -> Path:
    """The path of an input file, checked to be a readable regular file."""
    path = _path_arg(value, what)
    if path.is_dir():
        raise InputError(f"{value}: is a directory, not a {what}")
    if not path.exists():
        raise InputError(f"{value}: {what} not found")
    if not path.is_file():
        raise InputError(f"{value}: not a regular file; give the path of a {what}")
    with open(path, "rb"):  # an unreadable file raises OSError: one line, exit 2
        pass
    return path


def _check_scenario(name: str) -> None:
    """Fail fast on a scenario argument that is neither a readable file nor a built-in.

    The resolution of :func:`lapform.scenario.load_scenario` (a plain identifier is a
    built-in name, anything else a path), without importing it and numpy; the loader
    reads and validates the content afterwards.
    """
    if _BUILTIN_NAME.fullmatch(name):
        from importlib import resources

        data = resources.files("lapform").joinpath("data")
        if not data.joinpath(f"{name}.toml").is_file():
            names = sorted(e.name[:-5] for e in data.iterdir() if e.name.endswith(".toml"))
            raise ScenarioError(
                f"no built-in scenario of this name; built-in scenarios are: "
                f"{', '.join(names)}. To read a file, give its path (e.g. ./{name}.toml)",
                source=name,
            )
        return
    _check_readable(name, "scenario file")


def _target(out: Path) -> Path:
    """The path that is written for ``out``: a symbolic link's target, not the link."""
    return Path(os.path.realpath(out)) if out.is_symlink() else out


def _probe(folder: Path, value: str, name: str = "lapform") -> None:
    """Create and remove a file in ``folder``: the one sure test that it takes files.

    ``os.access`` misses read-only file systems, access control lists and root's view of
    permissions; creating a file does not. The file is named like the temporary file of
    the entry ``name`` the writer will create there, so a name the file system refuses
    (too long, say) is caught too.
    """
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{name}-", suffix=".probe", dir=folder)
    except OSError as err:
        where = "the current folder" if str(folder) == "." else folder
        raise InputError(f"{value}: cannot write in {where}: {err.strerror or err}") from None
    os.close(fd)
    with suppress(OSError):
        os.unlink(probe)


def _check_output(value: str | None, *, folder: bool, example: str = "") -> Path | None:
    """Check an output location before any work starts.

    Parameters
    ----------
    value : str or None
        The ``-o`` argument; ``None`` when there is no output.
    folder : bool
        The command writes a folder of files (created when missing, its files of the
        same names replaced) rather than one file (replaced when it exists).
    example : str
        A file name to suggest when a folder is given where a file is expected.

    Returns
    -------
    Path or None
        The output path as given.

    Raises
    ------
    InputError
        An existing file where a folder is expected or the reverse, a parent that is a
        file, or a folder that does not take new files.

    Notes
    -----
    The temporary files go beside the output, so the folder that holds it (or the
    nearest existing folder above, where the missing ones will be created) must take
    new files, and so must an existing output folder. Each is probed with
    :func:`_probe`; the check creates nothing that outlives it.
    """
    if value is None:
        return None
    out = _path_arg(value, "-o")
    target = _target(out)
    if folder:
        if os.path.lexists(target) and not target.is_dir():
            raise InputError(
                f"{value}: exists and is not a folder; give a folder for the output (it is "
                f"created if missing), or move the file away"
            )
    elif target.is_dir():
        raise InputError(f"{value}: is a folder; give the file to write, e.g. {out / example}")
    elif os.path.lexists(target) and not target.is_file():
        raise InputError(f"{value}: exists and is not a regular file; give another file name")
    parent, first = target.parent, target  # the nearest existing folder, the entry made in it
    while not os.path.lexists(parent) and parent.parent != parent:
        parent, first = parent.parent, parent
    if not parent.is_dir():
        raise InputError(f"{value}: {parent} is not a folder; choose an output path outside it")
    _probe(parent, value, first.name)
    if folder and target.is_dir():
        _probe(target, value)
    return out


@contextmanager
def _placing(out: Path) -> Iterator[None]:
    """Create the missing folders above ``out``; undo it all if the block fails.

    On any exception, ``KeyboardInterrupt`` included, ``out`` (when it did not exist
    before) and the folders created here are removed, then the exception goes on.
    """
    missing = []
    parent = out.parent
    while not os.path.lexists(parent) and parent.parent != parent:
        missing.append(parent)
        parent = parent.parent
    existed = os.path.lexists(out)
    try:
        for parent in reversed(missing):
            parent.mkdir()
        yield
    except BaseException:
        if not existed and out.is_dir() and not out.is_symlink():
            shutil.rmtree(out, ignore_errors=True)
        elif not existed:
            with suppress(OSError):
                out.unlink()
        for parent in missing:  # deepest first; only the ones still empty go
            with suppress(OSError):
                parent.rmdir()
        raise


@contextmanager
def _naming(out: Path) -> Iterator[None]:
    """Let an OSError name the output the user gave, not a temporary file beside it."""
    try:
        yield
    except OSError as err:
        if err.errno is None:
            raise
        raise OSError(err.errno, err.strerror, os.fspath(out)) from None


def _new_file_mode() -> int:
    """The mode ``open`` gives a new file under the process umask (mkstemp gives 0o600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _write_file(out: Path, text: str) -> None:
    """Write ``text`` to ``out`` through a temporary file beside it and an atomic rename."""
    target = _target(out)
    with _naming(out), _placing(target):
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}-", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.chmod(tmp, _new_file_mode())
            os.replace(tmp, target)
        finally:
            with suppress(FileNotFoundError):
                os.unlink(tmp)


def _write_folder(out: Path, write: Callable[[Path], None]) -> None:
    """Let ``write(folder)`` fill a temporary folder beside ``out``, then move its files in.

    ``out`` is created when missing; its other files stay, files of the same names are
    replaced, each by an atomic rename.
    """
    target = _target(out)
    with _naming(out), _placing(target):
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}-", suffix=".tmp", dir=target.parent))
        try:
            write(stage)
            names = sorted(p.name for p in stage.iterdir())
            for name in names:
                if (target / name).is_dir():
                    raise InputError(
                        f"{out / name}: is a folder where lapform writes a file; remove it or "
                        f"choose another output folder"
                    )
            target.mkdir(exist_ok=True)
            for name in names:
                os.replace(stage / name, target / name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


def _load(args, name: str):
    """The scenario ``name`` with the region (and ``--workers``) options of ``args``;
    inputs checked first."""
    region = {key: getattr(args, key) for key in _REGION if getattr(args, key, None) is not None}
    for key, value in region.items():
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"--{key.replace('_', '-')} must be positive and finite, got {value}")
        low, high = _REGION_RANGE
        if not low <= value <= high:
            raise InputError(
                f"--{key.replace('_', '-')} must be between {low:g} and {high:g}, got {value:g}"
            )
    for key, low, high, closed in (
        ("relative_error", 0.0, 1.0, "[0, 1)"),
        ("min_scaling", 0.0, 1.0, "(0, 1]"),
    ):
        value = getattr(args, key, None)
        if value is None:
            continue
        inside = low <= value < high if key == "relative_error" else low < value <= high
        if not (math.isfinite(value) and inside):
            raise InputError(f"--{key.replace('_', '-')} must be in {closed}, got {value}")
        region[key] = value
    slack = getattr(args, "slack", None)
    if slack is not None:
        if not (math.isfinite(slack) and 0 <= slack <= _MAX_SLACK):
            raise InputError(f"--slack must be a number between 0 and {_MAX_SLACK:g}, got {slack}")
        region["slack"] = slack
    workers = getattr(args, "workers", None)
    if workers is not None:
        if not 1 <= workers <= _MAX_WORKERS:
            raise InputError(f"--workers must be between 1 and {_MAX_WORKERS}, got {workers}")
        region["workers"] = workers
    _check_scenario(name)
    robot_file = getattr(args, "robot", None)
    if robot_file is not None:
        _check_readable(robot_file, "robot file")
    import dataclasses

    from .scenario import load_scenario

    scenario = load_scenario(name)
    if region:
        scenario = dataclasses.replace(scenario, gain_options={**scenario.gain_options, **region})
    if robot_file is not None:
        from .robot import load_robot

        # --robot replaces the scenario's [robot]
        scenario = dataclasses.replace(scenario, robot=load_robot(robot_file))
    return scenario


def _analyse(scenario, args, **kw):
    from .pipeline import analyse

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
    group.add_argument(
        "--slack",
        type=float,
        help="hold the loop stable up to (1 + SLACK) x the delay and the period (design "
        "default 0.1; given gains are checked at the stated values unless set)",
    )
    robust = parser.add_argument_group(
        "robustness", "per-robot errors the gains must survive (override [gains])"
    )
    robust.add_argument(
        "--relative-error",
        dest="relative_error",
        type=float,
        help="relative gain error |δ_i| <= E in [0, 1) (designs maximise the worst margin, "
        "0.01 by default, 0 with --min-scaling 1 for the nominal design; with --exact, "
        "certify proves the robust margin)",
    )
    robust.add_argument(
        "--min-scaling",
        dest="min_scaling",
        type=float,
        help="per-robot saturation scalings s_i in [S, 1], S in (0, 1] (designs: 0.1 by "
        "default, 1 ignores saturation)",
    )


def _robot_option(parser) -> None:
    """``--robot FILE``: the robots, replacing the scenario's ``[robot]``."""
    parser.add_argument(
        "--robot",
        metavar="FILE",
        help="a robot file (TOML with a [robot] table: sample_period, max_speed, ...; see "
        "lapform.Robot) replacing the scenario's [robot]: the gains are designed and "
        "checked for its period, delay and limits, and navigation and deployment use them",
    )


def _workers_option(parser) -> None:
    """``--workers``: threads of the gain design; the gains do not depend on it."""
    parser.add_argument(
        "--workers",
        type=int,
        help="threads for designing the gains (default: the CPUs, at most 4); the "
        "designed gains are the same for any number",
    )


def _cmd_check(args) -> int:
    scenario = _load(args, args.scenario)
    analysis = _analyse(
        scenario, args, run_simulation=False, exact=False if args.no_exact else None
    )
    return _finish(analysis, args)


def _cmd_design(args) -> int:
    if Path(args.output).suffix != ".toml":
        raise InputError(f"-o {args.output}: the output must be a .toml file")
    out = _check_output(args.output, folder=False, example="team.toml")
    scenario = _load(args, args.scenario)
    analysis = _analyse(
        scenario,
        args,
        run_simulation=False,
        exact=False,
        run_gain_design=True,
        run_navigation=False,
        use_designed_gains=True,
    )
    if not analysis.ok or analysis.gains is None:
        return _finish(analysis, args)
    from .scenario import scenario_to_toml

    # the gains were designed for analysis.laplacian (the given one, or the least-norm
    # design): write that one, so the file is the team the gains stabilise
    text = scenario_to_toml(analysis.scenario, weights=analysis.laplacian, gains=analysis.gains.d)
    _write_file(out, text)
    return _finish(analysis, args, [f"\nwrote the designed scenario to {out}"])


def _cmd_certify(args) -> int:
    out = _check_output(args.output, folder=False, example="certificate.json")
    scenario = _load(args, args.scenario)
    analysis = _analyse(
        scenario,
        args,
        run_simulation=False,
        exact=args.exact,
        run_gain_design=False,
        run_navigation=False,
    )
    extra = []
    if out is not None and analysis.certificate is not None:
        _write_file(out, json.dumps(analysis.certificate.to_dict(), indent=1))
        extra.append(f"\nwrote the certificate to {out}")
    return _finish(analysis, args, extra)


def _cmd_recheck(args) -> int:
    import stat

    path = _path_arg(args.certificate, "certificate")
    cap = 64 * 2**20  # lapform._certify.MAX_CERTIFICATE_BYTES
    hint = "give the JSON file 'lapform certify --exact -o FILE' writes"
    try:
        # without blocking: opening a FIFO must not wait for a writer (refused below)
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise InputError(f"{path}: no such certificate; {hint}") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read it ({err.strerror or err})") from None
    try:
        info = os.fstat(fd)
        size = info.st_size
        if stat.S_ISDIR(info.st_mode):
            raise InputError(f"{path}: is a folder, not a certificate; {hint}")
        if not stat.S_ISREG(info.st_mode):  # a FIFO or a device such as /dev/zero
            raise InputError(f"{path}: not a regular file; {hint}")
        data = b""
        if size <= cap:
            with os.fdopen(fd, "rb", closefd=False) as fh:
                data = fh.read(cap + 1)  # at most the cap and a byte, should it grow
    except OSError as err:
        raise InputError(f"{path}: cannot read it ({err.strerror or err})") from None
    finally:
        os.close(fd)
    size = max(size, len(data))
    if size > cap:
        raise InputError(
            f"{path}: {size} bytes, more than the {cap // 2**20} MiB a certificate may "
            f"hold (lapform's own are far smaller); {hint}"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a certificate (not UTF-8 text)") from None
    from ._certify import recheck

    try:
        result = recheck(text)
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    print(result.summary())
    return EXIT_OK if result.ok else EXIT_FAILED


def _cmd_simulate(args) -> int:
    out = _check_output(args.output, folder=True)
    scenario = _load(args, args.scenario)
    if scenario.initial_positions is None:
        raise InputError(f"{scenario.source}: [initial] positions are needed to simulate")
    analysis = _analyse(
        scenario,
        args,
        run_simulation=True,
        exact=False,
        run_gain_design=False,
        run_navigation=False,
    )
    extra = []
    tr = analysis.trajectory
    if out is not None and tr is not None:

        def write(folder: Path) -> None:
            from . import plotting

            text = json.dumps(tr.to_dict(every=max(1, tr.timepts.size // 500)))
            (folder / "trajectory.json").write_text(text, encoding="utf-8")
            trajectories = plotting.plot_trajectories(tr).figure
            plotting.save_figure(trajectories, folder / "trajectories.png")
            error = plotting.plot_formation_error(tr).figure
            plotting.save_figure(error, folder / "formation_error.png")

        _write_folder(out, write)
        extra.append(f"\nwrote trajectory.json and figures to {out}")
    return _finish(analysis, args, extra)


def _cmd_navigate(args) -> int:
    out = _check_output(args.output, folder=True)
    map_path = None if args.map is None else _check_readable(args.map, "map file")
    if args.resolution is not None and map_path is None:
        raise InputError(
            "--resolution is the cell size of --map: give --map too, or leave --resolution "
            "out (a scenario's own map has its [navigation] resolution)"
        )
    if args.resolution is None:
        args.resolution = 1.0
    if not (math.isfinite(args.resolution) and args.resolution > 0):
        raise InputError(f"--resolution must be positive and finite, got {args.resolution}")
    scenario = _load(args, args.scenario)
    if scenario.navigation is None:
        raise InputError(
            f"{scenario.source}: the scenario has no [navigation] table (start, goal, "
            f"radius, min_radius, speed, robot_radius)"
        )
    grid_map = None
    if map_path is not None:
        from .planning import GridMap

        grid_map = GridMap.from_ascii(map_path, resolution=args.resolution)
    analysis = _analyse(
        scenario, args, run_simulation=False, exact=False, run_gain_design=False, grid_map=grid_map
    )
    extra = []
    run = analysis.navigation
    if out is not None and run is not None:
        names = []

        def write(folder: Path) -> None:
            text = json.dumps(run.to_dict(), indent=1)
            (folder / "navigation.json").write_text(text, encoding="utf-8")
            names.extend(p.name for p, _ in run.figures(folder))
            from .animation import save_animation

            names.append(save_animation(run, folder / "navigation.gif").name)

        _write_folder(out, write)
        extra.append(f"\nwrote navigation.json and {', '.join(names)} to {out}")
    return _finish(analysis, args, extra)


def _positive_option(args, *names: str) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"--{name.replace('_', '-')} must be positive and finite, got {value}")


def _at_most(value: float) -> str:
    """``value`` rounded down to 4 significant digits: a limit that holds, as text."""
    scale = 10.0 ** (math.floor(math.log10(value)) - 3)
    return f"{math.floor(value / scale) * scale:.4g}"


def _check_robot_flags(args, robot, where: str) -> None:
    """The deploy flags that contradict the robot, refused before any computation.

    ``--dt``, ``--lookahead`` and ``--max-turn-rate`` may only repeat the robot's
    values; ``--max-speed`` may lower its point speed, ``--safety-distance`` raise its
    safety distance (what :class:`~lapform.Controller` accepts with a robot).
    """
    fix = f"drop it (the robot sets it) or change {where}"
    if args.dt is not None and args.dt != robot.sample_period:
        raise InputError(
            f"--dt {args.dt:g} contradicts the robot's sample_period = "
            f"{robot.sample_period:g} s ({where}); {fix}"
        )
    for flag, value in (("--lookahead", args.lookahead), ("--max-turn-rate", args.max_turn_rate)):
        if value is None:
            continue
        if robot.kinematics == "point":
            raise InputError(
                f"{flag} is for unicycles, but the robot ({where}) has kinematics = 'point'; "
                f"drop {flag}, or declare kinematics = 'unicycle' with its lookahead and "
                "max_turn_rate in the robot file"
            )
        key = flag[2:].replace("-", "_")
        mine = getattr(robot, key)
        if mine != value:
            said = "declares none" if mine is None else f"has {key} = {mine:g}"
            raise InputError(
                f"{flag} {value:g} contradicts the robot ({where}), which {said}; "
                f"drop {flag} and put {key} in the robot file"
            )
    speed, why = robot.speed, robot.point_speed_limit[1]
    if args.max_speed is not None and args.max_speed > speed * (1 + 1e-12):
        why = "its point_speed" if robot.point_speed is not None else why
        raise InputError(
            f"--max-speed {args.max_speed:g} m/s is more than the robot's point can do "
            f"({where}): {why} allows at most {_at_most(speed)} m/s; give --max-speed <= "
            f"{_at_most(speed)} or drop it"
        )
    if args.safety_distance is not None and args.safety_distance < robot.safety_distance:
        raise InputError(
            f"--safety-distance {args.safety_distance:g} m is below the robot's safety "
            f"distance {robot.safety_distance:g} m (2·radius + clearance, {where}); give at "
            "least that or drop it"
        )


def _deploy_dt(args, scenario, system) -> float:
    """The sample period without a robot: --dt, the scenario's own, else half the
    largest stable one (two digits, rounded down)."""
    from .deploy import sampled_limits

    if args.dt is not None:
        return args.dt
    nav = scenario.navigation or {}
    # the loop the robots run: the scenario's own, else the period the gains were
    # designed (or checked) for, else half the largest stable one
    dt = nav.get("control_period") or scenario.gain_options.get("sample_period")
    if dt is None:
        dt = 0.5 * sampled_limits(system)["max_dt"]
        dt = float(f"{dt:.2g}") if float(f"{dt:.2g}") <= dt else dt
    return dt


def _deploy_advice(word: str, run, controller, scenario, args, system_gains) -> list[str]:
    """What to change after a deployed run that did not converge (one line each)."""
    robot_file = getattr(args, "robot", None)
    name = args.scenario
    design = (
        f"lapform design {name} --robot {robot_file} -o team.toml"
        if robot_file is not None
        else f"lapform design {name} --sample-period {controller.dt:g} -o team.toml"
    )
    advice = []
    speed = controller.max_speed
    lead = abs(complex(scenario.leader_velocity))
    if word in ("not converged", "frozen governor"):
        sigma = float(run.reference_time[-1]) if run.reference_time is not None else None
        if speed is not None and (run.saturated_share > 0.5 or float(run.governor.min()) < 0.5):
            covered = (
                ""
                if sigma is None
                else f"; the leaders' reference covered {sigma:.3g} s of {scenario.duration:g} s"
            )
            advice.append(
                f"the team ran at its speed limit on {100 * run.saturated_share:.0f} % of steps "
                f"and the governor slowed the leaders down to {100 * float(run.governor.min()):.2g}"
                f" % of their speed{covered}: it needs more time (a lower --max-speed only "
                "slows it further); give a longer [motion] duration"
            )
            if lead > 0.95 * speed:
                advice.append(
                    f"the leaders' [motion] leader_velocity (|V| = {lead:.3g} m/s) is faster "
                    f"than the robots' {speed:g} m/s: slow it down"
                )
        else:
            advice.append(
                f"the loop is still settling after {scenario.duration:g} s: give a longer "
                "[motion] duration, or gains with a larger margin for this period "
                f"({design})"
            )
    elif word == "diverged":
        if controller.saturation == "robot" and speed is not None:
            advice.append(
                "per-robot saturation can destabilise this design: --saturation team scales "
                "every command by one factor (the nominal loop in slower time)"
            )
        advice.append(f"design the gains for this period and these limits: {design}")
    elif word == "distance undercut":
        advice.append(
            "the safety filter could not hold the distance at this period and speed: a "
            "shorter sample period or a lower speed limit (the robot's, or --max-speed)"
        )
    elif word in ("halted", "deadlocked"):
        advice.append(
            "the robots block each other under the safety filter: start them farther apart "
            "([initial] positions), spread the formation ([formation] points) or keep a "
            "smaller safety distance"
        )
    if robot_file is None and scenario.robot is None:
        advice.append(
            "give --robot FILE with the robots' real period and limits, so the gains are "
            "designed and checked for them"
        )
    elif robot_file is not None and system_gains == "scenario" and word != "diverged":
        advice.append(f"the scenario's own gains were not designed for this robot: {design}")
    return advice


def _cmd_deploy(args) -> int:
    _positive_option(args, "dt", "max_speed", "lookahead", "max_turn_rate", "safety_distance")
    if args.robot is None:
        if args.max_turn_rate is not None and args.lookahead is None:
            raise InputError("--max-turn-rate is for unicycles: give --lookahead too")
        if args.safety_distance is not None and args.max_speed is None:
            raise InputError("--safety-distance needs --max-speed (the filter bounds each step)")
    out = _check_output(args.output, folder=True)
    scenario = _load(args, args.scenario)
    if scenario.initial_positions is None:
        raise InputError(
            f"{scenario.source}: [initial] positions are needed: deploy runs the sampled loop "
            "from them and writes the controllers only when it converges; add an [initial] "
            "table with one position per robot"
        )
    robot = scenario.robot
    if robot is not None:
        where = args.robot if args.robot is not None else f"{scenario.source} [robot]"
        _check_robot_flags(args, robot, where)
    # a declared robot gets gains designed for it (its period, delay and limits): the
    # scenario's own were chosen without it
    analysis = _analyse(
        scenario,
        args,
        run_simulation=False,
        exact=False,
        run_gain_design=robot is not None,
        run_navigation=False,
        use_designed_gains=robot is not None,
    )
    if not analysis.ok or analysis.system is None:
        return _finish(analysis, args)
    from .deploy import Controller, Unicycle

    system = analysis.system
    if robot is not None:
        # the robot sets dt, the point speed, the kinematics, the delay, the acceleration
        # limit and the safety filter; the flags may only tighten it (checked above)
        controller = Controller(
            system,
            robot=robot,
            dt=args.dt,
            max_speed=args.max_speed,
            leader_velocity=scenario.leader_velocity,
            safety=args.safety_distance,
            saturation=args.saturation,
        )
    else:
        unicycle = (
            None
            if args.lookahead is None
            else Unicycle(
                args.lookahead, max_speed=args.max_speed, max_turn_rate=args.max_turn_rate
            )
        )
        controller = Controller(
            system,
            dt=_deploy_dt(args, scenario, system),
            max_speed=args.max_speed,
            leader_velocity=scenario.leader_velocity,
            unicycle=unicycle,
            safety=args.safety_distance,
            saturation=args.saturation,
        )
    uni, filt = controller.unicycle, controller.safety
    extra = [
        "",
        "deployment",
        f"  {system.n} robots, sample period {controller.dt:g} s (largest stable "
        f"{controller.limits['max_dt']:.4g} s)"
        + ("" if robot is None else f", delay {controller.delay:g} s")
        + ("" if controller.max_speed is None else f", speed limit {controller.max_speed:g} m/s")
        + (
            ""
            if controller.max_acceleration is None
            else f", acceleration limit {controller.max_acceleration:.4g} m/s²"
        )
        + ("" if uni is None else f", unicycles (look-ahead {uni.lookahead:g} m)")
        + ("" if filt is None else f", safety distance {filt.safety_distance:.4g} m"),
    ]
    # the leaders' reference runs its [motion] duration at the pace the governor allows
    # (at most 4 times as long), then the team has DEPLOY_SETTLE more to settle
    run = controller.run(
        scenario.initial_positions,
        duration=scenario.duration,
        headings=None if uni is None else _initial_headings(scenario),
        wait_for_reference=True,
        settle=DEPLOY_SETTLE,
    )
    extra += ["  " + ln for ln in run.summary().splitlines()]
    word, reason = run.verdict(tol=DEPLOY_TOL)
    if word != "converged":
        advice = _deploy_advice(word, run, controller, scenario, args, analysis.system_gains)
        failure = (
            f"the deployed run from the scenario's [initial] positions is {word!r} after "
            f"{run.timepts[-1]:g} s: {reason}; no controller files were written"
            + "".join(f"\n    - {line}" for line in advice)
        )
        import dataclasses

        analysis = dataclasses.replace(analysis, failures=(*analysis.failures, failure))
        return _finish(analysis, args, extra)
    extra.append(f"  verdict of the run: {word} ({reason}; tol {DEPLOY_TOL:g} m)")
    names = []

    def write(folder: Path) -> None:
        names.extend(p.name for p in controller.save(folder))

    _write_folder(out, write)
    extra.append(f"\nwrote {names[0]} and {len(names) - 1} robot files to {out}")
    return _finish(analysis, args, extra)


def _initial_headings(scenario):
    """Unicycles start facing the leaders' direction of motion (east when they stand)."""
    import numpy as np

    v = complex(scenario.leader_velocity)
    return np.full(scenario.n, np.angle(v) if v != 0 else 0.0)


def _report(args, scenario_name: str, output: str) -> int:
    out = _check_output(output, folder=True)
    t0 = time.perf_counter()
    scenario = _load(args, scenario_name)
    analysis = _analyse(scenario, args)
    from .report import build_report

    # build_report stages the report beside the folder and renames it in; _placing
    # removes the folders made on the way when it fails
    with _naming(out), _placing(_target(out)):
        path = build_report(analysis, _target(out))
    return _finish(analysis, args, [f"\nreport: {path}  ({time.perf_counter() - t0:.1f} s)"])


def _cmd_report(args) -> int:
    return _report(args, args.scenario, args.output)


def _cmd_demo(args) -> int:
    output = str(Path("reports") / "demo") if args.output is None else args.output
    return _report(args, "paper-six", output)


def _cmd_campaign(args) -> int:
    spec_path = _check_readable(args.spec, "campaign spec")
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise InputError(f"--workers must be between 1 and 1024, got {args.workers}")
    if args.scheduler is not None and not _ADDRESS.fullmatch(args.scheduler):
        raise InputError(
            f"--scheduler {args.scheduler!r}: not a scheduler address; give one such as "
            f"tcp://127.0.0.1:8786 (what 'dask scheduler' prints)"
        )
    from ._campaign import CONNECT_TIMEOUT as default_timeout
    from ._campaign import MAX_CONNECT_TIMEOUT as max_timeout

    timeout = args.timeout  # None: not given
    if args.timeout is None:
        args.timeout = default_timeout
    if not (math.isfinite(args.timeout) and 0 < args.timeout <= max_timeout):
        raise InputError(
            f"--timeout must be positive and at most {max_timeout:g} s (a day), got "
            f"{args.timeout:g}; give the seconds to wait for --scheduler"
        )
    # --timeout is the wait for --scheduler alone: given without it, it would do nothing
    if args.case is not None:
        given = [
            flag
            for flag, value in (
                ("-o", args.output),
                ("--workers", args.workers),
                ("--scheduler", args.scheduler),
                ("--timeout", timeout),
            )
            if value is not None
        ]
        if given:
            raise InputError(
                f"--case runs one case in this process and prints its row; drop {', '.join(given)}"
            )
        from ._campaign import load_campaign

        spec = load_campaign(spec_path)
        row = spec.run_case(spec.case(args.case).id)
        if args.json:
            print(json.dumps(row, indent=1))
        else:
            verdict = "passes every check" if row["ok"] else f"FAILS: {row['cause']}"
            print(f"case {row['case']}: {verdict}")
            for key, value in row.items():
                if key != "case" and value not in (None, ""):
                    print(f"  {key}: {value}")
        return EXIT_OK if row["ok"] else EXIT_FAILED
    if timeout is not None and args.scheduler is None:
        here = (
            "--in-process runs the cases here"
            if args.in_process
            else "a local cluster starts its own workers"
        )
        raise InputError(
            f"--timeout is the wait for --scheduler and its first worker, and there is no "
            f"--scheduler ({here}), so it would do nothing; drop it, or cap each case's "
            f"wall time with [gains] time_budget in the spec"
        )
    if args.output is None:
        raise InputError("-o DIR is required: the folder for results.csv and the summary")
    out = _check_output(args.output, folder=True)
    from ._campaign import campaign, load_campaign

    spec = load_campaign(spec_path)
    result = campaign(
        spec,
        _target(out),
        workers=args.workers,
        scheduler=args.scheduler,
        in_process=args.in_process,
        progress=True,
        connect_timeout=args.timeout,
    )
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
    else:
        print(result.summary())
        print(f"\nwrote results.csv, summary.html and summary.json to {out}")
    return EXIT_FAILED if result.errors else EXIT_OK


def _cmd_scenarios(args) -> int:
    from .scenario import builtin_scenarios

    for name, desc in builtin_scenarios().items():
        print(f"{name:12s} {desc}")
    return EXIT_OK


class _Version(argparse.Action):
    """``--version``, looking the version up only when asked (importlib.metadata is slow)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=argparse.SUPPRESS, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from . import __version__

        print(f"lapform {__version__}")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lapform", description="Formation control design with the complex Laplacian."
    )
    p.add_argument("--version", action=_Version, help="show the version and exit")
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
    _workers_option(d)

    c = add(
        "check",
        _cmd_check,
        "graph, weights, gains and certificate verdicts",
        "Two-rootedness, weight design and verification, gains and the certificate.",
    )
    c.add_argument("scenario", help=scen_help)
    c.add_argument("--json", action="store_true", help="print every result as JSON")
    c.add_argument("--no-exact", action="store_true", help="skip the exact proofs")
    _workers_option(c)

    g = add(
        "design",
        _cmd_design,
        "write the scenario with designed weights and gains",
        "Design the weights and gains and write the scenario with them filled in.",
    )
    g.add_argument("scenario", help=scen_help)
    g.add_argument(
        "-o", "--output", required=True, help="the .toml file to write (replaced if it exists)"
    )
    _robot_option(g)
    _region_options(g)
    _workers_option(g)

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
    f.add_argument("-o", "--output", help="write the certificate as JSON to this file")
    _robot_option(f)
    _region_options(f)
    _workers_option(f)

    r = add(
        "recheck",
        _cmd_recheck,
        "prove a certificate's claims again from its JSON",
        "Re-prove every claim of an exact certificate (lapform certify --exact -o FILE) "
        "from its own data, in rational arithmetic: exit 0 when every claim holds, 1 when "
        "one fails or the certificate was altered, 2 when the file is not a certificate.",
    )
    r.add_argument("certificate", help="the certificate's JSON file")

    m = add(
        "simulate",
        _cmd_simulate,
        "simulate the scenario's motion",
        "Simulate the closed loop from the scenario's initial positions.",
    )
    m.add_argument("scenario", help=scen_help)
    _workers_option(m)
    m.add_argument(
        "-o", "--output", help="folder for trajectory.json and figures (created if missing)"
    )

    n = add(
        "navigate",
        _cmd_navigate,
        "drive the formation through a map",
        "Plan with A* for the formation's smallest radius, shrink in narrow passages and "
        "restore after them (Algorithm 2), and check every robot's clearance.",
    )
    n.add_argument("scenario", help=scen_help)
    _workers_option(n)
    n.add_argument(
        "--map", help="an ASCII map ('#' obstacle, '.' free) replacing the scenario's own"
    )
    n.add_argument(
        "--resolution", type=float, default=None, help="metres per cell of --map (default 1)"
    )
    n.add_argument(
        "-o", "--output", help="folder for navigation.json and figures (created if missing)"
    )
    _robot_option(n)

    y = add(
        "deploy",
        _cmd_deploy,
        "write the per-robot sampled-data controllers",
        "Check the sample period against the design, run the sampled (speed-limited, "
        "filtered) loop from the scenario's [initial] positions for its [motion] duration, "
        "and, only when that run converges (formation error below "
        f"{DEPLOY_TOL * 100:g} cm, distances kept), write team.json and one robot_<i>.json "
        "per robot: its neighbours, weights, gain, H row, dt and limits. A run that does "
        "not converge exits 1 naming the verdict and what to change, and writes nothing.",
    )
    y.add_argument("scenario", help=scen_help)
    y.add_argument("-o", "--output", required=True, help="folder for the controller files")
    _robot_option(y)
    y.add_argument(
        "--dt",
        type=float,
        help="sample period in seconds (default: the robot's sample_period, else "
        "[navigation] control_period, else the [gains] sample_period, else half the "
        "largest stable)",
    )
    y.add_argument(
        "--max-speed",
        dest="max_speed",
        type=float,
        help="speed limit in m/s (with --robot: at most the robot's point speed)",
    )
    y.add_argument(
        "--saturation",
        choices=("auto", "robot", "team"),
        default="auto",
        help="how commands meet the speed limit: each robot scales its own ('robot'), all "
        "by one factor ('team': the nominal loop in slower time), or 'auto' (default: "
        "per-robot when a certificate proves it stable, else team)",
    )
    _workers_option(y)
    y.add_argument(
        "--lookahead", type=float, help="unicycle robots: look-ahead distance l in metres"
    )
    y.add_argument(
        "--max-turn-rate", dest="max_turn_rate", type=float, help="unicycles' |ω| limit (rad/s)"
    )
    y.add_argument(
        "--safety-distance",
        dest="safety_distance",
        type=float,
        help="add the inter-robot safety filter keeping robots this far apart (m; with "
        "--robot the filter is on, at the robot's distance or more)",
    )

    r = add(
        "report",
        _cmd_report,
        "the whole pipeline into a stability report",
        "Design, certify and simulate a scenario and write report.html, report.json "
        "and the figures.",
    )
    r.add_argument("scenario", help=scen_help)
    r.add_argument("-o", "--output", required=True, help="report folder (created if missing)")
    _robot_option(r)
    _workers_option(r)

    k = add(
        "campaign",
        _cmd_campaign,
        "the pipeline over a grid of random teams, on Dask",
        "Run every case of a campaign spec (graph family x n x bound x region x fault x "
        "seed: two-rootedness, weights, gains, certificate, simulation) on a local Dask "
        "cluster, an existing scheduler or in this process; results.csv grows as cases "
        "finish, so an interrupted campaign resumes where it stopped; summary.html and "
        "summary.json when every case has run. Exit 1 when a case raised (its error is "
        "in the table).",
    )
    k.add_argument("spec", help="the campaign spec, a TOML file")
    k.add_argument("-o", "--output", help="folder for the results (created if missing)")
    where = k.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="worker processes of the local cluster (default: all cores)"
    )
    where.add_argument("--scheduler", help="address of a running Dask scheduler to use instead")
    where.add_argument(
        "--in-process", dest="in_process", action="store_true", help="run here, without Dask"
    )
    k.add_argument("--case", help="run only this case here and print its row (writes nothing)")
    k.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="seconds to wait for --scheduler and its first worker (default 5, at most a day)",
    )
    k.add_argument("--json", action="store_true", help="print the summary (or the row) as JSON")

    add("scenarios", _cmd_scenarios, "list the built-in scenarios", "List the built-in scenarios.")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``lapform`` command; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``lapform``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code (see the module docstring). A usage error, ``--help`` and
        ``--version`` end in argparse's ``SystemExit`` (2, 0 and 0) instead.

    Notes
    -----
    The one boundary between lapform and the shell: an :class:`InputError` is exit 2,
    any other :class:`LapformError` exit 1, an ``OSError`` reading or writing a file
    exit 2, each printed as one line on stderr; Ctrl-C is exit 130 with
    ``lapform: interrupted``; a closed standard output is exit 141, silently.
    """
    try:
        parser = _parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit:
            sys.stdout.flush()  # --help into a closed pipe fails here, not at exit
            raise
        # catch_warnings swaps the process-wide filters and showwarning, which is not
        # thread-safe. It is safe here: main() is the command's outermost frame, in the
        # main thread, entered before and left after everything the command runs (a Dask
        # client's threads included), and no library code it calls swaps them again
        # (lapform avoids its warnings at their source; campaign cases run in Dask worker
        # processes or in this thread).
        with warnings.catch_warnings():
            warnings.simplefilter("always", LapformWarning)
            warnings.showwarning = _show_warning
            code = args.func(args)
        sys.stdout.flush()
        return code
    except InputError as err:
        print(f"lapform: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except LapformError as err:
        print(f"lapform: design fails verification: {err}", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError:
        _discard_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as err:
        print(f"lapform: error: {_os_error_line(err)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("lapform: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _os_error_line(err: OSError) -> str:
    """``PATH: reason`` for an OSError (``SOURCE -> DESTINATION: reason`` for a rename)."""
    reason = err.strerror or str(err)
    if err.filename is None:
        return reason
    where = str(err.filename)
    if err.filename2 is not None:
        where += f" -> {err.filename2}"
    return f"{where}: {reason}"


def _discard_stdout() -> None:
    """Point stdout at the null device, so the flush at exit cannot fail again.

    The recipe of the Python documentation (signal module, "Note on SIGPIPE").
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):
        pass  # stdout is no file descriptor (captured in tests): nothing to flush at exit


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"lapform: warning: {message}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
