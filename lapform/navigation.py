"""Global navigation of a formation through a map (:ref:`concepts-navigation`).

The formation is planned as one disk: its centre follows an A* path planned for the
smallest radius the formation can shrink to, preferring cells where the full formation
fits. Along the path the allowed radius is a rigorous lower bound of the clearance
(:func:`clearance_bound`), clipped to [min_radius, radius]; a look-ahead window makes
the shrinking finish before a narrow passage and keeps it until the formation is
through, and a rate limit makes the scale change smoothly. The leaders are driven along
the path by feedforward of the planned centre and scale, with the scaling law (eq. 17)
holding their distance; the followers run the certified control law. Every robot's
clearance is checked along the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ._validation import as_float
from .exceptions import InputError

#: Cells of clearance the planner's disk holds back for the grid's own error (√2: half a
#: diagonal for the centre-to-centre clearance, half a diagonal for a centre off-grid).
SAFETY = float(np.sqrt(2.0))

__all__ = [
    "NavigationRun",
    "clearance_bound",
    "enclosing_circle",
    "grid_map_of",
    "navigate",
    "navigate_scenario",
]


def clearance_bound(grid_map, points) -> np.ndarray:
    """A rigorous lower bound on the distance from points to the occupied cells (metres).

    The grid's clearance c(q) is centre to centre, so the true distance at a cell centre
    q is at least c(q) − h with h half a cell diagonal; distance is 1-Lipschitz, so at p
    it is at least c(q) − h − |p − q|. The best of the four cell centres around p is
    taken. Outside the map the bound is negative (the outside counts as occupied).
    """
    z = np.asarray(points, dtype=complex)
    res = grid_map.resolution
    rel = (z - grid_map.origin) / res
    r0 = np.floor(rel.imag).astype(np.int64)
    c0 = np.floor(rel.real).astype(np.int64)
    clear = grid_map.clearance()
    rows, cols = clear.shape
    best = np.full(z.shape, -np.inf)
    half_diag = res / np.sqrt(2.0)
    for dr in (0, 1):
        for dc in (0, 1):
            r, c = r0 + dr, c0 + dc
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            cq = np.where(inside, clear[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)], 0.0)
            q = grid_map.origin + res * (c + 1j * r)
            best = np.maximum(best, cq - half_diag - np.abs(z - q))
    return best


def enclosing_circle(points) -> tuple[complex, float]:
    """Centre and radius of a small enclosing circle of planar points.

    Bădoiu-Clarkson iterations (step towards the farthest point), then the radius of the
    farthest point: an enclosing circle within a fraction of a percent of the minimal one.
    """
    pts = np.asarray(points, dtype=complex)
    c = pts.mean()
    for k in range(1, 400):
        far = pts[np.argmax(np.abs(pts - c))]
        c = c + (far - c) / (k + 1)
    return complex(c), float(np.abs(pts - c).max())


@dataclass(frozen=True, eq=False)
class NavigationRun:
    """A formation's trip through a map.

    Attributes
    ----------
    trajectory : Trajectory or DeployRun
        The simulated closed loop (the sampled one with ``safety``).
    path : PlannedPath
        The planned (shortcut) path of the formation's centre.
    profile : SpeedProfile
        The centre's timed reference along the path.
    schedule : tuple of ndarray
        ``(timepts, radius)``: the formation radius commanded over time.
    reached : bool
        The formation's centre ended at the goal (within one cell) with a small
        formation error.
    time_to_goal : float or None
        When the centre first came within one cell of the goal.
    min_clearance : ndarray, shape (n,)
        A rigorous lower bound (:func:`clearance_bound`) on every robot's smallest
        distance to an obstacle, minus ``robot_radius``.
    collisions : list of (int, float)
        ``(robot, first time)`` for every robot whose clearance went below 0.
    contacts : list of (int, int, float)
        ``(robot, robot, first time)`` for every pair closer than two robot radii.
    min_inter_robot_distance : float
        Smallest distance between two robots (centre to centre) over the run.
    final_error : float
        Formation error at the end.
    radius, min_radius, robot_radius : float
    grid_map : GridMap
    safety : dict or None
        With the deployed loop: the control period, speed limit, safety and wall
        distances, the filter's activity (fraction of steps, largest change, stops, and
        ``activity`` = (times, change) over the run) and the governor's smallest factor.
    """

    trajectory: object = field(repr=False)
    path: object = field(repr=False)
    profile: object = field(repr=False)
    schedule: tuple = field(repr=False)
    reached: bool
    time_to_goal: float | None
    min_clearance: np.ndarray = field(repr=False)
    collisions: list = field(repr=False)
    min_inter_robot_distance: float
    final_error: float
    radius: float
    min_radius: float
    robot_radius: float
    grid_map: object = field(repr=False)
    speed: float = 0.0
    attempts: int = 1
    contacts: list = field(default_factory=list, repr=False)
    safety: dict | None = field(default=None, repr=False)

    @property
    def safe(self) -> bool:
        """No robot touched an obstacle or another robot."""
        return not self.collisions and not self.contacts

    def summary(self) -> str:
        """Reached, safety numbers and the radius schedule in a few lines."""
        r = self.schedule[1]
        t_goal = "never" if self.time_to_goal is None else f"{self.time_to_goal:.1f} s"
        lines = [
            f"navigation: {'reached the goal' if self.reached else 'did NOT reach the goal'} "
            f"(centre at goal: {t_goal}); path {self.path.length:.2f} m at {self.speed:g} m/s"
            + (
                f" (attempt {self.attempts}: slower runs after a collision or contact)"
                if self.attempts > 1
                else ""
            ),
            f"  formation radius {self.radius:g} m, shrinks to {r.min():.3g} m "
            f"(smallest allowed {self.min_radius:g} m)",
            f"  min clearance of any robot (minus robot radius {self.robot_radius:g} m): "
            f"{self.min_clearance.min():.3f} m; collisions: {len(self.collisions)}",
            f"  min distance between robots: {self.min_inter_robot_distance:.3f} m; final "
            f"formation error {self.final_error:.2e}",
        ]
        if self.safety is not None:
            sf = self.safety
            lines.append(
                f"  deployed loop: {sf['control_period']:g} s period, {sf['max_speed']:g} m/s "
                f"limit; safety filter (d_s = {sf['safety_distance']:g} m) active on "
                f"{100 * sf['filter_active_fraction']:.1f} % of steps, largest change "
                f"{sf['filter_max_change']:.3g} m/s, {len(sf['stops'])} stops; governor down "
                f"to {sf['governor_min']:.3f}"
            )
        for robot, t in self.collisions[:5]:
            lines.append(f"  collision: robot {robot} at t = {t:.2f} s")
        for a, b, t in self.contacts[:5]:
            lines.append(f"  contact: robots {a} and {b} at t = {t:.2f} s")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form (safety numbers, schedule and path, not the full trajectory)."""
        t, r = self.schedule
        step = max(1, t.size // 400)
        return {
            "reached": self.reached,
            "safe": self.safe,
            "speed": self.speed,
            "attempts": self.attempts,
            "time_to_goal": self.time_to_goal,
            "path_length": self.path.length,
            "radius": self.radius,
            "min_radius": self.min_radius,
            "robot_radius": self.robot_radius,
            "smallest_radius_used": float(r.min()),
            "min_clearance_per_robot": self.min_clearance.tolist(),
            "min_clearance": float(self.min_clearance.min()),
            "collisions": [[int(a), float(b)] for a, b in self.collisions],
            "contacts": [[int(a), int(b), float(c)] for a, b, c in self.contacts],
            "min_inter_robot_distance": self.min_inter_robot_distance,
            "final_formation_error": self.final_error,
            "path": [[z.real, z.imag] for z in self.path.waypoints.tolist()],
            "schedule": {"timepts": t[::step].tolist(), "radius": r[::step].tolist()},
            "deployed": None if self.safety is None else self._safety_dict(),
        }

    def _safety_dict(self) -> dict:
        out = {k: v for k, v in self.safety.items() if k != "activity"}
        times, change = self.safety["activity"]
        step = max(1, times.size // 400)
        dist = self.trajectory.min_distance
        out["activity"] = {
            "timepts": times[::step].tolist(),
            "change": change[::step].tolist(),
            "min_distance": dist[1:][::step].tolist(),
        }
        return out

    def figures(self, folder) -> list:
        """Write the navigation figures into ``folder``: ``[(path, caption), ...]``."""
        from . import plotting

        made = []
        for name, fig, caption in plotting.navigation_figures(self):
            made.append((plotting.save_figure(fig, folder / f"{name}.png"), caption))
        return made


def _radius_schedule(profile, grid_map, radius, min_radius, *, ahead, behind, rate):
    """Allowed radius along the timed path: clearance, windowed minimum, rate-limited.

    The window ``[t − behind, t + ahead]`` makes the formation small before a passage
    and keeps it small until through; the rate limit (``rate`` m/s of radius change) turns
    the steps into ramps that start early enough. Both are vectorised (a sliding-window
    minimum and two cumulative minima).
    """
    t = profile.timepts
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    allow = np.clip(clearance_bound(grid_map, profile.positions), min_radius, radius)
    n_ahead = int(np.ceil(ahead / dt))
    n_behind = int(np.ceil(behind / dt))
    padded = np.pad(allow, (n_behind, n_ahead), mode="edge")
    win = sliding_window_view(padded, n_behind + n_ahead + 1).min(axis=1)
    idx = np.arange(win.size) * rate * dt
    up = np.minimum.accumulate(win - idx) + idx  # restore no faster than the rate
    down = (np.minimum.accumulate((up + idx)[::-1]))[::-1] - idx  # shrink early enough
    return np.clip(down, min_radius, radius)


def navigate(
    system,
    grid_map,
    start,
    goal,
    *,
    radius: float,
    min_radius: float,
    speed: float,
    robot_radius: float,
    max_accel: float | None = None,
    scaling_gain: float | None = None,
    settle_time: float | None = None,
    min_spacing: float | None = None,
    dt: float = 0.05,
    positions=None,
    preferred_weight: float = 1.0,
    retries: int = 3,
    safety: bool = False,
    clearance: float = 0.1,
    max_speed: float | None = None,
    control_period: float | None = None,
) -> NavigationRun:
    """Drive a formation from ``start`` to ``goal`` through a map (Algorithm 2).

    Parameters
    ----------
    system : FormationSystem
        A certified closed loop. Its shape is the known one, or ξ solved from ker L
        (:meth:`~lapform.FormationSystem.shape`) for a system built from a bare matrix.
    grid_map : GridMap
    start, goal : complex
        World positions of the formation's centre.
    radius : float
        The formation's full radius in metres: the radius of the disk that holds every
        robot (robot bodies included) at the nominal scale.
    min_radius : float
        The smallest radius the formation may shrink to (robot bodies included).
    speed : float
        Cruise speed of the formation's centre (m/s).
    robot_radius : float
        Radius of one robot's body; clearances are reported minus it.
    max_accel : float, optional
        Acceleration limit of the centre's reference (default: ``speed`` per second).
    scaling_gain : float, optional
        k of the leaders' scaling law; default 0.5/min_radius² (settling in about a
        second at the smallest scale).
    settle_time : float, optional
        How long before a narrow passage the shrinking must be done, and the tail of the
        run after arrival; default 5 divided by the loop's slowest margin.
    min_spacing : float, optional
        Smallest allowed distance between two robots; default ``2·robot_radius``. The
        formation cannot shrink below it.
    dt : float
        Sampling interval of the reference and the output (s).
    positions : array_like, optional
        Initial positions; default: the formation at full size centred on ``start``.
    preferred_weight : float
        Extra cost of planning through cells where the full formation does not fit.
    retries : int
        If a robot touches an obstacle or another robot (the followers lag behind the
        moving leaders, the more so the smaller the margin), drive again at half the
        speed, up to this many times; the run records the attempts and the speed used.
        Not used with ``safety``.
    safety : bool
        Run the deployed loop instead of the continuous law: the sampled controller
        (:class:`~lapform.Controller`) with the speed limit, leaders tracking their
        planned positions, and the safety filter (:class:`~lapform.SafetyFilter`) keeping
        every pair of robots at least ``2·robot_radius + clearance`` apart and every robot
        ``robot_radius + clearance`` from the walls. One run, at the cruise speed.
    clearance : float
        The gap the safety filter keeps between two robots' bodies (m).
    max_speed : float, optional
        Robots' speed limit with ``safety`` (default twice the cruise speed).
    control_period : float, optional
        Sample period of the deployed loop; default the smaller of 0.05 s and half the
        design's largest stable sample period (rounded down to two digits).

    Returns
    -------
    NavigationRun

    Raises
    ------
    InputError
        Start or goal outside the map or in an obstacle; inconsistent radii; a formation
        whose robots would be closer than ``min_spacing`` at ``min_radius``.
    NoPathError
        No route even at ``min_radius``; the error names the narrowest gap of the best
        route and the radius the formation would need.
    """
    from . import planning

    shape = system.shape()  # the known shape, or ξ from ker L
    for name, value in (
        ("radius", radius),
        ("min_radius", min_radius),
        ("speed", speed),
        ("dt", dt),
    ):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be a positive number, got {value}")
    if not (np.isfinite(robot_radius) and robot_radius >= 0):
        raise InputError(f"robot_radius must be >= 0, got {robot_radius}")
    if min_radius > radius:
        raise InputError(f"min_radius ({min_radius:g}) must not exceed radius ({radius:g})")
    xi = shape.points
    centre, rho = enclosing_circle(xi)
    if min_radius <= robot_radius:
        raise InputError(
            f"min_radius ({min_radius:g} m) must exceed robot_radius ({robot_radius:g} m): the "
            f"formation's disk must hold the robots' bodies"
        )
    kappa_min = (min_radius - robot_radius) / rho
    spacing = 2 * robot_radius if min_spacing is None else float(min_spacing)
    gaps = np.abs(xi[:, None] - xi[None, :])[np.triu_indices(xi.size, 1)]
    closest = kappa_min * float(gaps.min())
    if closest < spacing:
        need = spacing / float(gaps.min()) * rho + robot_radius
        raise InputError(
            f"at min_radius = {min_radius:g} m two robots would be {closest:.3g} m apart, closer "
            f"than the minimum spacing {spacing:g} m: the formation's enclosing radius at its "
            f"smallest admissible scale is {need:.3g} m > min_radius; raise min_radius or "
            f"lower min_spacing"
        )
    margin = min(system.formation_margin(), system.velocity_margin())
    if margin <= 0:
        raise InputError("the closed loop is not stable; certify the system before navigating")
    settle = 5.0 / margin if settle_time is None else float(settle_time)
    k = 0.5 / min_radius**2 if scaling_gain is None else float(scaling_gain)
    accel = speed if max_accel is None else float(max_accel)

    # the planner's disk carries the grid's own error, like the radius schedule
    pad = SAFETY * grid_map.resolution
    path = planning.plan_path(
        grid_map,
        start,
        goal,
        radius=min_radius + pad,
        preferred_radius=radius + pad,
        preferred_weight=preferred_weight,
    )
    path = planning.shortcut(path, grid_map, radius=min_radius + pad)
    if safety:
        from .deploy import sampled_limits

        clearance = as_float(clearance, "clearance", minimum=0.0)
        vmax = 2.0 * speed if max_speed is None else as_float(max_speed, "max_speed", positive=True)
        if vmax <= speed:
            raise InputError(
                f"max_speed ({vmax:g} m/s) must exceed the cruise speed ({speed:g} m/s): the "
                f"followers need headroom to hold the formation"
            )
        if control_period is None:
            half = 0.5 * sampled_limits(system)["max_dt"]
            digits = 10.0 ** np.floor(np.log10(half)) / 10  # two significant digits, down
            control_period = min(0.05, float(np.floor(half / digits) * digits))
        period = as_float(control_period, "control_period", positive=True)
        return _drive(
            system,
            grid_map,
            path,
            centre,
            rho,
            speed=speed,
            accel=accel,
            dt=dt,
            settle=settle,
            k=k,
            radius=radius,
            min_radius=min_radius,
            robot_radius=robot_radius,
            positions=positions,
            attempts=1,
            deployed={"dt": period, "max_speed": vmax, "clearance": clearance},
        )
    for attempt in range(retries + 1):
        run = _drive(
            system,
            grid_map,
            path,
            centre,
            rho,
            speed=speed * 0.5**attempt,
            accel=accel * 0.25**attempt,
            dt=dt,
            settle=settle,
            k=k,
            radius=radius,
            min_radius=min_radius,
            robot_radius=robot_radius,
            positions=positions,
            attempts=attempt + 1,
        )
        if run.safe:
            break
    return run


def _drive(
    system,
    grid_map,
    path,
    centre,
    rho,
    *,
    speed,
    accel,
    dt,
    settle,
    k,
    radius,
    min_radius,
    robot_radius,
    positions,
    attempts,
    deployed=None,
):
    """One run along a planned path at a given speed: reference, simulation, safety.

    ``deployed`` (``dt``, ``max_speed``, ``clearance``) runs the sampled controller with
    the safety filter instead of the continuous law.
    """
    from . import planning
    from ._simulate import simulate

    shape = system.shape()
    xi = shape.points
    profile = planning.speed_profile(path.waypoints, speed=speed, max_accel=accel, dt=dt)

    # the run: the trip, then a tail to settle at the goal
    tail = int(np.ceil(2 * settle / dt))
    t_ref = profile.timepts
    t = np.concatenate([t_ref, t_ref[-1] + dt * np.arange(1, tail + 1)])
    c_ref = np.concatenate([profile.positions, np.full(tail, profile.positions[-1])])
    v_ref = np.concatenate([profile.velocities, np.zeros(tail, dtype=complex)])
    rad = _radius_schedule(
        profile,
        grid_map,
        radius,
        min_radius,
        ahead=settle + radius / speed,
        behind=radius / speed,
        rate=speed,
    )
    rad = np.concatenate([rad, np.full(tail, rad[-1])])
    kappa = (rad - robot_radius) / rho
    kappa_dot = np.gradient(kappa, t)
    r1, r2 = system.leaders
    off = xi[[r1, r2]] - centre  # leaders' offsets from the disk centre in the shape
    v_lead = v_ref[:, None] + kappa_dot[:, None] * off[None, :]
    dist = kappa * abs(xi[r1] - xi[r2])

    def leader_velocity(tt):
        return np.array(
            [
                np.interp(tt, t, v_lead[:, j].real) + 1j * np.interp(tt, t, v_lead[:, j].imag)
                for j in range(2)
            ]
        )

    def leader_distance(tt):
        return np.interp(tt, t, dist)

    p0 = (c_ref[0] + kappa[0] * (xi - centre)) if positions is None else positions
    safety = None
    if deployed is None:
        traj = simulate(
            system,
            p0,
            timepts=t,
            leader_velocity=leader_velocity,
            leader_distance=leader_distance,
            scaling_gain=k,
            rtol=1e-8,
            atol=1e-10,
        )
        pos = traj.positions
    else:
        traj, safety = _deployed_run(
            system, grid_map, p0, t, c_ref, kappa, off, robot_radius, deployed
        )
        pos = traj.positions
    tp = traj.timepts  # the assessment runs on the run's own samples
    clear = clearance_bound(grid_map, pos) - robot_radius
    min_clear = clear.min(axis=0)
    collisions = []
    for robot in np.flatnonzero(min_clear < 0).tolist():
        first = int(np.argmax(clear[:, robot] < 0))
        collisions.append((robot, float(tp[first])))
    n = pos.shape[1]
    iu = np.triu_indices(n, 1)
    stride = max(1, (tp.size * n * n) // 20_000_000)  # every sample unless very large
    inter = np.abs(pos[::stride, :, None] - pos[::stride, None, :])[:, iu[0], iu[1]]
    contacts = []
    for pair in np.flatnonzero(inter.min(axis=0) < 2 * robot_radius).tolist():
        first = int(np.argmax(inter[:, pair] < 2 * robot_radius))
        contacts.append((int(iu[0][pair]), int(iu[1][pair]), float(tp[::stride][first])))
    fit = shape.fit(pos)
    disc_centre = fit.c1 + fit.c2 * centre
    near = np.abs(disc_centre - profile.positions[-1]) <= grid_map.resolution
    time_to_goal = float(tp[int(np.argmax(near))]) if near.any() else None
    final_error = float(fit.residual[-1])
    reached = bool(near[-1]) and final_error < 1e-2 * radius
    return NavigationRun(
        trajectory=traj,
        path=path,
        profile=profile,
        schedule=(t, rad),
        reached=reached,
        time_to_goal=time_to_goal,
        min_clearance=min_clear,
        collisions=collisions,
        min_inter_robot_distance=float(inter.min()),
        final_error=final_error,
        radius=float(radius),
        min_radius=float(min_radius),
        robot_radius=float(robot_radius),
        grid_map=grid_map,
        speed=float(speed),
        attempts=attempts,
        contacts=contacts,
        safety=safety,
    )


def _deployed_run(system, grid_map, p0, t, c_ref, kappa, off, robot_radius, deployed):
    """The sampled, speed-limited, filtered loop along the planned reference.

    The leaders track their planned positions c(σ) + κ(σ)·(ξ_l − centre) with feedback;
    the reference time σ is the governor's, so the plan waits for saturated followers.
    Returns the :class:`~lapform.DeployRun` and its safety summary.
    """
    from .deploy import Controller
    from .safety import SafetyFilter

    dt = deployed["dt"]
    gap = deployed["clearance"]
    filt = SafetyFilter(
        2 * robot_radius + gap,
        max_speed=deployed["max_speed"],
        grid_map=grid_map,
        wall_distance=robot_radius + gap,
    )
    lead_ref = c_ref[:, None] + kappa[:, None] * off[None, :]

    def leader_path(sigma):
        tt = min(max(sigma, t[0]), t[-1])
        return np.array(
            [
                np.interp(tt, t, lead_ref[:, j].real) + 1j * np.interp(tt, t, lead_ref[:, j].imag)
                for j in range(2)
            ]
        )

    ctl = Controller(
        system,
        dt=dt,
        max_speed=deployed["max_speed"],
        leader_path=leader_path,
        saturation="team",
        safety=filt,
    )
    run = ctl.run(p0, duration=float(t[-1] - t[0]), wait_for_reference=True)
    active = run.filter_active
    summary = {
        "control_period": dt,
        "max_speed": deployed["max_speed"],
        "safety_distance": filt.safety_distance,
        "wall_distance": filt.wall_distance,
        "min_inter_robot_distance": float(run.min_distance.min()),
        "filter_active_fraction": float(active.mean()),
        "filter_max_change": float(run.safety_change.max()),
        "stops": [[float(a), b] for a, b in run.events],
        "governor_min": float(run.governor.min()),
        "activity": (run.timepts[1:], run.safety_change),
    }
    return run, summary


def grid_map_of(options: dict):
    """The map of a scenario's ``[navigation]`` options (an ASCII file or rectangles)."""
    from .planning import GridMap

    res = float(options.get("resolution", 1.0))
    if "map" in options:
        return GridMap.from_ascii(Path(options["map"]), resolution=res)
    return GridMap.from_shapes(
        options["width"],
        options["height"],
        rectangles=options.get("rectangles", ()),
        resolution=res,
    )


def navigate_scenario(system, options: dict, grid_map=None) -> NavigationRun:
    """Navigate a system with a scenario's ``[navigation]`` options."""
    gm = grid_map_of(options) if grid_map is None else grid_map
    return navigate(
        system,
        gm,
        options["start"],
        options["goal"],
        radius=options["radius"],
        min_radius=options["min_radius"],
        speed=options["speed"],
        robot_radius=options["robot_radius"],
        safety=options.get("safety", False),
        clearance=options.get("clearance", 0.1),
        max_speed=options.get("max_speed"),
        control_period=options.get("control_period"),
    )
