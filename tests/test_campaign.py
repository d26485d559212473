"""Campaigns: the grid, the table, resuming, Dask and in-process runs, the command."""

from __future__ import annotations

import csv
import json
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest
from conftest import INTERRUPTIBLE

import lapform
from lapform import _campaign
from lapform.exceptions import InputError, ScenarioError

#: 24 small cases: two families, two sizes, every fault, two seeds; some faults leave the
#: team not two-rooted, so the table holds failed verdicts as well as passes.
SPEC = """\
[campaign]
name = "small"
family = ["random", "sparse"]
n = [5, 6]
seeds = 2
faults = ["none", "link", "robot"]
"""


def run(*args, timeout=300, **kw):
    return subprocess.run(
        [sys.executable, "-m", "lapform", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


def rows_of(path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "small.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def reference(spec_file, tmp_path_factory):
    """The campaign run in this process: the table every other run must reproduce."""
    out = tmp_path_factory.mktemp("reference") / "campaign"
    result = lapform.campaign(spec_file, out, in_process=True)
    return result, out


# ---------------------------------------------------------------- the grid and the spec


def test_the_grid_and_its_ids(spec_file):
    spec = lapform.load_campaign(spec_file)
    cases = spec.cases()
    assert len(cases) == 2 * 2 * 3 * 2 and len({c.id for c in cases}) == len(cases)
    assert cases[0].id == "random-n5-b10-none-s0" and cases[-1].id == "sparse-n6-b10-robot-s1"
    # the region and the bound appear in the id when they are set
    spec = lapform.CampaignSpec.from_dict(
        {"campaign": {"n": 8, "seeds": [3], "bound": [4, 2.5], "delay": 0.05}}
    )
    assert [c.id for c in spec.cases()] == [
        "random-n8-b4-tau0.05-none-s3",
        "random-n8-b2.5-tau0.05-none-s3",
    ]
    assert spec.name == "campaign" and spec.gains["effort"] == 400 and spec.gains["starts"] == 2


def test_the_team_does_not_depend_on_the_fault_bound_or_region():
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": 7, "seeds": 1}})
    settings = spec.settings()
    first = _campaign._team(settings, _campaign.Case("a", "random", 7, 0, "none", 10.0, 0.0, 0.0))
    other = _campaign._team(settings, _campaign.Case("b", "random", 7, 0, "link", 3.0, 0.1, 0.0))
    assert all((x == y).all() for x, y in zip(first[:3], other[:3], strict=True))
    assert first[3] == other[3]
    # another seed, another team
    third = _campaign._team(settings, _campaign.Case("c", "random", 7, 1, "none", 10.0, 0.0, 0.0))
    assert not (first[1] == third[1]).all()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[campaign]\nn = [8, 2]\n", "[campaign.n] entry 1 must be >= 3, got 2"),
        ("[campaign]\nn = [8]\nfoo = 1\n", "[campaign.foo] unknown key; allowed in [campaign]"),
        ("[campaign]\nn = 8\nfaults = ['lost']\n", "[campaign.faults] entry 0 must be one of"),
        ("[campaign]\nn = [3]\nfaults = ['robot']\n", "must be >= 4 with the robot fault"),
        ("[campaign]\nn = 8\nseeds = 0\n", "[campaign.seeds] must be >= 1, got 0"),
        ("[campaign]\nn = 8\nseeds = 2.0\n", "[campaign.seeds] must be an integer"),
        ("[campaign]\nn = [8, 8]\n", "[campaign.n] lists 8 twice"),
        ("[campaign]\nn = 8\nbound = -1\n", "[campaign.bound] must be a positive number"),
        ("[campaign]\nn = 8\ndelay = -0.1\n", "[campaign.delay] must be >= 0"),
        ("[campaign]\nn = 8\nfamily = []\n", "[campaign.family] must not be an empty list"),
        (
            "[campaign]\nn = 8\nfamily = ['grid']\n",
            "[campaign.family] entry 0 must be one of random, sparse, dense, chain; got 'grid'",
        ),
        ("[campaign]\nseeds = 2\n", "[campaign.n] missing"),
        ("[gains]\nstarts = -1\n[campaign]\nn = 8\n", "[gains.starts] must be >= 0"),
        ("[gains]\nbogus = 1\n[campaign]\nn = 8\n", "[gains.bogus] unknown key"),
        ("[campaign]\nn = 8\n[simulation]\nsamples = 1\n", "[simulation.samples] must be >= 2"),
        ("[campaign]\nn = 8\n[results]\n", "[results] unknown key; allowed top-level tables"),
        ("n = 8\n", "[n] unknown key"),
        ("[campaign\n", "not valid TOML"),
        ("[gains]\nseed = 1\n", "[gains.seed] unknown key"),
        (
            "[campaign]\nn = 8\nseeds = 1000\nfamily = ['random', 'sparse', 'dense', 'chain']\n"
            "bound = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\ndelay = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]\n"
            "sample_period = [0, 1, 2, 3]\nfaults = ['none', 'link', 'robot']\n",
            "the grid has 4800000 cases",
        ),
    ],
)
def test_a_bad_spec_is_named(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        lapform.load_campaign(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


@pytest.mark.parametrize("path", [None, 3, ["spec.toml"]])
def test_a_spec_path_that_is_not_a_path_is_named(path):
    with pytest.raises(lapform.InputError, match=r"needs a spec file path .* got "):
        lapform.load_campaign(path)


# ---------------------------------------------------------------- the table


def test_the_table_records_every_verdict(reference):
    result, out = reference
    table = rows_of(out / "results.csv")
    assert table[0] == list(_campaign.NAMES)
    assert [r[0] for r in table[1:]] == [c.id for c in result.spec.cases()]
    rows = result.rows
    assert len(rows) == 24 and result.ran == 24 and result.resumed == 0 and not result.errors
    for r in rows:
        assert r["cause"] in ("", *_campaign.CAUSES) and r["ok"] is (r["cause"] == "")
        if r["fault"] == "none":  # both families are two-rooted as built
            assert r["two_rooted"] and r["stable"] and r["ok"] and r["margin"] > 0
            assert r["robots"] == r["n"] and r["fault_detail"] == ""
            assert r["final_error"] <= 0.01 * r["initial_error"]
        if r["fault"] == "robot":
            assert r["robots"] == r["n"] - 1 and r["fault_detail"].startswith("robot ")
        if r["fault"] == "link":
            assert r["fault_detail"].startswith("edge ") and r["robots"] == r["n"]
        if not r["two_rooted"]:
            assert r["cause"] == "not two-rooted" and r["witness_node"] is not None
            assert r["stable"] is None and ("cut off" in r["reason"] or "reached" in r["reason"])
    # a sparse team (two in-edges per follower) never survives a lost link
    assert not any(
        r["two_rooted"] for r in rows if r["family"] == "sparse" and r["fault"] == "link"
    )
    assert (out / "campaign.json").is_file()


def test_the_summary_page_is_self_contained(reference):
    result, out = reference
    html = (out / "summary.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 3
    assert "http" not in html.split("<body>")[1] and "<h1>Campaign: small</h1>" in html
    assert "Failure causes" in html and "not two-rooted" in html
    data = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert data["cases"] == 24 and data["ok"] == result.ok and data["errors"] == 0
    assert sum(g["cases"] for g in data["groups"]) == 24
    assert data["causes"] == {"not two-rooted": 24 - result.ok}
    assert "passed every check" in result.summary()


def test_a_local_cluster_gives_the_same_table(reference, spec_file, tmp_path):
    _, ref = reference
    result = lapform.campaign(spec_file, tmp_path / "dask", workers=2)
    assert result.where == "local cluster" and result.workers == 2 and result.ran == 24
    assert (tmp_path / "dask" / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()


def test_a_rerun_resumes_and_adds_no_row(reference, spec_file, tmp_path):
    _, ref = reference
    out = tmp_path / "resume"
    shutil.copytree(ref, out)
    lines = (ref / "results.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    # 20 finished cases and an interrupted write: a partial 21st line
    (out / "results.csv").write_text("".join(lines[:21]) + lines[21][:17], encoding="utf-8")
    result = lapform.campaign(spec_file, out, in_process=True)
    assert result.resumed == 20 and result.ran == 4
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    summary = (out / "summary.json").read_text(encoding="utf-8")
    assert json.loads(summary)["ran"] == 4 and json.loads(summary)["resumed"] == 20
    again = lapform.campaign(spec_file, out, in_process=True)
    assert again.ran == 0 and again.resumed == 24
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    # nothing ran: the summary of the run that finished the grid stays
    assert (out / "summary.json").read_text(encoding="utf-8") == summary


def test_duplicate_and_unreadable_lines_are_dropped(reference, spec_file, tmp_path):
    _, ref = reference
    out = tmp_path / "dup"
    shutil.copytree(ref, out)
    lines = (ref / "results.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    (out / "results.csv").write_text(
        "".join(lines) + lines[3] + "garbage,line\n" + lines[5], encoding="utf-8"
    )
    result = lapform.campaign(spec_file, out, in_process=True)
    assert result.ran == 0
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()


def test_a_bigger_grid_runs_only_the_new_cases(reference, tmp_path):
    _, ref = reference
    out = tmp_path / "grow"
    shutil.copytree(ref, out)
    spec = lapform.CampaignSpec.from_dict(
        {"campaign": {"family": ["random"], "n": [5, 7], "seeds": 2, "faults": ["none"]}}
    )
    result = lapform.campaign(spec, out, in_process=True)
    assert result.resumed == 2 and result.ran == 2 and len(result.rows) == 4
    table = {r[0]: r for r in rows_of(out / "results.csv")[1:]}
    old = {r[0]: r for r in rows_of(ref / "results.csv")[1:]}
    assert len(table) == 26 and all(table[k] == v for k, v in old.items())


def test_a_folder_of_other_settings_is_refused(reference, tmp_path):
    _, ref = reference
    out = tmp_path / "other"
    shutil.copytree(ref, out)
    before = (out / "results.csv").read_bytes()
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": 5}, "gains": {"effort": 100}})
    with pytest.raises(InputError, match="holds a campaign with other settings"):
        lapform.campaign(spec, out, in_process=True)
    assert (out / "results.csv").read_bytes() == before


def test_a_table_without_its_settings_is_refused(reference, spec_file, tmp_path):
    _, ref = reference
    out = tmp_path / "bare"
    out.mkdir()
    shutil.copy(ref / "results.csv", out / "results.csv")
    with pytest.raises(InputError, match=r"campaign\.json is missing"):
        lapform.campaign(spec_file, out, in_process=True)
    (out / "results.csv").write_text("case,family\n")
    with pytest.raises(InputError, match="its columns are not those"):
        lapform.campaign(spec_file, out, in_process=True)


def test_a_case_that_raises_is_recorded_and_the_campaign_goes_on(monkeypatch, tmp_path):
    def boom(n, rng):
        raise RuntimeError(f"no team of {n}\nrobots today")

    monkeypatch.setitem(_campaign.FAMILIES, "boom", (boom, "raises"))
    spec = {"campaign": {"family": ["boom", "random"], "n": [5], "seeds": 1}}
    result = lapform.campaign(spec, tmp_path / "c", in_process=True)
    bad, good = result.rows
    assert bad["case"] == "boom-n5-b10-none-s0" and bad["cause"] == "error" and not bad["ok"]
    assert bad["error"] == "RuntimeError: no team of 5 robots today"  # one line in the table
    assert good["ok"] and result.errors == [bad]
    assert (
        "RuntimeError: no team of 5 robots today" in (tmp_path / "c" / "summary.html").read_text()
    )


def test_options_are_checked(spec_file, tmp_path):
    with pytest.raises(InputError, match="give one of"):
        lapform.campaign(spec_file, tmp_path, workers=2, in_process=True)
    with pytest.raises(InputError, match="workers must be >= 1"):
        lapform.campaign(spec_file, tmp_path, workers=0)
    with pytest.raises(InputError, match="not a scheduler address"):
        lapform.campaign(spec_file, tmp_path, scheduler="no address")
    from lapform.cli import _ADDRESS

    assert _ADDRESS.pattern == _campaign.ADDRESS.pattern  # the command checks it alike
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the command


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_case_reproduces_its_row(reference, spec_file):
    result, _ = reference
    for row in (result.rows[4], next(r for r in result.rows if not r["ok"])):
        r = run("campaign", str(spec_file), "--case", row["case"], "--json")
        assert r.returncode == (0 if row["ok"] else 1), r.stderr
        assert json.loads(r.stdout) == row
    r = run("campaign", str(spec_file), "--case", result.rows[4]["case"])
    assert r.stdout.startswith(f"case {result.rows[4]['case']}: passes every check")


def test_the_command_runs_a_campaign(spec_file, tmp_path):
    small = tmp_path / "two.toml"
    small.write_text("[campaign]\nn = 5\nseeds = 2\nfaults = ['none', 'link']\n")
    r = run("campaign", str(small), "-o", str(tmp_path / "out"), "--in-process")
    assert r.returncode == 0, r.stderr
    assert "campaign two: 4 cases (4 run now, 0 already in the table)" in r.stdout
    assert "4/4 cases" in r.stderr and "Traceback" not in r.stderr
    assert {p.name for p in (tmp_path / "out").iterdir()} == {
        "results.csv",
        "campaign.json",
        "summary.html",
        "summary.json",
    }


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["{bad}", "-o", "{out}"], "[campaign.n] entry 1 must be >= 3, got 2"),
        (["{missing}", "-o", "{out}"], "campaign spec not found"),
        (["{spec}", "-o", "{out}", "--workers", "0"], "--workers must be between 1 and 1024"),
        (["{spec}", "-o", "{out}", "--scheduler", "nowhere"], "not a scheduler address"),
        (["{spec}", "-o", "{out}", "--timeout", "nan"], "--timeout must be positive"),
        (["{spec}"], "-o DIR is required"),
        (["{spec}", "--case", "random-n5-b10-none-s9"], "no case 'random-n5-b10-none-s9'"),
        (["{spec}", "--case", "random-n5-b10-none-s0", "-o", "{out}"], "drop -o"),
        (["{spec}", "-o", "{file}"], "exists and is not a folder"),
    ],
)
def test_bad_input_is_exit_2_and_writes_nothing(spec_file, tmp_path, argv, message):
    (tmp_path / "bad.toml").write_text("[campaign]\nn = [8, 2]\n")
    (tmp_path / "file").write_text("")
    paths = {
        "{bad}": str(tmp_path / "bad.toml"),
        "{missing}": str(tmp_path / "missing.toml"),
        "{spec}": str(spec_file),
        "{out}": str(tmp_path / "out"),
        "{file}": str(tmp_path / "file"),
    }
    r = run("campaign", *(paths.get(a, a) for a in argv))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("lapform: error: ") and len(r.stderr.splitlines()) == 1
    assert message in r.stderr
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_exit_2_and_writes_nothing(spec_file, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.perf_counter()
    r = run(
        "campaign",
        str(spec_file),
        "-o",
        str(tmp_path / "out"),
        "--scheduler",
        address,
        "--timeout",
        "1",
    )
    assert r.returncode == 2 and time.perf_counter() - t0 < 60
    assert r.stderr.startswith(f"lapform: error: --scheduler {address}: cannot reach a Dask")
    assert len(r.stderr.splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_ctrl_c_keeps_every_finished_case_and_a_rerun_completes(reference, spec_file, tmp_path):
    _, ref = reference
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lapform",
            "campaign",
            str(spec_file),
            "-o",
            str(out),
            "--in-process",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **INTERRUPTIBLE,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # interrupt once a few cases are in the table
        table = out / "results.csv"
        if table.is_file() and table.read_text(encoding="utf-8").count("\n") >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.endswith("lapform: interrupted\n") and "Traceback" not in err
    kept = rows_of(out / "results.csv")
    reference_rows = {r[0]: r for r in rows_of(ref / "results.csv")[1:]}
    assert 3 <= len(kept) - 1 < 24 and kept[0] == list(_campaign.NAMES)
    assert all(reference_rows[r[0]] == r for r in kept[1:])  # whole rows, as the reference
    r = run("campaign", str(spec_file), "-o", str(out), "--in-process")
    assert r.returncode == 0, r.stderr
    assert f"({24 - len(kept) + 1} run now, {len(kept) - 1} already in the table)" in r.stdout
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()


@pytest.mark.slow
def test_a_running_scheduler_gives_the_same_table(reference, spec_file, tmp_path):
    _, ref = reference
    info = tmp_path / "scheduler.json"
    common = ["--no-dashboard"]
    scheduler = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--scheduler-file",
            str(info),
            "--idle-timeout",
            "300",
            *common,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not info.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_worker",
                "--scheduler-file",
                str(info),
                "--nworkers",
                "2",
                "--nthreads",
                "1",
                "--death-timeout",
                "60",
                *common,
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        r = run(
            "campaign",
            str(spec_file),
            "-o",
            str(tmp_path / "out"),
            "--scheduler",
            address,
            "--timeout",
            "60",
        )
        assert r.returncode == 0, r.stderr
        assert f"(scheduler {address}, 2 workers)" in r.stdout
        assert (tmp_path / "out" / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
