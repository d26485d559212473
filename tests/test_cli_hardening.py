"""The lapform command at its boundary: output locations, OS errors, Ctrl-C, pipes, speed.

Most cases call :func:`lapform.cli.main` in-process with ``lapform.pipeline.analyse``
spied on, so "checked before any computation" is asserted directly (the spy records
every analysis); the signal, pipe and import cases run the command as a subprocess.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from conftest import INTERRUPTIBLE, SQUARE_TEAM
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lapform
from lapform import cli as cli_module
from lapform import pipeline
from lapform.cli import main

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
needs_permissions = pytest.mark.skipif(
    ROOT, reason="root writes into read-only folders and reads unreadable files"
)

HEAVY = ("numpy", "scipy", "numba", "cvxpy", "casadi", "matplotlib", "control", "flint")


def tree(folder) -> set[str]:
    """Every path below ``folder`` (hidden ones included), relative to it."""
    out = set()
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            out.add(os.path.relpath(os.path.join(dirpath, name), folder))
    return out


def leftovers(folder) -> set[str]:
    """Temporary files of lapform's writers and probes still below ``folder``."""
    return {p for p in tree(folder) if p.endswith((".tmp", ".probe"))}


def spy_on_analyse(monkeypatch, refuse: frozenset = frozenset()) -> list[str]:
    """Record the scenario of every ``lapform.pipeline.analyse`` call; fail on ``refuse``."""
    seen = []
    real = pipeline.analyse

    def spy(scenario, **kw):
        seen.append(scenario.name)
        assert scenario.name not in refuse, f"computed {scenario.name}"
        return real(scenario, **kw)

    monkeypatch.setattr(pipeline, "analyse", spy)
    return seen


@pytest.fixture
def analyses(monkeypatch):
    """The names of the scenarios analysed during the test."""
    return spy_on_analyse(monkeypatch)


@pytest.fixture
def cheap_analyses(monkeypatch):
    """As ``analyses``; computing the slow paper-six is an error, raised at once."""
    return spy_on_analyse(monkeypatch, frozenset({"paper-six"}))


def cli(capsys, *argv) -> tuple[int, str, str]:
    """``lapform ARGV`` in-process: (exit code, stdout, stderr); argparse's exit included."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in argv])
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 2
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def square(tmp_path):
    p = tmp_path / "square.toml"
    p.write_text(SQUARE_TEAM)
    return p


# ---------------------------------------------------------------- output locations


@pytest.mark.parametrize(
    "argv,message",
    [
        (["report", "paper-six", "-o", "{file}"], "exists and is not a folder"),
        (["simulate", "paper-six", "-o", "{file}"], "exists and is not a folder"),
        (["navigate", "paper-six", "-o", "{file}"], "exists and is not a folder"),
        (["demo", "-o", "{file}"], "exists and is not a folder"),
        (["certify", "paper-six", "--exact", "-o", "{dir}"], "is a folder; give the file"),
        (["design", "paper-six", "-o", "{file}/team.toml"], "is not a folder"),
        (["report", "paper-six", "-o", "{file}/deeper/rep"], "is not a folder"),
        (["report", "paper-six", "-o", ""], "the path is empty"),
    ],
)
def test_bad_output_location_fails_before_any_work(tmp_path, capsys, analyses, argv, message):
    # was: exit 1 with a FileExistsError / IsADirectoryError traceback after 28-47 s, and
    # `certify --exact -o DIR` left DIR.tmp behind; `report -o ""` a TypeError traceback
    (tmp_path / "taken").write_text("keep me")
    (tmp_path / "folder").mkdir()
    before = tree(tmp_path)
    values = {"file": tmp_path / "taken", "dir": tmp_path / "folder"}
    code, out, err = cli(capsys, *(a.format(**values) for a in argv))
    assert code == 2, err
    assert message in err and "Traceback" not in err and out == ""
    assert err.startswith("lapform: error: ") and err.count("\n") == 1
    assert analyses == []  # nothing computed
    assert tree(tmp_path) == before and (tmp_path / "taken").read_text() == "keep me"


@needs_permissions
@pytest.mark.parametrize(
    "argv",
    [
        ["report", "paper-six", "-o", "{ro}/rep"],
        ["simulate", "paper-six", "-o", "{ro}"],
        ["certify", "paper-six", "-o", "{ro}/new/cert.json"],
        ["design", "paper-six", "-o", "{ro}/team.toml"],
    ],
)
def test_read_only_output_folder_fails_before_any_work(tmp_path, capsys, analyses, argv):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        code, _, err = cli(capsys, *(a.format(ro=ro) for a in argv))
        assert code == 2 and "Traceback" not in err
        assert f"cannot write in {ro}: Permission denied" in err
        assert analyses == [] and tree(ro) == set()
    finally:
        ro.chmod(stat.S_IRWXU)


@needs_permissions
def test_unreadable_scenario_is_one_line_exit_2(square, capsys, analyses):
    square.chmod(0)
    try:
        code, _, err = cli(capsys, "check", square)
    finally:
        square.chmod(stat.S_IRUSR | stat.S_IWUSR)
    assert code == 2 and err == f"lapform: error: {square}: Permission denied\n"
    assert analyses == []


def test_os_error_while_writing_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    # was: any OSError escaped main() as a traceback with exit 1
    def full():  # the disk fills once the temporary file is written, before the rename
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    out = tmp_path / "new" / "cert.json"
    monkeypatch.setattr(cli_module, "_new_file_mode", full)
    code, _, err = cli(capsys, "certify", "paper-five", "-o", out)
    assert code == 2
    assert err.splitlines()[-1] == f"lapform: error: {out}: No space left on device"
    assert tree(tmp_path) == set()  # the temporary file and the folder made for it are gone


def test_outputs_replace_files_atomically_with_the_usual_mode(tmp_path, capsys):
    out = tmp_path / "cert.json"
    out.write_text("old")
    code, stdout, _ = cli(capsys, "certify", "paper-five", "--exact", "-o", out)
    assert code == 0 and f"wrote the certificate to {out}" in stdout
    assert lapform.recheck(out.read_text()).ok
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask
    assert tree(tmp_path) == {"cert.json"}


def test_output_through_a_symbolic_link_writes_its_target(tmp_path, capsys, square):
    target = tmp_path / "real.toml"
    target.write_text("old")
    link = tmp_path / "link.toml"
    link.symlink_to(target)
    code, _, err = cli(capsys, "design", square, "-o", link)
    assert code == 0, err
    assert link.is_symlink() and lapform.load_scenario(target).gains is not None


def test_folder_outputs_keep_other_files_and_refuse_a_folder_in_a_files_place(
    tmp_path, capsys, square
):
    out = tmp_path / "sim"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, err = cli(capsys, "simulate", square, "-o", out)
    assert code == 0, err
    assert json.loads((out / "trajectory.json").read_text())["formation_error"][-1] < 1e-3
    assert tree(out) == {"notes.txt", "trajectory.json", "trajectories.png", "formation_error.png"}
    # a folder where trajectory.json goes: nothing is replaced, nothing is left
    (out / "trajectory.json").unlink()
    (out / "trajectory.json").mkdir()
    before = tree(tmp_path)
    code, _, err = cli(capsys, "simulate", square, "-o", out)
    assert code == 2 and "trajectory.json: is a folder where lapform writes a file" in err
    assert tree(tmp_path) == before


def test_scenario_checks_before_the_computation(tmp_path, capsys, analyses, square):
    # was: a missing [initial] / [navigation] table was found after the whole analysis
    bare = tmp_path / "bare.toml"
    bare.write_text(SQUARE_TEAM.split("[initial]")[0])
    code, _, err = cli(capsys, "simulate", bare)
    assert code == 2 and "[initial] positions are needed to simulate" in err
    code, _, err = cli(capsys, "navigate", square)
    assert code == 2 and "the scenario has no [navigation] table" in err
    code, _, err = cli(capsys, "certify", square, "--delay", "inf")
    assert code == 2 and "--delay must be positive and finite, got inf" in err
    code, _, err = cli(capsys, "navigate", "paper-six", "--map", tmp_path)
    assert code == 2 and "is a directory, not a map file" in err
    code, _, err = cli(capsys, "check", "no-such-team")
    assert code == 2 and "built-in scenarios are: paper-five, paper-six" in err
    assert analyses == []


# ---------------------------------------------------------------- Ctrl-C and pipes


def test_ctrl_c_exits_130_with_one_line_and_leaves_nothing(tmp_path):
    # was: a KeyboardInterrupt traceback
    proc = subprocess.Popen(
        [sys.executable, "-m", "lapform", "report", "paper-six", "-o", tmp_path / "a" / "rep"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **INTERRUPTIBLE,
    )
    for line in proc.stderr:  # interrupt once the computation runs
        if line.startswith("lapform: weights"):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert err.endswith("lapform: interrupted\n") and "Traceback" not in err
    assert tree(tmp_path) == set()


def test_interrupt_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch, square):
    from lapform import plotting, report

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "_figures", interrupt)  # inside build_report's staging
    code, _, err = cli(capsys, "report", square, "-o", tmp_path / "a" / "b" / "rep")
    assert code == 130 and err.splitlines()[-1] == "lapform: interrupted"
    assert tree(tmp_path) == {"square.toml"}
    monkeypatch.setattr(plotting, "save_figure", interrupt)  # inside simulate's staging
    code, _, err = cli(capsys, "simulate", square, "-o", tmp_path / "sim")
    assert code == 130 and "Traceback" not in err
    assert tree(tmp_path) == {"square.toml"}


@pytest.mark.parametrize(
    "argv", [["scenarios"], ["check", "paper-five", "--no-exact"], ["--version"]]
)
def test_closed_stdout_exits_141_silently(argv):
    # was: a BrokenPipeError traceback (`lapform check paper-six | head -1`)
    proc = subprocess.Popen(
        [sys.executable, "-m", "lapform", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()  # the reader is gone before lapform prints anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "Exception ignored" not in err and "Broken" not in err


# ---------------------------------------------------------------- fast failure


def test_import_lapform_loads_no_numerics():
    # was: about 1.2 s of numpy, scipy, cvxpy, numba, ... before any argument was read
    code = f"import sys, lapform, lapform.cli\nprint([m for m in {HEAVY!r} if m in sys.modules])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_usage_errors_are_found_before_the_numerics_load(tmp_path):
    (tmp_path / "taken").write_text("")
    cases = [
        ["check", str(tmp_path / "missing.toml")],
        ["check", "no-such-team"],
        ["report", "paper-six", "-o", str(tmp_path / "taken")],
        ["certify", "paper-six", "-o", str(tmp_path)],
        ["certify", "paper-six", "--delay", "-1"],
        ["design", "paper-six", "-o", str(tmp_path / "t.toml"), "--workers", "5"],
        ["navigate", "paper-six", "--map", str(tmp_path / "missing.txt")],
    ]
    code = (
        "import sys\nfrom lapform.cli import main\n"
        f"codes = [main(argv) for argv in {cases!r}]\n"
        f"print(codes, [m for m in {HEAVY!r} if m in sys.modules])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{[2] * len(cases)} []"
    assert len(r.stderr.splitlines()) == len(cases) and "Traceback" not in r.stderr


def test_lazy_names_are_the_eager_ones():
    assert set(lapform.__all__) == set(lapform._HOME) | {"__version__"}
    names = {}
    exec("from lapform import *", names)
    assert set(lapform.__all__) <= set(names) and set(lapform.__all__) <= set(dir(lapform))
    assert names["design_gains"] is lapform.design_gains is lapform.gains.design_gains
    assert callable(lapform.certify) and callable(lapform.simulate)
    assert lapform.__version__.count(".") >= 1
    with pytest.raises(AttributeError, match="has no attribute 'no_such_name'"):
        lapform.no_such_name  # noqa: B018


@pytest.mark.parametrize("first", ["the modules", "the functions"])
def test_certify_and_simulate_stay_functions_whatever_is_imported_first(first):
    # the implementations are private modules (lapform._certify, lapform._simulate), so
    # importing them never replaces the public functions of the same name
    imports = "import lapform._certify, lapform._simulate, lapform.pipeline\n"
    functions = "f, g = lapform.certify, lapform.simulate\n"
    code = (
        "import numpy as np, lapform\n"
        + (imports + functions if first == "the modules" else functions + imports)
        + "from lapform import certify, simulate\n"
        "assert certify is f is lapform.certify and simulate is g is lapform.simulate\n"
        "s = lapform.load_scenario('paper-five')\n"
        "sysm = lapform.design(s)\n"
        "ok = bool(lapform.certify(sysm))\n"
        "traj = lapform.simulate(sysm, s.initial_positions, timepts=np.linspace(0, 20, 201))\n"
        "print(ok, bool(traj.formation_error()[-1] < traj.formation_error()[0]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True"]


# ---------------------------------------------------------------- fuzz


REGION = ["--delay", "--sample-period", "--damping", "--max-modulus"]
#: Each command's own options: (flags, options taking a value).
OPTIONS = {
    "check": (["--json", "--no-exact"], []),
    "design": ([], REGION),
    "certify": (["--exact"], REGION),
    "simulate": ([], []),
    "navigate": ([], ["--map", "--resolution"]),
    "report": ([], []),
    "demo": ([], []),
    "scenarios": ([], []),
    "bogus": ([], []),  # no such command
}
#: Commands writing one file (with its suffix), and a folder of figures (slow to fill,
#: so only invalid folder outputs are drawn).
FILE_OUTPUT = {"design": ".toml", "certify": ".json"}
FOLDER_OUTPUT = {"simulate", "navigate", "report", "demo"}
FLAGS = ["--json", "--no-exact", "--exact", "--help", "--bogus", "-x"]
VALUED = [*REGION, "--map", "--resolution"]
NUMBERS = ["0.5", "1", "0.033", "0", "-1", "nan", "inf", "-inf", "1e-300", "1e400", "abc", ""]
#: Tokens standing for sandbox paths (filled in per example).
PATHS = ["{square}", "{missing}", "{dir}", "{file}", "{ro}", "paper-six", "paper-five"]
INVALID_OUTPUTS = ("under-file", "empty", "mismatch") + (() if ROOT else ("read-only",))
#: Free text, NUL included; no "-", which argparse could take for an abbreviated option.
TEXT = st.text(st.characters(exclude_characters="-"), max_size=6)


@st.composite
def argument_lists(draw):
    """(argv with path and output tokens, command, output kind).

    Half are well formed (the command's own options with valid values, a built-in or
    the small square), so they get past argparse and some succeed; the other half mix
    any option with odd values and paths. The slow runs (paper-six, the demo, figures
    into a valid folder) are drawn only with an invalid output, which must stop them
    before they compute, or with an option argparse rejects.
    """
    cmd = draw(st.sampled_from(list(OPTIONS)))
    flags, valued = OPTIONS[cmd]
    own = st.sampled_from([[f] for f in flags] + [[v, "0.5"] for v in valued] or [["--json"]])
    if draw(st.booleans()):  # well formed: the command's own options, a cheap scenario
        scenario = draw(st.sampled_from(["paper-five", "{square}", "paper-six"]))
        units = draw(st.lists(own, max_size=2, unique_by=lambda u: u[0])) if flags or valued else []
    else:
        cheap = st.sampled_from(["paper-five", "{square}"])
        odd = st.sampled_from(["paper-six", "{missing}", "{dir}", "{file}", "", "-1"]) | TEXT
        scenario = draw(st.one_of(cheap, odd))
        value = st.sampled_from(NUMBERS + PATHS) | st.floats().map(repr) | TEXT
        own_valued = st.tuples(st.sampled_from(valued or ["--bogus"]), value).map(list)
        anything = (
            st.sampled_from(FLAGS).map(lambda f: [f])
            | st.tuples(st.sampled_from(VALUED), value).map(list)
            | st.sampled_from(VALUED).map(lambda f: [f])
        )
        units = draw(st.lists(st.one_of(own, own_valued, anything), max_size=3))
    out_kind = draw(st.sampled_from(["none", "fresh", "fresh", *INVALID_OUTPUTS]))
    writes = cmd in FILE_OUTPUT.keys() | FOLDER_OUTPUT
    slow = (
        cmd == "demo" or scenario == "paper-six" or (cmd in FOLDER_OUTPUT and out_kind == "fresh")
    )
    if slow and writes:
        out_kind = draw(st.sampled_from(INVALID_OUTPUTS))
    elif slow:
        units.append(["--bogus"])  # check paper-six: stopped by argparse
    if out_kind != "none":
        units.append(["-o", out_kind])
    order = draw(st.permutations(units))
    argv = [cmd] + ([scenario] if cmd != "demo" else []) + [t for u in order for t in u]
    return argv, cmd, out_kind


def output_path(kind: str, cmd: str, box: str) -> str:
    suffix = FILE_OUTPUT.get(cmd, "")
    return {
        "fresh": os.path.join(box, "new", "deeper", "out" + suffix),
        "under-file": os.path.join(box, "afile", "out" + suffix),
        "read-only": os.path.join(box, "ro", "out" + suffix),
        "empty": "",
        "mismatch": os.path.join(box, "adir" if cmd in FILE_OUTPUT else "afile"),
    }[kind]


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(case=argument_lists())
def test_fuzzed_argument_lists(tmp_path, capsys, cheap_analyses, case):
    """Exit 0, 1 or 2, never a traceback; nothing written on exit 2, no temporary files.

    An invalid output location stops every command before it computes anything. Each
    example runs in a fresh sandbox, its working folder, so a stray relative write shows.
    """
    argv, cmd, out_kind = case
    analyses = cheap_analyses
    analyses.clear()
    box = tempfile.mkdtemp(dir=tmp_path)
    try:
        with open(os.path.join(box, "square.toml"), "w") as fh:
            fh.write(SQUARE_TEAM)
        with open(os.path.join(box, "afile"), "w") as fh:
            fh.write("x")
        os.mkdir(os.path.join(box, "adir"))
        os.mkdir(os.path.join(box, "ro"), 0o555)
        paths = {
            "square": os.path.join(box, "square.toml"),
            "missing": os.path.join(box, "missing.toml"),
            "dir": os.path.join(box, "adir"),
            "file": os.path.join(box, "afile"),
            "ro": os.path.join(box, "ro"),
        }
        args = []
        for i, token in enumerate(argv):
            if i > 0 and argv[i - 1] == "-o" and token == out_kind:
                args.append(output_path(out_kind, cmd, box))
            elif token.startswith("{") and token.endswith("}") and token[1:-1] in paths:
                args.append(paths[token[1:-1]])
            else:
                args.append(token)
        before = tree(box)
        with contextlib.chdir(box):
            code, _, err = cli(capsys, *args)
        assert code in (0, 1, 2), (args, code, err)
        assert "Traceback" not in err, (args, err)
        assert not leftovers(box), args
        if code == 2:
            assert tree(box) == before, args
        else:  # exit 1 may write what records the failure: only the output itself
            new = {p for p in tree(box) - before if not p.startswith("new")}
            assert not new, (args, new)
        if out_kind in INVALID_OUTPUTS and cmd in FILE_OUTPUT.keys() | FOLDER_OUTPUT:
            assert analyses == [], args
    finally:
        os.chmod(os.path.join(box, "ro"), 0o755)
        shutil.rmtree(box)


def test_workers_option_reaches_the_design_and_is_checked(tmp_path, capsys, monkeypatch):
    from lapform import gains

    seen = []
    real = gains.design_gains

    def spy(lap, **kw):
        seen.append(kw.get("workers"))
        return real(lap, **kw)

    monkeypatch.setattr(gains, "design_gains", spy)
    out = tmp_path / "team.toml"
    code, _, err = cli(capsys, "design", "paper-six", "-o", out, "--workers", "1")
    assert code == 0, err
    assert seen == [1] and lapform.load_scenario(out).gain_options["workers"] == 1
    # the same gains as the default number of threads
    code, _, err = cli(capsys, "design", "paper-six", "-o", tmp_path / "default.toml")
    assert code == 0 and seen == [1, None]
    one = lapform.load_scenario(out).gains
    assert np.array_equal(one, lapform.load_scenario(tmp_path / "default.toml").gains)
    bad = tmp_path / "bad.toml"
    code, _, err = cli(capsys, "design", "paper-six", "-o", bad, "--workers", "0")
    assert code == 2 and "--workers must be between 1 and 4, got 0" in err
    assert cli_module._MAX_WORKERS == gains._bfgs.MAX_WORKERS
    assert cli_module._REGION_RANGE == gains._region.VALUE_RANGE
    assert cli_module._MAX_SLACK == gains._region.MAX_SLACK
    assert not bad.exists() and "Traceback" not in err
    many = tmp_path / "many.toml"
    many.write_text(out.read_text().replace("workers = 1", "workers = 9"))
    code, _, err = cli(capsys, "check", many)
    assert code == 2 and "workers" in err and "Traceback" not in err
