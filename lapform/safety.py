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

References
----------
.. [1] L. Wang, A. D. Ames and M. Egerstedt, "Safety barrier certificates for collisions-
   free multirobot systems", IEEE T-RO 33(3), 2017.
.. [2] A. Agrawal and K. Sreenath, "Discrete control barrier functions for
   safety-critical control of discrete systems", RSS 2017.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ._validation import as_choice, as_complex_vector, as_float, as_int
from .exceptions import InputError

__all__ = ["SafetyFilter", "SafetyStep"]

#: The speed limit enters the QP as an octagon inscribed in the disk |u| <= v_max.
_OCTAGON = np.exp(1j * np.pi / 4 * np.arange(4))
_OCTAGON_HALF_WIDTH = math.cos(math.pi / 8)
#: OSQP adapts its step every this many iterations (its default adapts by wall time, so
#: it would not be reproducible).
_RHO_INTERVAL = 50


def limit_speed(u: np.ndarray, max_speed: float) -> np.ndarray:
    """Each command scaled to |u_i| <= max_speed, its direction kept."""
    speed = np.abs(u)
    over = speed > max_speed
    return np.where(over, u * (max_speed / np.where(over, speed, 1.0)), u)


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
    gamma : float
        γ in (0, 1]: how fast a barrier may shrink per step, h[k+1] >= (1 − γ) h[k].
    grid_map : GridMap, optional
        Walls: the occupied cells (each covered by a disk of half its diagonal) and the
        map's border (the outside counts as occupied).
    wall_distance : float, optional
        Smallest distance from a robot's centre to a wall (m); default d_s / 2.
    solver : {"osqp", "clarabel"}
        The QP solver. Default OSQP, chosen by measurement (analysis/bench_deploy.py: a
        solved step at N = 30, 100, 300 takes 1.3, 3.3, 8.1 ms with OSQP and 1.6, 5.0,
        17.9 ms with Clarabel; Clarabel is faster only at N = 10); OSQP is warm-started
        at the nominal command and, when it stalls or its answer fails the barrier
        check, Clarabel (interior point) decides the step.
    walls_per_robot : int
        Nearest occupied cells constrained per robot.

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
    gamma: float = 0.3
    grid_map: object = None
    wall_distance: float | None = None
    solver: str = "osqp"
    walls_per_robot: int = 8
    _walls: object = field(default=None, init=False, repr=False)
    _border: object = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self.safety_distance = as_float(self.safety_distance, "safety_distance", positive=True)
        self.max_speed = as_float(self.max_speed, "max_speed", positive=True)
        if self.sensing_radius is not None:
            self.sensing_radius = as_float(self.sensing_radius, "sensing_radius", positive=True)
        self.gamma = as_float(self.gamma, "gamma", positive=True)
        if self.gamma > 1:
            raise InputError(f"gamma must be in (0, 1], got {self.gamma}")
        self.solver = as_choice(self.solver, "solver", ("osqp", "clarabel"))
        self.walls_per_robot = as_int(self.walls_per_robot, "walls_per_robot", minimum=1)
        if self.wall_distance is None:
            self.wall_distance = self.safety_distance / 2
        else:
            self.wall_distance = as_float(self.wall_distance, "wall_distance", positive=True)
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

    # ------------------------------------------------------------------ constraints

    def _checked(self, positions, dt) -> tuple[np.ndarray, float]:
        """Finite positions as a complex vector and a positive dt whose step is finite."""
        z = as_complex_vector(positions, "positions", noun="positions")
        dt = as_float(dt, "dt", positive=True)
        reach = 4 * self.max_speed * dt
        if not math.isfinite(reach) or not math.isfinite(float(np.abs(z).max(initial=0.0)) + reach):
            raise InputError(
                f"dt = {dt:g} s is too large: a robot at {self.max_speed:g} m/s would move "
                f"{self.max_speed * dt:g} m in one step"
            )
        return z, dt

    def radius(self, dt: float) -> float:
        """The sensing radius used at sample period dt."""
        reach = self.safety_distance + 2 * self.max_speed * dt
        if self.sensing_radius is None:
            return max(2 * self.safety_distance, self.safety_distance + 4 * self.max_speed * dt)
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

    def constraints(self, positions, dt: float):
        """The barrier rows G u >= b on the stacked command [Re u; Im u].

        Returns ``(G, b, h, barrier)``: G sparse (m, 2n), b (m,), the barriers h (m,) and
        ``barrier(q)``, the same m barriers evaluated at other positions q.
        """
        return self._constraints(*self._checked(positions, dt))

    def _constraints(self, z: np.ndarray, dt: float):
        """:meth:`constraints` of checked positions and dt."""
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
        rows = np.concatenate(
            [
                np.repeat(np.arange(m), 4),
                m + np.repeat(np.arange(w), 2),
                m + w + np.repeat(np.arange(b), 2),
            ]
        )
        cols = np.concatenate(
            [
                np.column_stack([i, n + i, j, n + j]).ravel(),
                np.column_stack([robot, n + robot]).ravel(),
                np.column_stack([side_robot, n + side_robot]).ravel(),
            ]
        )
        g = dt * np.concatenate(
            [
                2 * np.column_stack([delta.real, delta.imag, -delta.real, -delta.imag]).ravel(),
                2 * np.column_stack([dw.real, dw.imag]).ravel(),
                np.column_stack([side_normal.real, side_normal.imag]).ravel(),
            ]
        )
        gmat = sp.csc_array((g, (rows, cols)), shape=(m + w + b, 2 * n))
        h = barrier(z)
        return gmat, -self.gamma * h, h, barrier

    # ------------------------------------------------------------------ the filter

    def filter(self, positions, nominal, *, dt: float) -> tuple[np.ndarray, SafetyStep]:
        """The safe command nearest to ``nominal``.

        Parameters
        ----------
        positions : array_like of complex, shape (n,)
        nominal : array_like of complex, shape (n,)
            The commanded velocities; they are first scaled into |u_i| <= v_max.
        dt : float
            Sample period (s).

        Returns
        -------
        u : ndarray of complex, shape (n,)
        info : SafetyStep

        Notes
        -----
        The pairs come from a k-d tree (O(n log n)); the QP has 2n variables, one row per
        constrained pair or wall cell and 4n speed rows, and is solved only on the steps
        where the nominal command breaks a barrier. Positions and commands must be finite
        and as many, and dt positive and small enough that a step's reach is finite
        (InputError otherwise); a solver that fails stops the team with the reason.
        """
        z, dt = self._checked(positions, dt)
        u0 = as_complex_vector(nominal, "nominal", length=z.size, noun="commands")
        u0 = limit_speed(u0, self.max_speed)
        gmat, b, h, barrier = self._constraints(z, dt)
        x0 = np.concatenate([u0.real, u0.imag])
        min_h = float(h.min()) if h.size else math.inf
        if h.size == 0 or np.all(gmat @ x0 >= b):
            return u0, SafetyStep("inactive", int(h.size), 0.0, min_h)
        x, why = self._solve(gmat, b, x0, z.size)
        if x is not None:
            u = x[: z.size] + 1j * x[z.size :]
            why = self._unsafe(z, u, dt, h, barrier)
            if why and self.solver == "osqp":
                retry, _ = _solve_clarabel(*self._qp(gmat, b, z.size), x0)
                if retry is not None:
                    u = retry[: z.size] + 1j * retry[z.size :]
                    why = self._unsafe(z, u, dt, h, barrier)
            if not why:
                change = float(np.abs(u - u0).max())
                return u, SafetyStep("solved", int(h.size), change, min_h)
        stop = np.zeros_like(u0)
        return stop, SafetyStep("stopped", int(h.size), float(np.abs(u0).max()), min_h, why)

    def _unsafe(self, z, u, dt, h, barrier) -> str:
        """Check a solver's command against the barriers themselves ('' when safe)."""
        top = float(np.abs(u).max())
        if top > self.max_speed * (1 + 1e-6):
            return f"the QP answer exceeds the speed limit ({top:.4g} m/s)"
        h_next = barrier(z + dt * u)
        tol = 1e-9 * self.safety_distance**2
        bad = np.flatnonzero(h_next < (1 - self.gamma) * h - tol)
        if bad.size:
            return f"the QP answer breaks barrier {int(bad[0])} (h = {h_next[bad[0]]:.3g} m²)"
        return ""

    def _qp(self, gmat, b, n):
        """``(G, b tightened, speed rows, cap)`` of the QP."""
        k = np.arange(n)
        rows = np.concatenate([a * n + k for a in range(4)] * 2)
        cols = np.concatenate([k] * 4 + [n + k] * 4)
        vals = np.concatenate(
            [np.full(n, c) for c in _OCTAGON.real] + [np.full(n, s) for s in _OCTAGON.imag]
        )
        speed = sp.csc_array((vals, (rows, cols)), shape=(4 * n, 2 * n))
        # a small tightening keeps the solver's tolerance inside the true constraint
        tight = 1e-7 * max(1.0, float(np.abs(b).max()))
        return gmat, b + tight, speed, self.max_speed * _OCTAGON_HALF_WIDTH

    def _solve(self, gmat, b, x0, n):
        """Least-squares QP: min |x − x0|² s.t. G x >= b and the speed octagon."""
        gmat, b, speed, cap = self._qp(gmat, b, n)
        if self.solver == "osqp":
            x, why = _solve_osqp(gmat, b, speed, cap, x0)
            if x is not None:
                return x, why
            # a first-order method can stall on a degenerate QP; the interior-point
            # solver decides it
            x, why2 = _solve_clarabel(gmat, b, speed, cap, x0)
            return x, (why2 if x is None else "")
        return _solve_clarabel(gmat, b, speed, cap, x0)


def _failure(status: str) -> str:
    """The stop message for a solver status."""
    if "infeasible" in status.lower():
        return (
            "the safety QP is infeasible: no command within the speed limit keeps every "
            "barrier (robots already closer than the safety distance?)"
        )
    return f"the safety QP was not solved ({status})"


def _csc32(mat) -> sp.csc_matrix:
    """A CSC matrix with 32-bit indices, as OSQP's C interface takes."""
    out = sp.csc_matrix(mat)
    out.indices = out.indices.astype(np.int32)
    out.indptr = out.indptr.astype(np.int32)
    return out


def _solve_osqp(gmat, b, speed, cap, x0):
    import osqp

    try:
        return _run_osqp(osqp, gmat, b, speed, cap, x0)
    except Exception as err:  # the solver's own failure: the step stops with it
        return None, f"the safety QP solver OSQP failed ({type(err).__name__}: {err})"


def _run_osqp(osqp, gmat, b, speed, cap, x0):

    size = x0.size
    amat = _csc32(sp.vstack([gmat, speed]))
    lo = np.concatenate([b, np.full(speed.shape[0], -cap)])
    hi = np.concatenate([np.full(b.size, np.inf), np.full(speed.shape[0], cap)])
    solver = osqp.OSQP(algebra="builtin")  # no probing for GPU / MKL back-ends per step
    solver.setup(
        _csc32(sp.identity(size)),
        -x0,
        amat,
        lo,
        hi,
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


def _solve_clarabel(gmat, b, speed, cap, x0):
    import clarabel

    try:
        return _run_clarabel(clarabel, gmat, b, speed, cap, x0)
    except Exception as err:  # the solver's own failure: the step stops with it
        return None, f"the safety QP solver Clarabel failed ({type(err).__name__}: {err})"


def _run_clarabel(clarabel, gmat, b, speed, cap, x0):

    size = x0.size
    # clarabel: A x + s = b, s in the nonnegative cone  <=>  A x <= b
    amat = sp.vstack([-gmat, speed, -speed]).tocsc()
    rhs = np.concatenate([-b, np.full(2 * speed.shape[0], cap)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        sp.identity(size, format="csc"),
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
