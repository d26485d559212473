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
from .exceptions import InputError, NoPathError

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
        ``(timepts, radius)``: the formation radius commanded over time (κ·ρ plus the
        robot radius, ρ the shape's enclosing radius).
    rotation : tuple of ndarray
        ``(timepts, θ)``: the formation's commanded rotation (rad, relative to ξ).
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
    rotation: tuple | None = field(default=None, repr=False)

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
            f"(smallest allowed {self.min_radius:g} m)"
            + (
                ""
                if self.rotation is None
                else f"; turns between {np.degrees(self.rotation[1].min()):.0f}° and "
                f"{np.degrees(self.rotation[1].max()):.0f}°"
            ),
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
            "schedule": {
                "timepts": t[::step].tolist(),
                "radius": r[::step].tolist(),
                "rotation": None if self.rotation is None else self.rotation[1][::step].tolist(),
            },
            "rotation_range_deg": None
            if self.rotation is None
            else [
                float(np.degrees(self.rotation[1].min())),
                float(np.degrees(self.rotation[1].max())),
            ],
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


#: Rotations the footprint search tries (every 5°) and scales (geometric, full to smallest).
ANGLES, SCALES = 72, 24
#: Cost of one unit of lost scale against a half-turn away from the preferred heading.
SCALE_WEIGHT = 100.0


def half_widths(points, angles) -> np.ndarray:
    """Half-width of a point set across each direction: max_i |Im(e^{−jφ} z_i)|."""
    z = np.asarray(points, dtype=complex)
    return np.abs((np.exp(-1j * np.asarray(angles))[:, None] * z[None, :]).imag).max(axis=1)


def rho_of(offsets) -> float:
    """The enclosing radius of the shape's offsets from its centre."""
    return float(np.abs(np.asarray(offsets)).max())


def _fits(grid_map, centres, offsets, need, *, chunk: int = 2_000_000) -> np.ndarray:
    """``ok[s, a, k]``: every robot at centres[s] + offsets[a, k, :] has clearance >= need.

    Vectorised over path samples, rotations, scales and robots; chunked over the path so
    the point array stays a few tens of MB.
    """
    per = max(1, chunk // offsets.size)
    out = np.empty((centres.size, *offsets.shape[:2]), dtype=bool)
    for lo in range(0, centres.size, per):
        pts = centres[lo : lo + per, None, None, None] + offsets[None]
        out[lo : lo + per] = (clearance_bound(grid_map, pts) >= need).all(axis=-1)
    return out


@dataclass(frozen=True)
class _Schedule:
    """The formation's pose along the path, by arc length: rotation θ(s) and scale κ(s)."""

    arclength: np.ndarray
    centres: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray


def _footprint_schedule(
    grid_map,
    waypoints,
    offsets,
    *,
    kappa_full,
    kappa_min,
    need,
    heading,
    rotate,
    ahead,
    behind,
    turn_per_sample,
):
    """Rotation and scale along the path that keep every robot's footprint in free space.

    At path samples one cell apart, every rotation on a 5° grid and every scale on a
    geometric grid from full size to the smallest admissible is tested with the rigorous
    clearance bound at every robot (``need`` = body radius plus the grid's error). A pose
    must fit over the window ``[s − behind, s + ahead]`` of arc length, so the formation
    turns and shrinks before a passage and keeps it until through. Among the poses that
    fit, a dynamic programme over the path picks the largest scale first, then the
    rotation nearest ``heading``, turning at most ``turn_per_sample`` grid steps per
    sample. The scale then gets ramps of one metre of radius per metre of path.

    Returns the schedule, or ``None`` and the arc length of the first sample where no
    pose fits.
    """
    pts = np.asarray(waypoints, dtype=complex)
    seg = np.abs(np.diff(pts))
    total = float(seg.sum())
    step = grid_map.resolution
    count = max(2, int(np.ceil(total / step)) + 1)
    s = np.linspace(0.0, total, count)
    knots = np.concatenate([[0.0], np.cumsum(seg)])
    centres = np.interp(s, knots, pts.real) + 1j * np.interp(s, knots, pts.imag)
    angles = heading + (2 * np.pi / ANGLES) * np.arange(ANGLES if rotate else 1)
    scales = np.geomspace(kappa_full, kappa_min, SCALES) if kappa_full > kappa_min else [kappa_full]
    scales = np.asarray(scales, dtype=float)
    rot = np.exp(1j * angles)[:, None, None] * scales[None, :, None] * offsets[None, None, :]
    ok = _fits(grid_map, centres, rot, need)
    ds = total / (count - 1) if count > 1 else step
    n_ahead, n_behind = int(np.ceil(ahead / ds)), int(np.ceil(behind / ds))
    padded = np.pad(ok, ((n_behind, n_ahead), (0, 0), (0, 0)), mode="edge")
    ok = sliding_window_view(padded, n_behind + n_ahead + 1, axis=0).all(axis=-1)
    feasible = ok.any(axis=2)
    if not feasible.any(axis=1).all():
        return None, float(s[int(np.argmin(feasible.any(axis=1)))])
    best = np.argmax(ok, axis=2)  # first True: the largest scale that fits
    kap = scales[best]
    away = np.abs(np.angle(np.exp(1j * (angles - heading))))
    cost = np.where(feasible, SCALE_WEIGHT * (1 - kap / kappa_full) + away[None, :] / np.pi, np.inf)
    # the dynamic programme: J_s(a) = cost_s(a) + min_{|d| <= m} J_{s-1}(a - d) + turn cost
    m = int(turn_per_sample) if rotate else 0
    shifts = np.arange(-m, m + 1)
    jcur = cost[0].copy()
    back = np.zeros((count, angles.size), dtype=np.int64)
    for k in range(1, count):
        cand = np.stack([np.roll(jcur, d) + 0.01 * abs(d) for d in shifts])
        pick = np.argmin(cand, axis=0)
        back[k] = shifts[pick]
        jcur = cost[k] + cand[pick, np.arange(angles.size)]
        if not np.isfinite(jcur).any():
            return None, float(s[k])
    a = np.empty(count, dtype=np.int64)
    a[-1] = int(np.argmin(jcur))
    for k in range(count - 1, 0, -1):
        a[k - 1] = (a[k] - back[k, a[k]]) % angles.size
    theta = angles[0] + (2 * np.pi / ANGLES) * np.concatenate(
        [[a[0]], a[0] + np.cumsum(np.diff(a) - ANGLES * np.round(np.diff(a) / ANGLES))]
    )
    kappa = kap[np.arange(count), a]
    # the turn as a smooth ramp (a moving average over one enclosing radius of path on
    # each side): the leaders then start and stop turning gradually; the fit window
    # ahead and behind covers the difference
    width = max(1, int(np.ceil(rho_of(offsets) * kappa_full / ds)))
    kernel = np.ones(2 * width + 1) / (2 * width + 1)
    theta = np.convolve(np.pad(theta, width, mode="edge"), kernel, mode="valid")
    # ramps: no faster than one metre of radius per metre of path, shrinking in time
    rho = rho_of(offsets)
    idx = np.arange(count) * ds / max(rho, 1e-300)
    up = np.minimum.accumulate(kappa - idx) + idx
    kappa = np.minimum.accumulate((up + idx)[::-1])[::-1] - idx
    # smooth ramps that stay below the fitted scale: a running minimum over ±width
    # then a moving average over the same window (each average is of values at most
    # the scale at its centre)
    eroded = sliding_window_view(np.pad(kappa, width, mode="edge"), 2 * width + 1).min(axis=1)
    kappa = np.convolve(np.pad(eroded, width, mode="edge"), kernel, mode="valid")
    kappa = np.clip(kappa, kappa_min, kappa_full)
    return _Schedule(s, centres, theta, kappa), None


def _arclength(waypoints):
    """``(s, points)`` of a polyline's vertices for interpolation by arc length."""
    pts = np.asarray(waypoints, dtype=complex)
    s = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pts)))])
    return s, pts


def _warp(profile, sched, *, limit, dt):
    """Slow the timed reference where the formation turns or shrinks fast.

    Besides the centre's motion, the outermost robot moves at ρ·v·(κ|dθ/ds| + |dκ/ds|)
    when the reference drives the path at speed v. The speed is capped at
    ``limit / (κ|θ_s| + |κ_s|)`` (``limit`` in 1/s: the allowed extra speed over ρ), the
    time axis is stretched by the slowdown, and the reference is sampled every ``dt``
    again. The cap is reached and left within the profile's acceleration limit. Away from
    turning and shrinking the cruise speed is kept.
    """
    t, pos = profile.timepts, profile.positions
    s_prof = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pos)))])
    s_prof = np.minimum(s_prof, sched.arclength[-1])
    th_s = np.gradient(sched.rotation, sched.arclength) if sched.arclength.size > 1 else 0
    ka_s = np.gradient(sched.scale, sched.arclength) if sched.arclength.size > 1 else 0
    rate = sched.scale * np.abs(th_s) + np.abs(ka_s)
    cap_t = np.interp(s_prof, sched.arclength, limit / np.maximum(rate, 1e-300))
    # reach and leave the slow stretches within the acceleration limit:
    # v²(s) <= min over s' of cap(s')² + 2·a·|s − s'| (two cumulative minima)
    two_a = 2.0 * profile.max_accel
    v2 = np.minimum(cap_t, 1e150) ** 2
    fwd = np.minimum.accumulate(v2 - two_a * s_prof) + two_a * s_prof
    bwd = (np.minimum.accumulate((v2 + two_a * s_prof)[::-1]))[::-1] - two_a * s_prof
    cap_t = np.sqrt(np.maximum(np.minimum(fwd, bwd), 0.0))
    v = np.abs(profile.velocities)
    factor = np.ones_like(v)
    slow = v > cap_t
    factor[slow] = cap_t[slow] / v[slow]
    # stretch each interval by the slowdown at its ends, then sample uniformly again
    stretch = 2.0 / (factor[:-1] + factor[1:]) if t.size > 1 else np.zeros(0)
    t_new = np.concatenate([[0.0], np.cumsum(np.diff(t) * stretch)])
    grid = np.arange(0.0, t_new[-1] + 0.5 * dt, dt)
    s_new = np.interp(grid, t_new, s_prof)
    c_new = np.interp(grid, t_new, pos.real) + 1j * np.interp(grid, t_new, pos.imag)
    return grid, s_new, c_new


def navigate(
    system,
    grid_map,
    start,
    goal,
    *,
    radius: float,
    min_radius: float,
    speed: float,
    robot_radius: float | None = None,
    max_accel: float | None = None,
    scaling_gain: float | None = None,
    settle_time: float | None = None,
    min_spacing: float | None = None,
    dt: float = 0.05,
    positions=None,
    preferred_weight: float = 1.0,
    retries: int = 3,
    safety: bool = False,
    clearance: float | None = None,
    max_speed: float | None = None,
    control_period: float | None = None,
    rotate: bool = True,
    heading: float = 0.0,
    robot=None,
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
        Radius of one robot's body; clearances are reported minus it. Required unless
        ``robot`` gives it.
    max_accel : float, optional
        Acceleration limit of the centre's reference (default: the robot's point
        acceleration, else ``speed`` per second).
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
        ``robot_radius + clearance`` plus the grid's error (√2 cells) from the walls. One
        run, at the cruise speed.
    clearance : float, optional
        The gap the safety filter keeps between two robots' bodies (m); default the
        robot's, else 0.1.
    max_speed : float, optional
        Robots' speed limit with ``safety`` (default the robot's point speed, else twice
        the cruise speed).
    rotate : bool
        Let the formation turn to fit (default): along the path the rotation θ and scale
        κ are chosen so that every robot's body fits the free space, the largest scale
        first, then the rotation nearest ``heading``.
    heading : float
        The preferred rotation of the formation relative to ξ (rad); with
        ``rotate=False`` the only one.
    control_period : float, optional
        Sample period of the deployed loop; default the robot's sample period, else the
        smaller of 0.05 s and half the design's largest stable sample period (rounded
        down to two digits).
    robot : Robot, optional
        The robots (:class:`~lapform.Robot`, or a table of its limits): what is not
        given explicitly comes from it, ``robot_radius`` = ``robot.radius``,
        ``clearance`` = ``robot.clearance``, ``max_speed`` = ``robot.speed`` (the
        controlled point's speed limit), ``control_period`` = ``robot.sample_period``
        and ``max_accel`` = ``robot.acceleration`` (the point's acceleration limit, its
        ``max_acceleration`` for point robots; none when it declares none). An
        explicit value wins, as a scenario's ``[navigation]`` keys do.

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

    if robot is not None:
        from .deploy import _as_robot

        robot = _as_robot(robot)
        robot_radius = robot.radius if robot_radius is None else robot_radius
        clearance = robot.clearance if clearance is None else clearance
        max_speed = robot.speed if max_speed is None else max_speed
        control_period = robot.sample_period if control_period is None else control_period
        max_accel = robot.acceleration if max_accel is None else max_accel
    if robot_radius is None:
        raise InputError("robot_radius is required: give the robots' body radius, or robot=")
    clearance = 0.1 if clearance is None else clearance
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

    # the planner's disk and the footprint carry the grid's own error
    pad = SAFETY * grid_map.resolution
    offsets = xi - centre
    kappa_full = (radius - robot_radius) / rho
    # the formation's half-width across every direction (1° apart): its narrowest is
    # end-on; without rotation only the two axes of the fixed heading count
    widths = half_widths(offsets, np.linspace(0, np.pi, 180, endpoint=False))
    if rotate:
        narrow = float(widths.min())
    else:
        narrow = float(half_widths(offsets, [heading + np.pi / 2, heading]).min())
    footprint = {
        "offsets": offsets,
        "kappa_full": kappa_full,
        "kappa_min": kappa_min,
        "need": robot_radius + pad,
        "heading": float(heading),
        "rotate": bool(rotate),
        "ahead": settle * speed + radius,
        "behind": radius,
        "turn_per_sample": 1,
    }
    sched = None
    # the narrowest the formation can be (end-on, smallest scale) first, then the disk
    end_on = 2 * (kappa_min * float(widths.min()) + robot_radius + pad)
    for r_plan in dict.fromkeys([kappa_min * narrow + robot_radius + pad, min_radius + pad]):
        try:
            path = planning.plan_path(
                grid_map,
                start,
                goal,
                radius=r_plan,
                preferred_radius=radius + pad,
                preferred_weight=preferred_weight,
            )
        except NoPathError as err:
            if sched is None and r_plan == kappa_min * narrow + robot_radius + pad:
                gap = (
                    ""
                    if err.max_radius is None
                    else f" (the widest route is {2 * err.max_radius:.3g} m wide)"
                )
                raise NoPathError(
                    f"{err} — at its smallest scale (min_radius = {min_radius:g} m), turned "
                    f"end-on, the formation needs passages about {end_on:.3g} m wide{gap}; "
                    f"lower min_radius or choose a wider route",
                    radius=r_plan,
                    max_radius=err.max_radius,
                ) from None
            continue
        path = planning.shortcut(path, grid_map, radius=r_plan)
        sched, stuck = _footprint_schedule(grid_map, path.waypoints, **footprint)
        if sched is not None:
            break
    if sched is None:
        need = end_on
        where = np.interp(stuck, *_arclength(path.waypoints))
        raise NoPathError(
            f"no rotation and scale down to min_radius = {min_radius:g} m fits the formation "
            f"through the passage near ({where.real:.2f}, {where.imag:.2f}) "
            f"{stuck:.1f} m along the path: at its smallest scale, turned end-on, it needs "
            f"a passage about {need:.3g} m wide (its {2 * kappa_min * float(widths.min()):.3g} m "
            f"plus the robots' bodies and the grid's error); lower min_radius or widen it",
            radius=min_radius,
            max_radius=None,
        )
    # the followers lag a reference moving at u m/s by about u / λ; keep that lag from
    # turning and shrinking below a tenth of the smallest radius plus the grid's error
    lag_limit = margin * pad / rho
    common = {
        "system": system,
        "grid_map": grid_map,
        "path": path,
        "sched": sched,
        "centre": centre,
        "rho": rho,
        "lag_limit": lag_limit,
        "dt": dt,
        "settle": settle,
        "k": k,
        "radius": radius,
        "min_radius": min_radius,
        "robot_radius": robot_radius,
        "positions": positions,
    }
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
        top = sampled_limits(system)["max_dt"]
        if period >= top:
            raise InputError(
                f"control_period = {period:g} s is at or above the largest stable sample "
                f"period {top:.4g} s of this design; give a shorter control_period, or design "
                "the gains for it ([gains] sample_period)"
            )
        return _drive(
            **common,
            speed=speed,
            accel=accel,
            attempts=1,
            deployed={"dt": period, "max_speed": vmax, "clearance": clearance},
        )
    for attempt in range(retries + 1):
        run = _drive(
            **common,
            speed=speed * 0.5**attempt,
            accel=accel * 0.25**attempt,
            attempts=attempt + 1,
        )
        if run.safe:
            break
    return run


def _drive(
    system,
    grid_map,
    path,
    sched,
    centre,
    rho,
    *,
    lag_limit,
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
    base = planning.speed_profile(path.waypoints, speed=speed, max_accel=accel, dt=dt)
    t_trip, s_trip, c_trip = _warp(base, sched, limit=lag_limit, dt=dt)
    theta_trip = np.interp(s_trip, sched.arclength, sched.rotation)
    kappa_trip = np.interp(s_trip, sched.arclength, sched.scale)
    profile = planning.SpeedProfile(
        timepts=t_trip,
        positions=c_trip,
        velocities=np.gradient(c_trip, t_trip) if t_trip.size > 1 else np.zeros(1, complex),
        corner_speeds=base.corner_speeds,
        duration=float(t_trip[-1]),
        speed=speed,
        max_accel=accel,
        dt=dt,
    )

    # the run: the trip, then a tail to settle at the goal
    tail = int(np.ceil(2 * settle / dt))
    t = np.concatenate([t_trip, t_trip[-1] + dt * np.arange(1, tail + 1)])
    c_ref = np.concatenate([c_trip, np.full(tail, c_trip[-1])])
    theta = np.concatenate([theta_trip, np.full(tail, theta_trip[-1])])
    kappa = np.concatenate([kappa_trip, np.full(tail, kappa_trip[-1])])
    pose = kappa * np.exp(1j * theta)  # the similarity applied to ξ − centre
    rad = kappa * rho + robot_radius
    r1, r2 = system.leaders
    off = xi[[r1, r2]] - centre  # leaders' offsets from the disk centre in the shape
    lead_ref = c_ref[:, None] + pose[:, None] * off[None, :]
    v_lead = np.gradient(lead_ref, t, axis=0)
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

    p0 = (c_ref[0] + pose[0] * (xi - centre)) if positions is None else positions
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
            system, grid_map, p0, t, c_ref, pose, off, robot_radius, deployed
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
        rotation=(t, theta),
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


def _deployed_run(system, grid_map, p0, t, c_ref, pose, off, robot_radius, deployed):
    """The sampled, speed-limited, filtered loop along the planned reference.

    The leaders track their planned positions c(σ) + κ(σ)e^{jθ(σ)}·(ξ_l − centre) with
    feedback;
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
        # the filter keeps the true distance; the rigorous clearance bound the run is
        # judged by can be below it by the grid's error (√2 cells)
        wall_distance=robot_radius + gap + SAFETY * grid_map.resolution,
    )
    lead_ref = c_ref[:, None] + pose[:, None] * off[None, :]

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
        "stops": [[float(a), b] for a, b in run.stop_events],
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


def navigate_scenario(system, options: dict, grid_map=None, *, robot=None) -> NavigationRun:
    """Navigate a system with a scenario's ``[navigation]`` options.

    ``robot`` (the scenario's :class:`~lapform.Robot`) gives what the options do not
    set, as :func:`navigate` takes it.
    """
    gm = grid_map_of(options) if grid_map is None else grid_map
    return navigate(
        system,
        gm,
        options["start"],
        options["goal"],
        radius=options["radius"],
        min_radius=options["min_radius"],
        speed=options["speed"],
        robot_radius=options.get("robot_radius"),
        safety=options.get("safety", False),
        clearance=options.get("clearance"),
        max_speed=options.get("max_speed"),
        control_period=options.get("control_period"),
        robot=robot,
    )
