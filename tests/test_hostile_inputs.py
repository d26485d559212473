"""Hostile inputs of a second bad-input campaign: each class refused with an InputError
that names the real cause (or, at the CLI, exit 2 with one line), never a bare
exception, a silently ignored argument or a misleading message."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import lapform
from lapform import Controller, InputError, Robot


@pytest.fixture(scope="module")
def paper():
    s = lapform.load_scenario("paper-six")
    return s, lapform.design(s)


@pytest.fixture(scope="module")
def team_folder(paper, tmp_path_factory):
    folder = tmp_path_factory.mktemp("saved") / "team"
    Controller(paper[1], dt=0.01, max_speed=1.0).save(folder)
    return folder


# ------------------------------------------------------------------- the robot


@pytest.mark.parametrize(
    ("field", "value", "unit"),
    [
        ("radius", 1e308, "m"),
        ("position_noise", 1e308, "m"),
        ("sample_period", 1e-320, "s"),
        ("sample_period", 1e308, "s"),
        ("max_speed", 1e-320, "m/s"),
        ("max_speed", 10**20, "m/s"),
        ("max_turn_rate", 1e-320, "rad/s"),
        ("lookahead", 1e300, "m"),
    ],
)
def test_robot_fields_outside_their_range_are_refused_by_name(field, value, unit):
    kw = {"sample_period": 0.01, "max_speed": 1.0, field: value}
    if field in ("lookahead", "max_turn_rate"):
        kw["kinematics"] = "unicycle"
    with pytest.raises(InputError, match=rf"^{field} = .* {unit} is outside"):
        Robot(**kw)


def test_robot_arena_as_text_and_load_robot_of_no_path_are_refused():
    with pytest.raises(InputError, match=r"arena must be \[x_min"):
        Robot(0.01, 1.0, arena="0 0 5 5")
    for bad in (None, 3):
        with pytest.raises(InputError, match="needs the path of a robot file"):
            lapform.load_robot(bad)


# -------------------------------------------------------------- files on disk


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_not_read_as_a_robot_file(tmp_path):
    fifo = tmp_path / "robot.toml"
    os.mkfifo(fifo)
    code = (
        "import lapform, sys\n"
        "try:\n    lapform.load_robot(sys.argv[1])\n"
        "except lapform.InputError as e:\n    print(e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert "not a regular file" in out.stdout, out


def test_a_scenario_with_a_byte_order_mark_loads(tmp_path):
    from importlib import resources

    text = (resources.files("lapform") / "data" / "paper-six.toml").read_text(encoding="utf-8")
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeff".encode() + text.encode())
    assert lapform.load_scenario(path).n == 6


# ----------------------------------------------------------------- the controller


@pytest.mark.parametrize("kind", ["bytes", "dict", "set", "masked"])
def test_step_refuses_positions_without_an_order_or_with_holes(paper, kind):
    s, system = paper
    p = np.asarray(s.initial_positions)
    bad = {
        "bytes": b"123456",
        "dict": dict(enumerate(p)),
        "set": set(p.tolist()),
        "masked": np.ma.masked_array(p, mask=[0, 0, 1, 0, 0, 0]),
    }[kind]
    with pytest.raises(InputError, match=r"^positions: "):
        Controller(system, dt=0.01, max_speed=1.0).step(bad)


def test_controller_arguments_that_would_be_ignored_or_overflow(paper):
    s, system = paper
    p = s.initial_positions
    ctl = Controller(system, dt=0.01, max_speed=1.0)
    with pytest.raises(InputError, match="per_robot must be True or False"):
        ctl.step(p, per_robot="false")
    with pytest.raises(InputError, match="max_duration caps a run that waits"):
        ctl.run(p, duration=1.0, max_duration=0.5)
    with pytest.raises(InputError, match=r"^settle = 1e\+12 s"):
        ctl.run(p, duration=1.0, settle=1e12)
    with pytest.raises(InputError, match="leader_path or leader_velocity, not both"):
        Controller(system, dt=0.01, leader_velocity=100, leader_path=lambda g: (0, 4))
    with pytest.raises(InputError, match="max_speed must be <="):
        Controller(system, dt=0.01, max_speed=1e308)
    # a large but finite limit never overflows the commands
    with np.errstate(all="raise"):
        u = Controller(system, dt=0.01, max_speed=1e150).step(p)
    assert np.all(np.isfinite(u))


def _edited(team_folder, tmp_path, text: str):
    folder = tmp_path / "team"
    shutil.copytree(team_folder, folder)
    (folder / "team.json").write_text(text, encoding="utf-8")
    return folder


def test_team_files_that_are_not_one_unambiguous_object(team_folder, tmp_path):
    good = (team_folder / "team.json").read_text(encoding="utf-8")
    cases = {
        "a list": ("[]", r"team\.json: holds a JSON list"),
        "a repeated key": (
            good.replace('"governor"', '"governor": false, "governor"', 1),
            r"team\.json: the key 'governor' appears twice",
        ),
        "deep nesting": ("[" * 100_000 + "]" * 100_000, r"team\.json: nested too deeply"),
    }
    for k, (text, message) in enumerate(cases.values()):
        with pytest.raises(InputError, match=message):
            Controller.load(_edited(team_folder, tmp_path / str(k), text))


@pytest.mark.parametrize(("key", "value"), [("max_speed", -1), ("leader_gain", -5)])
def test_an_invalid_team_value_is_named_in_team_json(team_folder, tmp_path, key, value):
    doc = json.loads((team_folder / "team.json").read_text(encoding="utf-8"))
    doc[key] = value
    folder = _edited(team_folder, tmp_path, json.dumps(doc))
    with pytest.raises(InputError, match=rf"team\.json: {key} must be a positive number"):
        Controller.load(folder)


# ------------------------------------------------------------------ scenarios


def _paper_text() -> str:
    from importlib import resources

    return (resources.files("lapform") / "data" / "paper-six.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        (
            'leader_velocity = "0.25+0.25j"',
            "leader_velocity = [1e300, 1e300]",
            "motion.leader_velocity",
        ),
        ("width = 80.0", "width = 1e308", "navigation.width"),
        ("speed = 1.0", "speed = 1e308", "navigation.speed"),
        ("radius = 5.0", "radius = 1e300", "navigation.radius"),
        ("safety = true", "safety = false", "navigation.clearance"),
        ("[gains]", "[gains]\nbound = 1e308", "gains.bound"),
        ("[gains]", "[gains]\nslack = 1000", "gains.slack"),
    ],
)
def test_scenario_values_outside_what_their_stage_accepts_name_the_key(tmp_path, old, new, key):
    text = _paper_text()
    assert old in text
    path = tmp_path / "s.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(lapform.ScenarioError, match=rf"\[{key}\]"):
        lapform.load_scenario(path)


def test_a_shape_too_small_for_floats_and_negative_velocity_weights(tmp_path):
    tiny = (
        'name = "t"\n[formation]\npoints = [[0, 0], [1e-300, 0], [0.5e-300, 1e-300], '
        "[0, 1e-300]]\n[graph]\nposition = [[0, 2], [1, 2], [0, 3], [1, 3], [2, 3]]\n"
    )
    (tmp_path / "tiny.toml").write_text(tiny, encoding="utf-8")
    with pytest.raises(lapform.ScenarioError, match=r"\[formation\.points\] the shape spans"):
        lapform.load_scenario(tmp_path / "tiny.toml")
    weights = tiny.replace("0.5e-300", "0.5").replace("1e-300", "1") + (
        "velocity_weights = [[0, 2, -1], [1, 2, 1], [0, 3, 1], [1, 3, 1], [2, 3, 1]]\n"
    )
    (tmp_path / "vw.toml").write_text(weights, encoding="utf-8")
    with pytest.raises(lapform.ScenarioError, match="velocity weights must be positive"):
        lapform.load_scenario(tmp_path / "vw.toml")


def test_maps_arenas_and_tiny_values_are_refused_before_any_work(paper):
    with pytest.raises(InputError, match="grid cells"):
        lapform.GridMap.from_shapes(1e6, 1e6, resolution=0.01)
    with pytest.raises(InputError, match="inf grid cells"):
        lapform.GridMap.from_shapes(5, 5, resolution=1e-300)
    with pytest.raises(InputError, match="arena must be >="):
        lapform.fit_to_arena([0, 1, 1j], (-1e308, -1e308, 1e308, 1e308), safety_distance=0.1)
    with pytest.raises(InputError, match=r"relative_error = .* is below 1e-12"):
        lapform.certify(paper[1], relative_error=1e-320)
    with pytest.raises(InputError, match="lookahead must be >= 1e-06"):
        lapform.Unicycle(1e-320)


def test_navigate_refuses_a_resolution_without_a_map(capsys):
    from lapform.cli import main

    assert main(["navigate", "paper-six", "--resolution", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("lapform: error:") == 1 and "--resolution is the cell size of --map" in err


def test_a_rectangle_outside_the_map_and_a_controller_period_too_slow_or_too_fast(tmp_path, paper):
    text = _paper_text().replace("rectangles = [", "rectangles = [\n  [1038, 0, 1042, 22],", 1)
    (tmp_path / "r.toml").write_text(text, encoding="utf-8")
    with pytest.raises(lapform.ScenarioError, match="lies wholly outside the 80 m x 50 m map"):
        lapform.load_scenario(tmp_path / "r.toml")
    with pytest.raises(InputError, match=r"dt = .* s is below 1e-06 s"):
        Controller(paper[1], dt=1e-320)
    from lapform.navigation import navigate_scenario

    s = lapform.load_scenario("paper-six")
    options = {**s.navigation, "control_period": 10.0}
    with pytest.raises(InputError, match=r"^control_period = 10 s is at or above"):
        navigate_scenario(paper[1], options)
