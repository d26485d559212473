"""An inter-robot safety filter: control barrier functions, one sparse QP per step
(:ref:`concepts-deployment`).

Every pair of robots closer than a sensing radius R gets the barrier
h_ij = |p_i − p_j|² − d_s² [1]_, and every robot near a wall one barrier per occupied
cell within R. On a sampled single integrator (p[k+1] = p[k] + h·u[k]) the filter keeps
the discrete barrier condition [2]_

    h_ij(p[k+1]) ≥ (1 − γ) h_ij(p[k])

through the linear condition 2h (p_i − p_j)·(u_i − u_j) ≥ −γ h_ij: h_ij is a convex
quadratic of the command, so it lies above its tangent, and the condition holds along the
whole straight segment between samples, not only at them. A pair outside R cannot reach
d_s in one step when R ≥ d_s + 2·v_max·h, so with the speed limit inside the QP (an
octagon inscribed in the disk |u_i| ≤ v_max) the guarantee covers every pair. The filter
changes the nominal command as little as possible (least squares), solves only when the
nominal command breaks a constraint, checks the solver's answer against the barrier
itself, and stops the team (u = 0, always safe for h ≥ 0) when the QP is infeasible or
its answer is not safe, recording the event.

The QP separates over the groups of robots that pair rows couple (connected components
of the pair graph): a group whose rows all hold keeps its nominal commands, which are
its own optimum, and only the groups with a broken row are solved. Their target is the
nominal command scaled into the speed octagon, and a robot's octagon rows (and
acceleration rows) enter the QP only once its command leaves them: first those whose
target does, then those the answer pushes out, re-solved until none is. That is the
answer of the QP with every row, on a QP that is mostly barrier rows.

Robots that cannot change velocity at once (an acceleration limit a) get two more
things: the QP keeps every command within a·h of the previous one, and γ is at most
a·h / v_max, so a pair at the speed limit that meets its barrier can follow the
barrier's exponential approach by braking within a (the approach asks for a
deceleration of (γ/h)·v_max); the sensing radius covers every pair whose barrier can
bind. A step whose QP has no answer within the acceleration limit brakes every robot as
hard as allowed. Unicycles pass their headings: their centres move only along the
heading, ṗ_i = e^{jθ_i}·Re(u_i e^{−jθ_i}) for a command u_i of the point ahead of the
axle, and the barriers constrain that motion of the centres themselves; or, with
``sideways`` = l'/l in (0, 1], the motion of points l' ahead of the axles,
e^{jθ}·(Re(u e^{−jθ}) + j·(l'/l)·Im(u e^{−jθ})), which lets a robot that faces a
wall or another robot turn away (its centres keep d_s when those points keep d_s + 2l').

References
----------
.. [1] L. Wang, A. D. Ames and M. Egerstedt, "Safety barrier certificates for collisions-
   free multirobot systems", IEEE T-RO 33(3), 2017.
.. [2] A. Agrawal and K. Sreenath, "Discrete control barrier functions for
   safety-critical control of discrete systems", RSS 2017.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ._validation import (
    LARGEST_LENGTH,
    as_angles,
    as_box,
    as_choice,
    as_complex_vector,
    as_float,
    as_int,
)
from .exceptions import InputError

__all__ = ["SafetyFilter", "SafetyStep"]

#: The speed limit enters the QP as an octagon inscribed in the disk |u| <= v_max.
_OCTAGON = np.exp(1j * np.pi / 4 * np.arange(4))
_OCTAGON_HALF_WIDTH = math.cos(math.pi / 8)
_NONE, _NONE_F = np.zeros(0, dtype=np.int64), np.zeros(0)
#: OSQP adapts its step every this many iterations (its default adapts by wall time, so
#: it would not be reproducible).
_RHO_INTERVAL = 50


def limit_speed(u: np.ndarray, max_speed: float) -> np.ndarray:
    """Each command scaled to |u_i| <= max_speed, its direction kept."""
    speed = np.abs(u)
    over = speed > max_speed
    # the factor is at most 1, so a huge max_speed cannot overflow u
    return np.where(over, u * (max_speed / np.where(over, speed, max_speed)), u)


@dataclass(frozen=True)
class SafetyStep:
    """What the filter did at one step.

    Attributes
    ----------
    status : str
        ``"inactive"`` (the nominal command was already safe), ``"solved"`` (the QP changed
        it), ``"stopped"`` (infeasible or unsafe QP answer: every robot stopped).
    constraints : int
        Barrier constraints considered (pairs and walls).
    change : float
        Largest change of one robot's command, max_i |u_i − u_i,nom| (m/s).
    min_barrier : float
        Smallest h over the constraints considered (m²); ``inf`` when none.
    message : str
        Why the team was stopped, when it was.
    """

    status: str
    constraints: int
    change: float
    min_barrier: float
    message: str = ""

    @property
    def active(self) -> bool:
        """The filter changed the nominal command."""
        return self.status != "inactive"


@dataclass(eq=False)
class SafetyFilter:
    """Minimally invasive barrier-function filter for a team of planar robots.

    Parameters
    ----------
    safety_distance : float
        d_s, the smallest allowed centre-to-centre distance between two robots (m), say
        two body radii plus a clearance.
    max_speed : float
        v_max (m/s); the filtered command of every robot satisfies |u_i| <= v_max.
    sensing_radius : float, optional
        R: pairs (and walls) farther than R are not constrained. Default
        ``max(2·d_s, d_s + 4·v_max·dt)`` at the step's dt; a given R below
        ``d_s + 2·v_max·dt`` is refused at the step (a pair could jump the barrier).
    gamma : float, optional
        γ in (0, 1]: how fast a barrier may shrink per step, h[k+1] >= (1 − γ) h[k].
        Default 0.3, or ``min(0.3, a·dt / v_max)`` with ``max_acceleration``.
    grid_map : GridMap, optional
        Walls: the occupied cells (each covered by a disk of half its diagonal) and the
        map's border (the outside counts as occupied).
    wall_distance : float, optional
        Smallest distance from a robot's centre to a wall (m); default d_s / 2.
    solver : {"proxqp", "osqp", "clarabel"}
        The QP solver. Default ProxQP (proxsuite's sparse proximal augmented Lagrangian,
        stopped at residuals of 1e-9), chosen by measurement: analysis/bench_deploy.py
        times the three on a crowd of 100 robots where every robot binds. OSQP (ADMM,
        polished) and Clarabel (interior point) on request; when ProxQP or OSQP fails or
        its answer fails the barrier check, Clarabel decides the step.
    walls_per_robot : int
        Nearest occupied cells constrained per robot.
    max_acceleration : float, optional
        a (m/s²): every command stays within a·dt of the previous one (pass
        ``previous=`` to :meth:`filter`), and the default γ is ``min(0.3, a·dt /
        v_max)`` at the step's dt.
    arena : (x_min, y_min, x_max, y_max), optional
        A box whose four sides are walls (no map needed); centres keep
        ``wall_distance`` from them.

    Examples
    --------
    Two robots driving at each other are slowed before they touch:

    >>> import numpy as np
    >>> f = SafetyFilter(0.5, max_speed=1.0)
    >>> p = np.array([0.0, 0.8])
    >>> u, info = f.filter(p, np.array([1.0, -1.0]), dt=0.1)
    >>> info.status, bool(abs((p[1] + 0.1 * u[1]) - (p[0] + 0.1 * u[0])) >= 0.5)
    ('solved', True)
    """

    safety_distance: float
    max_speed: float
    sensing_radius: float | None = None
    gamma: float | None = None
    grid_map: object = None
    wall_distance: float | None = None
    solver: str = "proxqp"
    walls_per_robot: int = 8
    max_acceleration: float | None = None
    arena: tuple | None = None
    _walls: object = field(default=None, init=False, repr=False)
    _border: object = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self.safety_distance = as_float(
            self.safety_distance, "safety_distance", positive=True, maximum=LARGEST_LENGTH
        )
        self.max_speed = as_float(
            self.max_speed, "max_speed", positive=True, maximum=LARGEST_LENGTH
        )
        if self.sensing_radius is not None:
            self.sensing_radius = as_float(
                self.sensing_radius, "sensing_radius", positive=True, maximum=LARGEST_LENGTH
            )
        if self.gamma is not None:
            self.gamma = as_float(self.gamma, "gamma", positive=True)
            if self.gamma > 1:
                raise InputError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.max_acceleration is not None:
            self.max_acceleration = as_float(
                self.max_acceleration, "max_acceleration", positive=True
            )
        self.solver = as_choice(self.solver, "solver", tuple(_SOLVERS))
        self.walls_per_robot = as_int(self.walls_per_robot, "walls_per_robot", minimum=1)
        if self.wall_distance is None:
            self.wall_distance = self.safety_distance / 2
        else:
            self.wall_distance = as_float(
                self.wall_distance, "wall_distance", positive=True, maximum=LARGEST_LENGTH
            )
        if self.grid_map is not None:
            from scipy.spatial import cKDTree

            from .planning import _as_grid_map

            gm = self.grid_map = _as_grid_map(self.grid_map)
            rows, cols = np.nonzero(gm.occupied)
            centres = gm.origin + gm.resolution * (cols + 1j * rows)
            self._walls = (
                cKDTree(np.column_stack([centres.real, centres.imag])) if centres.size else None,
                centres,
                self.wall_distance + gm.resolution / math.sqrt(2.0),
            )
            # the outside of the map counts as occupied: its four sides are walls too
            half = gm.resolution / 2
            r_max, c_max = gm.occupied.shape
            lo = gm.origin - half * (1 + 1j)
            hi = gm.origin + gm.resolution * ((c_max - 1) + 1j * (r_max - 1)) + half * (1 + 1j)
            self._border = (np.array([1, -1, 1j, -1j]), np.array([lo, hi, lo, hi]))
        if self.arena is not None:
            if self.grid_map is not None:
                raise InputError("give the walls as grid_map or as arena, not both")
            box = self.arena = as_box(self.arena, "arena")
            lo, hi = complex(box[0], box[1]), complex(box[2], box[3])
            self._border = (np.array([1, -1, 1j, -1j]), np.array([lo, hi, lo, hi]))

    # ------------------------------------------------------------------ constraints

    def _checked(self, positions, dt) -> tuple[np.ndarray, float]:
        """Finite positions as a complex vector and a positive dt whose step is finite."""
        z = as_complex_vector(positions, "positions", noun="positions", largest=LARGEST_LENGTH)
        dt = as_float(dt, "dt", positive=True)
        reach = 4 * self.max_speed * dt
        if not math.isfinite(reach) or not math.isfinite(float(np.abs(z).max(initial=0.0)) + reach):
            raise InputError(
                f"dt = {dt:g} s is too large: a robot at {self.max_speed:g} m/s would move "
                f"{self.max_speed * dt:g} m in one step"
            )
        radius = self.radius(dt)
        if not math.isfinite(radius) or radius > LARGEST_LENGTH:
            accel = self.max_acceleration
            why = "" if accel is None else f" and max_acceleration {accel:g} m/s² (braking v²/a)"
            raise InputError(
                f"the sensing radius at dt = {dt:g} s would be {radius:g} m, beyond "
                f"{LARGEST_LENGTH:g} m: set by max_speed {self.max_speed:g} m/s{why}; give "
                "the limits of a real robot"
            )
        return z, dt

    def gamma_at(self, dt: float) -> float:
        """γ used at sample period dt: the given one, else 0.3, or min(0.3, a·dt / v_max)
        with an acceleration limit (braking within a follows the barrier)."""
        if self.gamma is not None:
            return self.gamma
        if self.max_acceleration is None:
            return 0.3
        gamma = min(0.3, self.max_acceleration * dt / self.max_speed)
        if not gamma > 0:
            raise InputError(
                f"max_acceleration·dt / max_speed = {self.max_acceleration:g}·{dt:g} / "
                f"{self.max_speed:g} underflows to 0: γ = 0 would never let a broken barrier "
                "recover; give a larger max_acceleration or dt, or gamma= itself"
            )
        return gamma

    def radius(self, dt: float) -> float:
        """The sensing radius used at sample period dt."""
        reach = self.safety_distance + 2 * self.max_speed * dt
        if self.sensing_radius is None:
            out = max(2 * self.safety_distance, self.safety_distance + 4 * self.max_speed * dt)
            if self.max_acceleration is not None:
                # every pair whose barrier can bind closing at 2·v_max:
                # 2·dt·r·2v >= γ (r² − d²)  <=>  r <= c + sqrt(c² + d²), c = 2·v·dt / γ
                c = 2 * self.max_speed * dt / self.gamma_at(dt)
                bind = c + math.sqrt(c * c + self.safety_distance**2)
                out = max(out, bind + 2 * self.max_speed * dt)
            return out
        if self.sensing_radius < reach:
            raise InputError(
                f"sensing_radius {self.sensing_radius:g} m is too small for dt = {dt:g} s: two "
                f"robots at {self.max_speed:g} m/s close {2 * self.max_speed * dt:g} m per step, "
                f"so R must be at least d_s + 2·v_max·dt = {reach:g} m"
            )
        return self.sensing_radius

    def pairs(self, positions, dt: float) -> np.ndarray:
        """Index pairs (i < j) closer than the sensing radius, shape (m, 2)."""
        return self._pairs(*self._checked(positions, dt))

    def _pairs(self, z: np.ndarray, dt: float) -> np.ndarray:
        from scipy.spatial import cKDTree

        tree = cKDTree(np.column_stack([z.real, z.imag]))
        return tree.query_pairs(self.radius(dt), output_type="ndarray").reshape(-1, 2)

    def _wall_points(self, z: np.ndarray, dt: float):
        """(robot index, obstacle point) of the nearest occupied cells within reach."""
        if self._walls is None or self._walls[0] is None:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=complex), 0.0
        tree, centres, dist = self._walls
        reach = dist + max(self.safety_distance, 4 * self.max_speed * dt)
        k = min(self.walls_per_robot, centres.size)
        d, idx = tree.query(np.column_stack([z.real, z.imag]), k=k, distance_upper_bound=reach)
        d, idx = d.reshape(z.size, -1), idx.reshape(z.size, -1)
        robot, slot = np.nonzero(np.isfinite(d))
        return robot, centres[idx[robot, slot]], dist

    def constraints(self, positions, dt: float, *, headings=None, sideways: float = 0.0):
        """The barrier rows G u >= b on the stacked command [Re u; Im u].

        Returns ``(G, b, h, barrier)``: G sparse (m, 2n), b (m,), the barriers h (m,) and
        ``barrier(q)``, the same m barriers evaluated at other positions q. With
        ``headings`` (unicycles) the rows constrain the centres' motion
        e^{jθ}·Re(u e^{−jθ}).
        """
        z, dt = self._checked(positions, dt)
        return self._constraints(z, dt, self._motion(headings, sideways, z.size))

    @classmethod
    def _motion(cls, headings, sideways, n: int):
        """(e^{jθ}, l'/l) of checked headings, or None: the constrained points move at
        e^{jθ}·(Re(u e^{−jθ}) + j·(l'/l)·Im(u e^{−jθ}))."""
        c = cls._directions(headings, n)
        if c is None:
            return None
        k = as_float(sideways, "sideways", minimum=0.0)
        if k > 1:
            raise InputError(f"sideways must be in [0, 1] (l'/l), got {k}")
        return c, k

    @staticmethod
    def _directions(headings, n: int):
        """e^{jθ} of checked headings, or None."""
        return None if headings is None else np.exp(1j * as_angles(headings, n))

    def _constraints(self, z: np.ndarray, dt: float, motion=None):
        """:meth:`constraints` of checked positions, dt and :meth:`_motion`."""
        rows = self._rows(z, dt, motion)
        return rows.matrix(np.arange(z.size)), rows.b, rows.h, rows.barrier

    def _rows(self, z: np.ndarray, dt: float, motion=None) -> _Rows:
        """The barrier rows of checked positions, dt and :meth:`_motion`, as entries."""
        n = z.size
        pr = self._pairs(z, dt)
        i, j = pr[:, 0], pr[:, 1]
        robot, obst, dist = self._wall_points(z, dt)
        ds2 = self.safety_distance**2
        # map sides within reach: h = n·(q − side) − wall_distance, linear in q
        if self._border is not None:
            normal, anchor = self._border
            reach = self.wall_distance + max(self.safety_distance, 4 * self.max_speed * dt)
            gap = (np.conj(normal)[None, :] * (z[:, None] - anchor[None, :])).real
            side_robot, side = np.nonzero(gap < reach)
            side_normal, side_anchor = normal[side], anchor[side]
        else:
            side_robot = np.zeros(0, dtype=np.int64)
            side_normal = side_anchor = np.zeros(0, dtype=complex)

        def barrier(q):
            return np.concatenate(
                [
                    np.abs(q[i] - q[j]) ** 2 - ds2,
                    np.abs(q[robot] - obst) ** 2 - dist**2,
                    (np.conj(side_normal) * (q[side_robot] - side_anchor)).real
                    - self.wall_distance,
                ]
            )

        delta, dw = z[i] - z[j], z[robot] - obst
        m, w, b = i.size, robot.size, side_robot.size
        # one entry (row, robot, g) per robot a row involves, g = ∂(row)/∂(robot's motion)
        ent_row = np.concatenate(
            [np.arange(m), np.arange(m), m + np.arange(w), m + w + np.arange(b)]
        )
        ent_robot = np.concatenate([i, j, robot, side_robot])
        ent_g = dt * np.concatenate([2 * delta, -2 * delta, 2 * dw, side_normal])
        if motion is not None:
            # the guarded point moves at M·u, M = R(θ) diag(1, k) R(θ)ᵀ: g·M on the command
            c, k = motion
            cr = c[ent_robot]
            body = np.conj(cr) * ent_g
            ent_g = cr * (body.real + 1j * k * body.imag)
        h = barrier(z)
        return _Rows(ent_row, ent_robot, ent_g, -self.gamma_at(dt) * h, h, barrier, pr, n)

    # ------------------------------------------------------------------ the filter

    def filter(
        self, positions, nominal, *, dt: float, headings=None, sideways=0.0, previous=None
    ) -> tuple[np.ndarray, SafetyStep]:
        """The safe command nearest to ``nominal``.

        Parameters
        ----------
        positions : array_like of complex, shape (n,)
            The robots' positions (unicycles with ``headings``: their centres).
        nominal : array_like of complex, shape (n,)
            The commanded velocities; they are first scaled into |u_i| <= v_max (and,
            with ``max_acceleration`` and ``previous``, moved within a·dt of it).
        dt : float
            Sample period (s).
        headings : array_like of float, shape (n,), optional
            Unicycles: θ_i. The commands are then the velocities of points l ahead of the
            axles and the barriers keep ``positions`` apart: the centres, or points l'
            ahead of the axles with ``sideways`` = l'/l.
        sideways : float
            l'/l in [0, 1] (unicycles): how much of a command's sideways part moves the
            constrained points (0: they are the centres).
        previous : array_like of complex, shape (n,), optional
            The commands of the previous step (needed for the acceleration limit;
            default: no limit on this step).

        Returns
        -------
        u : ndarray of complex, shape (n,)
        info : SafetyStep

        Notes
        -----
        The pairs come from a k-d tree (O(n log n)); the QP has 2n variables, one row per
        constrained pair or wall cell, 4n speed rows (and 4n acceleration rows), and is
        solved only on the steps where the nominal command breaks a barrier. Positions
        and commands must be finite and as many, and dt positive and small enough that a
        step's reach is finite (InputError otherwise); a solver that fails stops the team
        with the reason (an acceleration-limited team brakes as hard as it may).
        """
        z, dt = self._checked(positions, dt)
        n = z.size
        u0 = as_complex_vector(nominal, "nominal", length=n, noun="commands")
        c = self._motion(headings, sideways, n)
        prev, step = None, None
        if previous is not None:
            prev = as_complex_vector(previous, "previous", length=n, noun="commands")
        if prev is not None and self.max_acceleration is not None:
            # a previous command beyond the speed limit was never one this filter sent:
            # braking from it could not keep |u| <= v_max, so it counts at the limit
            prev = limit_speed(prev, self.max_speed)
            step = self.max_acceleration * dt
            u0 = prev + limit_speed(u0 - prev, step)
        u0 = limit_speed(u0, self.max_speed)
        rows = self._rows(z, dt, c)
        h, barrier, gamma = rows.h, rows.barrier, self.gamma_at(dt)
        min_h = float(h.min()) if h.size else math.inf
        broken = rows.broken(u0)
        if not broken.any():
            return u0, SafetyStep("inactive", int(h.size), 0.0, min_h)
        # the QP separates over the groups of robots its pair rows couple: a group whose
        # rows all hold keeps its nominal command (its own optimum); only the others solve
        team = rows.coupled(broken)
        gmat, b = rows.entries(team), rows.b[rows.of(team)]
        sub_prev = None if prev is None else prev[team]
        target = _into_octagon(u0[team], self.max_speed)
        x0 = np.concatenate([target.real, target.imag])
        x, why = self._solve(gmat, b, x0, team.size, sub_prev, step)
        if x is None and min_h < 0:
            why = self._violated(z, h, dt) + "; " + why
        if x is not None:
            u = u0.copy()
            u[team] = x[: team.size] + 1j * x[team.size :]
            why = self._unsafe(z, u, dt, h, barrier, gamma, c, prev, step)
            if why and self.solver != "clarabel":
                retry, _ = _solve_clarabel(self._qp(gmat, b, team.size, sub_prev, step), x0)
                if retry is not None:
                    u[team] = retry[: team.size] + 1j * retry[team.size :]
                    why = self._unsafe(z, u, dt, h, barrier, gamma, c, prev, step)
            if not why:
                change = float(np.abs(u - u0).max())
                return u, SafetyStep("solved", int(h.size), change, min_h)
        if step is None:
            stop = np.zeros_like(u0)
        else:  # brake as hard as the acceleration limit allows
            stop = prev - limit_speed(prev, step)
            why += f"; braking at {self.max_acceleration:g} m/s²"
        change = float(np.abs(stop - u0).max())
        return stop, SafetyStep("stopped", int(h.size), change, min_h, why)

    def _violated(self, z: np.ndarray, h: np.ndarray, dt: float) -> str:
        """What is already inside its safety distance (the most violated barrier)."""
        k = int(np.argmin(h))
        pr = self._pairs(z, dt)
        if k < pr.shape[0]:
            i, j = pr[k]
            return (
                f"robots {i} and {j} are already {abs(z[i] - z[j]):.3g} m apart, inside the "
                f"safety distance {self.safety_distance:g} m"
            )
        return (
            "a robot is already inside the wall distance "
            f"{self.wall_distance:g} m of a wall (or outside the walls)"
        )

    def _unsafe(self, z, u, dt, h, barrier, gamma, c=None, prev=None, step=None) -> str:
        """Check a solver's command against the barriers themselves ('' when safe)."""
        top = float(np.abs(u).max())
        if top > self.max_speed * (1 + 1e-6):
            return f"the QP answer exceeds the speed limit ({top:.4g} m/s)"
        if step is not None:
            jump = float(np.abs(u - prev).max())
            if jump > step + 1e-6:
                return f"the QP answer exceeds the acceleration limit ({jump / dt:.4g} m/s²)"
        if c is None:
            move = u
        else:
            body = c[0].conj() * u
            move = c[0] * (body.real + 1j * c[1] * body.imag)
        h_next = barrier(z + dt * move)
        tol = 1e-9 * self.safety_distance**2
        bad = np.flatnonzero(h_next < (1 - gamma) * h - tol)
        if bad.size:
            return f"the QP answer breaks barrier {int(bad[0])} (h = {h_next[bad[0]]:.3g} m²)"
        return ""

    def _qp(self, g, b, n, prev=None, step=None, robots=None) -> _QP:
        """The QP on n robots' stacked commands: the barrier rows ``g`` = (row, column,
        value) entries with G x >= b, then the speed octagon (and the acceleration octagon
        around ``prev``) of ``robots`` (default all) as two-sided rows."""
        k = np.arange(n) if robots is None else np.asarray(robots, dtype=np.int64)
        r, m = k.size, b.size
        o_row, o_col, o_val = _octagon_entries(k, n) if r else (_NONE, _NONE, _NONE_F)
        parts = [g, (m + o_row, o_col, o_val)]
        cap = np.full(4 * r, self.max_speed * _OCTAGON_HALF_WIDTH)
        # a small tightening keeps the solver's tolerance inside the true constraint
        tight = 1e-7 * max(1.0, float(np.abs(b).max(initial=0.0)))
        lo, hi = [b + tight, -cap], [np.full(m, np.inf), cap]
        if step is not None:
            x = np.concatenate([prev.real, prev.imag])
            centre = np.bincount(o_row, o_val * x[o_col], minlength=4 * r)
            # kept inside by the solver's absolute tolerance (1e-6)
            reach = max(step * _OCTAGON_HALF_WIDTH - 2e-6, 0.5 * step * _OCTAGON_HALF_WIDTH)
            parts.append((m + 4 * r + o_row, o_col, o_val))
            lo.append(centre - reach)
            hi.append(centre + reach)
        row, col, val = (np.concatenate(v) for v in zip(*parts, strict=True))
        return _QP(row, col, val, np.concatenate(lo), np.concatenate(hi), 2 * n)

    def _outside(self, x, n, prev=None, step=None) -> np.ndarray:
        """Robots whose command in x leaves the speed octagon (or the acceleration octagon
        around ``prev``), a boolean mask; 1e-7 relative to spare."""
        u = x[:n] + 1j * x[n:]
        out = _octagon_gauge(u) > self.max_speed * _OCTAGON_HALF_WIDTH * (1 + 1e-7)
        if step is not None:
            out |= _octagon_gauge(u - prev) > step * _OCTAGON_HALF_WIDTH - 1e-6
        return out

    def _solve(self, gmat, b, x0, n, prev=None, step=None):
        """Least squares: min |x − x0|² s.t. G x >= b and the speed (and acceleration)
        octagons. A robot's octagon rows enter only once its command leaves them (first
        the robots whose x0 does, then those the answer pushes out, re-solved until none
        is): the answer of the QP with every row, on a QP that is mostly barrier rows."""
        need = self._outside(x0, n, prev, step)
        while True:
            qp = self._qp(gmat, b, n, prev, step, np.flatnonzero(need))
            x, why = self._solve_qp(qp, x0)
            if x is None:
                return x, why
            more = self._outside(x, n, prev, step) & ~need
            if not more.any():
                return x, why
            need |= more

    def _solve_qp(self, qp: _QP, x0):
        """One QP by the chosen solver: its answer, or (None, why)."""
        x, why = _SOLVERS[self.solver](qp, x0)
        if x is not None or self.solver == "clarabel":
            return x, why
        # a first-order or proximal method can stall on a degenerate QP; the interior-point
        # solver decides it
        x, why2 = _solve_clarabel(qp, x0)
        return x, (why2 if x is None else "")


@dataclass(frozen=True)
class _Rows:
    """Barrier rows G u >= b as entries: row ``row[e]`` has ∂/∂(robot ``robot[e]``'s
    command) = ``g[e]`` (complex: the Re and Im columns); ``pairs`` couple two robots."""

    row: np.ndarray
    robot: np.ndarray
    g: np.ndarray
    b: np.ndarray
    h: np.ndarray
    barrier: object
    pairs: np.ndarray
    n: int

    def broken(self, u: np.ndarray) -> np.ndarray:
        """Rows the commands u break, a boolean mask."""
        terms = (np.conj(self.g) * u[self.robot]).real
        return np.bincount(self.row, terms, minlength=self.b.size) < self.b

    def coupled(self, broken: np.ndarray) -> np.ndarray:
        """Sorted robots in the groups (connected by pair rows) that hold a broken row."""
        first = np.zeros(self.b.size, dtype=np.int64)
        first[self.row] = self.robot  # any robot of the row: its group is the row's
        label = _components(self.pairs, self.n)
        hit = np.zeros(self.n, dtype=bool)
        hit[label[first[broken]]] = True
        return np.flatnonzero(hit[label])

    def of(self, team: np.ndarray) -> np.ndarray:
        """The rows of the robots in ``team`` (sorted): a row's robots share a group."""
        inside = np.zeros(self.n, dtype=bool)
        inside[team] = True
        keep = np.zeros(self.b.size, dtype=bool)
        keep[self.row[inside[self.robot]]] = True
        return np.flatnonzero(keep)

    def entries(self, team: np.ndarray):
        """G on the stacked commands [Re u; Im u] of ``team`` (sorted) as (row, column,
        value) entries, its rows :meth:`of` the team, in order."""
        keep = self.of(team)
        new_row = np.full(self.b.size, -1, dtype=np.int64)
        new_row[keep] = np.arange(keep.size)
        new_col = np.full(self.n, -1, dtype=np.int64)
        new_col[team] = np.arange(team.size)
        e = new_col[self.robot] >= 0
        r, k, g = new_row[self.row[e]], new_col[self.robot[e]], self.g[e]
        return (
            np.concatenate([r, r]),
            np.concatenate([k, team.size + k]),
            np.concatenate([g.real, g.imag]),
        )

    def matrix(self, team: np.ndarray) -> sp.csc_array:
        """:meth:`entries` as a sparse matrix."""
        row, col, val = self.entries(team)
        return sp.csc_array((val, (row, col)), shape=(self.of(team).size, 2 * team.size))


@dataclass(frozen=True)
class _QP:
    """min ½|x − x0|² s.t. lo <= A x <= hi, A given by (row, col, val) entries."""

    row: np.ndarray
    col: np.ndarray
    val: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    size: int

    def csc(self) -> sp.csc_matrix:
        """A in CSC with 32-bit indices, as the solvers take it, assembled without
        scipy's general conversions (this runs every step)."""
        val = self.val
        order = np.lexsort((self.row, self.col))
        indptr = np.zeros(self.size + 1, dtype=np.int32)
        np.cumsum(np.bincount(self.col, minlength=self.size), out=indptr[1:])
        shape = (self.lo.size, self.size)
        return sp.csc_matrix((val[order], self.row[order].astype(np.int32), indptr), shape)


def _components(pairs: np.ndarray, n: int) -> np.ndarray:
    """The connected components of n robots joined by ``pairs`` (m, 2): each robot's
    label is the smallest robot of its component.

    Minimum-label propagation with full path compression, vectorised: a round gives every
    robot the smallest label across its pairs and then follows labels to their fixed
    point, so labels stay robots of the same component and a round that changes nothing
    leaves every pair with one label. A few rounds suffice (the smallest label travels
    about twice as far each round); at the step's sizes this costs a tenth of
    ``scipy.sparse.csgraph.connected_components``, whose input checks dominate there.
    """
    label = np.arange(n)
    i, j = pairs[:, 0], pairs[:, 1]
    while True:
        low = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        while True:  # path compression: follow labels to a fixed point
            nxt = new[new]
            if np.array_equal(nxt, new):
                break
            new = nxt
        if np.array_equal(new, label):
            return label
        label = new


def _octagon_gauge(u: np.ndarray) -> np.ndarray:
    """max_k |Re(e^{−jkπ/4} u)|: u is inside the octagon of half-width c iff this <= c."""
    return np.abs((np.conj(_OCTAGON)[:, None] * u[None, :]).real).max(axis=0)


def _into_octagon(u: np.ndarray, max_speed: float) -> np.ndarray:
    """Each command scaled (direction kept) into the speed octagon inscribed in
    |u| <= max_speed."""
    gauge = _octagon_gauge(u)
    cap = max_speed * _OCTAGON_HALF_WIDTH
    return np.where(gauge > cap, u * (cap / np.where(gauge > cap, gauge, 1.0)), u)


def _octagon_entries(robots: np.ndarray, n: int):
    """(row, column, value) of the four rows Re(e^{−jkπ/4} u_i) of each robot in
    ``robots`` (row k·r + t for robot t) on [Re u; Im u]."""
    r = robots.size
    rows = np.tile(np.arange(4 * r), 2)
    cols = np.concatenate([np.tile(robots, 4), n + np.tile(robots, 4)])
    vals = np.concatenate([np.repeat(_OCTAGON.real, r), np.repeat(_OCTAGON.imag, r)])
    return rows, cols, vals


def _failure(status: str) -> str:
    """The stop message for a solver status."""
    if "infeasible" in status.lower():
        return (
            "the safety QP is infeasible: no command within the speed (and acceleration) "
            "limit keeps every barrier"
        )
    return f"the safety QP was not solved ({status})"


@functools.lru_cache(maxsize=8)
def _identity(size: int) -> sp.csc_matrix:
    """The QP's cost matrix I in CSC with 32-bit indices (the same every step)."""
    idx = np.arange(size + 1, dtype=np.int32)
    return sp.csc_matrix((np.ones(size), idx[:-1], idx), shape=(size, size))


def _solve_osqp(qp: _QP, x0):
    import osqp

    try:
        return _run_osqp(osqp, qp, x0)
    except Exception as err:  # the solver's own failure: the step stops with it
        return None, f"the safety QP solver OSQP failed ({type(err).__name__}: {err})"


def _run_osqp(osqp, qp: _QP, x0):
    solver = osqp.OSQP(algebra="builtin")  # no probing for GPU / MKL back-ends per step
    solver.setup(
        _identity(qp.size),
        -x0,
        qp.csc(),
        qp.lo,
        qp.hi,
        verbose=False,
        eps_abs=1e-6,
        eps_rel=1e-6,
        polishing=True,
        max_iter=20000,
        adaptive_rho_interval=_RHO_INTERVAL,
    )
    solver.warm_start(x=x0)  # the nominal command: most of it is already feasible
    res = solver.solve(raise_error=False)
    if res.info.status_val not in (1, 2):  # solved, solved inaccurate
        return None, _failure(str(res.info.status))
    return np.asarray(res.x, dtype=float), ""


def _solve_proxqp(qp: _QP, x0):
    import proxsuite

    try:
        return _run_proxqp(proxsuite, qp, x0)
    except Exception as err:  # the solver's own failure: the step stops with it
        return None, f"the safety QP solver ProxQP failed ({type(err).__name__}: {err})"


def _run_proxqp(proxsuite, qp: _QP, x0):
    amat = qp.csc()
    solver = proxsuite.proxqp.sparse.QP(qp.size, 0, amat.shape[0])
    solver.settings.eps_abs = 1e-9
    solver.settings.eps_rel = 0.0
    solver.settings.verbose = False
    # a binding step takes 6-9 iterations; an infeasible or degenerate QP (a zero row with
    # a positive bound: two robots at one point) would run ProxQP's default 10^4 x 1500
    # for about a minute. Capped by iterations (the same on every machine), the step
    # falls back to Clarabel, which proves infeasibility.
    solver.settings.max_iter = 200
    solver.settings.max_iter_in = 100
    # ProxQP's infinity is 1e20
    lo, hi = np.maximum(qp.lo, -1e20), np.minimum(qp.hi, 1e20)
    solver.init(_identity(qp.size), -x0, None, None, amat, lo, hi)
    solver.solve()
    status = solver.results.info.status
    if status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
        name = status.name.removeprefix("PROXQP_").replace("_", " ").lower()
        return None, _failure(name)
    return np.array(solver.results.x, dtype=float), ""


def _solve_clarabel(qp: _QP, x0):
    import clarabel

    try:
        return _run_clarabel(clarabel, qp, x0)
    except Exception as err:  # the solver's own failure: the step stops with it
        return None, f"the safety QP solver Clarabel failed ({type(err).__name__}: {err})"


def _run_clarabel(clarabel, qp: _QP, x0):
    # clarabel: A x + s = b, s in the nonnegative cone  <=>  A x <= b; one row per finite
    # side of lo <= A x <= hi
    amat = qp.csc()
    upper, lower = np.isfinite(qp.hi), np.isfinite(qp.lo)
    amat = sp.vstack([amat[upper], -amat[lower]]).tocsc()
    rhs = np.concatenate([qp.hi[upper], -qp.lo[lower]])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        sp.identity(qp.size, format="csc"),
        -x0,
        amat,
        rhs,
        [clarabel.NonnegativeConeT(rhs.size)],
        settings,
    )
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None, _failure(str(sol.status))
    return np.asarray(sol.x, dtype=float), ""


#: The QP solvers by name.
_SOLVERS = {"proxqp": _solve_proxqp, "osqp": _solve_osqp, "clarabel": _solve_clarabel}
