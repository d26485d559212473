"""The lapform command, run as a user would (subprocess): output and exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "lapform", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


SQUARE = """
name = "square"
[formation]
points = [[0, 0], [1, 0], [1, 1], [0, 1]]
[graph]
position = [[0, 2], [1, 2], [0, 3], [2, 3]]
"""


def test_demo_prints_check_and_weights():
    r = run("demo")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "two-rooted: yes, from leaders 0 and 1" in out
    assert "follower 4: 0 -> 4   |   1 -> 5 -> 4" in out
    assert "given Laplacian (scenario)" in out and "designed weights (least-norm)" in out
    assert out.count("proven exactly") == 2
    assert "verdict: VERIFIED" in out


def test_scenarios_lists_builtins():
    r = run("scenarios")
    assert r.returncode == 0 and "paper-five" in r.stdout and "paper-six" in r.stdout


def test_check_json(tmp_path):
    p = tmp_path / "square.toml"
    p.write_text(SQUARE)
    r = run("check", str(p), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["ok"] is True and data["two_rooted"]["ok"] is True
    assert data["weights"]["designed"]["exact"]["ok"] is True


@pytest.mark.parametrize(
    "text,match",
    [
        (None, "file not found"),
        (SQUARE.replace("name =", "name = ="), "not valid TOML"),
        (SQUARE + "\nspeed = 2\n", "unknown key"),
        (SQUARE.replace('"square"', "3"), "must be a string"),
        (SQUARE.replace("[0, 1]]", "[1, 0]]"), "coincide"),
    ],
)
def test_bad_input_exits_2_without_traceback(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    if text is not None:
        p.write_text(text)
    r = run("check", str(p))
    assert r.returncode == 2
    assert match in r.stderr and "Traceback" not in r.stderr
    assert r.stdout == ""


def test_not_two_rooted_exits_1(tmp_path):
    p = tmp_path / "cut.toml"
    p.write_text(SQUARE.replace("[0, 3], [2, 3]", "[2, 3]"))
    r = run("check", str(p))
    assert r.returncode == 1
    assert "agent 3 is cut off when agent 2 is lost" in r.stdout
    assert "verdict: FAILED" in r.stdout and "Traceback" not in r.stderr


def test_help_for_every_command():
    for cmd in ([], ["demo"], ["check"], ["scenarios"]):
        r = run(*cmd, "--help")
        assert r.returncode == 0 and "usage: lapform" in r.stdout
