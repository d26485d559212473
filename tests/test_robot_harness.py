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

ROBOTS = {
    "lab": dict(sample_period=0.033, max_speed=0.2, lookahead=0.05, arena=(0, 0, 3.2, 2.0)),
    "wheeled": dict(
        sample_period=0.1,
        max_speed=1.0,
        max_acceleration=1.0,
        max_turn_rate=2.0,
        radius=0.2,
        arena=(0, 0, 10, 10),
    ),
}
DURATION = {"lab": 120.0, "wheeled": 150.0}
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
