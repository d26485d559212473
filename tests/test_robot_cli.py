"""``--robot FILE`` on the commands, and ``lapform deploy``'s verdict on its own run.

The commands run in-process (:func:`lapform.cli.main`), as in test_cli_hardening.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import re

import numpy as np
import pytest

import lapform
from lapform.cli import main

#: A point robot the paper's D2 runs on: 100 Hz, 3 m/s, 100 m/s² (and by default a delay
#: of one period and a few millimetres of position noise).
FAST = """
[robot]
sample_period = 0.01
max_speed = 3.0
max_acceleration = 100.0
radius = 0.06
"""

#: A laboratory unicycle: 30 Hz, 0.2 m/s, driven through a point 5 cm ahead.
SLOW = """
[robot]
sample_period = 0.033
max_speed = 0.2
lookahead = 0.05
"""


def cli(*argv) -> tuple[int, str, str]:
    """``lapform ARGV`` in-process: (exit code, stdout, stderr); argparse's exit included."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 2
    return code, out.getvalue(), err.getvalue()


def robot_file(folder, text: str, name: str = "robot.toml"):
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot-deploy")
    robot = robot_file(folder, FAST)
    out = folder / "team"
    return cli("deploy", "paper-six", "--robot", robot, "-o", out), robot, out


def test_deploy_with_a_robot_writes_its_controller(deployed):
    (code, out, err), robot_path, folder = deployed
    assert code == 0, out + err
    robot = lapform.load_robot(robot_path)
    assert f"robot (--robot {robot_path})" in out and "point robots" in out
    # the gains are designed for the robot (its region), not the scenario's D2
    assert "note: deployment region from the robot: " in out
    assert re.search(
        r"sample period 0.01 s \(largest stable [0-9.]+ s\), delay 0.01 s, speed limit 3 m/s, "
        r"acceleration limit 100 m/s²",
        out,
    )
    assert "verdict of the run: converged" in out and "verdict: VERIFIED" in out
    assert sorted(p.name for p in folder.iterdir()) == [f"robot_{i}.json" for i in range(6)] + [
        "team.json"
    ]
    team = json.loads((folder / "team.json").read_text())
    assert team["robot"] == robot.to_dict() and team["dt"] == 0.01 and team["max_speed"] == 3.0


def test_the_deployed_files_run_as_a_robot_loop_would(deployed):
    _, robot_path, folder = deployed
    robot = lapform.load_robot(robot_path)
    s = lapform.load_scenario("paper-six")
    ctl = lapform.Controller.load(folder)
    assert ctl.robot == robot and ctl.dt == robot.sample_period and ctl.delay == robot.delay
    assert ctl.safety is not None and ctl.safety.safety_distance >= robot.safety_distance
    # the same design built in memory gives the same commands as the files
    sysm = ctl.system
    same = lapform.FormationSystem(sysm.L, sysm.d, sysm.H, leaders=sysm.leaders)
    direct = lapform.Controller(same, robot=robot, leader_velocity=s.leader_velocity)
    z = s.initial_positions.copy()
    heading = np.zeros(6)
    sent = np.zeros(6, dtype=complex)  # the command acting now: a period late
    for _ in range(300):
        poses = np.vstack([z.real, z.imag, heading])  # (3, n), as robot simulators give
        u = ctl.step(poses)
        assert u.shape == (2, 6) and np.all(np.isfinite(u))
        np.testing.assert_allclose(u, direct.step(poses), rtol=0, atol=1e-9)
        cmd = u[0] + 1j * u[1]
        assert np.abs(cmd).max() <= robot.max_speed * (1 + 1e-9)
        change = np.abs(cmd - sent).max() / robot.sample_period
        assert change <= robot.max_acceleration * (1 + 1e-6)
        z, sent = z + robot.sample_period * sent, cmd


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (None, "robot file not found"),
        ("[robot\nsample_period = 0.01", "not valid TOML"),
        (FAST + "wheel_base = 0.1\n", "unknown key 'wheel_base'"),
        (SLOW + "max_turn_rate = 2.0\npoint_speed = 0.2\n", "point_speed = 0.2 m/s is more"),
        (SLOW.replace("max_speed = 0.2", "max_speed = -1"), "max_speed must be a positive"),
    ],
    ids=["missing", "not-toml", "unknown-key", "contradictory", "negative"],
)
def test_a_bad_robot_file_exits_2_naming_it_and_writes_nothing(tmp_path, text, match):
    path = tmp_path / "robot.toml"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    before = sorted(tmp_path.iterdir())
    for command in (["deploy", "-o", tmp_path / "team"], ["design", "-o", tmp_path / "t.toml"]):
        code, out, err = cli(command[0], "paper-six", *command[1:], "--robot", path)
        assert code == 2, out + err
        assert err.startswith(f"lapform: error: {path}: ") and match in err
        assert "Traceback" not in err and len(err.splitlines()) == 1
        assert sorted(tmp_path.iterdir()) == before
    if text is not None and "point_speed" in text:
        # the limit it breaks and a value that works
        assert "lookahead·max_turn_rate = 0.05 m x 2 rad/s" in err and "point_speed <= 0.1" in err


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--dt", "0.02"], "--dt 0.02 contradicts the robot's sample_period = 0.01 s"),
        (["--max-speed", "4"], "max_speed = 3 m/s allows at most 3 m/s; give --max-speed <= 3"),
        (["--lookahead", "0.1"], "--lookahead is for unicycles, but the robot"),
        (["--safety-distance", "0.1"], "below the robot's safety distance 0.15 m"),
    ],
)
def test_deploy_flags_that_contradict_the_robot_exit_2(tmp_path, flags, match):
    robot = robot_file(tmp_path, FAST)
    code, out, err = cli("deploy", "paper-six", "--robot", robot, "-o", tmp_path / "team", *flags)
    assert code == 2, out + err
    assert match in err and str(robot) in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml"]


def test_deploy_designs_the_gains_for_the_robot(tmp_path):
    # the paper's D2 needs h < 0.023 s and a delay under 0.0115 s: a 30 Hz robot cannot
    # run it, so deploy designs gains for the robot, runs them and writes the controllers
    robot = robot_file(tmp_path, SLOW)
    code, out, err = cli("deploy", "paper-six", "--robot", robot, "-o", tmp_path / "team")
    assert code == 0, out + err
    assert "note: deployment region from the robot: " in out and "verdict: VERIFIED" in out
    assert "verdict of the run: converged" in out
    ctl = lapform.Controller.load(tmp_path / "team")
    assert ctl.robot == lapform.load_robot(robot) and ctl.dt == 0.033


def test_design_for_a_robot_writes_it_into_the_scenario(tmp_path):
    robot = robot_file(tmp_path, SLOW)
    team = tmp_path / "team.toml"
    code, out, err = cli("design", "paper-six", "--robot", robot, "-o", team)
    assert code == 0, out + err
    assert "note: deployment region from the robot: " in out and "h = 0.033 s" in out
    designed = lapform.load_scenario(team)
    assert designed.robot == lapform.load_robot(robot)
    # the file's own [robot] is the region certify checks the designed gains against
    code, out, err = cli("certify", team)
    assert code == 0, out + err
    assert "robot (the scenario's [robot])" in out and "verdict: VERIFIED" in out


def test_navigate_with_a_robot_slower_than_the_cruise_speed_exits_2(tmp_path):
    robot = robot_file(tmp_path, SLOW)
    code, out, err = cli("navigate", "paper-six", "--robot", robot, "-o", tmp_path / "nav")
    assert code == 2, out + err
    assert "[navigation.speed] 1 m/s is not below the robot's point speed 0.2 m/s" in err
    assert not (tmp_path / "nav").exists()


def test_navigate_takes_what_it_is_not_given_from_the_robot():
    from lapform.navigation import navigate
    from lapform.planning import GridMap

    system = lapform.design("paper-five")
    room = GridMap.from_shapes(20.0, 20.0, resolution=0.5)
    common = {"radius": 4.0, "min_radius": 3.0, "speed": 0.5}
    with pytest.raises(lapform.InputError, match=r"must exceed robot_radius \(3.5 m\)"):
        big = lapform.Robot(0.01, 1, radius=3.5)
        navigate(system, room, 10 + 10j, 12 + 10j, **common, robot=big)
    with pytest.raises(lapform.InputError, match="robot_radius is required"):
        navigate(system, room, 10 + 10j, 12 + 10j, **common)
    # the robot's point speed is the deployed loop's speed limit, unless given
    slow = lapform.Robot(0.01, 0.4, radius=0.1)
    with pytest.raises(lapform.InputError, match=r"max_speed \(0.4 m/s\) must exceed the cruise"):
        navigate(system, room, 10 + 10j, 12 + 10j, **common, safety=True, robot=slow)


def test_deploy_into_an_arena_the_scenario_does_not_fit_exits_2(tmp_path):
    # paper-six's [initial] positions span about 3 m x 6 m; the robot declares a
    # 3.2 m x 2 m box: refused before any run, naming a robot outside it
    robot = robot_file(
        tmp_path,
        "sample_period = 0.033\nmax_speed = 0.2\nlookahead = 0.05\narena = [0, 0, 3.2, 2.0]\n",
    )
    code, out, err = cli("deploy", "paper-six", "--robot", robot, "-o", tmp_path / "team")
    assert code == 2, out + err
    assert "starts at (1, 3.3), outside the arena [0.0, 0.0, 3.2, 2.0]" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml"]
