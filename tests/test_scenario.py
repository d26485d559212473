"""Scenario files: built-ins, schema validation, error messages that name file and key."""

from __future__ import annotations

import numpy as np
import pytest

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
