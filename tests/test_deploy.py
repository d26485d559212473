"""Deployment: robot-by-robot agents, controller files, the sampled loop, saturation and the
reference governor, unicycles, input checks, arena fitting."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lapform
from lapform import Agent, Controller, FormationSystem, InfeasibleError, InputError, Unicycle

#: The sample period the designed gains of :func:`designed` are built for (s).
DT = 0.033
#: The speed limit of the saturation and unicycle tests (m/s).
VMAX = 0.2
#: A leader velocity the team can follow under VMAX (|V| = 0.11 m/s).
SLOW = 0.1 + 0.05j


@pytest.fixture(scope="module")
def paper():
    s = lapform.load_scenario("paper-six")
    return s, lapform.design(s)


@pytest.fixture(scope="module")
def designed(paper):
    """paper-six's L2 and H2 with gains designed for dt = 0.033 s and |d_i| <= 1."""
    s, _ = paper
    lap = lapform.laplacian_from_matrix(s.position_laplacian, s.formation, leaders=s.leaders)
    gains = lapform.design_gains(lap, bound=1.0, seed=0, sample_period=DT)
    return s, FormationSystem(lap, gains, s.velocity_laplacian)


def random_team(seed: int, n: int = 8) -> FormationSystem:
    """A random two-rooted team: designed weights, Ballantine gains, H on the same graph."""
    rng = np.random.default_rng(seed)
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, method="ballantine", bound=2.0)
    return FormationSystem(lap, gains, edges)


def team_of(name, paper) -> FormationSystem:
    return paper[1] if name == "paper-six" else random_team(int(name.split("-")[1]))


def turning(t):
    """A moving, turning reference for the two leaders (a pair of velocities)."""
    v = 0.3 * np.exp(0.2j * t)
    return np.array([v, v - 0.1])


def roundoff(system, *values) -> float:
    """Roundoff bound of one step of the law: ~500 eps times the size of what is summed."""
    size = max(1.0, *(float(np.abs(v).max()) for v in values))
    gain = max(1.0, float(np.abs(system.d[:, None] * system.L).sum(axis=1).max()))
    return 1e-13 * gain * size


# --------------------------------------------------------------------------- agents


def by_agents(ctl, q, est, ref, sigma, v_of, pace):
    """One step computed robot by robot, each from its own neighbours only.

    Follows ``Controller._command``: the followers' commands (own estimate, neighbours'
    positions); the governor (the one team-wide number: cut by the most loaded
    follower's ratio, restored smoothly);
    the leaders' broadcast estimates g·V; the followers' next estimates from their
    velocity neighbours; the leaders' tracking commands; the reference advanced by
    dt·g·V and the reference time by g·dt.
    """
    n = ctl.system.n
    lead = list(ctl.system.leaders)
    fol = [i for i in range(n) if i not in lead]
    v = np.asarray(v_of(sigma), dtype=complex)
    nominal = np.zeros(n, dtype=complex)
    for i in fol:
        a = ctl.agent(i)
        nominal[i] = a.command(q[i], q[a.neighbours], est[i], est[a.velocity_neighbours])[0]
    g = 1.0
    if ctl.max_speed is not None:
        ratio = float(np.abs(nominal[fol]).max()) / (
            (1 - lapform.deploy.GOVERNOR_HEADROOM) * ctl.max_speed
        )
        if ratio > 1:
            pace /= ratio
        else:
            pace = min(1.0, pace + ctl.dt / lapform.deploy.GOVERNOR_RECOVERY * (1 - ratio))
        g = pace
    heard = est.copy()
    heard[lead] = g * v
    nxt = heard.copy()
    for i in fol:
        a = ctl.agent(i)
        u_i, nxt[i] = a.command(q[i], q[a.neighbours], heard[i], heard[a.velocity_neighbours])
        assert u_i == nominal[i]  # the command does not use the neighbours' estimates
    for k, i in enumerate(lead):
        nominal[i] = ctl.agent(i).lead(q[i], ref[k], g * v[k])
    u = np.array([ctl.agent(i).limit(nominal[i]) for i in range(n)])
    return u, nominal, nxt, ref + ctl.dt * g * v, sigma + g * ctl.dt, g, pace


@pytest.mark.parametrize("max_speed", [None, 0.5])
@pytest.mark.parametrize("team", ["paper-six", "random-0"])
def test_agents_alone_compute_the_team_command(paper, team, max_speed):
    system = team_of(team, paper)
    n, lead = system.n, list(system.leaders)
    dt = 0.5 * lapform.sampled_limits(system)["max_dt"]
    ctl = Controller(
        system, dt=dt, max_speed=max_speed, leader_velocity=turning, saturation="robot"
    )
    rng = np.random.default_rng(11)
    p = 4 * (rng.normal(size=n) + 1j * rng.normal(size=n))
    est, ref, sigma, pace = np.zeros(n, dtype=complex), p[lead].copy(), 0.0, 1.0
    governed = False
    for _ in range(25):
        if any(m.startswith("stall resolved") for _, _, m in ctl.events):
            break  # the team switched to team saturation: no longer the per-robot law
        u_team = ctl.step(p)
        u, nominal, est, ref, sigma, g, pace = by_agents(ctl, p, est, ref, sigma, turning, pace)
        tol = roundoff(system, p, est, nominal)
        np.testing.assert_allclose(ctl.last["nominal"], nominal, rtol=0, atol=tol)
        np.testing.assert_allclose(u_team, u, rtol=0, atol=tol)
        np.testing.assert_allclose(ctl.estimates, est, rtol=0, atol=tol)
        np.testing.assert_allclose(ctl.reference, ref, rtol=0, atol=tol)
        assert ctl.reference_time == pytest.approx(sigma, rel=1e-13)
        assert ctl.last["governor"] == pytest.approx(g, rel=1e-12)
        governed |= g < 1
        # the measured positions need not follow the commands: disturbances, noise
        p = p + dt * u_team + 0.05 * (rng.normal(size=n) + 1j * rng.normal(size=n))
    assert governed == (max_speed is not None)


@pytest.mark.parametrize("team", ["paper-six", "random-0"])
def test_an_agent_holds_only_its_own_neighbours(paper, team):
    system = team_of(team, paper)
    ctl = Controller(system, dt=0.5 * lapform.sampled_limits(system)["max_dt"], max_speed=1.0)
    keys = {
        "format",
        "robot",
        "role",
        "neighbours",
        "weights",
        "gain",
        "velocity_neighbours",
        "velocity_weights",
        "dt",
        "max_speed",
        "leader_gain",
    }
    for i in range(system.n):
        a = ctl.agent(i)
        cols = np.flatnonzero(system.L[i])
        vcols = np.flatnonzero(system.H[i])
        assert sorted(a.neighbours.tolist()) == sorted(set(cols.tolist()) - {i})
        assert sorted(a.velocity_neighbours.tolist()) == sorted(set(vcols.tolist()) - {i})
        np.testing.assert_array_equal(a.weights, -system.L[i, a.neighbours])
        np.testing.assert_array_equal(a.velocity_weights, -system.H[i, a.velocity_neighbours])
        assert a.gain == system.d[i]
        assert a.role == ("leader" if i in system.leaders else "follower")
        data = a.to_dict()
        assert set(data) == keys
        assert data["robot"] == i and data["neighbours"] == a.neighbours.tolist()
        assert len(data["weights"]) == a.neighbours.size
        assert len(data["velocity_weights"]) == a.velocity_neighbours.size
        again = Agent.from_dict(json.loads(json.dumps(data, allow_nan=False)))
        assert again.to_dict() == data
    for i in system.leaders:
        assert ctl.agent(i).neighbours.size == 0
        with pytest.raises(InputError, match="leader"):
            ctl.agent(i).command(0j, [], 0j, [])
    with pytest.raises(InputError, match="follower"):
        ctl.agent(int(system.followers[0])).lead(0j, 0j, 0j)
    with pytest.raises(InputError, match="robot"):
        ctl.agent(system.n)


# --------------------------------------------------------------------------- files


def spread(s) -> np.ndarray:
    """paper-six's initial positions, scaled so that every pair is 0.9 m or more apart."""
    return 3 * s.initial_positions


def commands(ctl, p0, steps: int = 12, headings=None, statuses=None) -> np.ndarray:
    """The commands of ``steps`` steps from p0, the robots moving as commanded (and the
    safety filter's statuses appended to ``statuses``)."""
    ctl.reset()
    p, th, out = np.array(p0, dtype=complex), headings, []
    for _ in range(steps):
        if ctl.unicycle is None:
            u = ctl.step(p)
            p = p + ctl.dt * u
        else:
            u = ctl.step(np.vstack([p.real, p.imag, th]))
            p, th = Unicycle.integrate(p, th, u[0], u[1], ctl.dt)
        out.append(u)
        if statuses is not None and ctl.last["safety"] is not None:
            statuses.append(ctl.last["safety"].status)
    return np.array(out)


CONTROLLERS = {
    "plain": dict(dt=0.01, leader_velocity=(0.2 + 0.1j, 0.1 - 0.2j), leader_gain=0.8),
    "saturated": dict(dt=0.02, max_speed=0.7, leader_velocity=0.25 + 0.25j, governor=False),
    "unicycle": dict(
        dt=0.01,
        max_speed=0.3,
        leader_velocity=0.2j,
        unicycle=Unicycle(0.15, max_speed=0.8, max_turn_rate=2.0),
    ),
    # the leaders drive at each other (no governor to slow them): the filter acts
    "safety": dict(
        dt=0.02,
        max_speed=1.0,
        safety=0.85,
        governor=False,
        leader_velocity=(0.5j, -0.5j),
        saturation="robot",
    ),
}


def build(name, paper):
    s, system = paper
    ctl = Controller(system, **CONTROLLERS[name])
    heads = np.linspace(0, 2, s.n) if ctl.unicycle is not None else None
    p0 = spread(s)
    if name == "safety":
        p0[1] = p0[0] + 1j  # the leaders 1 m apart
    return ctl, p0, heads


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_json_round_trip_gives_the_same_commands(paper, name):
    ctl, p0, heads = build(name, paper)
    statuses = []
    first = commands(ctl, p0, headings=heads, statuses=statuses)
    if name == "safety":  # the case only tests the filter if the filter acts
        assert "solved" in statuses
    text = json.dumps(ctl.to_dict(), allow_nan=False)
    back = Controller.from_dict(json.loads(text))
    assert [a.to_dict() for a in back.agents] == [a.to_dict() for a in ctl.agents]
    # L's diagonal is rebuilt as the sum of the weights: equal up to roundoff
    tol = roundoff(ctl.system, p0, first)
    np.testing.assert_allclose(commands(back, p0, headings=heads), first, rtol=0, atol=tol)


@pytest.mark.parametrize("name", ["plain", "unicycle", "safety"])
def test_save_and_load_give_the_same_commands(paper, name, tmp_path):
    ctl, p0, heads = build(name, paper)
    written = ctl.save(tmp_path / "team")
    assert written[0].name == "team.json" and len(written) == ctl.system.n + 1
    for a in ctl.agents:  # one file per robot, holding exactly its agent
        robot = json.loads((tmp_path / "team" / f"robot_{a.index}.json").read_text())
        assert robot == a.to_dict()
    back = Controller.load(tmp_path / "team")
    tol = roundoff(ctl.system, p0)
    np.testing.assert_allclose(
        commands(back, p0, headings=heads), commands(ctl, p0, headings=heads), rtol=0, atol=tol
    )


def test_load_reads_only_its_own_folder_and_names_what_is_wrong(paper, tmp_path):
    ctl, _, _ = build("plain", paper)
    folder = tmp_path / "team"
    ctl.save(folder)
    other = tmp_path / "other"
    ctl.save(other)
    team = json.loads((folder / "team.json").read_text())
    cases = {
        "outside": ("../other/robot_0.json", r"robots\[0\] = '\.\./other/robot_0\.json' is not"),
        "absolute": (str(other / "robot_0.json"), r"robots\[0\] = .* is not the name of a file"),
        "parent": ("..", r"robots\[0\] = '\.\.' is not"),
        "number": (3, r"robots\[0\] = 3 is not"),
    }
    for entry, match in cases.values():
        edited = dict(team, robots=[entry, *team["robots"][1:]])
        (folder / "team.json").write_text(json.dumps(edited))
        with pytest.raises(InputError, match=match):
            Controller.load(folder)
    (folder / "team.json").write_bytes(b"\xff\xfe binary")
    with pytest.raises(InputError, match=r"team\.json: not a controller file \(not UTF-8"):
        Controller.load(folder)
    (folder / "team.json").write_text("{not json")
    with pytest.raises(InputError, match=r"team\.json: not valid JSON"):
        Controller.load(folder)
    with pytest.raises(InputError, match="not a folder"):
        Controller.load(folder / "robot_0.json")
    with pytest.raises(InputError, match="no such folder"):
        Controller.load(tmp_path / "missing")


def walled_controller(system):
    """A controller whose safety filter has non-default settings and walls."""
    gm = lapform.GridMap.from_shapes(40, 30, rectangles=[(30, 0, 40, 30)], resolution=0.5)
    fil = lapform.SafetyFilter(
        0.85,
        max_speed=1.0,
        sensing_radius=2.0,
        gamma=0.6,
        grid_map=gm,
        wall_distance=0.3,
        solver="clarabel",
        walls_per_robot=4,
    )
    return Controller(system, dt=0.01, max_speed=1.0, safety=fil), gm


def test_safety_filter_survives_the_file(paper):
    ctl, gm = walled_controller(paper[1])
    data = json.loads(json.dumps(ctl.to_dict(), allow_nan=False))
    back = Controller.from_dict(data, grid_map=gm)
    for name in (
        "safety_distance",
        "max_speed",
        "sensing_radius",
        "gamma",
        "wall_distance",
        "solver",
        "walls_per_robot",
    ):
        assert getattr(back.safety, name) == getattr(ctl.safety, name), name
    assert back.safety.grid_map is gm


def test_from_dict_leaves_its_input_alone(paper):
    ctl, gm = walled_controller(paper[1])
    data = json.loads(json.dumps(ctl.to_dict(), allow_nan=False))
    kept = json.loads(json.dumps(data))
    Controller.from_dict(data, grid_map=gm)
    assert data == kept, "from_dict changed the dict it was given"
    # the walls are not in the file: loading without the map is refused, every time
    for _ in range(2):
        with pytest.raises(InputError, match="grid_map"):
            Controller.from_dict(data)


def _set(*path, value):
    def edit(data):
        for key in path[:-1]:
            data = data[key]
        data[path[-1]] = value

    return edit


def _drop(*path):
    def edit(data):
        for key in path[:-1]:
            data = data[key]
        del data[path[-1]]

    return edit


#: (edit of the controller's dict, what the message must say). Robot 3 of paper-six hears
#: robots 2 and 4 in both graphs.
MALFORMED = {
    "team-format": (_set("format", value="lapform-controller/0"), "lapform-controller/1"),
    "robot-format": (_set("agents", 3, "format", value="other"), "lapform-controller/1"),
    "team-key": (_drop("dt"), "dt"),
    "robot-key": (_drop("agents", 3, "gain"), "gain"),
    "robot-missing": (_drop("agents", 4), "one entry per robot"),
    "weights-length": (_set("agents", 3, "weights", value=[[1.0, 0.0]]), "length"),
    "neighbour-high": (_set("agents", 3, "neighbours", 0, value=6), "neighbour"),
    "neighbour-negative": (_set("agents", 3, "neighbours", 0, value=-1), "neighbour"),
    "velocity-neighbour-high": (_set("agents", 3, "velocity_neighbours", 0, value=6), "neighbour"),
    "velocity-neighbour-negative": (
        _set("agents", 3, "velocity_neighbours", 0, value=-1),
        "neighbour",
    ),
    "robot-not-an-object": (_set("agents", 3, value=[2, 4]), "robot"),
    "not-an-object": (lambda data: None, "format"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_controller_is_refused(paper, case):
    edit, says = MALFORMED[case]
    data = json.loads(json.dumps(Controller(paper[1], dt=0.01).to_dict()))
    edit(data)
    if case == "not-an-object":
        data = [data]
    with pytest.raises(InputError, match=says):
        Controller.from_dict(data)


def test_malformed_folder_is_refused(paper, tmp_path):
    ctl = Controller(paper[1], dt=0.01)
    folder = tmp_path / "team"
    ctl.save(folder)
    robot = folder / "robot_2.json"
    data = json.loads(robot.read_text())
    robot.write_text(json.dumps({**data, "format": "lapform-controller/9"}))
    with pytest.raises(InputError, match="lapform-controller/1"):
        Controller.load(folder)
    robot.write_text("{not json")
    with pytest.raises(InputError, match=r"robot_2\.json: not valid JSON"):
        Controller.load(folder)
    robot.unlink()
    with pytest.raises(InputError, match=r"robot_2\.json"):
        Controller.load(folder)
    with pytest.raises(InputError, match=r"elsewhere: no such folder"):
        Controller.load(tmp_path / "elsewhere")


# --------------------------------------------------------------------------- sampled loop


def sampled_team(system, p0, velocity, dt: float, steps: int) -> np.ndarray:
    """The controller's law iterated by hand, no limits: p += dt·(γ − D L p), γ_f −= dt·(Hγ)_f.

    Leaders start on their reference, so they move exactly with V (L and H have zero
    leader rows). Returns the positions, shape (steps + 1, n).
    """
    lmat, hmat, d = system.L, system.H, system.d
    lead = list(system.leaders)
    p = np.array(p0, dtype=complex)
    gam = np.zeros(system.n, dtype=complex)
    gam[lead] = velocity
    out = np.empty((steps + 1, system.n), dtype=complex)
    out[0] = p
    for k in range(steps):
        p, gam = p + dt * (gam - d * (lmat @ p)), gam - dt * (hmat @ gam)
        out[k + 1] = p
    return out


def test_sampled_loop_diverges_just_above_the_bound(paper):
    s, system = paper
    lim = lapform.sampled_limits(system)
    assert lim["max_dt"] == pytest.approx(0.02295, abs=5e-6)  # the paper's D2
    # a scenario name builds its system; a bare matrix is refused with the way to build one
    assert lapform.sampled_limits("paper-six") == lim
    with pytest.raises(lapform.InputError, match=r"6 x 6 array.*FormationSystem\(L, gains, H\)"):
        lapform.sampled_limits(np.asarray(system.laplacian.dense()))
    # the loop by hand is the controller's loop (checked where the controller runs)
    dt_ok = 0.01
    ref = Controller(system, dt=dt_ok, leader_velocity=s.leader_velocity).run(
        s.initial_positions, duration=2.0
    )
    by_hand = sampled_team(system, s.initial_positions, s.leader_velocity, dt_ok, 200)
    np.testing.assert_allclose(by_hand, ref.positions, rtol=0, atol=1e-11)
    # the continuous loop converges ...
    tr = lapform.simulate(
        system,
        s.initial_positions,
        timepts=np.linspace(0, 40, 401),
        leader_velocity=s.leader_velocity,
    )
    assert tr.formation_error()[-1] < 1e-8
    # ... and 2 % above the bound the sampled one grows, at the rate of its unstable mode
    dt = 1.02 * lim["max_dt"]
    b = system.blocks()
    rho = float(np.abs(1 - dt * np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"])).max())
    assert rho > 1
    steps = 12000
    err = s.formation.fit(sampled_team(system, s.initial_positions, 0j, dt, steps)).residual
    assert err[-1] > 100 * err[0]
    # once the stable modes have died (they contract by 0.99 or faster per step), the
    # residual of one complex mode grows by exactly rho per step
    rate = math.log(err[-1] / err[steps // 2]) / (steps - steps // 2)
    assert rate == pytest.approx(math.log(rho), rel=1e-6)


@pytest.mark.parametrize("team", ["paper-six", "random-0", "random-1"])
def test_dt_above_the_bound_is_refused_naming_the_largest_safe_dt(paper, team):
    system = team_of(team, paper)
    max_dt = lapform.sampled_limits(system)["max_dt"]
    for dt in (1.01 * max_dt, max_dt):
        with pytest.raises(InputError, match="largest stable sample period") as err:
            Controller(system, dt=dt)
        safe = float(re.search(r"with dt < ([0-9.e-]+) s", str(err.value)).group(1))
        assert safe == pytest.approx(max_dt, rel=1e-3)  # 4 digits
        # the advice must be safe: a dt just below the number named is accepted
        assert safe <= max_dt
        Controller(system, dt=safe * (1 - 1e-9))
    if team == "paper-six":
        assert "0.02295" in str(err.value)


def test_sampled_run_below_the_bound_converges_to_the_continuous_solution(paper):
    s, system = paper
    dt, duration = 0.01, 40.0
    run = Controller(system, dt=dt, leader_velocity=s.leader_velocity).run(
        s.initial_positions, duration=duration
    )
    steps = run.timepts.size - 1
    assert steps == 4000 and run.timepts[-1] == pytest.approx(duration)
    tr = lapform.simulate(
        system, s.initial_positions, timepts=[0, duration], leader_velocity=s.leader_velocity
    )
    # the leaders start on their reference and move exactly with V in both
    lead = list(system.leaders)
    np.testing.assert_allclose(
        run.positions[-1, lead], s.initial_positions[lead] + duration * s.leader_velocity
    )
    # both followers' loops converge to the same moving formation the leaders define (γ = V,
    # p_f = −L_ff⁻¹ L_fl p_l solves both exactly); what is left is their transients: the
    # slowest sampled mode shrinks by rho per step, the slowest continuous one by e^{−αT};
    # from an initial error of about 10 m with a transient peak below 100
    b = system.blocks()
    lam = np.concatenate(
        [np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"]), np.linalg.eigvals(b["H_ff"])]
    )
    rho = float(np.abs(1 - dt * lam).max())
    alpha = float(lam.real.min())
    tol = 1e3 * max(rho**steps, math.exp(-alpha * duration))
    assert tol < 1e-7
    assert run.formation_error()[-1] < tol
    target = s.formation.place(run.positions[-1, lead], system.leaders)
    assert np.abs(run.positions[-1] - target).max() < tol
    assert np.abs(run.positions[-1] - tr.positions[-1]).max() < 2 * tol


# --------------------------------------------------------------------------- saturation


def test_saturation_keeps_the_direction_and_the_limit(designed):
    s, system = designed
    run = Controller(system, dt=DT, max_speed=VMAX, leader_velocity=SLOW, saturation="robot").run(
        s.initial_positions, duration=80.0
    )
    u, nom = run.commands, run.nominal
    # up to a stall, when the controller switches to team saturation (an event)
    switch = [t for t, _, m in run.events if m.startswith("stall resolved")]
    end = round(switch[0] / DT) + 1 if switch else len(u)
    u, nom = u[:end], nom[:end]
    assert np.all(np.abs(u) <= VMAX * (1 + 1e-12))
    over = np.abs(nom) > VMAX
    assert over.any() and (~over).any()
    np.testing.assert_allclose(np.abs(u[over]), VMAX, rtol=1e-12)
    np.testing.assert_allclose(u[over] / np.abs(u[over]), nom[over] / np.abs(nom[over]), atol=1e-12)
    np.testing.assert_array_equal(u[~over], nom[~over])
    # the governor: cut by the load ratio r = max_f |u_f| / (0.95 v_max) when r > 1,
    # else restored by dt (1 − r) / GOVERNOR_RECOVERY, never above 1
    ratio = np.abs(nom[:, system.followers]).max(axis=1) / (
        (1 - lapform.deploy.GOVERNOR_HEADROOM) * VMAX
    )
    g = run.governor[:end]
    prev = np.concatenate([[1.0], g[:-1]])
    restored = np.minimum(1.0, prev + DT / lapform.deploy.GOVERNOR_RECOVERY * (1 - ratio))
    np.testing.assert_allclose(g, np.where(ratio > 1, prev / ratio, restored), rtol=1e-12)
    assert np.all(g <= 1) and g.min() < 0.1 and (g[-1] == 1 or switch)


@pytest.mark.parametrize("saturation", ["robot", "team"])
@pytest.mark.parametrize(
    "velocity",
    [pytest.param(SLOW, id="slower-than-the-limit"), pytest.param(0.25 + 0.25j, id="paper-V")],
)
def test_saturated_designed_team_converges(designed, velocity, saturation):
    """The paper's V (0.354 m/s) is faster than the limit: the governor must slow it."""
    s, system = designed
    ctl = Controller(system, dt=DT, max_speed=VMAX, leader_velocity=velocity, saturation=saturation)
    run = ctl.run(s.initial_positions, duration=120.0)
    assert np.all(np.abs(run.commands) <= VMAX * (1 + 1e-12))
    err = run.formation_error()
    assert err[-1] < 1e-6, f"formation error {err[-1]:.3g} m, governor {run.governor[-1]:.3f}"
    # the leaders are on their (governed) reference, not left behind it
    lag = np.abs(ctl.reference - run.positions[-1, list(system.leaders)]).max()
    assert lag < 1e-6


# --------------------------------------------------------------------------- unicycles


def test_unicycles_reach_the_single_integrator_formation(designed):
    s, system = designed
    look = 0.1
    heading = 0.7  # the leaders' initial heading; the followers' are random
    rng = np.random.default_rng(1)
    th0 = rng.uniform(-np.pi, np.pi, s.n)
    th0[list(system.leaders)] = heading
    kw = dict(dt=DT, max_speed=VMAX, leader_velocity=SLOW)
    si = Controller(system, **kw).run(s.initial_positions, duration=120.0)
    robots = Unicycle(look, max_speed=0.25, max_turn_rate=3.0)
    uni = Controller(system, unicycle=robots, **kw).run(
        s.initial_positions, duration=120.0, headings=th0
    )
    assert np.all(np.abs(uni.commands) <= VMAX * (1 + 1e-9))
    assert uni.formation_error()[-1] < 1e-6  # the look-ahead points are in formation
    # every robot ends driving straight along V
    np.testing.assert_allclose(
        np.exp(1j * uni.headings[-1]), np.exp(1j * np.angle(SLOW)), atol=1e-6
    )
    # the formation the leaders define: their look-ahead points start l·e^{jθ0} off the
    # single integrators and their reference advanced by V times the governed reference
    # time Σ g·dt, which the two runs' transients slowed differently; the followers'
    # steady state is affine in the leaders' with weights summing to 1 (L·1 = 0)
    shift = DT * (uni.governor.sum() - si.governor.sum()) * SLOW
    np.testing.assert_allclose(
        uni.points[-1], si.positions[-1] + look * np.exp(1j * heading) + shift, atol=1e-6
    )
    # so the axles are within 2·l of the single integrators: q − p = l·e^{jθ}
    assert np.abs(uni.positions[-1] - (si.positions[-1] + shift)).max() <= 2 * look


def fine_unicycle(p, th, v, w, dt):
    """ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω by DOP853 at rtol 1e-13."""
    sol = solve_ivp(
        lambda t, y: [v * np.cos(y[2]), v * np.sin(y[2]), w],
        (0, dt),
        [p.real, p.imag, th],
        method="DOP853",
        rtol=1e-13,
        atol=1e-16,
    )
    return complex(sol.y[0, -1], sol.y[1, -1]), float(sol.y[2, -1])


@pytest.mark.parametrize("w", [0.0, 1e-13, 1e-11, -1e-9, 1e-8, 1e-7, 1e-6, 1e-4, 0.3, -2.0, 12.0])
def test_unicycle_integrate_is_exact(w):
    dt, v, th0, p0 = 0.1, 0.7, 2.3, 1 - 2j
    p, th = Unicycle.integrate(np.array([p0]), np.array([th0]), np.array([v]), np.array([w]), dt)
    p_ref, th_ref = fine_unicycle(p0, th0, v, w, dt)
    # DOP853 at rtol 1e-13 agrees with the closed form evaluated stably (sin t and
    # 2·sin²(t/2)) to ~3e-15 of the step; "exact" is roundoff: 1e-12 of the step
    assert abs(p[0] - p_ref) < 1e-12 * v * dt
    assert th[0] == pytest.approx(th_ref, abs=1e-14)


def test_unicycle_integrate_vectorised_and_backwards():
    rng = np.random.default_rng(4)
    n, dt = 7, 0.25
    p0 = rng.normal(size=n) + 1j * rng.normal(size=n)
    th0, v, w = rng.uniform(-3, 3, n), rng.uniform(-1, 1, n), rng.uniform(-4, 4, n)
    w[0] = 0.0
    p, th = Unicycle.integrate(p0, th0, v, w, dt)
    for i in range(n):
        p_ref, th_ref = fine_unicycle(p0[i], th0[i], v[i], w[i], dt)
        # 1e-12 of the step, and the roundoff of the reference's ~10 steps added to p
        assert abs(p[i] - p_ref) < 1e-12 * abs(v[i]) * dt + 1e-14 * abs(p0[i])
        assert th[i] == pytest.approx(th_ref, abs=1e-14)
    # the exact motion can be undone: (−v, −ω) from the end returns to the start
    back, th_back = Unicycle.integrate(p, th, -v, -w, dt)
    np.testing.assert_allclose(back, p0, atol=1e-14)
    np.testing.assert_allclose(th_back, th0, atol=1e-14)


def test_unicycle_commands_drive_the_look_ahead_point():
    robot = Unicycle(0.2)
    th = np.array([0.0, 1.0, -2.5])
    u = np.array([1 + 0.5j, -0.3j, 0.2 - 0.1j])
    v, w = robot.commands(u, th)
    # the look-ahead point moves with v·e^{jθ} + j·l·ω·e^{jθ} = u
    np.testing.assert_allclose((v + 1j * robot.lookahead * w) * np.exp(1j * th), u, atol=1e-15)
    lim = Unicycle(0.2, max_speed=0.5, max_turn_rate=1.0)
    v, w = lim.commands(10 * u, th)
    assert np.all(np.abs(v) <= 0.5) and np.all(np.abs(w) <= 1.0)


# --------------------------------------------------------------------------- inputs


def test_bad_settings_are_refused(paper):
    system = paper[1]
    for dt in (0, -0.01):
        with pytest.raises(InputError, match="dt must be a positive number"):
            Controller(system, dt=dt)
    with pytest.raises(InputError, match="dt must be a finite number"):
        Controller(system, dt=math.nan)
    with pytest.raises(InputError, match=r"largest stable sample period 0\.02295"):
        Controller(system, dt=0.023)
    for vmax in (0, -1.0):
        with pytest.raises(InputError, match="max_speed must be a positive number"):
            Controller(system, dt=0.01, max_speed=vmax)
    with pytest.raises(InputError, match="leader_gain"):
        Controller(system, dt=0.01, leader_gain=150.0)
    with pytest.raises(InputError, match="needs max_speed"):
        Controller(system, dt=0.01, safety=0.5)
    with pytest.raises(InputError, match="lookahead must be a positive number"):
        Unicycle(0.0)
    with pytest.raises(InputError, match="Unicycle"):
        Controller(system, dt=0.01, unicycle=0.1)


def test_bad_positions_are_refused(paper):
    s, system = paper
    ctl = Controller(system, dt=0.01)
    p = spread(s)
    with pytest.raises(InputError, match="expected 6"):
        ctl.step(p[:5])
    for shape in ((6, 4), (4, 6), (2, 3)):
        with pytest.raises(InputError, match=re.escape(f"got shape {shape}")):
            ctl.step(np.zeros(shape))
    bad = p.copy()
    bad[2] = np.nan
    with pytest.raises(InputError, match=r"entry 2 .* not finite"):
        ctl.step(bad)
    rows = np.column_stack([p.real, p.imag])
    rows[4, 1] = np.inf
    with pytest.raises(InputError, match="not finite"):
        ctl.step(rows)
    poses = np.vstack([p.real, p.imag, np.zeros(6)])
    poses[2, 3] = np.nan
    with pytest.raises(InputError, match=r"headings .* must be finite"):
        ctl.step(poses)
    uni = Controller(system, dt=0.01, unicycle=Unicycle(0.1))
    with pytest.raises(InputError, match="unicycles need headings"):
        uni.step(p)
    with pytest.raises(InputError, match="unicycles need headings"):
        uni.run(p, duration=1.0)
    with pytest.raises(InputError, match="headings: expected 6 angles"):
        uni.step(p, headings=np.zeros(5))
    with pytest.raises(InputError, match=r"headings must be finite; robot 1's is nan"):
        uni.step(p, headings=np.array([0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(InputError, match="headings must be real angles"):
        uni.step(p, headings=np.zeros(6) + 1j)
    with pytest.raises(InputError, match="lookahead must be <= 1000"):
        Unicycle(1e308)


def test_robots_starting_too_close_are_named(paper):
    s, system = paper
    p = spread(s)
    p[5] = p[2] + 0.3  # the only pair closer than 0.85 m
    ctl = Controller(system, dt=0.01, max_speed=1.0, safety=0.85)
    message = r"robots 2 and 5 start 0.3 m apart .*safety distance 0.85 m"
    with pytest.raises(InputError, match=message):
        ctl.step(p)
    with pytest.raises(InputError, match=message):
        ctl.run(p, duration=1.0)
    # unicycles without a robot: the filter keeps their look-ahead points d_s + 2l apart
    uni = Controller(system, dt=0.01, max_speed=1.0, safety=0.5, unicycle=Unicycle(0.2))
    assert uni.safety.safety_distance == pytest.approx(0.5 + 2 * 0.2)
    message = r"robots 2 and 5 start 0.3 m apart \(points 0.2 m ahead of the axles\), .* 0.9 m"
    with pytest.raises(InputError, match=message):
        uni.step(np.vstack([p.real, p.imag, np.zeros(6)]))


def test_position_layouts_give_the_same_commands(paper):
    s, system = paper
    p = spread(s)
    layouts = {
        "complex": (p, lambda u: u),
        "rows": (np.column_stack([p.real, p.imag]), lambda u: u[:, 0] + 1j * u[:, 1]),
        "columns": (np.vstack([p.real, p.imag]), lambda u: u[0] + 1j * u[1]),
        "poses": (np.vstack([p.real, p.imag, np.linspace(0, 3, 6)]), lambda u: u[0] + 1j * u[1]),
    }
    shapes = {"complex": (6,), "rows": (6, 2), "columns": (2, 6), "poses": (2, 6)}
    out = {}
    for name, (positions, to_complex) in layouts.items():
        ctl = Controller(system, dt=0.01, max_speed=1.5, leader_velocity=s.leader_velocity)
        got = []
        for _ in range(3):
            u = ctl.step(positions)
            assert u.shape == shapes[name]
            got.append(to_complex(u))
        out[name] = np.array(got)
    for name in layouts:
        np.testing.assert_array_equal(out[name], out["complex"])
    # unicycles: (3, n) poses and headings= agree, and give [v; ω]
    a = Controller(system, dt=0.01, unicycle=Unicycle(0.1), leader_velocity=s.leader_velocity)
    b = Controller(system, dt=0.01, unicycle=Unicycle(0.1), leader_velocity=s.leader_velocity)
    vw = a.step(layouts["poses"][0])
    assert vw.shape == (2, 6)
    np.testing.assert_array_equal(vw, b.step(p, headings=np.linspace(0, 3, 6)))


# --------------------------------------------------------------------------- arenas


def box_scale(xi, theta, width, height):
    """The largest scale of e^{jθ}·ξ whose bounding box fits width × height."""
    r = xi * np.exp(1j * theta)
    return min(width / np.ptp(r.real), height / np.ptp(r.imag))


@pytest.mark.parametrize(
    "shape",
    [
        pytest.param("paper-six", id="paper-six"),
        pytest.param([0, 1, 1 + 1j, 1j], id="square"),
        pytest.param([0, 1, 2, 3 + 0.01j], id="almost-a-line"),
    ],
)
@pytest.mark.parametrize("margin", [0.0, 0.4])
def test_fit_to_arena_is_the_largest_similar_placement(paper, shape, margin):
    xi = lapform.as_formation(paper[0].formation if shape == "paper-six" else shape).points
    box = (-1.0, 2.0, 11.0, 8.0)
    ds = 0.05
    fit = lapform.fit_to_arena(xi, box, safety_distance=ds, margin=margin)
    z = fit.positions
    lo, hi = box[0] + margin, box[2] - margin
    tiny = 1e-12 * 12
    assert np.all((z.real >= lo - tiny) & (z.real <= hi + tiny))
    assert np.all((z.imag >= box[1] + margin - tiny) & (z.imag <= box[3] - margin + tiny))
    gaps = np.abs(z[:, None] - z[None, :])[np.triu_indices(z.size, 1)]
    assert gaps.min() >= ds
    assert fit.closest_pair == pytest.approx(gaps.min(), rel=1e-12)
    assert fit.extent == pytest.approx(gaps.max(), rel=1e-12)
    ref = np.abs(xi[:, None] - xi[None, :])[np.triu_indices(xi.size, 1)]
    assert fit.ratio == pytest.approx(ref.min() / ref.max(), rel=1e-12)
    # similar to the shape, with the scale and rotation reported
    sim = lapform.as_formation(xi).fit(z)
    assert sim.residual < 1e-12 * fit.extent
    assert abs(sim.c2) == pytest.approx(fit.scale, rel=1e-12)
    np.testing.assert_allclose(np.exp(1j * np.angle(sim.c2)), np.exp(1j * fit.rotation), atol=1e-12)
    assert fit.centre == pytest.approx(complex(5, 5))
    # maximal: at every angle of the search grid a slightly larger copy leaves the box
    w, h = box[2] - box[0] - 2 * margin, box[3] - box[1] - 2 * margin
    grid = np.linspace(0, np.pi, 720, endpoint=False)
    assert max(box_scale(xi, t, w, h) for t in grid) <= fit.scale * (1 + 1e-12)
    # and between grid points little is lost: the box's sides are Lipschitz in the angle
    # with constant 2·diameter, and every angle is within π/1440 of the grid, so the best
    # angle θ' beats the grid by at most 2·diameter·(π/1440)/(smallest side at θ')
    fine = np.linspace(0, np.pi, 7200, endpoint=False)
    scales = [box_scale(xi, t, w, h) for t in fine]
    r = xi * np.exp(1j * fine[int(np.argmax(scales))])
    side = min(np.ptp(r.real), np.ptp(r.imag))
    assert max(scales) <= fit.scale * (1 + 2 * ref.max() * (np.pi / 1440) / side)


def test_fit_to_arena_in_a_map(paper):
    s = paper[0]
    gm = lapform.GridMap.from_shapes(12, 6, resolution=0.5)
    fit = lapform.fit_to_arena(s.formation, gm, safety_distance=0.3, margin=0.25)
    x0, x1, y0, y1 = gm.extent
    assert fit.centre == pytest.approx(complex((x0 + x1) / 2, (y0 + y1) / 2))
    box = lapform.fit_to_arena(s.formation, (x0, y0, x1, y1), safety_distance=0.3, margin=0.25)
    np.testing.assert_allclose(fit.positions, box.positions, atol=1e-12)


def test_fit_to_arena_too_small_names_the_ratio(paper):
    xi = paper[0].formation.points
    gaps = np.abs(xi[:, None] - xi[None, :])[np.triu_indices(xi.size, 1)]
    ratio = gaps.min() / gaps.max()
    with pytest.raises(InfeasibleError, match="closest pair / extent") as err:
        lapform.fit_to_arena(xi, (0, 0, 2, 1.5), safety_distance=0.5)
    text = str(err.value)
    assert f"{ratio:.3g}" in text and "0.5 m" in text
    # the size it asks for is right: that much larger fits, a little less does not
    need = float(re.search(r"must be ([0-9.]+) times larger", text).group(1))
    lapform.fit_to_arena(xi, (0, 0, 2 * need * 1.01, 1.5 * need * 1.01), safety_distance=0.5)
    with pytest.raises(InfeasibleError):
        lapform.fit_to_arena(xi, (0, 0, 2 * need * 0.99, 1.5 * need * 0.99), safety_distance=0.5)
    with pytest.raises(InputError, match="no room"):
        lapform.fit_to_arena(xi, (0, 0, 2, 1.5), safety_distance=0.1, margin=1.0)
    with pytest.raises(InputError, match="x_min, y_min, x_max, y_max"):
        lapform.fit_to_arena(xi, (0, 0, 2), safety_distance=0.1)
