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
    monkeypatch.setattr(_campaign, "ISOLATE", False)  # the helper would not know boom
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


# ---------------------------------------------------------------- bounded cases


def _old_team(settings, case):
    """The team as the unbounded retry loop of table format 1 drew it (small n only)."""
    import math

    import numpy as np

    seq = np.random.SeedSequence(
        settings["seed"], spawn_key=(_campaign._code(case.family), case.n, case.seed)
    )
    rng = np.random.default_rng(seq)
    edges = _campaign.FAMILIES[case.family][0](case.n, rng)
    side = 2.0 * math.sqrt(case.n)
    while True:
        shape = rng.uniform(-side, side, case.n) + 1j * rng.uniform(-side, side, case.n)
        gaps = np.abs(shape[:, None] - shape[None, :]) + np.eye(case.n) * 1e9
        if gaps.min() >= 0.5:
            break
    positions = rng.uniform(-2 * side, 2 * side, case.n) + 1j * rng.uniform(
        -2 * side, 2 * side, case.n
    )
    return edges, shape, positions, int(rng.integers(0, 2**31))


def test_small_teams_are_drawn_as_before():
    spec = lapform.CampaignSpec.from_dict(
        {"campaign": {"family": ["random", "sparse"], "n": [5, 12, 40], "seeds": 3}}
    )
    for case in spec.cases():
        new, old = _campaign._team(spec.settings(), case), _old_team(spec.settings(), case)
        assert (
            all((a == b).all() for a, b in zip(new[:3], old[:3], strict=True)) and new[3] == old[3]
        )


def test_the_largest_shape_is_placed_in_bounded_work(monkeypatch):
    import numpy as np
    from scipy.spatial.distance import pdist

    calls = []
    real = _campaign._too_close
    monkeypatch.setattr(_campaign, "_too_close", lambda z: calls.append(1) or real(z))
    n = _campaign.MAX_N
    for seed in range(3):
        calls.clear()
        t0 = time.perf_counter()
        shape = _campaign._shape(np.random.default_rng(seed), n, 2.0 * n**0.5)
        # every draw failed (about 25 close pairs each), then a few rounds mend the last
        assert _campaign.SHAPE_TRIES < len(calls) <= _campaign.SHAPE_TRIES + 10
        assert time.perf_counter() - t0 < 30  # 0.1 s unloaded; the old loop never ended
        assert shape.size == n and pdist(np.column_stack([shape.real, shape.imag])).min() >= 0.5


def test_a_shape_that_cannot_be_placed_is_a_recorded_error(monkeypatch):
    monkeypatch.setattr(_campaign, "SHAPE_TRIES", 1)
    monkeypatch.setattr(_campaign, "SHAPE_ROUNDS", 0)
    spec = lapform.CampaignSpec.from_dict({"campaign": {"family": ["sparse"], "n": [1000]}})
    row = spec.run_case("sparse-n1000-b10-none-s0")
    assert row["cause"] == "error" and not row["ok"] and row["two_rooted"] is None
    assert "points closer than 0.5 m after 1 draws and 0 rounds" in row["error"]


def test_the_largest_sparse_case_finishes_within_its_budget():
    budget = 60.0
    spec = lapform.CampaignSpec.from_dict(
        {"campaign": {"family": ["sparse"], "n": [1000]}, "gains": {"time_budget": budget}}
    )
    t0 = time.perf_counter()
    row = spec.run_case("sparse-n1000-b10-none-s0")
    took = time.perf_counter() - t0
    assert took < 1.1 * budget  # about 3 s on 2 cores; the shape's loop never ended before
    assert row["two_rooted"] and row["weights_ok"] and row["stable"] and not row["time_capped"]
    assert row["cause"] in ("", "no convergence") and row["sim_duration"] > 0


def test_above_the_whole_loop_size_the_table_holds_certify_numbers():
    from lapform import _build
    from lapform._certify import WHOLE_LOOP_MAX
    from lapform.gains import design_gains

    n = WHOLE_LOOP_MAX + 5
    spec = lapform.CampaignSpec.from_dict({"campaign": {"family": ["sparse"], "n": [n]}})
    case = spec.cases()[0]
    edges, shape, _, seed = _campaign._team(spec.settings(), case)
    scenario = _campaign._scenario(spec.settings(), case, edges, shape, seed)
    lap, _, _ = _build._weights(scenario)
    gains = design_gains(lap, **_build._gain_options(scenario))
    system = _build._system(scenario, lap, gains, _build._velocity(scenario))
    cert = lapform.certify(system)
    assert _campaign._certificate(system) == {
        "stable": cert.stable,
        "formation_margin": cert.formation_margin,
        "velocity_margin": cert.velocity_margin,
        "decay_rate": cert.decay_rate,
        "delay_margin": cert.delay_margin,
        "max_sample_period": cert.max_sample_period,
    }


def test_a_case_out_of_time_is_recorded_with_the_stage_it_missed(monkeypatch):
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": [6]}, "gains": {"time_budget": 1e-9}})
    row = spec.run_case("random-n6-b10-none-s0")
    assert row["cause"] == "time budget" and not row["ok"] and row["robots"] == 6
    assert "time budget of 1e-09 s (gains.time_budget) ran out" in row["reason"]
    assert "before the two-rootedness check" in row["reason"] and row["two_rooted"] is None

    # the design gets what is left less the share kept for the later stages; one that
    # comes back late leaves its columns, and the certificate is not run
    clock = [0.0]
    monkeypatch.setattr(_campaign._Clock, "elapsed", lambda self: clock[0])
    given = []
    real = lapform.gains.design_gains

    def late(lap, **options):
        given.append(options["time_budget"])
        clock[0] = 150.0
        return real(lap, **options)

    monkeypatch.setattr(lapform.gains, "design_gains", late)
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": [6]}})  # budget 120 s
    row = spec.run_case("random-n6-b10-none-s0")
    assert given == [pytest.approx(120.0 * (1 - _campaign.AFTER_DESIGN_SHARE))]
    assert row["cause"] == "time budget" and "after 150 s, before the certificate" in row["reason"]
    assert row["margin"] > 0 and row["stable"] is None and row["sim_duration"] is None


def _helper(script: str) -> list[str]:
    """A stand-in helper process: ready, then ``script`` once it has read a case."""
    return [
        sys.executable,
        "-c",
        "import json, os, sys, time\n"
        "print(json.dumps({'ready': True}), flush=True)\n"
        "sys.stdin.readline()\n" + script,
    ]


def test_a_case_past_its_budget_is_stopped_in_its_stage():
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": [6]}, "gains": {"time_budget": 1}})
    case = spec.cases()[0]
    row = _campaign._case_row(case)
    row.update(robots=6, two_rooted=True, weights_ok=True)
    cells = [_campaign._text(row[name]) for name in _campaign.NAMES]
    stage = json.dumps({"stage": "the gain design", "cells": cells})
    # a design that never returns: the helper is killed half a second past the budget
    helper = _campaign._CaseProcess(_helper(f"print({stage!r}, flush=True)\ntime.sleep(60)"))
    t0 = time.perf_counter()
    got = _campaign._typed(helper.run(spec.settings(), case))
    assert time.perf_counter() - t0 < 1.5 + 5 and not helper.alive()
    assert got["cause"] == "time budget" and not got["ok"] and got["two_rooted"]
    assert "budget of 1 s (gains.time_budget) ran out during the gain design" in got["reason"]
    assert got["margin"] is None
    # a helper that dies in a stage: the case is an error naming the stage
    helper = _campaign._CaseProcess(_helper(f"print({stage!r}, flush=True)\nos._exit(3)"))
    got = _campaign._typed(helper.run(spec.settings(), case))
    assert got["cause"] == "error" and got["two_rooted"] and not helper.alive()
    assert got["error"] == "the case's helper process ended during the gain design: exit code 3"


def test_campaign_cases_run_in_a_helper_and_give_its_row(reference):
    result, _ = reference
    assert not _campaign._no_helpers  # the reference ran in this process's helper
    assert getattr(_campaign._helpers, "process", None) is not None
    assert result.spec.run_case(result.rows[7]["case"]) == result.rows[7]


# ---------------------------------------------------------------- the output folder


def _snapshot(folder) -> dict:
    """Every entry of a folder: a link's target, a folder's mark, a file's bytes."""
    out = {}
    for p in sorted(folder.iterdir()):
        if p.is_symlink():
            out[p.name] = ("link", str(p.readlink()))
        elif p.is_dir():
            out[p.name] = ("folder", _snapshot(p))
        else:
            out[p.name] = ("file", p.read_bytes())
    return out


def _no_case(monkeypatch):
    def refuse(*args):
        raise AssertionError("a case ran in a refused folder")

    monkeypatch.setattr(_campaign, "_run_case", refuse)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: (d / "results.csv").write_bytes(b"one line of junk"), "its columns are not"),
        (lambda d: (d / "results.csv").write_bytes(b"junk\n"), "its columns are not"),
        (lambda d: (d / "results.csv").write_bytes(bytes(range(256))), "its columns are not"),
        (lambda d: (d / "results.csv").write_bytes(b""), "campaign.json is missing"),
        (
            lambda d: (
                (d.parent / "precious.txt").write_bytes(b"precious"),
                (d / "results.csv").symlink_to(d.parent / "precious.txt"),
            ),
            "results.csv: is a symbolic link, not the file",
        ),
        (lambda d: (d / "notes.txt").write_text("mine"), "holds 'notes.txt', which this"),
        (lambda d: (d / "campaign.json").write_text("[]"), "not a lapform campaign record"),
        (lambda d: (d / "summary.json").write_text("{}"), "not a lapform campaign summary"),
        (lambda d: (d / "summary.html").write_text("<html>"), "not a lapform campaign summary"),
        (lambda d: (d / "summary.html").mkdir(), "summary.html: is a folder, not the file"),
        (lambda d: (d / "summary.json").mkdir(), "summary.json: is a folder, not the file"),
        (lambda d: (d / "campaign.json").mkdir(), "campaign.json: is a folder, not the file"),
    ],
)
def test_a_folder_holding_foreign_files_is_refused_untouched(monkeypatch, tmp_path, make, message):
    out = tmp_path / "out"
    out.mkdir()
    make(out)
    before, beside = _snapshot(out), _snapshot(tmp_path)
    _no_case(monkeypatch)
    with pytest.raises(InputError, match=r"move (it|them) away|restore it") as info:
        lapform.campaign({"campaign": {"n": 5}}, out, in_process=True)
    assert message in str(info.value)
    assert _snapshot(out) == before and _snapshot(tmp_path) == beside


def test_a_table_of_another_format_is_refused(reference, tmp_path):
    _, ref = reference
    out = tmp_path / "old"
    shutil.copytree(ref, out)
    meta = json.loads((out / "campaign.json").read_text())
    meta["settings"]["format"], meta["fingerprint"] = 1, "0123456789abcdef"
    (out / "campaign.json").write_text(json.dumps(meta))
    before = _snapshot(out)
    with pytest.raises(InputError, match="table of format 1, written by another lapform"):
        lapform.campaign(reference[0].spec, out, in_process=True)
    assert _snapshot(out) == before


def test_the_command_refuses_a_foreign_folder_with_exit_2(spec_file, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_bytes(b"\x89PNG\r\n\x1a\x00junk")
    before = _snapshot(out)
    r = run("campaign", str(spec_file), "-o", str(out), "--in-process")
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("lapform: error: ") and len(r.stderr.splitlines()) == 1
    assert "move it away or choose another folder" in r.stderr and "cases" not in r.stderr
    assert _snapshot(out) == before


# ---------------------------------------------------------------- the summaries


@pytest.fixture
def blank_figures(monkeypatch):
    """Summary pages without their figures (rendering them is most of a page's time)."""
    from lapform import _campaign_report

    for name in ("_success_figure", "_margin_figure", "_causes_figure"):
        monkeypatch.setattr(_campaign_report, name, lambda *args: b"")


def test_the_summaries_are_rendered_before_either_is_replaced(reference, tmp_path, monkeypatch):
    from lapform import _campaign_report

    result, ref = reference
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    (out / "summary.json").write_text("{}")
    before = _snapshot(out)

    def interrupted(result):
        raise KeyboardInterrupt

    monkeypatch.setattr(_campaign_report, "summary_html", interrupted)
    moved = type(result)(
        **{
            **{f: getattr(result, f) for f in result.__dataclass_fields__},
            "summary_html": out / "summary.html",
            "summary_json": out / "summary.json",
        }
    )
    with pytest.raises(KeyboardInterrupt):
        _campaign_report.write_summary(moved)
    assert _snapshot(out) == before  # neither written, no temporary file left


def test_ctrl_c_between_the_summaries_waits_for_both(
    reference, tmp_path, monkeypatch, blank_figures
):
    import threading

    from lapform import _campaign_report

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    result, ref = reference
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    (out / "summary.html").unlink()
    (out / "summary.json").unlink()
    real, writes = _campaign._write_atomic, []

    def write(path, text):
        if path.name == "summary.html":
            signal.raise_signal(signal.SIGINT)  # Ctrl-C as the first summary is replaced
        writes.append(path.name)
        real(path, text)

    monkeypatch.setattr(_campaign, "_write_atomic", write)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            lapform.campaign(result.spec, out, in_process=True)
    finally:
        signal.signal(signal.SIGINT, old)
    assert writes == ["results.csv", "summary.html", "summary.json"]
    again = lapform.campaign(result.spec, out, in_process=True)
    assert _campaign_report.summary_is_current(again)


@pytest.mark.parametrize("damage", ["html missing", "json missing", "html stale", "json stale"])
def test_a_missing_or_stale_summary_is_rebuilt_on_resume(
    reference, tmp_path, damage, blank_figures
):
    from lapform import _campaign_report

    result, ref = reference
    out = tmp_path / "s"
    shutil.copytree(ref, out)
    html, data = out / "summary.html", out / "summary.json"
    damaged = html if damage.startswith("html") else data
    if damage.endswith("missing"):
        damaged.unlink()
    elif damage == "html stale":  # a page of another grid: its marker says so
        page = html.read_text(encoding="utf-8")
        html.write_text(page.replace(result.spec.fingerprint + " ", "0" * 16 + " ", 1))
    else:
        old = json.loads(data.read_text(encoding="utf-8"))
        data.write_text(json.dumps({**old, "grid": "0" * 16}), encoding="utf-8")
    left = damaged.read_bytes() if damaged.exists() else None
    again = lapform.campaign(result.spec, out, in_process=True)
    assert again.ran == 0 and _campaign_report.summary_is_current(again)
    assert damaged.is_file() and damaged.read_bytes() != left
    assert json.loads(data.read_text(encoding="utf-8"))["resumed"] == 24
    # current summaries stay as they are
    before = _snapshot(out)
    lapform.campaign(result.spec, out, in_process=True)
    assert _snapshot(out) == before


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
