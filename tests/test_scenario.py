"""Scenario files: built-ins, schema validation, error messages that name file and key."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lapform import ScenarioError, builtin_scenarios, load_scenario

GOOD = """
name = "square"
leaders = [0, 1]
[formation]
points = [[0, 0], [1, 0], [1, 1], [0, 1]]
[graph]
position = [[0, 2], [1, 2], [0, 3], [2, 3]]
[initial]
positions = ["0", "1", "1+1j", "2j"]
[motion]
leader_velocity = [0.5, 0.5]
duration = 12
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtins_listed_and_loadable():
    names = builtin_scenarios()
    assert set(names) >= {"paper-five", "paper-six"}
    for name in names:
        s = load_scenario(name)
        assert s.name == name and s.source == name


def test_paper_six_contents():
    s = load_scenario("paper-six")
    assert s.n == 6 and s.leaders == (0, 1)
    np.testing.assert_array_equal(s.formation.points, [0, 4, -1, -1 - 5j, -5 - 7j, 3 - 8j])
    np.testing.assert_array_equal(s.gains, [1, 1, -4j, -2, -2j, 1])
    assert s.position_laplacian[2, 1] == -4j and s.position_laplacian[4, 5] == -0.8 + 0.4j
    # velocity graph defaults to the position graph
    assert sorted(s.velocity_graph.pairs()) == sorted(s.position_graph.pairs())
    assert s.leader_velocity == 0.25 + 0.25j


def test_paper_five_velocity_graph_differs():
    s = load_scenario("paper-five")
    assert sorted(s.velocity_graph.pairs()) != sorted(s.position_graph.pairs())
    assert s.gains[3] == 0.03 - 0.3j


def test_file_scenario(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.n == 4 and s.duration == 12.0 and s.leader_velocity == 0.5 + 0.5j
    assert s.initial_positions[3] == 2j
    assert s.position_laplacian is None and s.gains is None


@pytest.mark.parametrize(
    "edit,key,match",
    [
        (("duration = 12", "duration = 12\nspeed = 3"), "motion.speed", "unknown key"),
        (('name = "square"', 'name = "square"\ncolour = "red"'), "colour", "unknown key"),
        (("duration = 12", 'duration = "long"'), "motion.duration", "must be a number"),
        (("leaders = [0, 1]", "leaders = 0"), "leaders", "must be an array"),
        (("[1, 1], [0, 1]]", "[1, 1], [1, 0]]"), "formation.points", "points 1 and 3 coincide"),
        (("[0, 3], [2, 3]]", "[0, 3], [2, 7]]"), "graph.position", "only 4 agents"),
        (('"1+1j", "2j"]', '"1+1j"]'), "initial.positions", "expected 4 points"),
        (('positions = ["0", "1"', 'positions = ["0", "0"'), "initial.positions", "same point"),
        (("leaders = [0, 1]", "leaders = [0, 0]"), "leaders", "must differ"),
        (("duration = 12", "duration = -1"), "motion.duration", "positive"),
    ],
)
def test_schema_errors_name_the_key(tmp_path, edit, key, match):
    old, new = edit
    assert old in GOOD
    p = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(p)
    assert err.value.key == key
    assert str(p) in str(err.value) and f"[{key}]" in str(err.value)


def test_toml_syntax_error_has_line(tmp_path):
    p = write(tmp_path, GOOD.replace("duration = 12", "duration = = 12"))
    with pytest.raises(ScenarioError, match=r"not valid TOML.*line 12"):
        load_scenario(p)


def test_missing_file_and_name(tmp_path):
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="built-in scenarios are: paper-five, paper-six"):
        load_scenario("paper-seven")


def test_missing_required(tmp_path):
    with pytest.raises(ScenarioError, match="missing required key 'name'"):
        load_scenario(write(tmp_path, GOOD.replace('name = "square"', "")))
    with pytest.raises(ScenarioError, match="position graph"):
        load_scenario(
            write(tmp_path, GOOD.replace("position = [[0, 2], [1, 2], [0, 3], [2, 3]]", ""))
        )


def test_explicit_laplacian_must_match_edges(tmp_path):
    text = GOOD.replace(
        "[initial]",
        'position_laplacian = [["0","0","0","0"],["0","0","0","0"],["-1","-1","2","0"],'
        '["-1","0","-1","2"]]\n[initial]',
    )
    assert load_scenario(write(tmp_path, text)).position_laplacian[3, 0] == -1
    bad = text.replace('["-1","0","-1","2"]', '["0","-1","-1","2"]')
    with pytest.raises(ScenarioError, match="disagree on edge"):
        load_scenario(write(tmp_path, bad))


def test_weights_triples(tmp_path):
    text = GOOD.replace(
        "[initial]",
        'position_weights = [[0, 2, "0.5"], [1, 2, "0.5"], [0, 3, 1], [2, 3, "1j"]]\n[initial]',
    )
    s = load_scenario(write(tmp_path, text))
    assert s.position_laplacian[3, 3] == 1 + 1j and s.position_laplacian[3, 2] == -1j


def test_leader_gain_must_be_one(tmp_path):
    text = GOOD + '\n[gains]\nd = ["2", "1", "1", "1"]\n'
    with pytest.raises(ScenarioError, match="gain of leader 0"):
        load_scenario(write(tmp_path, text))


def test_to_dict_is_json_safe():
    import json

    d = json.loads(json.dumps(load_scenario("paper-five").to_dict()))
    assert d["name"] == "paper-five" and len(d["formation"]) == 5


# ---------------------------------------------------------------- hardening regressions

PAPER_SIX = (resources.files("lapform") / "data" / "paper-six.toml").read_text(encoding="utf-8")


def paper_six(tmp_path, old, new, name="six.toml"):
    """paper-six with one edit, written to a file."""
    assert old in PAPER_SIX, old
    return write(tmp_path, PAPER_SIX.replace(old, new, 1), name)


TWO_ROBOTS = """
name = "pair"
[formation]
points = [[0, 0], [1, 0]]
[graph]
position = []
"""


@pytest.mark.parametrize(
    "old, new, key, match",
    [
        ("leaders = [0, 1]", 'leaders = ["a", "b"]', "leaders", "agent indices"),
        ("leaders = [0, 1]", "leaders = [[0, 1], [2, 3]]", "leaders", "agent indices"),
        (None, None, "formation.points", "at least one follower: give at least 3 points"),
        ("seed = 0", "seed = -1", "gains.seed", "must be >= 0, got -1"),
        (
            "[gains]",
            "[weights]\nmethod = 'socp'\nsparsity = nan\n\n[gains]",
            "weights.sparsity",
            "must be a finite number, got nan",
        ),
        (
            "[38, 0, 42, 22], [38",
            '["38", "0", "42", "22"], [38',
            "navigation.rectangles",
            r"entry 0: x0 must be a number, got '38' \(a str\)",
        ),
        (
            "width = 80.0",
            "width = 1e9",
            "navigation.resolution",
            r"5e\+16 grid cells.*the limit is 1e\+08 cells",
        ),
    ],
    ids=["leader-strings", "leader-nested", "two-robots", "seed", "sparsity", "rect", "huge"],
)
def test_bad_values_exit_2_with_one_line(tmp_path, capsys, old, new, key, match):
    from lapform.cli import main

    if old is None:
        path = write(tmp_path, TWO_ROBOTS)
    else:
        path = paper_six(tmp_path, old, new)
        if key == "navigation.resolution":
            path.write_text(path.read_text().replace("resolution = 0.25", "resolution = 0.001"))
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(path)
    assert err.value.key == key
    assert main(["check", str(path), "--no-exact"]) == 2
    _, errs = capsys.readouterr()
    assert errs.splitlines() == [
        f"lapform: error: {path}: [{key}] " + str(err.value).split("] ", 1)[1]
    ]
    assert "Traceback" not in errs


def test_huge_map_states_the_memory_it_would_need(tmp_path):
    path = paper_six(tmp_path, "width = 80.0", "width = 1e9")
    path.write_text(path.read_text().replace("resolution = 0.25", "resolution = 0.001"))
    with pytest.raises(ScenarioError, match=r"would need about 2.17 EiB of memory") as err:
        load_scenario(path)
    # the resolution the message suggests is accepted
    fits = str(err.value).split("resolution of at least ")[1].split(" m")[0]
    path.write_text(path.read_text().replace("resolution = 0.001", f"resolution = {fits}"))
    assert load_scenario(path).navigation["resolution"] == float(fits)


@pytest.mark.parametrize(
    "old, new, key, match",
    [
        ("leaders = [0, 1]", "leaders = [0.7, 1.9]", "leaders", r"integers 0\.\.5"),
        ("leaders = [0, 1]", "leaders = [0.0, 1.0]", "leaders", "integers"),
        ("leaders = [0, 1]", "leaders = [false, true]", "leaders", "integers"),
        ('points = ["0", "4"', 'points = [true, "4"', "formation.points", "is a boolean"),
        ('points = ["0", "4"', 'points = [[true, 0], "4"', "formation.points", "two real"),
        ("starts = 4", "starts = -3", "gains.starts", "must be >= 0, got -3"),
        ("starts = 4", "starts = 4.0", "gains.starts", "write 4 without the decimal point"),
        ("starts = 4", "starts = 10001", "gains.starts", "must be <= 10000"),
        ("seed = 0", "seed = true", "gains.seed", r"must be an integer, got True \(a bool\)"),
        ("seed = 0", "seed = 0\neffort = 1.5", "gains.effort", "must be an integer"),
        ("time_budget = 5.0", "time_budget = inf", "gains.time_budget", "finite"),
        ("time_budget = 5.0", 'time_budget = "5"', "gains.time_budget", "must be a number"),
        ('d = ["1", "1"', 'd = [true, "1"', "gains.d", "entry 0: True is a boolean"),
        ("position = [[1, 2]", "position = [[true, 2]", "graph.position", "agent indices"),
        ("position = [[1, 2]", "position = [[1.0, 2]", "graph.position", "agent indices"),
        ("position = [[1, 2]", "position = [[1, 2, 3]", "graph.position", r"edge \[j, i\]"),
        ("duration = 30.0", "duration = true", "motion.duration", "must be a number"),
        ("radius = 5.0", "radius = true", "navigation.radius", "must be a number"),
        ("[38, 0, 42, 22]", "[38, false, 42, 22]", "navigation.rectangles", "y0 must be"),
        ("start = [8, 25]", "start = [8, true]", "navigation.start", "two real numbers"),
        (
            '["0", "0", "0", "0", "0", "0"],',
            '["0", "0", "0", "0", "0", false],',
            "graph.position_laplacian",
            r"entry \[0\]\[5\]: False is a boolean",
        ),
    ],
)
def test_no_silent_coercion(tmp_path, old, new, key, match):
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(paper_six(tmp_path, old, new))
    assert err.value.key == key


def test_checked_values_are_canonical(tmp_path):
    s = load_scenario(paper_six(tmp_path, "time_budget = 5.0", "time_budget = 5\nbound = 4"))
    assert s.gain_options == {"seed": 0, "starts": 4, "time_budget": 5.0, "bound": 4.0}
    assert all(type(v) is float for k, v in s.gain_options.items() if k in ("time_budget", "bound"))
    assert type(s.gain_options["seed"]) is int and type(s.duration) is float
    assert type(s.leader_velocity) is complex and type(s.navigation["start"]) is complex


@pytest.mark.parametrize(
    "name",
    [
        "a\x00b\x01\x1f\x7fc",
        'quote " backslash \\ tab \t newline \n return \r',
        "\b\f\x1b[31mred\x1b[0m",
        "naïve 名前 🤖",
    ],
)
def test_control_characters_in_names_round_trip(tmp_path, name):
    import dataclasses
    import tomllib

    from lapform.scenario import scenario_to_toml

    s = dataclasses.replace(load_scenario("paper-six"), name=name, description=name[::-1])
    text = scenario_to_toml(s)
    assert tomllib.loads(text)["name"] == name
    again = load_scenario(write(tmp_path, text))
    assert again.name == name and again.description == name[::-1]


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(name=st.text(), description=st.text())
def test_toml_writer_round_trips_any_text(tmp_path_factory, name, description):
    import dataclasses
    import tomllib

    from lapform.scenario import scenario_to_toml

    s = dataclasses.replace(load_scenario("paper-five"), name=name, description=description)
    text = scenario_to_toml(s)
    data = tomllib.loads(text)
    assert data["name"] == name and data.get("description", "") == description
    path = tmp_path_factory.mktemp("roundtrip") / "s.toml"
    path.write_text(text, encoding="utf-8")
    again = load_scenario(path)
    assert (again.name, again.description) == (name, description)


def test_writer_refuses_a_lone_surrogate():
    import dataclasses

    from lapform import InputError
    from lapform.scenario import scenario_to_toml

    with pytest.raises(InputError, match="surrogate"):
        scenario_to_toml(dataclasses.replace(load_scenario("paper-five"), name="a\ud800"))


def test_builtin_names_never_leave_the_data_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # relative to the package's data folder, this is the project's pyproject.toml
    for name in ("../../pyproject", "../../pyproject.toml", "paper-six/../../../pyproject"):
        with pytest.raises(ScenarioError, match="file not found"):
            load_scenario(name)
    with pytest.raises(ScenarioError, match="no built-in scenario"):
        load_scenario("pyproject")


def test_plain_names_are_built_ins_and_paths_are_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, GOOD, name="team")
    write(tmp_path, GOOD.replace('"square"', '"local"'), name="paper-six")
    # a plain name is only ever a built-in, even when a file of that name exists
    assert load_scenario("paper-six").name == "paper-six"
    with pytest.raises(
        ScenarioError, match=r"no built-in scenario.*give its path \(e\.g\. \./team"
    ):
        load_scenario("team")
    assert load_scenario("./team").name == "square"
    assert load_scenario("./paper-six").name == "local"
    (tmp_path / "folder").mkdir()
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario("folder/")
    with pytest.raises(ScenarioError, match="expected a file path or a built-in"):
        load_scenario(6)


def test_bad_point_names_file_and_key_once(tmp_path):
    path = paper_six(tmp_path, 'points = ["0", "4"', 'points = ["zz", "4"')
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert str(err.value) == (
        f"{path}: [formation.points] entry 0: cannot read 'zz' as a complex number; write "
        f"it as '1-2j' or as an [x, y] pair"
    )


def test_unknown_keys_list_the_known_ones(tmp_path):
    with pytest.raises(ScenarioError, match="allowed in \\[gains\\]: d, method, bound, seed") as e:
        load_scenario(paper_six(tmp_path, "seed = 0", "sead = 0"))
    assert e.value.key == "gains.sead"


def test_a_string_where_a_table_belongs(tmp_path):
    text = PAPER_SIX.replace("[gains]\n", "[gainz]\n").replace(
        'name = "paper-six"', 'gains = "x"\nname = "paper-six"'
    )
    with pytest.raises(ScenarioError, match=r"must be a table .*got 'x' \(a str\)") as err:
        load_scenario(write(tmp_path, text))
    assert err.value.key == "gains"


@pytest.mark.parametrize(
    "old, new, key, match",
    [
        (
            '["0", "-4j", "4+4j", "-4", "0", "0"]',
            '["0", "-4j", "5", "-4", "0", "0"]',
            "graph.position_laplacian",
            r"row 2 of L does not sum to zero: .*L·1 ≠ 0",
        ),
        (
            "[0, 0, 0, 0, 0, 0],\n    [0, -1",
            "[0, 0, 0, 0, 0, 1],\n    [0, -1",
            "graph.velocity_laplacian",
            "row 1 is nonzero, but 1 is a leader",
        ),
        (
            "[0, -1, 2, -1, 0, 0]",
            "[0, -1, 3, -1, 0, 0]",
            "graph.velocity_laplacian",
            r"row 2 of H does not sum to zero: .*H\[2,2\]",
        ),
        ("[gains]", "[weights]\nbound = 2.0\n\n[gains]", "weights.bound", "method = 'socp'"),
        ("min_radius = 2.6", "min_radius = 6", "navigation.min_radius", "exceeds radius"),
        ("robot_radius = 0.2", "robot_radius = 3", "navigation.robot_radius", "not below"),
        ("width = 80.0", 'map = "room.txt"\nwidth = 80.0', "navigation.map", "not both"),
    ],
)
def test_content_checked_at_load(tmp_path, old, new, key, match):
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(paper_six(tmp_path, old, new))
    assert err.value.key == key


def test_starts_limit_is_shared_with_the_api(tmp_path):
    from lapform import InputError, design_gains
    from lapform.gains._design import MAX_STARTS

    s = load_scenario(paper_six(tmp_path, "starts = 4", f"starts = {MAX_STARTS}"))
    assert s.gain_options["starts"] == MAX_STARTS
    with pytest.raises(ScenarioError, match=f"must be <= {MAX_STARTS}"):
        load_scenario(paper_six(tmp_path, "starts = 4", f"starts = {MAX_STARTS + 1}"))
    with pytest.raises(InputError, match=f"starts must be <= {MAX_STARTS}"):
        design_gains(s.position_laplacian, starts=MAX_STARTS + 1)


def test_map_path_survives_writing_elsewhere(tmp_path):
    from lapform.scenario import scenario_to_toml

    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "room.txt").write_text("......\n......\n", encoding="utf-8")
    text = GOOD + (
        '\n[navigation]\nmap = "maps/room.txt"\nstart = [1, 1]\ngoal = [5, 1]\nradius = 1.0\n'
        "min_radius = 0.5\nspeed = 1.0\nrobot_radius = 0.1\n"
    )
    s = load_scenario(write(tmp_path, text))
    assert s.navigation["map"] == str((tmp_path / "maps" / "room.txt").absolute())
    (tmp_path / "out").mkdir()
    again = load_scenario(write(tmp_path / "out", scenario_to_toml(s)))
    assert again.navigation == s.navigation
    (tmp_path / "maps" / "room.txt").unlink()
    with pytest.raises(ScenarioError, match=r"\[navigation\.map\] the map file 'maps/room.txt' "):
        load_scenario(tmp_path / "s.toml")


# ---------------------------------------------------------------- [robot]

#: A unicycle robot with every kind of limit, as a [robot] table.
ROBOT = """
[robot]
sample_period = 0.033
max_speed = 0.2
lookahead = 0.05
radius = 0.055
clearance = 0.02
max_acceleration = 1.5
max_turn_rate = 4.0
max_angular_acceleration = 40
arena = [-1.6, -1.0, 1.6, 1.0]
"""


def test_robot_table_round_trip(tmp_path):
    from lapform import Robot
    from lapform.scenario import scenario_to_toml

    s = load_scenario(write(tmp_path, GOOD + ROBOT))
    assert isinstance(s.robot, Robot)
    assert s.robot == Robot(
        0.033,
        0.2,
        lookahead=0.05,
        radius=0.055,
        clearance=0.02,
        max_acceleration=1.5,
        max_turn_rate=4.0,
        max_angular_acceleration=40.0,
        arena=(-1.6, -1.0, 1.6, 1.0),
    )
    assert s.robot.kinematics == "unicycle" and s.robot.delay == 0.033
    assert s.to_dict()["robot"] == s.robot.to_dict()
    (tmp_path / "out").mkdir()
    again = load_scenario(write(tmp_path / "out", scenario_to_toml(s)))
    assert again.robot == s.robot
    assert load_scenario(write(tmp_path, GOOD, "plain.toml")).robot is None


def test_robot_table_has_exactly_the_robot_keys():
    from lapform.robot import ROBOT_KEYS
    from lapform.scenario import _SCHEMA

    assert tuple(_SCHEMA["robot"]) == ROBOT_KEYS


@pytest.mark.parametrize(
    ("old", "new", "key", "match"),
    [
        ("max_speed = 0.2", "max_speed = 0.2\nwheel_base = 0.1", "robot.wheel_base", "unknown key"),
        ("max_speed = 0.2\n", "", "robot.max_speed", "missing required key"),
        ("radius = 0.055", 'radius = "big"', "robot.radius", "must be a number"),
        ("max_speed = 0.2", "max_speed = 0", "robot.max_speed", "must be a positive number"),
        ("lookahead = 0.05", 'kinematics = "car"', "robot.kinematics", "one of point, unicycle"),
        # contradictory limits name the limit and a value that works
        (
            "max_turn_rate = 4.0",
            "max_turn_rate = 2.0\npoint_speed = 0.2",
            "robot.point_speed",
            r"lookahead·max_turn_rate = 0.05 m x 2 rad/s .* allows at most 0.1 m/s; set "
            r"point_speed <= 0.1",
        ),
        (
            "lookahead = 0.05",
            'lookahead = 0.05\nkinematics = "point"',
            "robot.lookahead",
            "lookahead is for unicycles, but kinematics = 'point'",
        ),
        ("arena = [-1.6, -1.0, 1.6, 1.0]", "arena = [0, 0, 0.1, 2]", "robot.arena", "no room"),
    ],
)
def test_robot_table_errors_name_the_file_and_the_key(tmp_path, old, new, key, match):
    assert old in ROBOT
    path = write(tmp_path, GOOD + ROBOT.replace(old, new))
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(path)
    assert err.value.key == key and err.value.source == str(path)
    assert str(err.value).startswith(f"{path}: [{key}] ")


def test_navigation_takes_the_body_radius_from_the_robot(tmp_path):
    nav = (
        "\n[navigation]\nwidth = 10.0\nheight = 10.0\nstart = [2, 5]\ngoal = [8, 5]\n"
        "radius = 2.0\nmin_radius = 1.0\nspeed = 0.1\n"
    )
    with pytest.raises(ScenarioError, match="missing required key") as err:
        load_scenario(write(tmp_path, GOOD + nav))
    assert err.value.key == "navigation.robot_radius"
    s = load_scenario(write(tmp_path, GOOD + nav + ROBOT))
    assert "robot_radius" not in s.navigation and s.robot.radius == 0.055
    big = ROBOT.replace("radius = 0.055", "radius = 1.2").replace("arena", "# arena")
    with pytest.raises(ScenarioError, match="not below min_radius") as err:
        load_scenario(write(tmp_path, GOOD + nav + big))
    assert err.value.key == "robot.radius"
