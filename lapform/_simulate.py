"""Closed-loop simulation (:ref:`concepts-control-law`, :ref:`concepts-scaling`).

The team's state is the complex positions p and the followers' velocity estimates γ.
Leaders move with a commanded velocity V(t); with a scaling term (eq. 17) they also
steer their distance to r(t):

    ṗ_r1 = V_r1 + k (p_r2 − p_r1)(|p_r2 − p_r1|² − r²),   ṗ_r2 likewise,
    ṗ_f = γ_f − D_f (L p)_f,                               γ̇_f = −(H γ)_f.

Without the scaling term the loop is linear and time-invariant, so a piecewise-constant
leader velocity gives the exact solution at the sample times from matrix exponentials:
one ``expm`` per distinct step (zero-order hold, dense teams) or, for large sparse
teams, sparse Taylor stepping (scipy sparse products) truncated below roundoff. A
callable V(t) or the scaling term use scipy's ``solve_ivp`` on the real/imaginary split.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from ._validation import _given, as_choice, as_complex_vector
from .exceptions import InputError, LapformWarning, NumericalError
from .formation import Formation, SimilarityFit

__all__ = ["ZOH_MAX", "Trajectory", "simulate"]

#: Largest follower count simulated by dense zero-order-hold stepping; above it the
#: sparse Taylor path is used (chosen by measurement, analysis/bench_simulate.py).
ZOH_MAX = 30


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated run. Unpacks like python-control's responses: ``t, p = traj``.

    Attributes
    ----------
    timepts : ndarray, shape (T,)
    positions : ndarray of complex, shape (T, n)
    velocities : ndarray of complex, shape (T, n)
        The followers' velocity estimates γ; for leaders, their commanded velocity.
    inputs : ndarray of complex, shape (T, n)
        The control inputs u_i = ṗ_i.
    formation : Formation or None
        The shape the formation error is measured against.
    leaders : tuple of int
    leader_distance : ndarray or None
        The commanded leader distance r(t) (scaling runs).
    method : str
        How the run was computed (``"zoh"``, ``"taylor"`` or ``"solve_ivp"``).
    """

    timepts: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)
    formation: Formation | None = field(repr=False)
    leaders: tuple[int, int]
    leader_distance: np.ndarray | None = field(default=None, repr=False)
    method: str = ""
    _estimates: np.ndarray = field(default=None, repr=False)
    _leader_velocity: np.ndarray = field(default=None, repr=False)
    _system: object = field(default=None, repr=False)
    _scaling_gain: float | None = field(default=None, repr=False)

    @cached_property
    def velocities(self) -> np.ndarray:
        """γ over time, shape (T, n): followers' estimates, leaders' commanded velocity."""
        vel = np.empty_like(self.positions)
        vel[:, self._system.followers] = self._estimates
        vel[:, list(self.leaders)] = self._leader_velocity
        return vel

    @cached_property
    def inputs(self) -> np.ndarray:
        """The control inputs u_i = ṗ_i over time, shape (T, n)."""
        sysm = self._system
        f = sysm.followers
        lp = (sp.csr_array(sysm.L) @ self.positions.T).T
        u = np.empty_like(self.positions)
        u[:, f] = self._estimates - sysm.d[f] * lp[:, f]
        r1, r2 = self.leaders
        u[:, [r1, r2]] = self._leader_velocity
        if self._scaling_gain is not None:
            delta = self.positions[:, r2] - self.positions[:, r1]
            term = self._scaling_gain * delta * (np.abs(delta) ** 2 - self.leader_distance**2)
            u[:, r1] += term
            u[:, r2] -= term
        return u

    def __iter__(self):
        return iter((self.timepts, self.positions))

    def __repr__(self) -> str:
        t = self.timepts
        return (
            f"Trajectory(n={self.positions.shape[1]}, T={t.size}, t=[{t[0]:g}, {t[-1]:g}], "
            f"method={self.method!r})"
        )

    def fit(self) -> SimilarityFit:
        """The best similarity c1 + c2·ξ at every time (arrays over time)."""
        if self.formation is None:
            raise InputError("this trajectory has no formation shape to fit")
        return self.formation.fit(self.positions)

    def formation_error(self, t: float | None = None):
        """Distance from the similar formations S_ξ: over time, or at the sample nearest t."""
        err = self.fit().residual
        if t is None:
            return err
        return float(err[int(np.argmin(np.abs(self.timepts - t)))])

    def error_vector(self) -> np.ndarray:
        """Per-agent error p − (c1 + c2·ξ) of the best fit, shape (T, n) complex."""
        fit = self.fit()
        return self.positions - fit.c1[:, None] - fit.c2[:, None] * self.formation.points

    def scale(self) -> np.ndarray:
        """κ(t) = |c2(t)| of the fitted similarity."""
        return np.abs(self.fit().c2)

    def rotation(self) -> np.ndarray:
        """θ(t) = arg c2(t), unwrapped, in radians."""
        return np.unwrap(np.angle(self.fit().c2))

    def leader_gap(self) -> np.ndarray:
        """|p_r1 − p_r2| over time."""
        r1, r2 = self.leaders
        return np.abs(self.positions[:, r1] - self.positions[:, r2])

    def to_dict(self, *, every: int = 1) -> dict:
        """JSON-safe form (every ``every``-th sample)."""
        sl = slice(None, None, every)
        return {
            "timepts": self.timepts[sl].tolist(),
            "positions": [[[z.real, z.imag] for z in row] for row in self.positions[sl]],
            "formation_error": None
            if self.formation is None
            else self.formation_error()[sl].tolist(),
            "leaders": list(self.leaders),
            "method": self.method,
        }


# --------------------------------------------------------------------------- inputs


#: Largest leader velocity (m/s) or distance (m) a schedule holds.
SCHEDULE_LARGEST = 1e9


def _schedule(value, name: str, *, pair: bool):
    """A callable t -> value(s) and, when piecewise constant, its breakpoints.

    Returns ``(fun, breaks)``; ``breaks`` is ``None`` for a general callable, else the
    sorted change times (possibly empty) of a piecewise-constant schedule.
    """
    width = 2 if pair else 1

    def as_row(v):
        try:
            arr = np.atleast_1d(np.asarray(v, dtype=complex if pair else float))
        except (TypeError, ValueError):
            raise InputError(
                f"{name}: expected a number{' or a pair' if pair else ''}, got {_given(v)}"
            ) from None
        if arr.size == 1:
            arr = np.repeat(arr, width)
        if arr.shape != (width,):
            raise InputError(f"{name}: expected a number{' or a pair' if pair else ''}, got {v!r}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: non-finite value {v!r}")
        if np.abs(arr).max() > SCHEDULE_LARGEST:
            raise InputError(
                f"{name}: {v!r} is beyond {SCHEDULE_LARGEST:g} (m/s for a velocity, m for a "
                "distance): positions would overflow over a run; give SI units"
            )
        return arr

    if callable(value):

        def fun(t):
            return as_row(value(t))

        return fun, None
    if isinstance(value, tuple) and len(value) == 2 and np.ndim(value[0]) == 1:
        try:
            times = np.asarray(value[0], dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                f"{name}: schedule times must be numbers, got {_given(value[0])}"
            ) from None
        vals = [as_row(v) for v in value[1]]
        if times.size != len(vals) or times.size == 0:
            raise InputError(f"{name}: a schedule is (times, values) of equal, nonzero length")
        if np.any(np.diff(times) <= 0):
            raise InputError(f"{name}: schedule times must increase strictly")
        vals = np.array(vals)

        def fun(t):
            k = int(np.searchsorted(times, t, side="right")) - 1
            return vals[max(k, 0)]

        return fun, times[1:]
    row = as_row(value)
    return (lambda t: row), np.zeros(0)


def _check_stable(system, allow_unstable: bool) -> None:
    """Refuse (or warn about) an unstable loop; large teams get a bounded ARPACK check."""
    margins = system.margins(max_dense=500)
    if margins is None:
        warnings.warn(
            "stability of this large team was not checked (its eigenvalues did not converge "
            "quickly); certify the system first. Simulating anyway",
            LapformWarning,
            stacklevel=3,
        )
        return
    fm, vm = margins
    margin = min(fm, vm)
    if margin > 0:
        return
    msg = (
        f"the closed loop is NOT stable (min Re λ = {margin:.4g} of "
        f"{'D_f L_ff' if fm <= vm else 'H_ff'}): the formation will not converge"
    )
    if not allow_unstable:
        raise InputError(msg + "; pass allow_unstable=True to simulate it anyway")
    warnings.warn(msg, LapformWarning, stacklevel=3)


# --------------------------------------------------------------------------- linear case


def _linear_model(system):
    """x = [p (n); γ_f (k)], u = γ_l (2): ẋ = A x + B u (complex, sparse)."""
    n, f, lead = system.n, system.followers, list(system.leaders)
    k = f.size
    lmat = sp.csr_array(system.L)
    dl = sp.diags_array(system.d) @ lmat
    blocks = system.blocks(sparse=True)
    hff, hfl = blocks["H_ff"], blocks["H_fl"]
    sel_f = sp.csr_array((np.ones(k), (f, np.arange(k))), shape=(n, k))
    top = sp.hstack([-dl, sel_f])
    bottom = sp.hstack([sp.csr_array((k, n)), -hff])
    a = sp.vstack([top, bottom]).tocsr().astype(complex)
    b = (
        sp.vstack(
            [
                sp.csr_array((np.ones(2), (lead, [0, 1])), shape=(n, 2)),
                -hfl,
            ]
        )
        .tocsr()
        .astype(complex)
    )
    return a, b


def _runs(timepts: np.ndarray, breaks) -> list[tuple[int, int, float, list[float]]]:
    """Split the sample grid into runs of equal steps with a constant input.

    Returns ``(i0, i1, h, cuts)``: samples i0..i1 are h apart; ``cuts`` are input change
    times strictly inside a single step (then i1 = i0 + 1).
    """
    dt = np.diff(timepts)
    inner = np.asarray(breaks if breaks is not None else [], dtype=float)
    inner = inner[(inner > timepts[0]) & (inner < timepts[-1])]
    bounds = {0, timepts.size - 1}
    # sample times carry roundoff of their own magnitude: steps equal to 1e-9 are one run
    change = np.flatnonzero(np.abs(np.diff(dt)) > 1e-9 * np.abs(dt[1:])) + 1
    bounds.update(change.tolist())
    inside: dict[int, list[float]] = {}
    for b in inner.tolist():
        m = int(np.searchsorted(timepts, b))
        if timepts[m] == b:
            bounds.add(m)
        else:
            bounds.update((m - 1, m))
            inside.setdefault(m - 1, []).append(b)
    marks = sorted(bounds)
    runs = []
    for i0, i1 in itertools.pairwise(marks):
        h = float(timepts[i1] - timepts[i0]) / (i1 - i0)
        runs.append((i0, i1, h, sorted(inside.get(i0, []))))
    return runs


def _augmented(a, b):
    m = b.shape[1]
    return sp.bmat([[a, b], [None, sp.csr_array((m, m))]]).tocsr()


def _propagate(aug, x0, u_of, timepts, breaks, advance):
    """Sample the affine system run by run.

    ``advance(z, h, out)`` fills ``out[k]`` with the augmented state k steps of h after
    ``z``; the state part of the sampled runs is written straight into the result.
    """
    size = aug.shape[0] - 2
    out = np.empty((timepts.size, size + 2), dtype=complex)
    out[0, :size] = x0
    for i0, i1, h, cuts in _runs(timepts, breaks):
        t = timepts[i0]
        if cuts:
            x = out[i0, :size]
            step = np.empty((1, size + 2), dtype=complex)
            for t_next in [*cuts, timepts[i1]]:
                advance(np.concatenate([x, u_of(t)]), t_next - t, step)
                x = step[0, :size]
                t = t_next
            out[i1, :size] = x
            continue
        out[i0, size:] = u_of(t)
        advance(out[i0].copy(), h, out[i0 + 1 : i1 + 1])
    return out[:, :size]


def _zoh(a, b, x0, u_of, timepts, breaks):
    """Exact sampling for piecewise-constant u: one dense ``expm`` per distinct step.

    States at all samples of a run come from repeated doubling, Z[j + s] = E^s Z[j]:
    log₂(T) matrix products instead of T matrix-vector steps.
    """
    aug = _augmented(a, b).toarray()
    cache: dict[float, np.ndarray] = {}

    def advance(z, h, out):
        key = round(h, 15)
        if key not in cache:
            cache[key] = scipy.linalg.expm(aug * h)
        power = cache[key]
        steps = out.shape[0]
        states = np.empty((steps + 1, z.size), dtype=complex)
        states[0] = z
        filled = 1
        while filled <= steps:
            take = min(filled, steps + 1 - filled)
            states[filled : filled + take] = states[:take] @ power.T
            power = power @ power
            # decayed modes would sink into subnormal numbers, which are very slow
            power[np.abs(power) < 1e-40 * np.abs(power).max()] = 0
            filled += take
        out[:] = states[1:]

    return _propagate(aug, x0, u_of, timepts, breaks, advance)


def _taylor(a, b, x0, u_of, timepts, breaks, *, order: int = 24, tol: float = 1e-17):
    """Exact-to-roundoff sampling of large sparse teams by local Taylor series.

    At an anchor state z the vectors w_j = A^j z, j <= p, cost p sparse products; every
    sample at t + τ is then z(t + τ) = Σ_j τ^j/j!·w_j, one dense product for a whole
    block of samples. The block length τ_max keeps the last two terms below ``tol``
    relative to |z| (the series' truncation error is then below roundoff, as for
    ``expm``), and the block's end becomes the next anchor.
    """
    from math import factorial

    aug = _augmented(a, b)
    inv_fact = np.array([1.0 / factorial(j) for j in range(order + 1)])

    def advance(z, h, out):
        steps = out.shape[0]
        done = 0
        w = np.empty((order + 1, z.size), dtype=complex)
        while done < steps:
            w[0] = z if done == 0 else out[done - 1]
            for j in range(1, order + 1):
                w[j] = aug @ w[j - 1]
            scale = max(float(np.abs(w[0]).max()), 1e-300)
            last = np.abs(w[-2:]).max(axis=1) / scale  # |A^(p-1) z|, |A^p z| relative
            # largest τ with τ^j |w_j| / j! <= tol for both j = p-1, p
            tau = min(
                (tol / max(last[0] * inv_fact[-2], 1e-300)) ** (1.0 / (order - 1)),
                (tol / max(last[1] * inv_fact[-1], 1e-300)) ** (1.0 / order),
            )
            count = max(1, min(steps - done, int(tau / h)))
            taus = h * np.arange(1, count + 1)
            powers = taus[:, None] ** np.arange(order + 1)[None, :] * inv_fact[None, :]
            np.matmul(powers, w, out=out[done : done + count])
            done += count

    return _propagate(aug, x0, u_of, timepts, breaks, advance)


# --------------------------------------------------------------------------- ODE cases


def _ode(system, a, b, x0, v_of, v_breaks, r_of, r_breaks, k_scale, timepts, rtol, atol):
    """solve_ivp (DOP853) on the real/imaginary split, with the leaders' distance term.

    The integration restarts at every change of a piecewise-constant schedule, so each
    piece is smooth. Small teams use a dense system matrix (cheaper per call).
    """
    r1, r2 = system.leaders
    size = a.shape[0]
    ar = sp.bmat([[a.real, -a.imag], [a.imag, a.real]]).tocsr()
    if size <= 400:
        ar = ar.toarray()
    bd = b.toarray()
    br = np.block([[bd.real, -bd.imag], [bd.imag, bd.real]])
    i1, i2 = r1, r2
    j1, j2 = size + r1, size + r2
    v_fixed = v_breaks is not None
    r_fixed = r_breaks is not None or not k_scale

    def make_rhs(t_piece):
        """The right-hand side; inputs that are constant on this piece are folded in."""
        c_fixed = None
        if v_fixed:
            u = v_of(t_piece)
            c_fixed = br @ np.concatenate([u.real, u.imag])
        r2_fixed = r_of(t_piece)[0] ** 2 if (k_scale and r_fixed) else None

        def rhs(t, y):
            if c_fixed is None:
                u = v_of(t)
                dy = ar @ y + br @ np.concatenate([u.real, u.imag])
            else:
                dy = ar @ y + c_fixed
            if k_scale:
                dx, dyy = y[i2] - y[i1], y[j2] - y[j1]
                rr = r2_fixed if r2_fixed is not None else r_of(t)[0] ** 2
                c = k_scale * (dx * dx + dyy * dyy - rr)
                dy[i1] += c * dx
                dy[j1] += c * dyy
                dy[i2] -= c * dx
                dy[j2] -= c * dyy
            return dy

        return rhs

    y = np.concatenate([x0.real, x0.imag])
    breaks = list(v_breaks if v_breaks is not None else [])
    breaks += list(r_breaks if r_breaks is not None else [])
    cuts = np.unique(np.asarray(breaks, dtype=float))  # a change of both schedules at once
    cuts = cuts[(cuts > timepts[0]) & (cuts < timepts[-1])]
    edges = np.concatenate([[timepts[0]], cuts, [timepts[-1]]])
    out = np.empty((timepts.size, size), dtype=complex)
    out[0] = x0
    for lo, hi in itertools.pairwise(edges):
        sel = np.flatnonzero((timepts > lo) & (timepts <= hi))
        t_eval = (
            np.concatenate([timepts[sel], [hi]])
            if timepts[sel[-1:]].tolist() != [hi]
            else (timepts[sel])
        )
        sol = solve_ivp(
            make_rhs(lo), (lo, hi), y, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol
        )
        if sol.status != 0:
            raise NumericalError(f"solve_ivp failed on [{lo:g}, {hi:g}]: {sol.message}")
        out[sel] = sol.y[:size, : sel.size].T + 1j * sol.y[size:, : sel.size].T
        y = sol.y[:, -1]
    return out


def _shape_of(system):
    """The shape errors are measured against: known, or from ker L (None if singular)."""
    from .exceptions import DegenerateDesignError

    if system.formation is not None:
        return system.formation
    try:
        return system.shape()
    except (DegenerateDesignError, NumericalError, InputError):
        return None


# --------------------------------------------------------------------------- public API


def simulate(
    system,
    positions,
    *,
    timepts,
    leader_velocity=0j,
    leader_distance=None,
    scaling_gain=None,
    velocities=None,
    allow_unstable: bool = False,
    method: str = "auto",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Trajectory:
    """Simulate the closed loop from given positions.

    Parameters
    ----------
    system : FormationSystem
    positions : array_like, shape (n,)
        Initial positions (complex, or ``[x, y]`` pairs).
    timepts : array_like
        Increasing sample times; the first is the initial time.
    leader_velocity : complex, pair, callable or (times, values)
        The leaders' commanded velocity V: one complex number for both, a pair (one per
        leader), a callable ``V(t)``, or a piecewise-constant schedule ``(times, values)``
        (value k holds from ``times[k]``).
    leader_distance : float, callable or (times, values), optional
        The desired leader distance r(t) of the scaling law (eq. 17); needs
        ``scaling_gain``. A schedule shrinks and restores the formation.
    scaling_gain : float, optional
        k > 0 of the scaling term.
    velocities : array_like, shape (n,), optional
        Followers' initial velocity estimates (default 0).
    allow_unstable : bool
        Simulate an unstable loop anyway (with a warning) instead of refusing.
    method : {"auto", "zoh", "taylor", "solve_ivp"}
        How to compute a linear run; ``"auto"`` picks ZOH (dense ``expm``) for small
        teams and sparse Taylor stepping for large ones, both exact at the
        samples to roundoff; the scaling term and callable velocities always use
        ``solve_ivp``.
    rtol, atol : float
        Tolerances of ``solve_ivp``.

    Returns
    -------
    Trajectory

    Raises
    ------
    InputError
        Wrong-length or non-finite positions, leaders starting at the same point, r <= 0,
        a distance without a gain, or an unstable system without ``allow_unstable``.

    Examples
    --------
    >>> import numpy as np, lapform
    >>> s = lapform.load_scenario("paper-six")
    >>> sysm = lapform.design(s)
    >>> traj = lapform.simulate(sysm, s.initial_positions, timepts=np.linspace(0, 30, 301),
    ...                         leader_velocity=s.leader_velocity)
    >>> bool(traj.formation_error()[-1] < 1e-6)
    True
    """
    from .system import FormationSystem

    if not isinstance(system, FormationSystem):
        raise InputError("simulate needs a FormationSystem (see lapform.design)")
    n = system.n
    p0 = as_complex_vector(positions, "positions", length=n)
    r1, r2 = system.leaders
    if p0[r1] == p0[r2]:
        raise InputError(
            f"leaders {r1} and {r2} start at the same point, so the similar formation they "
            f"define is undefined; move one of them"
        )
    g0 = (
        np.zeros(n, dtype=complex)
        if velocities is None
        else as_complex_vector(velocities, "velocities", length=n)
    )
    try:
        t = np.asarray(timepts, dtype=float)
    except (TypeError, ValueError):
        t = np.zeros(0)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError(
            f"timepts must be at least two finite, strictly increasing times, got {_given(timepts)}"
        )
    method = as_choice(method, "method", ("auto", "zoh", "taylor", "solve_ivp"))
    if (leader_distance is None) != (scaling_gain is None):
        raise InputError("leader_distance and scaling_gain go together (eq. 17); give both")
    if scaling_gain is not None and not (np.isfinite(scaling_gain) and scaling_gain > 0):
        raise InputError(f"scaling_gain must be positive, got {scaling_gain}")
    v_of, v_breaks = _schedule(leader_velocity, "leader_velocity", pair=True)
    r_of = r_breaks = None
    if leader_distance is not None:
        r_of, r_breaks = _schedule(leader_distance, "leader_distance", pair=False)
        probe = np.concatenate([[t[0]], r_breaks if r_breaks is not None else [], t[-1:]])
        if any(r_of(tt)[0] <= 0 for tt in probe):
            raise InputError("leader_distance r must be positive")
    _check_stable(system, allow_unstable)

    f = system.followers
    x0 = np.concatenate([p0, g0[f]])
    a, b = _linear_model(system)
    linear = scaling_gain is None and v_breaks is not None and method != "solve_ivp"
    if linear:
        use = method if method != "auto" else ("zoh" if f.size <= ZOH_MAX else "taylor")
        runner = _zoh if use == "zoh" else _taylor
        states = runner(a, b, x0, v_of, t, v_breaks)
    else:
        use = "solve_ivp"
        states = _ode(system, a, b, x0, v_of, v_breaks, r_of, r_breaks, scaling_gain, t, rtol, atol)

    vv = np.array([v_of(tt) for tt in t]) if v_breaks is None or len(v_breaks) else None
    if vv is None:
        vv = np.broadcast_to(v_of(t[0]), (t.size, 2))
    dist = None
    if scaling_gain is not None:
        dist = np.array([r_of(tt)[0] for tt in t])
    return Trajectory(
        timepts=t,
        positions=states[:, :n],
        formation=_shape_of(system),
        leaders=system.leaders,
        leader_distance=dist,
        method=use,
        _estimates=states[:, n:],
        _leader_velocity=vv,
        _system=system,
        _scaling_gain=scaling_gain,
    )
