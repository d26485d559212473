"""``lapform deploy``: controller files that load back, the sample period checked first, and
no files for a run that does not converge."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import lapform


def run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "lapform", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    out = tmp_path_factory.mktemp("deploy") / "team"
    r = run("deploy", "paper-six", "-o", str(out), "--dt", "0.01", "--max-speed", "3")
    return r, out


def test_deploy_writes_one_file_per_robot(deployed):
    r, out = deployed
    assert r.returncode == 0, r.stderr
    assert "sample period 0.01 s (largest stable 0.02295 s)" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == [f"robot_{i}.json" for i in range(6)] + [
        "team.json"
    ]
    robot = json.loads((out / "robot_3.json").read_text())
    lap = lapform.load_scenario("paper-six").position_laplacian
    # robot 3 holds exactly its in-neighbours in the position graph and their weights
    cols = [j for j in range(6) if j != 3 and lap[3, j] != 0]
    assert robot["neighbours"] == cols
    np.testing.assert_array_equal(
        [complex(*w) for w in robot["weights"]], -np.asarray(lap[3, cols], dtype=complex)
    )
    assert robot["dt"] == 0.01 and robot["max_speed"] == 3.0 and robot["role"] == "follower"


def test_deployed_files_give_the_designed_commands(deployed):
    _, out = deployed
    s = lapform.load_scenario("paper-six")
    loaded = lapform.Controller.load(out)
    direct = lapform.Controller(
        lapform.design(s), dt=0.01, max_speed=3.0, leader_velocity=s.leader_velocity
    )
    p = s.initial_positions.copy()
    for _ in range(50):
        u1, u2 = loaded.step(p), direct.step(p)
        # the files store every number at full precision; the loaded Laplacian's diagonal
        # is rebuilt as the sum of the weights, so agreement is to roundoff
        np.testing.assert_allclose(u1, u2, rtol=0, atol=1e-12 * np.abs(u2).max())
        p = p + 0.01 * u2


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--dt", "0.05"], "largest stable sample period 0.02295 s"),
        (["--dt", "0"], "--dt must be positive"),
        (["--dt", "nan"], "--dt must be positive"),
        (["--max-speed", "-1"], "--max-speed must be positive"),
        (["--max-turn-rate", "2"], "give --lookahead too"),
        (["--safety-distance", "0.3"], "needs --max-speed"),
        # the paper's start has robots 1 and 3 0.3 m apart
        (["--dt", "0.01", "--max-speed", "2", "--safety-distance", "0.5"], "robots 1 and 3"),
    ],
)
def test_bad_deployments_exit_2_and_write_nothing(tmp_path, args, match):
    out = tmp_path / "team"
    r = run("deploy", "paper-six", "-o", str(out), *args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert match in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_deploy_runs_the_period_the_gains_were_designed_for(tmp_path):
    # a design for a 30 Hz loop is deployed at 0.033 s, not at half its largest period
    team = tmp_path / "robots.toml"
    r = run("design", "paper-six", "-o", str(team), "--sample-period", "0.033")
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("deploy", str(team), "-o", str(tmp_path / "team"))
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads((tmp_path / "team" / "team.json").read_text())
    assert data["dt"] == 0.033 and data["max_sample_period"] > 0.033


def test_a_deployment_that_does_not_converge_fails_and_writes_nothing(tmp_path):
    # at 0.1 m/s the governor holds the paper's leaders while D2's followers crawl: after
    # 4 x the scenario's 30 s and 30 s to settle the formation is metres off; that is no
    # verified deployment
    out = tmp_path / "team"
    r = run("deploy", "paper-six", "-o", str(out), "--max-speed", "0.1")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "verdict: FAILS VERIFICATION" in r.stdout and "VERIFIED\n" not in r.stdout
    assert "the deployed run from the scenario's [initial] positions is 'frozen governor'" in (
        r.stdout
    )
    # what to change: more time, not a lower speed limit; the real robot
    assert "a lower --max-speed only slows it further" in r.stdout
    assert "longer [motion] duration" in r.stdout and "--robot FILE" in r.stdout
    assert "no controller files were written" in r.stdout and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_deploy_needs_initial_positions(tmp_path):
    from conftest import SQUARE_TEAM

    team = tmp_path / "square.toml"
    team.write_text(SQUARE_TEAM.replace('[initial]\npositions = ["0", "1.5", "2+1j", "-1j"]', ""))
    r = run("deploy", str(team), "-o", str(tmp_path / "team"))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "[initial] positions are needed" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["square.toml"]
