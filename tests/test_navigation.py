"""Navigation (Algorithm 2): shrink through a corridor, restore, never touch an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

import lapform
from lapform import InputError
from lapform.exceptions import NoPathError
from lapform.navigation import enclosing_circle, navigate
from lapform.planning import GridMap


@pytest.fixture(scope="module")
def six():
    return lapform.design("paper-six")


def corridor_map(gap: float) -> GridMap:
    """A 60 x 40 m room split by a wall with one corridor ``gap`` metres wide."""
    lo, hi = 20 - gap / 2, 20 + gap / 2
    return GridMap.from_shapes(
        60, 40, rectangles=[(28, 0, 32, lo), (28, hi, 32, 40)], resolution=0.25
    )


def through_corridor(system, gap, *, start=8 + 20j, goal=52 + 20j, min_radius=2.6, **kw):
    """Drive a 5 m formation across the room through a corridor ``gap`` metres wide."""
    return navigate(
        system,
        corridor_map(gap),
        start,
        goal,
        radius=5.0,
        min_radius=min_radius,
        speed=1.0,
        robot_radius=0.2,
        **kw,
    )


@pytest.fixture(scope="module")
def corridor_run(six):
    # radius 5 does not fit the 6 m corridor (clearance 3 at its middle); 2.6 does
    return through_corridor(six, 6.0)


def test_enclosing_circle_holds_every_point():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=40) + 1j * rng.normal(size=40)
    c, r = enclosing_circle(pts)
    assert np.all(np.abs(pts - c) <= r + 1e-12)
    # within 1 % of the optimum for three points on a circle
    c, r = enclosing_circle([1, -1, 1j])
    assert abs(c) < 0.01 and r == pytest.approx(1.0, rel=0.01)


def test_corridor_is_passed_by_shrinking(corridor_run):
    run = corridor_run
    assert run.reached and run.safe and not run.collisions
    assert run.min_clearance.min() >= 0
    t, rad = run.schedule
    assert rad.max() == pytest.approx(5.0) and rad.min() >= 2.6 - 1e-9
    # shrunk in the corridor (the 5 m formation cannot pass the 6 m corridor at full
    # size in any rotation), restored after it
    centre_x = np.interp(t, run.profile.timepts, run.profile.positions.real)
    inside = (centre_x > 28) & (centre_x < 32)
    assert rad[inside].max() <= 3.6
    assert rad[-1] == pytest.approx(5.0)
    # no slower retry: the reference slows only where the formation turns or shrinks
    assert run.attempts == 1 and run.speed == 1.0
    assert run.final_error < 1e-3
    assert run.trajectory.scale()[-1] == pytest.approx(
        (5.0 - 0.2) / enclosing_circle(run.trajectory.formation.points)[1], rel=1e-3
    )


def test_clearance_holds_for_every_robot_at_every_sample(corridor_run):
    run = corridor_run
    pos = run.trajectory.positions
    clear = run.grid_map.clearance_at(pos) - run.robot_radius
    assert clear.min() > 0
    assert run.min_inter_robot_distance > 2 * run.robot_radius


def test_too_narrow_corridor_is_refused_with_the_needed_radius(six):
    with pytest.raises(NoPathError) as err:
        through_corridor(six, 4.0)
    assert err.value.max_radius == pytest.approx(2.0, abs=0.3)
    assert "2.6" in str(err.value) or "radius" in str(err.value)


def test_formation_that_cannot_shrink_enough(six):
    with pytest.raises(InputError, match="closer than the minimum spacing"):
        through_corridor(six, 6.0, min_radius=1.0)


@pytest.mark.parametrize(
    "start,goal,match", [(30 + 5j, 52 + 20j, "start"), (8 + 20j, 80 + 20j, "goal")]
)
def test_bad_endpoints(six, start, goal, match):
    with pytest.raises(InputError, match=match):
        through_corridor(six, 6.0, start=start, goal=goal)


def test_summary_and_dict(corridor_run):
    import json

    text = corridor_run.summary()
    assert "reached the goal" in text and "collisions: 0" in text
    d = json.loads(json.dumps(corridor_run.to_dict()))
    assert d["reached"] and d["safe"] and d["smallest_radius_used"] <= 3.0 + 1e-9


@pytest.fixture(scope="module")
def filtered_run(six):
    return through_corridor(six, 6.0, safety=True, clearance=0.1)


def test_safety_filter_keeps_bodies_apart_at_cruise_speed(six, filtered_run, corridor_run):
    run = filtered_run
    assert run.reached and run.safe and run.attempts == 1 and run.speed == 1.0
    # every sample of the deployed run, bodies 0.2 m plus 0.1 m clearance
    assert run.trajectory.min_distance.min() >= 0.5 * (1 - 1e-9)
    assert run.min_inter_robot_distance >= 0.5 * (1 - 1e-9)
    assert run.min_clearance.min() > 0 and run.safety["stops"] == []
    # the continuous law alone touches at this speed and needs the slower retry
    assert corridor_run.attempts > 1 or corridor_run.min_inter_robot_distance < 0.5
    # the deployed loop respected its period and speed limit
    traj = run.trajectory
    assert traj.dt <= 0.5 * lapform.sampled_limits(six)["max_dt"]
    assert np.abs(traj.commands).max() <= run.safety["max_speed"] * (1 + 1e-9)
    data = run.to_dict()
    assert data["deployed"]["min_inter_robot_distance"] == pytest.approx(traj.min_distance.min())
    assert "safety filter (d_s = 0.5 m)" in run.summary()


def test_safety_needs_headroom_above_the_cruise_speed(six):
    with pytest.raises(InputError, match="must exceed the cruise speed"):
        through_corridor(six, 6.0, safety=True, max_speed=1.0)


# --------------------------------------------------------------------------- footprint


@pytest.fixture(scope="module")
def long_team():
    """Six robots in a 2:1 formation (4 m long along x, 2 m wide), leaders at the ends."""
    shape = np.array([-2, 2, -1 + 1j, 1 + 1j, -1 - 1j, 1 - 1j])
    edges = [(0, 2), (1, 2), (0, 3), (1, 3), (0, 4), (1, 4), (0, 5), (1, 5), (2, 3), (4, 5)]
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, bound=2.0, seed=0)
    return lapform.FormationSystem(lap, gains, edges)


def long_through(system, gap, **kw):
    """Through a corridor ``gap`` metres wide, the formation preferring to go broadside."""
    return navigate(
        system,
        corridor_map(gap),
        8 + 20j,
        52 + 20j,
        radius=4.7,  # κ = 2.25: 9 m long, 4.5 m wide, with 0.2 m bodies
        min_radius=2.7,
        speed=1.0,
        robot_radius=0.2,
        heading=kw.pop("heading", np.pi / 2),
        **kw,
    )


def test_a_long_formation_turns_end_on_instead_of_shrinking(long_team):
    # 7 m: narrower than the 9.4 m disk, wider than the 4.9 m the formation is end-on
    run = long_through(long_team, 7.0)
    assert run.reached and run.safe and run.attempts == 1
    rad = run.schedule[1]
    assert rad.min() == pytest.approx(4.7)  # never shrinks
    theta = run.rotation[1]
    in_corridor = np.abs(run.profile.positions.real - 30) < 2
    k = np.flatnonzero(in_corridor)
    # broadside before, end-on (θ ≡ 0 mod π) in the corridor
    assert abs(np.cos(theta[0])) < 0.1
    assert np.all(np.abs(np.sin(theta[k])) < 0.2)
    # every robot's rigorous clearance held along the run
    assert run.min_clearance.min() > 0


def test_without_rotation_the_long_formation_must_shrink(long_team):
    run = long_through(long_team, 7.0, rotate=False)
    assert run.reached and run.safe
    assert run.schedule[1].min() < 4.0  # broadside, it shrinks to pass
    np.testing.assert_allclose(run.rotation[1], np.pi / 2, rtol=1e-15)


def test_a_corridor_narrower_than_its_end_on_width_still_needs_shrinking(long_team):
    # 4 m: narrower than the 4.9 m end-on width at full size
    run = long_through(long_team, 4.0)
    assert run.reached and run.safe
    assert run.schedule[1].min() < 4.7 - 0.5


def test_a_corridor_too_narrow_even_end_on_is_refused_with_the_width(long_team):
    with pytest.raises(NoPathError, match=r"needs passages about 3\.\d+ m wide"):
        long_through(long_team, 2.5)


def test_a_bare_matrix_system_navigates(six):
    s = lapform.load_scenario("paper-six")
    bare = lapform.FormationSystem(np.asarray(s.position_laplacian), s.gains, s.velocity_laplacian)
    run = navigate(
        bare,
        GridMap.from_shapes(30, 20, resolution=0.25),
        6 + 10j,
        24 + 10j,
        radius=4.0,
        min_radius=3.0,
        speed=1.0,
        robot_radius=0.2,
    )
    assert run.reached and run.safe
