"""A robot-in-the-loop harness that is not lapform's own model of the robots.

lapform's :meth:`Controller.run` moves unicycles on exact arcs with velocities that
change at once. Robot simulators do not: this harness steps differential-drive robots
the way simple robot simulators do, and drives them with nothing but poses in and
commands out, as a robot loop would:

- **forward Euler**: x += v·cos θ·dt, y += v·sin θ·dt, θ += ω·dt;
- **limits the robot enforces itself**: |v| <= v_max, |ω| <= ω_max, and the wheels'
  acceleration, |Δv| <= a·dt, |Δω| <= α·dt (what is asked beyond them is clipped);
- **one step of actuation delay**: the command computed from the poses at step k acts
  during step k + 1 (the robot executes the previous command while the controller
  computes);
- **measurement noise**: every measured x, y carries Gaussian noise (5 mm by default),
  θ a tenth of that in radians per metre of noise;
- **walls**: a box; a body that would cross a wall is stopped at it (a contact,
  counted).

Point robots (``kinematics="point"``) get the same treatment on their velocity vector.
:func:`placement` and :func:`seeded_start` set a start up (the formation placed in the
robot's box by ``lapform.fit_to_arena``, the leaders on it, the followers anywhere);
:func:`run_start` runs it and returns what was measured, using the controller exactly
as a simulator would (``Controller.step(poses)``) and nothing else of lapform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import pdist

#: Standard deviation of the position noise (m).
NOISE = 0.005

#: The two declared robots the harness runs paper-six as (``lapform.Robot`` keywords):
#: a laboratory unicycle in a 3.2 m x 2 m box, and a wheeled robot with acceleration
#: and turn-rate limits in a 10 m box.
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
#: Simulated seconds per start of each robot.
DURATION = {"lab": 120.0, "wheeled": 150.0}


@dataclass
class Outcome:
    """What one start did, measured by the harness on the true robots."""

    converged: bool
    error: float  # final formation error of the true controlled points (m)
    settle: float  # time the error last went below the threshold (s), nan when never
    closest: float  # closest centre-to-centre distance over the run (m)
    wall: float  # closest centre-to-wall distance (m)
    contacts: int  # steps on which a body hit a wall
    frozen: float  # longest stretch the leaders' reference was held without an event (s)
    events: int  # the controller's events
    steps: int


def formation_error(points: np.ndarray, xi: np.ndarray) -> float:
    """Distance of the points from the nearest similar copy of ξ (least squares)."""
    xc = xi - xi.mean()
    pc = points - points.mean()
    a = np.vdot(xc, pc) / np.vdot(xc, xc)
    return float(np.linalg.norm(pc - a * xc))


def placement(robot, formation):
    """(fit, margin): the formation placed in the robot's box by ``fit_to_arena``, its
    closest pair the safety distance plus 2·look-ahead (any headings keep the centres
    apart), its points the filter's wall distance plus the look-ahead plus 1 cm from the
    walls; ``margin`` is that wall distance, also used for the followers' starts."""
    from lapform import fit_to_arena

    ahead = robot.lookahead if robot.kinematics == "unicycle" else 0.0
    margin = robot.filter_distances[1] + ahead + 0.01
    fit = fit_to_arena(
        formation, robot.arena, safety_distance=robot.safety_distance + 2 * ahead, margin=margin
    )
    return fit, margin


def seeded_start(robot, fit, leaders, margin, rng):
    """(centres, headings) of one start: the placement or its half-turn about the arena's
    centre (a coin toss), leaders on it, followers anywhere (:func:`random_start`)."""
    target = fit.positions if rng.random() < 0.5 else 2 * fit.centre - fit.positions
    ahead = robot.lookahead if robot.kinematics == "unicycle" else 0.0
    gap = robot.safety_distance + 2 * ahead + 0.02
    q, th = random_start(robot, target, leaders, rng, gap=gap, margin=margin)
    return q - ahead * np.exp(1j * th), th


def random_start(robot, targets, leaders, rng, *, gap: float, margin: float):
    """Leaders on their targets, followers anywhere in the arena, all ``gap`` apart."""
    x0, y0, x1, y1 = robot.arena
    n = targets.size
    follow = np.setdiff1d(np.arange(n), leaders)
    for _ in range(100_000):
        q = np.empty(n, dtype=complex)
        q[list(leaders)] = targets[list(leaders)]
        q[follow] = rng.uniform(x0 + margin, x1 - margin, follow.size) + 1j * rng.uniform(
            y0 + margin, y1 - margin, follow.size
        )
        if pdist(np.column_stack([q.real, q.imag])).min() >= gap:
            return q, rng.uniform(-np.pi, np.pi, n)
    raise RuntimeError("no spaced start found")  # pragma: no cover


def run_start(
    controller,
    robot,
    xi,
    centres,
    headings,
    *,
    duration: float,
    rng,
    noise: float = NOISE,
    tol: float = 0.02,
    delay_steps: int = 1,
) -> Outcome:
    """Run one start in the harness; ``centres``/``headings`` are the true initial poses."""
    dt = robot.sample_period
    n = centres.size
    unicycle = robot.kinematics == "unicycle"
    x, y = centres.real.copy(), centres.imag.copy()
    th = headings.copy()
    v = np.zeros(n)
    w = np.zeros(n)
    vel = np.zeros(n, dtype=complex)  # point robots' velocity
    queue = [np.zeros((2, n)) for _ in range(delay_steps)]
    x0, y0, x1, y1 = robot.arena
    r = robot.radius
    steps = math.ceil(duration / dt - 1e-9)
    closest, wall, contacts = math.inf, math.inf, 0
    errors = np.empty(steps + 1)
    sigma = np.empty(steps + 1)
    evented = np.zeros(steps + 1, dtype=bool)
    ahead = robot.lookahead if unicycle else 0.0
    controller.reset()
    for k in range(steps + 1):
        q_true = x + 1j * y + ahead * np.exp(1j * th)
        errors[k] = formation_error(q_true, xi)
        closest = min(closest, float(pdist(np.column_stack([x, y])).min()))
        wall = min(wall, float(np.min([x - x0, x1 - x, y - y0, y1 - y])))
        sigma[k] = controller.reference_time
        if k == steps:
            break
        mx = x + rng.normal(0, noise, n)
        my = y + rng.normal(0, noise, n)
        if unicycle:
            mth = th + rng.normal(0, noise / 10, n)
            cmd = np.asarray(controller.step(np.vstack([mx, my, mth])), dtype=float)
        else:
            u = controller.step(mx + 1j * my)
            cmd = np.vstack([u.real, u.imag])
        evented[k] = bool(controller.last.get("events"))
        queue.append(cmd)
        act = queue.pop(0)
        if unicycle:
            vt = np.clip(act[0], -robot.max_speed, robot.max_speed)
            wt = act[1]
            if robot.max_turn_rate is not None:
                wt = np.clip(wt, -robot.max_turn_rate, robot.max_turn_rate)
            if robot.max_acceleration is not None:
                vt = v + np.clip(vt - v, -robot.max_acceleration * dt, robot.max_acceleration * dt)
            if robot.max_angular_acceleration is not None:
                a = robot.max_angular_acceleration * dt
                wt = w + np.clip(wt - w, -a, a)
            v, w = vt, wt
            nx = x + v * np.cos(th) * dt
            ny = y + v * np.sin(th) * dt
            th = th + w * dt
        else:
            target = act[0] + 1j * act[1]
            speed = np.abs(target)
            target = np.where(speed > robot.max_speed, target * robot.max_speed / speed, target)
            if robot.max_acceleration is not None:
                dv = target - vel
                cap = robot.max_acceleration * dt
                mag = np.abs(dv)
                dv = np.where(mag > cap, dv * cap / np.maximum(mag, 1e-300), dv)
                target = vel + dv
            vel = target
            nx, ny = x + vel.real * dt, y + vel.imag * dt
        cx = np.clip(nx, x0 + r, x1 - r)
        cy = np.clip(ny, y0 + r, y1 - r)
        contacts += int(np.any((cx != nx) | (cy != ny)))
        x, y = cx, cy
    below = errors < tol
    settle = math.nan
    if below[-1]:
        above = np.flatnonzero(~below)
        settle = 0.0 if above.size == 0 else float((above[-1] + 1) * dt)
    frozen = _frozen_without_event(sigma, evented, dt, controller.events)
    return Outcome(
        converged=bool(below[-1]),
        error=float(errors[-1]),
        settle=settle,
        closest=closest,
        wall=wall,
        contacts=contacts,
        frozen=frozen,
        events=len(controller.events),
        steps=steps,
    )


def _frozen_without_event(
    sigma, evented, dt, events=(), window: float = 5.0, rate: float = 0.05
) -> float:
    """Longest stretch (s), of ``window`` or more, over which the leaders' reference
    advanced at less than ``rate`` of real time without an event saying so: an event in
    the stretch's first ``window`` seconds, or a governor hold or stall announced before
    the stretch and not ended by its start, announces the whole stretch."""
    k = max(1, round(window / dt))
    if sigma.size <= k:
        return 0.0
    slow = (sigma[k:] - sigma[:-k]) < rate * window  # window [i, i + k]
    marks = np.concatenate([[0], np.cumsum(evented)])
    edges = np.diff(np.concatenate([[0], slow.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    held = ("governor", "stall")
    streaks = [(t, kind, "ended" in msg) for t, kind, msg in events if kind in held]
    worst = 0.0
    for a, b in zip(starts, ends, strict=True):
        announced = marks[min(a + k + 1, marks.size - 1)] - marks[a] > 0
        if not announced:
            t0 = a * dt
            for kind in ("governor", "stall"):
                mine = [(t, end) for t, kd, end in streaks if kd == kind and t <= t0 + 1e-9]
                if mine and not mine[-1][1]:  # announced before, not ended by the start
                    announced = True
        if not announced:
            worst = max(worst, (b - a - 1) * dt + window)
    return float(worst)
