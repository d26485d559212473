"""One way to build a team's closed loop: build_system, design() and analyse() agree."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import lapform
from lapform import build_system
from lapform.exceptions import GraphConditionError, InputError, NotTwoRootedError
from lapform.pipeline import analyse

QUICK = {"run_simulation": False, "run_navigation": False, "exact": False}
#: A deterministic, instant gain design (no random starts, no time cap involved).
BALLANTINE = {"method": "ballantine"}


def same_system(a, b) -> None:
    assert np.array_equal(a.L, b.L)
    assert np.array_equal(a.d, b.d)
    assert np.array_equal(a.H, b.H)
    assert a.leaders == b.leaders
    assert type(a.laplacian) is type(b.laplacian)
    assert a.laplacian.method == b.laplacian.method


def designed_weights(s):
    return lapform.design_weights(s.position_graph, s.formation, leaders=s.leaders)


def with_laplacian(s, matrix):
    """The scenario with ``matrix`` as its explicit position Laplacian."""
    return dataclasses.replace(s, position_laplacian=np.asarray(matrix))


def row_scaled(s, factor):
    """The least-norm L with follower 2's row scaled: the same kernel, other weights."""
    mat = designed_weights(s).dense().copy()
    mat[2] *= factor
    return with_laplacian(s, mat)


def test_the_builtin_scenarios_are_the_paper_ones():
    assert {"paper-five", "paper-six"} <= set(lapform.builtin_scenarios())


@pytest.mark.parametrize("name", sorted(lapform.builtin_scenarios()))
def test_design_and_analyse_build_the_same_system(name):
    s = lapform.load_scenario(name)
    built = build_system(s)
    analysis = analyse(s, run_gain_design=False, **QUICK)
    same_system(lapform.design(s), built.system)
    same_system(analysis.system, built.system)
    # the paper's scenarios give L, d and H: the system is theirs, not a design
    assert built.laplacian is not built.designed
    assert built.gain_design is None
    assert np.array_equal(built.gains, s.gains)
    assert np.array_equal(built.velocity_laplacian, s.velocity_laplacian)
    # (the diagonal is rebuilt as the row's weight sum, so it may differ by rounding)
    np.testing.assert_allclose(built.system.L, s.position_laplacian, rtol=0, atol=1e-12)


def test_design_and_analyse_agree_on_designed_pieces():
    # no explicit L, d or H: everything is designed, and both paths design the same
    s = dataclasses.replace(
        lapform.load_scenario("paper-five"),
        position_laplacian=None,
        velocity_laplacian=None,
        gains=None,
        gain_options=BALLANTINE,
    )
    built = build_system(s)
    analysis = analyse(s, **QUICK)
    same_system(lapform.design(s), built.system)
    same_system(analysis.system, built.system)
    assert built.laplacian is built.designed
    assert built.gain_design is not None
    assert np.array_equal(built.gains, built.gain_design.d)
    assert built.system.gain_design is built.gain_design
    assert np.array_equal(analysis.gains.d, built.gains)


def test_a_laplacian_equal_to_the_design_is_replaced_by_the_design():
    s = lapform.load_scenario("paper-six")
    same = row_scaled(s, 1 + 1e-14)  # within 1e-12 relative of the least-norm design
    built = build_system(same)
    assert built.laplacian is built.designed
    assert built.system.laplacian is built.designed
    assert built.laplacian.method == "least-norm"
    assert any("least-norm design" in note for note in built.notes)
    analysis = analyse(same, run_gain_design=False, **QUICK)
    assert analysis.laplacian is analysis.designed
    assert analysis.notes == built.notes
    assert "given" not in analysis.checks
    same_system(analysis.system, built.system)
    assert lapform.design(same).laplacian.method == "least-norm"


def test_a_perturbed_laplacian_is_kept():
    s = lapform.load_scenario("paper-six")
    other = row_scaled(s, 1 + 1e-9)  # the same kernel, weights 1e-9 away from the design
    built = build_system(other)
    assert built.laplacian is not built.designed
    assert built.laplacian.method != "least-norm"
    np.testing.assert_allclose(built.system.L, other.position_laplacian, rtol=0, atol=1e-12)
    assert not built.notes
    analysis = analyse(other, run_gain_design=False, **QUICK)
    assert analysis.laplacian is not analysis.designed
    assert "given" in analysis.checks
    same_system(analysis.system, built.system)


def test_gains_designed_beside_the_scenarios_are_bounded_by_them():
    s = dataclasses.replace(lapform.load_scenario("paper-six"), gain_options=BALLANTINE)
    largest = float(np.abs(s.gains).max())  # |−4j| = 4, below the default bound 10
    assert largest < 10
    built = build_system(s, design_gains=True)
    assert built.gain_design.bound == largest
    assert np.abs(built.gain_design.d).max() <= largest * (1 + 1e-9)
    # the system still runs the scenario's gains; the design is there to compare
    assert np.array_equal(built.gains, s.gains)
    assert analyse(s, **QUICK).gains.bound == largest


def test_an_explicit_bound_wins_over_the_given_gains():
    s = dataclasses.replace(
        lapform.load_scenario("paper-six"), gain_options={**BALLANTINE, "bound": 6.0}
    )
    assert build_system(s, design_gains=True).gain_design.bound == 6.0
    assert analyse(s, **QUICK).gains.bound == 6.0


def test_without_given_gains_the_bound_is_the_default():
    s = dataclasses.replace(lapform.load_scenario("paper-six"), gains=None, gain_options=BALLANTINE)
    assert build_system(s).gain_design.bound == 10.0


def test_design_gains_false_needs_the_scenarios_gains():
    s = lapform.load_scenario("paper-six")
    assert build_system(s, design_gains=False).gain_design is None
    with pytest.raises(InputError, match="gives no gains"):
        build_system(dataclasses.replace(s, gains=None), design_gains=False)


# robot 3 hears robot 2 alone: losing 2 cuts it off from both leaders
BROKEN = """
name = "broken"
leaders = [0, 1]
[formation]
points = ["0", "1", "0.5+1j", "1j"]
[graph]
position = [[0, 2], [1, 2], [2, 3]]
"""


def test_a_graph_that_is_not_two_rooted_raises_and_is_recorded(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(BROKEN, encoding="utf-8")
    with pytest.raises(NotTwoRootedError):
        build_system(str(path))
    with pytest.raises(NotTwoRootedError):
        lapform.design(str(path))
    analysis = analyse(str(path), **QUICK)
    assert not analysis.ok and analysis.system is None
    assert "not two-rooted" in analysis.failures[0]


def test_a_velocity_graph_that_misses_a_follower_raises_and_is_recorded():
    s = lapform.load_scenario("paper-five")
    # follower 4 hears nobody in the velocity graph
    s = dataclasses.replace(
        s,
        velocity_laplacian=None,
        velocity_graph=lapform.as_edge_list([(1, 2), (0, 3), (1, 3)], n=5),
    )
    with pytest.raises(GraphConditionError, match="velocity graph"):
        build_system(s)
    analysis = analyse(s, run_gain_design=False, **QUICK)
    assert analysis.system is None
    assert analysis.failures[-1].startswith("velocity graph:")


def test_the_build_is_frozen():
    built = build_system("paper-five")
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.system = None
