"""The shared argument checks: integers, numbers, choices, points, leaders, map sizes.

The same helpers serve the scenario loader and the public functions, so a bad value
gives the same :class:`~lapform.InputError` whichever way it comes in.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import lapform
from lapform import InputError, LapformError, design_gains
from lapform._validation import (
    MAX_GRID_CELLS,
    as_choice,
    as_complex_vector,
    as_float,
    as_int,
    as_leaders,
    as_point,
    check_grid_size,
)
from lapform.gains._design import MAX_STARTS


@pytest.fixture(scope="module")
def l2():
    return lapform.load_scenario("paper-six").position_laplacian


class TestInt:
    @pytest.mark.parametrize("value", [3, np.int64(3), np.uint8(3)])
    def test_integers_pass_as_python_int(self, value):
        out = as_int(value, "starts", minimum=0)
        assert out == 3 and type(out) is int

    @pytest.mark.parametrize(
        "value, match",
        [
            (3.0, "must be an integer, got 3.0; write 3 without the decimal point"),
            (0.7, r"must be an integer, got 0.7$"),
            (True, r"must be an integer, got True \(a bool\)"),
            (np.bool_(False), r"must be an integer, got .*False_? \(a bool\)"),
            ("3", r"must be an integer, got '3' \(a str\)"),
            (None, "must be an integer, got None"),
            ([1], "must be an integer"),
        ],
    )
    def test_no_coercion(self, value, match):
        with pytest.raises(InputError, match=match):
            as_int(value, "seed")

    def test_range(self):
        with pytest.raises(InputError, match=r"^seed must be >= 0, got -1$"):
            as_int(-1, "seed", minimum=0)
        with pytest.raises(InputError, match=r"^starts must be <= 10, got 11$"):
            as_int(11, "starts", maximum=10)
        assert as_int(10**400, "seed", minimum=0) == 10**400


class TestFloat:
    @pytest.mark.parametrize("value", [4, 4.0, np.float32(4), np.int16(4)])
    def test_reals_pass_as_python_float(self, value):
        out = as_float(value, "bound", positive=True)
        assert out == 4.0 and type(out) is float

    @pytest.mark.parametrize(
        "value, match",
        [
            ("4", r"^bound must be a number, got '4' \(a str\)$"),
            (True, r"^bound must be a number, got True \(a bool\)$"),
            (1 + 2j, "must be a number"),
            (math.nan, "must be a finite number, got nan"),
            (math.inf, "must be a finite number, got inf"),
            (10**400, "must be a finite number, got inf"),
            (0, "must be a positive number, got 0"),
            (-1.5, "must be a positive number, got -1.5"),
        ],
    )
    def test_rejected(self, value, match):
        with pytest.raises(InputError, match=match):
            as_float(value, "bound", positive=True)

    def test_minimum_maximum_and_infinite(self):
        with pytest.raises(InputError, match=r"^slack must be >= 0, got -0.1$"):
            as_float(-0.1, "slack", minimum=0.0)
        with pytest.raises(InputError, match="must be <= 1"):
            as_float(2, "x", maximum=1)
        assert as_float(math.inf, "t", finite=False) == math.inf
        with pytest.raises(InputError, match="finite"):
            as_float(math.nan, "t", finite=False)


def test_choice():
    assert as_choice("sdp", "method", ("auto", "sdp")) == "sdp"
    with pytest.raises(InputError, match=r"^method must be one of auto, sdp; got 3$"):
        as_choice(3, "method", ("auto", "sdp"))


class TestPoints:
    @pytest.mark.parametrize(
        "value, expected",
        [("1-2j", 1 - 2j), ("1 - 2i", 1 - 2j), ([3, -1], 3 - 1j), (2, 2), (0.5j, 0.5j)],
    )
    def test_forms(self, value, expected):
        assert as_point(value, "start") == expected

    @pytest.mark.parametrize(
        "value, match",
        [
            (True, "is a boolean, not a planar point"),
            ([True, 1], "holds two real numbers"),
            ([[0, 1], [2, 3]], "holds two real numbers"),
            (["1", "2"], "holds two real numbers"),
            ([1, 2, 3], "holds two real numbers"),
            ("zz", "cannot read 'zz' as a complex number"),
            ("nan", "is not finite"),
            ("1e999", "is not finite"),
            ([1, 10**400], "is not finite"),
            (None, "cannot read None as a planar point"),
        ],
    )
    def test_rejected(self, value, match):
        with pytest.raises(InputError, match=match):
            as_point(value, "start")

    def test_vector_names_the_entry(self):
        with pytest.raises(InputError, match=r"^points: entry 1: True is a boolean"):
            as_complex_vector([0, True, 1j], "points")
        with pytest.raises(InputError, match="expected numbers, got dtype bool"):
            as_complex_vector(np.array([True, False, True]), "points")
        np.testing.assert_array_equal(as_complex_vector([[0, 1], "2", 3j]), [1j, 2, 3j])


class TestLeaders:
    @pytest.mark.parametrize("value", [(0, 2), [0, 2], np.array([0, 2])])
    def test_pairs(self, value):
        out = as_leaders(value, 4)
        assert out == (0, 2) and all(type(v) is int for v in out)

    @pytest.mark.parametrize(
        "value, match",
        [
            ([0.7, 1.9], r"integers 0\.\.3.*got \[0.7, 1.9\]"),
            ([0.0, 1.0], "integers"),
            ([True, False], r"integers.*got \[True, False\]"),
            (["a", "b"], "integers"),
            ([[0, 1], [2, 3]], "integers"),
            ("01", "expected two agent indices"),
            (0, "expected two agent indices"),
            ([0], "exactly two"),
            ([0, 0], "must differ"),
            ([0, 9], "agent 9 does not exist"),
            ([-1, 0], "agent -1 does not exist"),
        ],
    )
    def test_rejected(self, value, match):
        with pytest.raises(InputError, match=match):
            as_leaders(value, 4)


class TestGridSize:
    def test_limit_is_inclusive(self):
        side = math.isqrt(MAX_GRID_CELLS)
        check_grid_size(side, side, 1.0, "map")
        with pytest.raises(InputError, match="grid cells"):
            check_grid_size(side + 1, side, 1.0, "map")

    def test_message_gives_size_memory_and_a_resolution_that_fits(self):
        with pytest.raises(InputError) as err:
            check_grid_size(1e9, 50.0, 0.001, "navigation.resolution")
        message = str(err.value)
        assert "5e+16 grid cells" in message and "EiB of memory" in message
        assert "the limit is 1e+08 cells" in message
        fits = float(message.split("resolution of at least ")[1].split(" m")[0])
        check_grid_size(1e9, 50.0, fits, "navigation.resolution")

    @pytest.mark.parametrize("width, height", [(1e9, 50.0), (1e12, 1e-3), (3e4, 3e4), (1e5, 7e3)])
    def test_suggested_resolution_fits(self, width, height):
        with pytest.raises(InputError) as err:
            check_grid_size(width, height, 1e-3, "map")
        fits = float(str(err.value).split("resolution of at least ")[1].split(" m")[0])
        check_grid_size(width, height, fits, "map")


class TestDesignGainsKeywords:
    """design_gains checks its keywords with the same helpers, before any work."""

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"bound": "4"}, r"^bound must be a number, got '4' \(a str\)$"),
            ({"bound": True}, "bound must be a number"),
            ({"bound": math.nan}, "bound must be a finite number"),
            ({"seed": -1}, r"^seed must be >= 0, got -1$"),
            ({"seed": True}, "seed must be an integer"),
            ({"seed": 2.0}, "write 2 without the decimal point"),
            ({"starts": -3}, "starts must be >= 0"),
            ({"starts": MAX_STARTS + 1}, f"starts must be <= {MAX_STARTS}"),
            ({"effort": 1.5}, "effort must be an integer"),
            ({"effort": 0}, "effort must be >= 1"),
            ({"sdp_iterations": -1}, "sdp_iterations must be >= 0"),
            ({"time_budget": "5"}, "time_budget must be a number"),
            ({"time_budget": math.inf}, "time_budget must be a finite number"),
            ({"method": 3}, "method must be one of"),
            ({"solver": np.ones(2)}, r"solver must be a cvxpy solver's name \(a str\), got a 2 "),
            ({"method": "sdp", "solver": "NOSUCH"}, r"installed cvxpy solver .*CLARABEL.*'NOSUCH'"),
            # installed, but takes no semidefinite constraints
            ({"method": "sdp", "solver": "HIGHS"}, r"takes semidefinite constraints .*'HIGHS'"),
        ],
    )
    def test_bad_keyword_is_a_lapform_error(self, l2, kwargs, match):
        with pytest.raises(LapformError, match=match) as err:
            design_gains(l2, **kwargs)
        assert isinstance(err.value, InputError) and isinstance(err.value, ValueError)

    def test_same_message_as_the_helper(self, l2):
        with pytest.raises(InputError) as api:
            design_gains(l2, bound="4")
        with pytest.raises(InputError) as helper:
            as_float("4", "bound", positive=True)
        assert str(api.value) == str(helper.value)


def test_a_solver_name_is_read_without_case(l2):
    g = design_gains(l2, method="sdp", solver="clarabel", bound=4)
    assert g.stats.solver == "CLARABEL" and g.stats.status == "optimal"


@pytest.fixture(scope="module")
def team():
    from types import SimpleNamespace

    sc = lapform.load_scenario("paper-six")
    return SimpleNamespace(
        sc=sc,
        system=lapform.build_system("paper-six").system,
        mat=np.asarray(sc.position_laplacian),
        grid=lapform.GridMap(np.zeros((10, 10), bool), resolution=0.5),
    )


_TWO = np.ones((2, 2))
#: (label, call on the team, message): one public function, one argument of a wrong type
_WRONG_TYPES = [
    (
        "n of as_edge_list",
        lambda t: lapform.check_two_rooted([(0, 2), (1, 2)], n="3"),
        "n must be an integer, got '3'",
    ),
    (
        "n of velocity_laplacian",
        lambda t: lapform.velocity_laplacian([(0, 2), (1, 2)], n=_TWO),
        "n must be an integer, got a 2 x 2 array",
    ),
    (
        "velocity weights",
        lambda t: lapform.velocity_laplacian([(0, 2), (1, 2)], weights="ab"),
        "velocity weights must be positive real numbers",
    ),
    (
        "velocity weights by edge",
        lambda t: lapform.velocity_laplacian([(0, 2), (1, 2)], weights={(0, 2): 1.0, (1, 2): 1j}),
        r"velocity weight on edge \(1, 2\) must be a number, got 1j",
    ),
    (
        "sparse of velocity_laplacian",
        lambda t: lapform.velocity_laplacian([(0, 2), (1, 2)], sparse=_TWO),
        "sparse must be True or False",
    ),
    (
        "sparse of follower_block",
        lambda t: lapform.follower_block(t.mat, sparse=_TWO),
        "sparse must be True or False",
    ),
    (
        "name of follower_block",
        lambda t: lapform.follower_block(t.mat, name=_TWO),
        r"name must be the matrix's name \(a str\)",
    ),
    (
        "method of design_weights",
        lambda t: lapform.design_weights(t.sc.position_graph, t.sc.formation, method=_TWO),
        "method must be one of least-norm",
    ),
    (
        "sparsity of design_weights",
        lambda t: lapform.design_weights(
            t.sc.position_graph, t.sc.formation, method="socp", sparsity=_TWO
        ),
        "sparsity must be a number",
    ),
    (
        "check of design_weights",
        lambda t: lapform.design_weights(t.sc.position_graph, t.sc.formation, check=_TWO),
        "check must be True or False",
    ),
    (
        "design_gains of build_system",
        lambda t: lapform.build_system("paper-six", design_gains=_TWO),
        "design_gains must be True or False",
    ),
    (
        "timepts of simulate",
        lambda t: lapform.simulate(t.system, t.sc.initial_positions, timepts="0 1"),
        r"timepts must be at least two finite, strictly increasing times, got '0 1'",
    ),
    (
        "leader_velocity of simulate",
        lambda t: lapform.simulate(
            t.system, t.sc.initial_positions, timepts=[0, 1], leader_velocity="fast"
        ),
        r"leader_velocity: expected a number or a pair, got 'fast'",
    ),
    (
        "schedule times of simulate",
        lambda t: lapform.simulate(
            t.system, t.sc.initial_positions, timepts=[0, 1], leader_velocity=(["a"], [1j])
        ),
        "leader_velocity: schedule times must be numbers",
    ),
    (
        "method of simulate",
        lambda t: lapform.simulate(t.system, t.sc.initial_positions, timepts=[0, 1], method=_TWO),
        "method must be one of auto, zoh, taylor, solve_ivp",
    ),
    (
        "connectivity of plan_path",
        lambda t: lapform.plan_path(t.grid, 0.5 + 0.5j, 4 + 4j, radius=0.2, connectivity=_TWO),
        "connectivity must be 4 or 8, got a 2 x 2 array",
    ),
    (
        "connectivity True",
        lambda t: lapform.plan_path(t.grid, 0.5 + 0.5j, 4 + 4j, radius=0.2, connectivity=True),
        "connectivity must be 4 or 8, got True",
    ),
    (
        "heuristic of plan_path",
        lambda t: lapform.plan_path(t.grid, 0.5 + 0.5j, 4 + 4j, radius=0.2, heuristic=["octile"]),
        "heuristic must be one of euclidean, manhattan, octile",
    ),
    (
        "method of plan_path",
        lambda t: lapform.plan_path(t.grid, 0.5 + 0.5j, 4 + 4j, radius=0.2, method=_TWO),
        "method must be one of auto",
    ),
    (
        "governor of Controller",
        lambda t: lapform.Controller(t.system, dt=0.01, governor=_TWO),
        "governor must be True or False",
    ),
    (
        "grid_map of SafetyFilter",
        lambda t: lapform.SafetyFilter(safety_distance=0.3, max_speed=1.0, grid_map=_TWO),
        "grid_map must be a GridMap",
    ),
]


@pytest.mark.parametrize(
    ("call", "match"), [c[1:] for c in _WRONG_TYPES], ids=[c[0] for c in _WRONG_TYPES]
)
def test_a_wrong_type_is_named_by_every_public_function(team, call, match):
    with pytest.raises(InputError, match=match):
        call(team)
