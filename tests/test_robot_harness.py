"""The declared robots in a robot-in-the-loop harness that is not lapform's own model.

``analysis/robot_sim.py`` steps forward-Euler unicycles that clip speed, turn rate and
acceleration themselves, act one step late, and measure positions with 5 mm of noise,
inside box walls; the controller sees only poses and returns only commands, as on a
robot. What the deployment promises is asserted on every start (no pair of centres
closer than the safety distance, no centre closer to a wall than the wall distance, no
wall contact, no frozen reference without an event); convergence, which no theorem
promises from an arbitrary start, is asserted as a rate over seeded starts.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

import lapform
from lapform import Controller, Robot
from lapform.weights import laplacian_from_matrix

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "analysis"))
import robot_sim

ROBOTS, DURATION = robot_sim.ROBOTS, robot_sim.DURATION
STARTS = 6


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def declared(request):
    robot = Robot(**ROBOTS[request.param])
    s = lapform.load_scenario("paper-six")
    lap = laplacian_from_matrix(s.position_laplacian, s.formation, leaders=s.leaders)
    system = lapform.FormationSystem(
        lap, lapform.design_gains(lap, robot=robot), s.velocity_laplacian
    )
    ctl = Controller(system, robot=robot)
    fit, margin = robot_sim.placement(robot, s.formation)
    outcomes = []
    for k in range(STARTS):
        rng = np.random.default_rng([0, k])
        p0, th = robot_sim.seeded_start(robot, fit, s.leaders, margin, rng)
        outcomes.append(
            robot_sim.run_start(
                ctl, robot, s.formation.points, p0, th, duration=DURATION[request.param], rng=rng
            )
        )
    return request.param, robot, outcomes


def test_the_promised_distances_hold_on_every_start(declared):
    name, robot, outcomes = declared
    for k, out in enumerate(outcomes):
        assert out.closest >= robot.safety_distance, (name, k, out)
        assert out.wall >= robot.wall_distance, (name, k, out)
        assert out.contacts == 0, (name, k, out)


def test_the_reference_is_never_frozen_without_an_event(declared):
    name, _, outcomes = declared
    assert max(out.frozen for out in outcomes) == 0.0, name


def test_most_seeded_starts_converge_below_2_cm(declared):
    # the benchmark measures 39/40 (lab) and 40/40 (wheeled) over more starts; one miss in
    # six is allowed here so the rate, not one chaotic route, is what is asserted
    name, _, outcomes = declared
    converged = [out.converged for out in outcomes]
    assert sum(converged) >= STARTS - 1, (name, [round(o.error, 4) for o in outcomes])


def test_unicycles_without_a_robot_pass_each_other_in_a_walled_arena():
    # the controller a user builds from d_s alone (no Robot): the filter keeps the
    # look-ahead points d_s + 2l apart, so robots that meet can turn away; filtering the
    # centres along their headings at d_s instead deadlocked every one of these starts
    s = lapform.load_scenario("paper-six")
    lap = laplacian_from_matrix(s.position_laplacian, s.formation, leaders=s.leaders)
    gains = lapform.design_gains(lap, bound=1.0, seed=0, sample_period=0.033)
    system = lapform.FormationSystem(lap, gains, s.velocity_laplacian)
    look, ds, wall = 0.05, 0.3, 0.1
    walls = [[0, 0, 6, wall], [0, 4 - wall, 6, 4], [0, 0, wall, 4], [6 - wall, 0, 6, 4]]
    gm = lapform.GridMap.from_shapes(6, 4, rectangles=walls, resolution=0.05, origin=0.025 + 0.025j)
    box = (wall, wall, 6 - wall, 4 - wall)
    ctl = Controller(
        system,
        dt=0.033,
        max_speed=0.2,
        unicycle=lapform.Unicycle(look, max_speed=0.2, max_turn_rate=4.0),
        safety=ds,
        grid_map=gm,
    )
    assert ctl.safety.safety_distance == pytest.approx(ds + 2 * look)
    fit = lapform.fit_to_arena(s.formation, box, safety_distance=ds + 2 * look, margin=0.3)
    converged = 0
    for k in range(3):
        rng = np.random.default_rng([0, k])
        q, th = robot_sim.random_start(
            Robot(sample_period=0.033, max_speed=0.2, lookahead=look, arena=box),
            fit.positions,
            s.leaders,
            rng,
            gap=ds + 2 * look + 0.05,
            margin=0.3,
        )
        run = ctl.run(q - look * np.exp(1j * th), headings=th, duration=60.0)
        assert run.min_distance.min() >= ds * (1 - 1e-9), k
        converged += run.converged(0.02)
    assert converged >= 2
