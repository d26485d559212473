"""The declared robot: its checks, the region it derives, and the controller it sets up
(acceleration, delay, centres kept apart, events, honest verdicts, checked files)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import lapform
from lapform import Controller, InputError, Robot, SafetyFilter, load_robot
from lapform.gains import follower_block

SLOW_DIFF = {"sample_period": 0.1, "max_speed": 1.0, "max_acceleration": 1.0}


@pytest.fixture(scope="module")
def paper():
    return lapform.load_scenario("paper-six")


@pytest.fixture(scope="module")
def wheeled():
    """A differential-drive robot: 0.1 s, 1 m/s, 1 m/s², 2 rad/s, radius 0.2 m, 10 m box."""
    return Robot(**SLOW_DIFF, max_turn_rate=2.0, radius=0.2, arena=(0, 0, 10, 10))


@pytest.fixture(scope="module")
def wheeled_design(paper, wheeled):
    lap = lapform.weights.laplacian_from_matrix(
        paper.position_laplacian, paper.formation, leaders=paper.leaders
    )
    gains = lapform.design_gains(lap, robot=wheeled)
    system = lapform.FormationSystem(lap, gains, paper.velocity_laplacian)
    return gains, system


# --------------------------------------------------------------------------- the robot


def test_defaults_follow_from_what_is_declared():
    r = Robot(0.033, 0.2, lookahead=0.05)
    assert r.kinematics == "unicycle" and r.delay == 0.033
    assert r.radius == 0.05 and r.clearance == 0.025
    assert r.safety_distance == pytest.approx(0.125) and r.wall_distance == pytest.approx(0.075)
    assert r.speed == 0.2 and r.acceleration is None
    p = Robot(0.05, 0.5)
    assert p.kinematics == "point" and p.lookahead is None and p.speed == 0.5
    u = Robot(0.1, 1.0, max_turn_rate=2.0, radius=0.2)
    assert u.kinematics == "unicycle" and u.lookahead == 0.2  # default: the body radius
    assert Robot(0.1, 1.0, delay=0.0).delay == 0.0


def test_the_point_speed_is_the_tightest_limit_and_says_which():
    r = Robot(0.1, 1.0, max_acceleration=1.0, max_turn_rate=2.0, radius=0.2)
    s, why = r.point_speed_limit
    # v_max 1, l·ω_max 0.4, sqrt(a·l/2) = 0.316: the turning terms s²/l bind
    assert s == pytest.approx(math.sqrt(0.1)) and "max_acceleration" in why
    # the point's acceleration: a less the turning term s²/l, half of a by construction
    assert r.acceleration == pytest.approx(0.5)
    assert Robot(0.1, 1.0, max_turn_rate=2.0, lookahead=0.1).speed == pytest.approx(0.2)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (
            dict(max_turn_rate=2.0, lookahead=0.1, point_speed=0.5),
            r"point_speed = 0.5 .*lookahead·max_turn_rate .*at most 0.2 m/s",
        ),
        (dict(point_speed=2.0), r"max_speed = 1 m/s allows at most 1 m/s"),
        (dict(kinematics="point", lookahead=0.1), r"lookahead is for unicycles"),
        (dict(arena=(0, 0, 0.1, 5)), r"arena .*no room for a robot"),
        (dict(arena=(0, 0, 1)), r"arena must be"),
        (dict(clearance=-0.1), r"clearance"),
        (dict(kinematics="car"), r"kinematics"),
        (dict(position_noise=float("nan")), r"position_noise"),
    ],
)
def test_contradictory_or_bad_limits_are_refused_naming_the_limit(kwargs, words):
    with pytest.raises(InputError, match=words):
        Robot(0.1, 1.0, **kwargs)


def test_files_are_checked_naming_the_file_and_key(tmp_path):
    good = tmp_path / "robot.toml"
    good.write_text("[robot]\nsample_period = 0.1\nmax_speed = 1.0\nlookahead = 0.15\n")
    r = load_robot(good)
    assert r == Robot(0.1, 1.0, lookahead=0.15)
    assert Robot.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    cases = {
        "[robot]\nsample_period = 0.1\nmax_speed = 1\nwheels = 2\n": r"unknown key 'wheels'",
        "[robot]\nmax_speed = 1\n": r"sample_period is required",
        "[robot]\nsample_period = 0.1\nmax_speed = 1\n[other]\n": r"unknown table 'other'",
        "sample_period = = 1\n": r"not valid TOML",
        "[robot]\nsample_period = 0.1\nmax_speed = 1\nmax_turn_rate = 1\n"
        "lookahead = 0.1\npoint_speed = 0.5\n": r"point_speed = 0.5 .*at most 0.1",
    }
    for k, (text, words) in enumerate(cases.items()):
        path = tmp_path / f"bad{k}.toml"
        path.write_text(text)
        with pytest.raises(InputError, match=words) as err:
            load_robot(path)
        assert path.name in str(err.value)
    with pytest.raises(InputError, match="no such robot file"):
        load_robot(tmp_path / "missing.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="not UTF-8"):
        load_robot(tmp_path / "bin.toml")


# --------------------------------------------------------------------------- design


def test_design_from_the_robot_meets_the_region_it_derives(paper, wheeled, wheeled_design):
    gains, _ = wheeled_design
    opts, reasons = wheeled.region()
    assert set(opts) == {"sample_period", "delay", "max_modulus"} and len(reasons) == 3
    assert opts["max_modulus"] == pytest.approx(wheeled.acceleration / wheeled.speed)
    assert any("deployment region from the robot" in n and "acceleration" in n for n in gains.notes)
    # recomputed from the eigenvalues, not trusted
    a, f, _ = follower_block(paper.position_laplacian, None)
    lam = np.linalg.eigvals(np.diag(np.asarray(gains.d)[f]) @ np.asarray(a))
    h, tau, rho = opts["sample_period"], opts["delay"], opts["max_modulus"]
    assert lam.real.min() > 0
    assert np.abs(lam).max() <= rho * (1 + 1e-6)
    assert np.all(np.abs(1 - h * lam) < 1)
    assert np.all(np.abs(np.angle(lam)) + tau * np.abs(lam) < math.pi / 2)


def test_region_and_robot_are_not_both_given(paper, wheeled):
    with pytest.raises(InputError, match="robot= or as region="):
        lapform.design_gains(paper.position_laplacian, robot=wheeled, region={"sample_period": 0.1})


# --------------------------------------------------------------------------- controller


def test_controller_takes_the_robot_and_refuses_what_it_cannot_do(wheeled, wheeled_design):
    _, system = wheeled_design
    ctl = Controller(system, robot=wheeled)
    assert ctl.dt == 0.1 and ctl.max_speed == pytest.approx(wheeled.speed)
    assert ctl.unicycle.lookahead == 0.2 and ctl.unicycle.max_turn_rate == 2.0
    assert ctl.safety is not None and ctl.safety.arena == (0, 0, 10, 10)
    assert ctl.safety.max_acceleration == pytest.approx(wheeled.acceleration)
    assert ctl.saturation in ("robot", "team") and ctl.saturation_reason
    with pytest.raises(InputError, match=r"dt = 0.05 s contradicts .*sample_period = 0.1"):
        Controller(system, robot=wheeled, dt=0.05)
    with pytest.raises(InputError, match=r"max_speed = 0.9 .*at most 0.3162"):
        Controller(system, robot=wheeled, max_speed=0.9)
    with pytest.raises(InputError, match=r"safety = 0.3 m is below .*0.5 m"):
        Controller(system, robot=wheeled, safety=0.3)


def test_a_start_outside_the_robots_arena_is_refused_naming_the_robot(wheeled, wheeled_design):
    _, system = wheeled_design
    ctl = Controller(system, robot=wheeled)
    poses = np.vstack([np.linspace(1, 9, 6), np.full(6, 5.0), np.zeros(6)])
    poses[1, 3] = 10.5  # robot 3 beyond the top wall of the 10 m box
    with pytest.raises(InputError, match=r"robot 3 starts at \(5\.8, 10\.5\), outside the arena"):
        ctl.step(poses)
    with pytest.raises(InputError, match=r"robot 3 .*outside the arena"):
        ctl.run(poses[0] + 1j * poses[1], headings=poses[2], duration=1.0)


def test_a_unicycle_point_faster_than_its_turn_rate_is_refused(wheeled_design):
    _, system = wheeled_design
    uni = lapform.Unicycle(0.15, max_speed=0.8, max_turn_rate=2.0)
    with pytest.raises(InputError, match=r"max_speed = 1 m/s .*lookahead·max_turn_rate"):
        Controller(system, dt=0.1, max_speed=1.0, unicycle=uni)
    Controller(system, dt=0.1, max_speed=0.3, unicycle=uni)  # 0.15 x 2 = 0.3 is the limit


@pytest.mark.parametrize("kinematics", ["point", "unicycle"])
def test_commands_respect_the_acceleration_limit(paper, kinematics):
    extra = {} if kinematics == "point" else {"lookahead": 0.2, "max_turn_rate": 3.0}
    robot = Robot(**SLOW_DIFF, **extra, position_noise=0.0)
    gains = lapform.design_gains(paper.position_laplacian, robot=robot)
    system = lapform.FormationSystem(paper.position_laplacian, gains, paper.velocity_laplacian)
    step = robot.acceleration * robot.sample_period
    for safety in (None, False):
        ctl = Controller(system, robot=robot, safety=safety)
        heads = np.zeros(6) if kinematics == "unicycle" else None
        run = ctl.run(3 * paper.initial_positions, headings=heads, duration=20.0)
        sent = np.diff(np.vstack([np.zeros(6), _sent(ctl, run)]), axis=0)
        assert np.abs(sent).max() <= step * (1 + 1e-6) + 1e-6


def _sent(ctl, run):
    """The point commands the controller sent at every step of a run, replayed."""
    ctl.reset()
    out = []
    for k in range(run.timepts.size - 1):
        p = run.positions[k]
        if ctl.unicycle is None:
            ctl.step(p)
        else:
            ctl.step(np.vstack([p.real, p.imag, run.headings[k]]))
        out.append(ctl.last["commands"])
    return np.array(out)


def test_simulator_layouts_in_and_out(wheeled, wheeled_design):
    _, system = wheeled_design
    ctl = Controller(system, robot=wheeled)
    rng = np.random.default_rng(3)
    poses = np.column_stack([1 + 8 * rng.random((6, 2)), rng.uniform(-3, 3, 6)])
    # keep them apart
    poses[:, 0] = 1 + 1.5 * np.arange(6)
    rows = ctl.step(poses)
    assert rows.shape == (6, 2)
    ctl.reset()
    cols = ctl.step(poses.T)
    np.testing.assert_array_equal(rows, cols.T)
    ctl.reset()
    pairs = ctl.step(poses.T, per_robot=True)
    assert len(pairs) == 6 and pairs[0] == (cols[0, 0], cols[1, 0])
    q = ctl.points(poses)
    np.testing.assert_allclose(q, poses[:, 0] + 1j * poses[:, 1] + 0.2 * np.exp(1j * poses[:, 2]))
    with pytest.raises(InputError, match="headings= is for unicycles"):
        Controller(system, dt=0.1).step(np.zeros(6, complex), headings=np.zeros(6))


# --------------------------------------------------------------------------- the filter


def test_the_filter_keeps_unicycle_centres_apart_along_their_headings():
    fil = SafetyFilter(0.5, max_speed=1.0)
    p = np.array([0.0, 0.6 + 0.0j])
    th = np.array([0.0, math.pi])  # facing each other
    u0 = np.array([0.6 + 0.3j, -0.6 + 0.3j])
    u, info = fil.filter(p, u0, dt=0.1, headings=th)
    assert info.status == "solved"
    c = np.exp(1j * th)
    nxt = p + 0.1 * c * (np.conj(c) * u).real  # the centres move along their headings
    assert abs(nxt[1] - nxt[0]) ** 2 - 0.25 >= 0.7 * (0.36 - 0.25) - 1e-9
    # the sideways part (a turn) is left alone: it does not move the centres
    np.testing.assert_allclose((np.conj(c) * u).imag, (np.conj(c) * u0).imag, atol=1e-6)


def test_a_robot_facing_a_wall_can_turn_away_only_with_sideways():
    fil = SafetyFilter(0.4, max_speed=1.0, arena=(0, 0, 10, 10), wall_distance=0.2)
    p = np.array([5 + 9.8j, 2 + 2j])
    th = np.array([math.pi / 4, 0.0])  # robot 0 faces the top wall at 45 degrees
    u0 = np.array([0.5 * np.exp(1j * math.pi / 4), 0.0])
    held, _ = fil.filter(p, u0, dt=0.1, headings=th)
    assert abs(held[0]) < 1e-5  # the centre can only move along the heading: into the wall
    turned, info = fil.filter(p + 0.1 * np.exp(1j * th), u0, dt=0.1, headings=th, sideways=0.5)
    assert info.status == "solved" and abs(turned[0]) > 0.1


def test_the_filter_keeps_within_the_acceleration_limit_or_brakes():
    fil = SafetyFilter(0.5, max_speed=1.0, max_acceleration=2.0)
    p = np.array([0.0, 0.8 + 0.0j])
    prev = np.array([0.8, -0.8 + 0j])
    u, info = fil.filter(p, np.array([1.0, -1.0 + 0j]), dt=0.1, previous=prev)
    assert np.abs(u - prev).max() <= 0.2 + 1e-6
    assert fil.gamma_at(0.1) == pytest.approx(0.2)  # a·dt / v_max
    # too close and too fast to keep the barrier within the limit: brake at a
    close = np.array([0.0, 0.52 + 0.0j])
    u, info = fil.filter(close, np.array([1.0, -1.0 + 0j]), dt=0.1, previous=prev)
    assert info.status == "stopped" and "braking" in info.message
    np.testing.assert_allclose(u, prev * (1 - 0.2 / 0.8))


# --------------------------------------------------------------------------- events


def test_a_frozen_reference_is_an_event_and_is_resolved(paper):
    # the paper's high-gain D2 with per-robot saturation: the governor freezes the
    # leaders' reference; the controller says so and switches to team saturation
    system = lapform.design(paper)
    ctl = Controller(system, dt=0.01, max_speed=0.2, leader_velocity=0.05j, saturation="robot")
    run = ctl.run(paper.initial_positions, duration=12.0)
    kinds = [k for _, k, _ in run.events]
    assert "governor" in kinds and "stall" in kinds
    assert any(m.startswith("stall resolved") for _, _, m in run.events)
    assert ctl._mode == "team"
    # no stretch of 5 s with the reference held and no event before it
    first = min(t for t, k, _ in run.events if k in ("governor", "stall"))
    assert first <= 5.0


def test_verdicts_say_what_went_wrong(paper):
    system = lapform.design(paper)
    ctl = Controller(system, dt=0.01, max_speed=1.0, saturation="robot", governor=False)
    run = ctl.run(paper.initial_positions, duration=20.0)
    word, why = run.verdict(tol=0.02)
    assert word != "converged" and not run.ok(tol=0.02) and why
    good = Controller(system, dt=0.01).run(paper.initial_positions, duration=20.0)
    assert good.verdict(tol=0.02)[0] == "converged" and good.ok(tol=0.02)


# --------------------------------------------------------------------------- files


def test_tampered_files_are_refused_naming_file_and_field(wheeled, wheeled_design, tmp_path):
    _, system = wheeled_design
    ctl = Controller(system, robot=wheeled)
    folder = tmp_path / "team"
    ctl.save(folder)
    robot0 = json.loads((folder / "robot_0.json").read_text())
    assert robot0["robot_description"] == wheeled.to_dict()
    back = Controller.load(folder)
    assert back.robot == wheeled and back.dt == ctl.dt

    def shape(d):
        d["formation"][3][0] += 1.0

    def period(d):
        d["max_sample_period"] *= 2

    def dt(d):
        d["dt"] = 0.05

    def speed(d):
        d["max_speed"] = 0.9

    cases = [
        ("team.json", shape, r"weights and formation disagree"),
        ("team.json", period, r"max_sample_period"),
        ("robot_2.json", dt, r"robot_2.json: dt = 0.05 disagrees with team.json"),
        ("robot_3.json", speed, r"robot_3.json: max_speed = 0.9 disagrees"),
    ]
    for name, change, words in cases:
        with pytest.raises(InputError, match=words):
            Controller.load(edited_folder(ctl, tmp_path, name, change))


def edited_folder(ctl, tmp_path, name, change):
    target = tmp_path / f"{name}-{change.__name__}"
    ctl.save(target)
    data = json.loads((target / name).read_text())
    change(data)
    (target / name).write_text(json.dumps(data))
    return target


def test_fit_to_arena_keeps_robots_off_the_walls_of_a_map(paper):
    walls = [[0, 0, 6, 0.1], [0, 3.9, 6, 4], [0, 0, 0.1, 4], [5.9, 0, 6, 4]]
    gm = lapform.GridMap.from_shapes(
        6, 4, rectangles=walls, resolution=0.05, origin=complex(0.025, 0.025)
    )
    fit = lapform.fit_to_arena(paper.formation, gm, safety_distance=0.3, margin=0.2)
    assert gm.clearance_at(fit.positions).min() >= 0.2
    # the same walls as a box give the same placement up to the map's cells
    box = lapform.fit_to_arena(
        paper.formation, (0.1, 0.1, 5.9, 3.9), safety_distance=0.3, margin=0.2
    )
    assert fit.scale <= box.scale and fit.scale >= 0.95 * box.scale
