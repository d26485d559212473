"""From a design to robots: the sampled-data distributed controller
(:ref:`concepts-deployment`).

Every follower i runs, once per sample period h, on what it measures and hears:

    u_i[k]   = γ_i[k] + d_i Σ_j w_ij (p_j[k] − p_i[k])          (its velocity command)
    γ_i[k+1] = γ_i[k] + h Σ_j h_ij (γ_j[k] − γ_i[k])             (its velocity estimate)

the forward-Euler form of eq. 8-11. With p[k+1] = p[k] + h·u[k] (a zero-order hold on a
single integrator) the followers' loop is block triangular with blocks I − h·D_f L_ff and
I − h·H_ff, so it is stable exactly when |1 − hλ| < 1 for every eigenvalue λ of both,
i.e. h < min 2 Re λ / |λ|². :class:`Controller` refuses a sample period at or above that
bound and names the largest safe one.

Leaders track a reference with feedback, u_l = g·V + k_l (p_ref − p_l), so a robot pushed
off its path (by the safety filter, by contact) returns to it instead of redefining the
formation. The reference governor g = min(1, v_max / max_f |u_f|) slows the leaders'
reference while a follower's command is saturated, so the team keeps its shape instead
of stretching. Commands are limited to v_max by per-robot norm scaling (direction kept)
or, with a safety filter, inside the filter's QP (:mod:`lapform.safety`).

Unicycles (ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω) are driven through the point
q = p + l·e^{jθ} ahead of the axle, a single integrator under v = Re(u e^{−jθ}),
ω = Im(u e^{−jθ}) / l; the law runs on the q points.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ._validation import (
    LARGEST_LENGTH,
    _given,
    _real,
    as_angles,
    as_bool,
    as_box,
    as_choice,
    as_complex_vector,
    as_float,
    as_int,
    as_leaders,
    read_text,
    unique_keys,
)
from ._validation import down_text as _down
from .exceptions import InfeasibleError, InputError
from .robot import LIMITS as ROBOT_LIMITS
from .safety import limit_speed

__all__ = [
    "CONTROLLER_FORMAT",
    "Agent",
    "ArenaFit",
    "Controller",
    "DeployRun",
    "Unicycle",
    "fit_to_arena",
    "sampled_limits",
]

#: Format tag of controller files; a reader refuses other formats.
CONTROLLER_FORMAT = "lapform-controller/1"

#: Seconds the reference governor takes to restore full speed once no follower is
#: saturated (``saturation="robot"``).
GOVERNOR_RECOVERY = 1.0
#: Fraction of the speed limit the governor keeps free for the followers' corrections.
GOVERNOR_HEADROOM = 0.05
#: The leaders' default tracking gain (1/s), below 0.5/dt.
DEFAULT_LEADER_GAIN = 5.0
#: The governor "holds" the reference while g is below this; a hold of
#: :data:`EVENT_TIME` seconds is an event.
GOVERNOR_HOLD = 0.5
#: A "stall": g below this for :data:`STALL_TIME` seconds (the reference all but frozen).
STALL_LEVEL = 0.05
#: Seconds of a stall before the controller resolves it.
STALL_TIME = 2.0
#: Seconds a governor hold or a saturation streak lasts before it is an event.
EVENT_TIME = 1.0
#: With team saturation a robot whose filtered command was below this share of its own
#: (held at a wall or by another robot) does not set the team's pace.
HELD_SHARE = 0.5
#: A robot-built filter guards unicycles' points this share of the look-ahead ahead of
#: the axles: a robot facing a wall or another robot can then turn away (at 0 the
#: filter guards the centres, and a command along the heading into a wall is all it
#: can refuse). Without a robot the filter guards the look-ahead points (share 1).
SIDEWAYS = 0.5
#: Robots closer than this many filter distances and closing turn right
#: (:meth:`Controller._roundabout`).
ROUNDABOUT_REACH = 2.0
#: ``saturation="auto"`` looks for a per-robot scaling certificate up to this many
#: followers (a diagonal Lyapunov SDP); larger teams scale as a team.
AUTO_SATURATION_MAX = 30


# --------------------------------------------------------------------------- robots


@dataclass(frozen=True)
class Unicycle:
    """Unicycle robots driven through a point ahead of the axle.

    Parameters
    ----------
    lookahead : float
        l > 0 (m): the controlled point is p + l·e^{jθ}.
    max_speed : float, optional
        |v| limit (m/s).
    max_turn_rate : float, optional
        |ω| limit (rad/s).
    """

    lookahead: float
    max_speed: float | None = None
    max_turn_rate: float | None = None

    def __post_init__(self):
        object.__setattr__(
            self,
            "lookahead",
            as_float(
                self.lookahead,
                "lookahead",
                positive=True,
                minimum=MIN_LOOKAHEAD,
                maximum=MAX_LOOKAHEAD,
            ),
        )
        for name in ("max_speed", "max_turn_rate"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, as_float(value, name, positive=True))

    def points(self, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The controlled points q = p + l·e^{jθ}."""
        return positions + self.lookahead * np.exp(1j * headings)

    def commands(self, u: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v, ω) for single-integrator commands u at the controlled points, limited."""
        rot = u * np.exp(-1j * headings)
        v, w = rot.real, rot.imag / self.lookahead
        if self.max_speed is not None:
            v = np.clip(v, -self.max_speed, self.max_speed)
        if self.max_turn_rate is not None:
            w = np.clip(w, -self.max_turn_rate, self.max_turn_rate)
        return v, w

    @staticmethod
    def integrate(positions, headings, v, w, dt: float):
        """Exact motion over dt under constant (v, ω): arcs, or lines where ω = 0."""
        turn = w * dt
        # (e^{jΔθ} − 1)/(jω) = dt·(sin Δθ/Δθ + j·2 sin²(Δθ/2)/Δθ), without cancellation
        chord = dt * (np.sinc(turn / np.pi) + 0.5j * turn * np.sinc(turn / (2 * np.pi)) ** 2)
        return positions + v * np.exp(1j * headings) * chord, headings + turn


def sampled_limits(system) -> dict[str, float]:
    """The largest stable sample periods of a system's two follower loops.

    ``system`` is a FormationSystem, or a scenario (a Scenario, a scenario file path or a
    built-in scenario name) that :func:`lapform.design` builds; plain matrices make one
    with ``lapform.FormationSystem(L, gains, H)``.

    Returns ``{"formation": h_M, "velocity": h_H, "max_dt": min}`` with
    h = min 2 Re λ / |λ|² over the eigenvalues of D_f L_ff and H_ff (0 when a loop is
    not stable).

    Notes
    -----
    Dense eigenvalues up to 2000 followers; above, block by block over the strongly
    connected components of each loop (it is block triangular in their order), from the
    system's own blocks: O(Σ block³), and a sparse team is never densified.
    """
    from .gains._region import spectrum_limits
    from .gains._spectrum import loop_eigvals
    from .system import FormationSystem, design

    if not isinstance(system, FormationSystem):
        system = design(system)
    b = system.blocks()
    h_m = spectrum_limits(loop_eigvals(b["L_ff"], b["D_f"]))["max_sample_period"]
    h_h = spectrum_limits(loop_eigvals(b["H_ff"]))["max_sample_period"]
    return {"formation": float(h_m), "velocity": float(h_h), "max_dt": float(min(h_m, h_h))}


def _team_positions(positions, n: int):
    """Positions in any of the usual layouts -> (complex (n,), headings or None, layout).

    Layouts: complex (n,), ``[x, y]`` rows (n, 2), simulator columns (2, n) or poses
    (3, n) with the heading in the third row.
    """
    arr = positions
    if isinstance(arr, np.ndarray) and arr.ndim == 2 and not np.iscomplexobj(arr):
        if arr.shape == (2, n) and n != 2:
            z = as_complex_vector(arr.T, "positions", length=n, largest=LARGEST_LENGTH)
            return z, None, "columns"
        if arr.shape == (3, n):
            z = as_complex_vector(arr[:2].T, "positions", length=n, largest=LARGEST_LENGTH)
            th = as_angles(arr[2], n, "positions: the headings (third row)")
            return z, th, "columns"
        if arr.shape == (n, 2):
            return (
                as_complex_vector(arr, "positions", length=n, largest=LARGEST_LENGTH),
                None,
                "rows",
            )
        if arr.shape == (n, 3):  # one (x, y, θ) pose per robot
            z = as_complex_vector(arr[:, :2], "positions", length=n, largest=LARGEST_LENGTH)
            th = as_angles(arr[:, 2], n, "positions: the headings (third column)")
            return z, th, "poses"
        raise InputError(
            f"positions: expected {n} complex numbers, an ({n}, 2) array of [x, y] rows, a "
            f"(2, {n}) array of columns, or poses as (3, {n}) columns or ({n}, 3) rows; got "
            f"shape {arr.shape}"
        )
    return as_complex_vector(arr, "positions", length=n, largest=LARGEST_LENGTH), None, "complex"


def _closest_pair(z: np.ndarray) -> tuple[float, int, int]:
    """Smallest distance between two points and the pair (k-d tree, O(n log n))."""
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack([z.real, z.imag]))
    d, idx = tree.query(np.column_stack([z.real, z.imag]), k=2)
    i = int(np.argmin(d[:, 1]))
    return float(d[i, 1]), i, int(idx[i, 1])


#: Smallest and largest look-ahead distance a unicycle may have (m), as a Robot's:
#: ω = Im(·)/l overflows for a smaller one.
MIN_LOOKAHEAD, MAX_LOOKAHEAD = ROBOT_LIMITS["lookahead"][:2]
#: Smallest sample period (s) a controller runs at, as a Robot's.
MIN_DT = ROBOT_LIMITS["sample_period"][0]
#: Largest run :meth:`Controller.run` records (bytes of its arrays).
MAX_RUN_BYTES = 4 * 2**30


def _pair(value, name: str) -> complex:
    """A complex number stored as [re, im] (finite numbers), else InputError naming it."""
    ok = (
        isinstance(value, (list, tuple))
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    )
    if not ok or not all(math.isfinite(_real(v)) for v in value):
        raise InputError(f"{name}: expected [re, im] as two finite numbers, got {value!r}")
    return complex(value[0], value[1])


def _list(data: dict, key: str) -> list:
    """``data[key]``, which must be a JSON list."""
    value = data[key]
    if not isinstance(value, list):
        raise InputError(f"{key} must be a list, got {_given(value)}")
    return value


def _pairs(data: dict, key: str) -> np.ndarray:
    """A JSON list of [re, im] pairs, ``data[key]``, as a complex array."""
    items = _list(data, key)
    return np.array([_pair(v, f"{key}[{k}]") for k, v in enumerate(items)], dtype=complex)


def _indices(value, name: str) -> np.ndarray:
    """A JSON list of robot indices (integers, not 1.0 or true) as an int64 array."""
    if not isinstance(value, list):
        raise InputError(f"{name} must be a list of robot indices, got {_given(value)}")
    top = np.iinfo(np.int64).max
    return np.array(
        [as_int(v, f"{name}[{k}]", minimum=0, maximum=top) for k, v in enumerate(value)],
        dtype=np.int64,
    )


def _check_run_size(
    steps: float, n: int, dt: float, duration: float, name: str = "duration"
) -> None:
    """Refuse a run whose record would not fit in memory (or whose step count is not
    finite), before allocating it; ``name`` is what set its length."""
    need = steps * n * 16 * 4.5
    if need > MAX_RUN_BYTES:
        from ._validation import _format_bytes

        top = MAX_RUN_BYTES / (n * 16 * 4.5) * dt
        raise InputError(
            f"{name} = {duration:g} s is {steps:.3g} steps of dt = {dt:g} s for {n} robots: "
            f"its record would take {_format_bytes(need)}; run at most {top:.4g} s at a "
            "time, or use a larger dt (sample period)"
        )


def _as_robot(robot):
    from .robot import Robot

    if isinstance(robot, Robot):
        return robot
    if isinstance(robot, dict):
        return Robot.from_dict(robot)
    raise InputError(
        f"robot must be a lapform.Robot (or a table of its limits), got {type(robot).__name__}"
    )


_CERTIFICATES: dict = {}


def _scaling_certificate(system, s_min: float):
    """The diagonal Lyapunov margin of D_f L_ff under per-robot scalings (cached)."""
    from .gains._robust import diagonal_lyapunov_bound

    lff = system.blocks()["L_ff"]
    lff = lff.toarray() if sp.issparse(lff) else np.asarray(lff)
    m = np.asarray(system.d, dtype=complex)[system.followers][:, None] * lff
    key = (m.shape, m.tobytes(), s_min)
    if key not in _CERTIFICATES:
        _CERTIFICATES[key] = diagonal_lyapunov_bound(m, s_min)
    return _CERTIFICATES[key]


# --------------------------------------------------------------------------- one robot


@dataclass(frozen=True, eq=False)
class Agent:
    """What one robot holds and computes: its neighbours, weights, gain and H row.

    Attributes
    ----------
    index : int
    role : {"leader", "follower"}
    neighbours : ndarray of int
        Its in-neighbours j in the position graph (w_ij ≠ 0).
    weights : ndarray of complex
        w_ij = −L_ij for those neighbours.
    gain : complex
        d_i.
    velocity_neighbours : ndarray of int
        Its in-neighbours in the velocity graph.
    velocity_weights : ndarray of float
        h_ij = −H_ij for those.
    dt : float
    max_speed : float or None
    leader_gain : float
        k_l of a leader's tracking feedback.
    """

    index: int
    role: str
    neighbours: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    gain: complex
    velocity_neighbours: np.ndarray = field(repr=False)
    velocity_weights: np.ndarray = field(repr=False)
    dt: float
    max_speed: float | None = None
    leader_gain: float = 1.0

    def command(self, position, neighbour_positions, estimate, neighbour_estimates):
        """A follower's command and next velocity estimate from its neighbours alone.

        Parameters
        ----------
        position : complex
            Its own (controlled) position p_i.
        neighbour_positions : array_like of complex
            p_j for ``neighbours``, in that order.
        estimate : complex
            Its velocity estimate γ_i.
        neighbour_estimates : array_like of complex
            γ_j for ``velocity_neighbours``, in that order.

        Returns
        -------
        (u_i, γ_i next) : tuple of complex
            The command before the speed limit, and the estimate for the next step.
        """
        if self.role != "follower":
            raise InputError(f"robot {self.index} is a leader; use lead()")
        pj = np.asarray(neighbour_positions, dtype=complex)
        gj = np.asarray(neighbour_estimates, dtype=complex)
        u = estimate + self.gain * np.dot(self.weights, pj - position)
        nxt = estimate + self.dt * np.dot(self.velocity_weights, gj - estimate)
        return complex(u), complex(nxt)

    def lead(self, position, reference, velocity):
        """A leader's command: feedforward plus feedback to its reference position."""
        if self.role != "leader":
            raise InputError(f"robot {self.index} is a follower; use command()")
        return complex(velocity + self.leader_gain * (reference - position))

    def limit(self, u: complex) -> complex:
        """The command scaled to |u| <= max_speed, direction kept."""
        if self.max_speed is None or abs(u) <= self.max_speed:
            return u
        return u * (self.max_speed / abs(u))

    def to_dict(self) -> dict:
        """JSON-safe form: everything the robot needs, nothing of the others."""
        return {
            "format": CONTROLLER_FORMAT,
            "robot": self.index,
            "role": self.role,
            "neighbours": self.neighbours.tolist(),
            "weights": [[w.real, w.imag] for w in self.weights.tolist()],
            "gain": [self.gain.real, self.gain.imag],
            "velocity_neighbours": self.velocity_neighbours.tolist(),
            "velocity_weights": self.velocity_weights.tolist(),
            "dt": self.dt,
            "max_speed": self.max_speed,
            "leader_gain": self.leader_gain,
        }

    @classmethod
    def from_dict(cls, data: dict) -> Agent:
        """Rebuild from :meth:`to_dict`."""
        if not isinstance(data, dict):
            raise InputError(f"a robot entry must be an object {{...}}, got {type(data).__name__}")
        try:
            if data.get("format") != CONTROLLER_FORMAT:
                raise InputError(
                    f"robot file format {data.get('format')!r}; expected {CONTROLLER_FORMAT!r}"
                )
            _no_unknown_keys(data, _AGENT_KEYS, "a robot entry")
            w = _pairs(data, "weights")
            nb = _indices(data["neighbours"], "neighbours")
            vn = _indices(data["velocity_neighbours"], "velocity_neighbours")
            vw = np.array(
                [
                    as_float(v, f"velocity_weights[{k}]")
                    for k, v in enumerate(_list(data, "velocity_weights"))
                ],
                dtype=float,
            )
            if nb.shape != w.shape or vn.shape != vw.shape:
                raise InputError("neighbours and weights have different lengths")
            return cls(
                index=as_int(data["robot"], "robot", minimum=0),
                role=data["role"],
                neighbours=nb,
                weights=w,
                gain=_pair(data["gain"], "gain"),
                velocity_neighbours=vn,
                velocity_weights=vw,
                dt=as_float(data["dt"], "dt", positive=True),
                max_speed=None
                if data["max_speed"] is None
                else as_float(data["max_speed"], "max_speed", positive=True),
                leader_gain=as_float(data["leader_gain"], "leader_gain", positive=True),
            )
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, InputError):
                raise
            raise InputError(f"malformed robot entry: {err!r}") from None


# --------------------------------------------------------------------------- the team


class Controller:
    """The team's sampled-data controller, one robot's law stacked for every robot.

    Parameters
    ----------
    system : FormationSystem, Scenario or scenario name/path
        The closed loop (a scenario is designed first with :func:`~lapform.design`).
    robot : Robot, optional
        The robots (:class:`~lapform.Robot`): its sample period, point speed,
        kinematics, acceleration limit, delay, safety distance and arena set ``dt``,
        ``max_speed``, ``unicycle`` and the safety filter, unless given; a given value
        the robot cannot do is refused, naming the limit. Commands then respect the
        point's acceleration limit, and with a delay the law and the filter act on the
        positions predicted for when the command takes effect (the commands already
        sent but not yet acting are known). Robots closing on each other near their
        safety distance also turn to their right (``roundabout``), so two that meet
        head-on pass instead of holding each other.
    dt : float
        Sample period (s); refused at or above the largest stable one. Required
        without ``robot``.
    max_speed : float, optional
        Speed limit of every controlled point (m/s): commands are scaled to it,
        direction kept. With unicycles it may not exceed the wheels' ``max_speed`` nor
        l·``max_turn_rate``.
    leader_velocity : complex, pair, callable or (times, values)
        The leaders' reference velocity V, as in :func:`~lapform.simulate`; a callable
        or schedule is evaluated at the governed reference time.
    leader_path : callable, optional
        ``leader_path(σ)`` -> the two leaders' reference positions at reference time σ
        (instead of integrating ``leader_velocity``); the feedforward velocity is the
        path's difference over one step.
    leader_gain : float, optional
        k_l (1/s) of the leaders' tracking feedback; needs k_l·dt < 1. Default
        ``min(5, 0.5 / dt)``: a leader pushed by a follower through the safety filter
        gives way by about v_max / k_l, and the formation it defines with it, so a stiff
        leader keeps the shape (at 1/s a follower pushing at 0.2 m/s moved its leader by
        0.2 m and deadlocked 5 of 50 random arena starts; at 5/s none). With ``robot=``
        it is also at most the stiffest follower's own gain max_i |d_i·ℓ_ii|: where the
        formation's places come within the filter's distances (a small arena), a
        follower pushing a leader stiffer than itself holds the shape distorted by
        about (k_l / (d_i·ℓ_ii))·(the leader's offset), while a leader no stiffer gives
        way and the formation moves as a whole (paper-six as the lab robot in a
        3.2 m × 2 m box: 15 of 20 harness starts converged at 5/s, 39 of 40 at the
        stiffest follower's 1.07/s).
    governor : bool
        Slow the leaders' reference while a follower is saturated or held back by the
        safety filter. With ``saturation="robot"`` the factor g is cut at once by the
        most loaded follower's ratio |u_f| / (0.95·v_max) and restored smoothly, so it
        settles with every follower just below the limit (for a reference faster than
        the robots, at about 0.95·v_max / |V|).
    saturation : {"auto", "robot", "team"}
        How commands meet ``max_speed``. ``"robot"``: each robot scales its own command
        (direction kept), and the governor slows the leaders by the most saturated
        follower's factor. ``"team"``: every command and the leaders' reference are
        scaled by one factor, so the team runs the nominal law in slower time and keeps
        its shape exactly (what a high-gain, rotating design such as the paper's D2
        needs: per-robot saturation can destabilise it). ``"auto"`` (default): per-robot
        when a diagonal Lyapunov matrix proves D_f L_ff stable under every constant
        per-robot scaling in [0.1, 1] (teams of up to 30 followers), else team;
        ``saturation_reason`` says which and why. A governor stall (g below 0.05 for
        2 s) switches a per-robot team to team scaling, as an event.
    unicycle : Unicycle, optional
        Drive unicycles through their look-ahead points.
    safety : SafetyFilter, float or False, optional
        An inter-robot safety filter, or its safety distance d_s (m) between robot
        centres (needs ``max_speed``). Without ``robot``, unicycles' look-ahead points
        are kept d_s + 2l apart, which keeps the centres d_s apart whatever the
        headings; with ``robot``, points half the look-ahead ahead of the axles, d_s +
        l apart plus the noise allowance. With ``robot`` the default is the robot's
        filter (its safety distance, arena walls and acceleration); ``False`` switches
        it off.
    grid_map : GridMap, optional
        Walls for a filter built from a distance.

    Attributes
    ----------
    system : FormationSystem
    agents : list of Agent
    limits : dict
        :func:`sampled_limits` of the design.
    estimates : ndarray of complex
        The velocity estimates γ (leaders: their last reference velocity).
    last : dict
        What the last step did: ``governor``, ``saturated`` (robots), ``safety``
        (:class:`~lapform.safety.SafetyStep` or None), ``nominal`` commands, ``points``
        (the controlled points the law used), ``commands`` (the point velocities sent)
        and ``events`` (those of this step).
    events : list of (float, str, str)
        (time, kind, message) of every governor hold, stall, saturation streak and
        filter stop since the last reset; kinds ``"governor"``, ``"stall"``,
        ``"saturation"``, ``"safety"``.
    saturation_reason : str
        Why ``saturation`` is what it is.

    Examples
    --------
    >>> import numpy as np, lapform
    >>> s = lapform.load_scenario("paper-six")
    >>> ctl = lapform.Controller(lapform.design(s), dt=0.01, leader_velocity=s.leader_velocity)
    >>> u = ctl.step(s.initial_positions)
    >>> u.shape
    (6,)
    >>> lapform.Controller(lapform.design(s), dt=0.05)
    Traceback (most recent call last):
    ...
    lapform.exceptions.InputError: dt = 0.05 s is at or above the largest stable sample period ...
    """

    def __init__(
        self,
        system,
        *,
        robot=None,
        dt: float | None = None,
        max_speed: float | None = None,
        leader_velocity=0j,
        leader_path=None,
        leader_gain: float | None = None,
        governor: bool = True,
        saturation: str = "auto",
        unicycle: Unicycle | None = None,
        safety=None,
        grid_map=None,
    ):
        from ._simulate import _schedule
        from .system import FormationSystem
        from .system import design as build

        if not isinstance(system, FormationSystem):
            system = build(system)
        self.system = system
        self.robot = None if robot is None else _as_robot(robot)
        dt, max_speed, unicycle = self._from_robot(dt, max_speed, unicycle)
        self.dt = as_float(dt, "dt", positive=True)
        if self.dt < MIN_DT:
            raise InputError(
                f"dt = {self.dt:g} s is below {MIN_DT:g} s, faster than any robot's loop; "
                "give the sample period in seconds"
            )
        self.max_speed = (
            None
            if max_speed is None
            else as_float(max_speed, "max_speed", positive=True, maximum=LARGEST_LENGTH)
        )
        if leader_gain is None:
            leader_gain = min(DEFAULT_LEADER_GAIN, 0.5 / self.dt)
            if self.robot is not None:
                leader_gain = min(leader_gain, _stiffest_follower(system))
        self.leader_gain = as_float(leader_gain, "leader_gain", positive=True)
        if self.leader_gain * self.dt >= 1:
            raise InputError(
                f"leader_gain·dt = {self.leader_gain * self.dt:.3g} must be below 1 (the leaders' "
                f"sampled tracking loop would overshoot); lower leader_gain below {1 / self.dt:.4g}"
            )
        if unicycle is not None and not isinstance(unicycle, Unicycle):
            raise InputError("unicycle must be a lapform.Unicycle(lookahead, ...)")
        self.unicycle = unicycle
        self._check_unicycle_speed()
        self.governor = as_bool(governor, "governor")
        saturation = as_choice(saturation, "saturation", ("auto", "robot", "team"))
        self.limits = sampled_limits(system)
        self._check_dt()
        self.saturation, self.saturation_reason = self._saturation(saturation)
        self._v_of, breaks = _schedule(leader_velocity, "leader_velocity", pair=True)
        self._v_constant = breaks is not None and len(breaks) == 0
        if leader_path is not None and not callable(leader_path):
            raise InputError("leader_path must be a callable σ -> the leaders' two positions")
        if leader_path is not None and not (
            isinstance(leader_velocity, complex | int | float) and leader_velocity == 0
        ):
            raise InputError(
                "give leader_path or leader_velocity, not both: with a path the leaders' "
                "velocity is the path's own"
            )
        self._path = leader_path
        self.max_acceleration = None if self.robot is None else self.robot.acceleration
        self.delay = 0.0 if self.robot is None else self.robot.delay
        # weights of the pending commands u[k-1], u[k-2], ... in the motion still to come
        # before a new command acts: clip(τ − (i − 1)·dt, 0, dt)
        count = math.ceil(self.delay / self.dt - 1e-9)
        self._pending_weights = np.clip(self.delay - self.dt * np.arange(count), 0.0, self.dt)
        self.roundabout = self.robot is not None
        # with a robot the filter guards points SIDEWAYS·l ahead of the axles (the body
        # and its noise are known); without one, the look-ahead points themselves, d_s +
        # 2l apart, as a user who gives d_s between centres expects of a unicycle team
        self.sideways = 0.0 if unicycle is None else (SIDEWAYS if self.robot is not None else 1.0)
        self.safety = self._safety(safety, grid_map)
        self._build()
        self.reset()

    def _from_robot(self, dt, max_speed, unicycle):
        """dt, max_speed and unicycle from the robot where not given; contradictions
        refused, naming the limit."""
        robot = self.robot
        if robot is None:
            if dt is None:
                raise InputError(
                    "dt is required: give the sample period, or robot=lapform.Robot(...)"
                )
            return dt, max_speed, unicycle
        if dt is None:
            dt = robot.sample_period
        elif as_float(dt, "dt", positive=True) != robot.sample_period:
            raise InputError(
                f"dt = {dt:g} s contradicts the robot's sample_period = {robot.sample_period:g} "
                "s; leave dt out (the robot sets it) or change the robot"
            )
        speed, why = robot.speed, robot.point_speed_limit[1]
        if max_speed is None:
            max_speed = speed
        elif as_float(max_speed, "max_speed", positive=True) > speed * (1 + 1e-12):
            raise InputError(
                f"max_speed = {max_speed:g} m/s is more than the robot's point can do: "
                f"{why if robot.point_speed is None else 'its point_speed'} allows at most "
                f"{_down(speed)} m/s; set max_speed <= {_down(speed)} or leave it out"
            )
        if robot.kinematics == "unicycle":
            if unicycle is None:
                unicycle = Unicycle(
                    robot.lookahead, max_speed=robot.max_speed, max_turn_rate=robot.max_turn_rate
                )
        elif unicycle is not None:
            raise InputError(
                "unicycle= was given but the robot's kinematics is 'point'; declare "
                "kinematics = 'unicycle' with its lookahead in the robot instead"
            )
        return dt, max_speed, unicycle

    def _check_unicycle_speed(self) -> None:
        """A point speed the wheels or the turn rate cannot give is refused."""
        uni, vmax = self.unicycle, self.max_speed
        if uni is None or vmax is None:
            return
        from .robot import _point_speed_bounds

        caps = _point_speed_bounds(
            uni.max_speed,
            uni.lookahead,
            max_turn_rate=uni.max_turn_rate,
            speed_name="the unicycle's max_speed",
        )
        if caps:
            cap, why = min(caps)
            if vmax > cap * (1 + 1e-12):
                raise InputError(
                    f"max_speed = {vmax:g} m/s is more than a unicycle's point can do: {why} "
                    f"allows at most {_down(cap)} m/s (a faster command is clipped and voids "
                    f"the speed and safety guarantees); set max_speed <= {_down(cap)}"
                )

    def _saturation(self, choice: str) -> tuple[str, str]:
        """The saturation mode and why."""
        if choice != "auto":
            return choice, f"saturation={choice!r} as given"
        if self.max_speed is None:
            return "robot", "no speed limit: nothing saturates"
        nf = int(self.system.followers.size)
        if nf > AUTO_SATURATION_MAX:
            return "team", (
                f"team scaling: {nf} followers is more than the {AUTO_SATURATION_MAX} a per-"
                "robot scaling certificate is sought for; team scaling runs the nominal loop "
                "in slower time, which is stable whenever the design is"
            )
        from .gains._robust import DEFAULT_MIN_SCALING

        bound = _scaling_certificate(self.system, DEFAULT_MIN_SCALING)
        if bound is not None and bound > 0:
            return "robot", (
                f"per-robot scaling: a diagonal Lyapunov matrix proves every constant "
                f"per-robot scaling in [{DEFAULT_MIN_SCALING:g}, 1] keeps D_f L_ff stable "
                f"(margin >= {bound:.3g})"
            )
        return "team", (
            f"team scaling: no diagonal Lyapunov matrix proves per-robot scalings in "
            f"[{DEFAULT_MIN_SCALING:g}, 1] stable for this design, so every command and the "
            "leaders' reference are scaled by one factor (the nominal loop in slower time)"
        )

    # -- construction

    def _check_dt(self) -> None:
        lim = self.limits
        if lim["max_dt"] <= 0:
            raise InputError("the design is not stable; certify it before deploying")
        if self.dt >= lim["max_dt"]:
            loop = "D_f L_ff" if lim["formation"] <= lim["velocity"] else "H_ff"
            safe = _down(lim["max_dt"])
            raise InputError(
                f"dt = {self.dt:g} s is at or above the largest stable sample period "
                f"{safe} s of this design (the sampled loop I − dt·{loop} has an "
                f"eigenvalue on or outside the unit circle); run the robots with dt < "
                f"{safe} s, or design the gains for this period "
                f"(design_gains(..., sample_period={self.dt:g}))"
            )

    def _safety(self, safety, grid_map):
        from .safety import SafetyFilter

        robot = self.robot
        if safety is False:
            return None
        if safety is None and robot is None:
            if grid_map is not None:
                raise InputError(
                    "grid_map= is for the safety filter's walls: give safety= (a distance "
                    "or a SafetyFilter) too, or leave grid_map out"
                )
            return None
        if isinstance(safety, SafetyFilter):
            self.safety_promise = safety.safety_distance
            return safety
        if self.max_speed is None:
            raise InputError("a safety filter needs max_speed (it bounds how far robots move)")
        # the filter guards points l' = sideways·l ahead of unicycles' axles: they keep
        # 2l' more between them and l' more from the walls than the centres
        ahead = 0.0 if self.unicycle is None else self.sideways * self.unicycle.lookahead
        if safety is None:
            promise = robot.safety_distance
            ds = robot.filter_distances[0] + 2 * ahead
        else:
            ds = promise = as_float(safety, "safety", positive=True)
            if robot is not None:
                if ds < robot.safety_distance:
                    raise InputError(
                        f"safety = {ds:g} m is below the robot's safety distance "
                        f"{robot.safety_distance:g} m (2·radius + clearance); give at least that"
                    )
                ds += robot.filter_distances[0] - robot.safety_distance
            ds += 2 * ahead
        self.safety_promise = promise
        kw = {}
        if robot is not None:
            kw = {
                "wall_distance": robot.filter_distances[1] + ahead,
                "max_acceleration": robot.acceleration,
                "arena": None if grid_map is not None else robot.arena,
            }
        return SafetyFilter(ds, max_speed=self.max_speed, grid_map=grid_map, **kw)

    def _build(self) -> None:
        sysm = self.system
        n = sysm.n
        lmat = sp.csr_array(sysm.L)
        hmat = sp.csr_array(sysm.H)
        self._lap, self._hlap = lmat, hmat
        self._f = sysm.followers
        self._lead = np.array(sysm.leaders)
        roles = np.full(n, "follower", dtype=object)
        roles[self._lead] = "leader"
        agents = []
        for i in range(n):
            lo, hi = lmat.indptr[i], lmat.indptr[i + 1]
            cols, vals = lmat.indices[lo:hi], lmat.data[lo:hi]
            keep = cols != i
            vlo, vhi = hmat.indptr[i], hmat.indptr[i + 1]
            vcols, vvals = hmat.indices[vlo:vhi], hmat.data[vlo:vhi]
            vkeep = vcols != i
            agents.append(
                Agent(
                    index=i,
                    role=str(roles[i]),
                    neighbours=cols[keep].astype(np.int64),
                    weights=-vals[keep].astype(complex),
                    gain=complex(sysm.d[i]),
                    velocity_neighbours=vcols[vkeep].astype(np.int64),
                    velocity_weights=-vvals[vkeep].astype(float),
                    dt=self.dt,
                    max_speed=self.max_speed,
                    leader_gain=self.leader_gain,
                )
            )
        self.agents = agents

    def agent(self, i: int) -> Agent:
        """Robot i's own controller."""
        i = as_int(i, "robot", minimum=0, maximum=self.system.n - 1)
        return self.agents[i]

    def reset(self, velocities=None) -> None:
        """Forget the estimates, the leaders' reference, the commands sent and the events
        (the next step starts afresh, robots at rest)."""
        n = self.system.n
        self.estimates = (
            np.zeros(n, dtype=complex)
            if velocities is None
            else as_complex_vector(velocities, "velocities", length=n)
        )
        self.reference = None
        self.reference_time = 0.0
        self._pace = 1.0
        self._mode = self.saturation
        self._wait_off = False
        self._held = None
        self.steps = 0
        self.last: dict = {}
        self.events: list = []
        self._sent = np.zeros(n, dtype=complex)
        self._held_robots = np.zeros(n, dtype=bool)
        self._pending = np.zeros((self._pending_weights.size, n), dtype=complex)
        self._pending_turn = np.zeros((self._pending_weights.size, n))
        self._streaks = {"governor": None, "stall": None, "saturation": None, "safety": None}

    # -- one step

    def step(self, positions, *, leader_velocity=None, headings=None, per_robot: bool = False):
        """The commands of every robot for one sample period.

        Parameters
        ----------
        positions : array_like
            Measured positions: complex (n,), (n, 2) rows, (2, n) columns, or poses
            (x, y, θ) as robot simulators use them: (3, n) columns or (n, 3) rows.
        leader_velocity : complex or pair, optional
            The leaders' reference velocity for this step (default: the controller's
            reference).
        headings : array_like, shape (n,), optional
            θ of every robot (unicycles; instead of poses).
        per_robot : bool
            Return a list with one command per robot (a complex velocity, or a (v, ω)
            pair for unicycles) instead of an array.

        Returns
        -------
        ndarray or list
            Single integrators: commands in the layout of ``positions`` (complex (n,),
            (n, 2) or (2, n)). Unicycles: a (2, n) array of [v; ω], or (n, 2) rows when
            the poses came as (n, 3) rows.
        """
        n = self.system.n
        per_robot = as_bool(per_robot, "per_robot")
        z, th, layout = _team_positions(positions, n)
        if headings is not None:
            if self.unicycle is None:
                raise InputError(
                    "headings= is for unicycles; these robots are single integrators (give "
                    "unicycle= or a unicycle robot, or leave headings out)"
                )
            th = as_angles(headings, n)
        if self.unicycle is not None and th is None:
            raise InputError("unicycles need headings: pass headings= or (3, n) poses")
        u, v, w = self._step(z, th, leader_velocity)
        if self.unicycle is not None:
            if per_robot:
                return list(zip(v.tolist(), w.tolist(), strict=True))
            return np.column_stack([v, w]) if layout == "poses" else np.vstack([v, w])
        if per_robot:
            return u.tolist()
        if layout in ("rows", "poses"):
            return np.column_stack([u.real, u.imag])
        if layout == "columns":
            return np.vstack([u.real, u.imag])
        return u

    def points(self, positions, headings=None) -> np.ndarray:
        """The controlled points of robots at ``positions`` (poses, or positions with
        ``headings`` for unicycles): q = p + l·e^{jθ}, or p itself."""
        z, th, _ = _team_positions(positions, self.system.n)
        if self.unicycle is None:
            return z
        if headings is not None:
            th = as_angles(headings, self.system.n)
        if th is None:
            raise InputError("unicycles need headings: pass headings= or (3, n) poses")
        return self.unicycle.points(z, th)

    def _step(self, z, th, leader_velocity):
        """(point commands u, v, ω) from measured positions and headings; the law and
        the filter act on the positions predicted for when the command takes effect."""
        uni = self.unicycle
        q = z if uni is None else uni.points(z, th)
        w = self._pending_weights
        if w.size:
            q_hat = q + w @ self._pending
            if uni is None:
                centres, th_hat = None, None
            else:
                c = np.exp(1j * th)
                centres = z + w @ (c * (c.conj() * self._pending).real)
                th_hat = th + w @ self._pending_turn
        else:
            q_hat, centres, th_hat = q, (None if uni is None else z), th
        if uni is not None:
            # the filter guards the points l' = sideways·l ahead of the axles
            centres = centres + self.sideways * uni.lookahead * np.exp(1j * th_hat)
        if self.steps == 0 and self.safety is not None:
            self._check_arena(z)
            self._check_spacing(q_hat if uni is None else centres)
        u = self._command(q_hat, leader_velocity, centres, th_hat)
        v = wr = None
        if uni is not None:
            v, wr = uni.commands(u, th_hat)
        if w.size:
            self._pending = np.roll(self._pending, 1, axis=0)
            self._pending[0] = u
            if uni is not None:
                self._pending_turn = np.roll(self._pending_turn, 1, axis=0)
                self._pending_turn[0] = wr
        self.last["points"] = q
        return u, v, wr

    def _leader_path(self, sigma: float) -> np.ndarray:
        ref = np.asarray(self._path(sigma), dtype=complex)
        if ref.shape != (2,) or not np.all(np.isfinite(ref)):
            raise InputError(
                f"leader_path({sigma:g}) must give the two leaders' finite positions, got {ref!r}"
            )
        return ref

    def _check_arena(self, q: np.ndarray) -> None:
        box = self.safety.arena
        if box is not None:
            # a robot outside the walls can never be brought back inside by the filter
            out = np.flatnonzero(
                (q.real < box[0]) | (q.real > box[2]) | (q.imag < box[1]) | (q.imag > box[3])
            )
            if out.size:
                k = int(out[0])
                raise InputError(
                    f"robot {k} starts at ({q[k].real:.4g}, {q[k].imag:.4g}), outside the "
                    f"arena {list(box)}"
                    + (f" (and {out.size - 1} more)" if out.size > 1 else "")
                    + ": start every robot inside the walls, or declare the arena the robots "
                    "are in (a formation can be placed in an arena with fit_to_arena)"
                )

    def _check_spacing(self, q: np.ndarray) -> None:
        ds = self.safety.safety_distance
        dist, i, j = _closest_pair(q)
        if dist < ds:
            what, keeps = "robots", ""
            if self.unicycle is not None:  # the filter guards points ahead of the axles
                ahead = self.sideways * self.unicycle.lookahead
                what = f"points {ahead:.3g} m ahead of the axles"
                keeps = f" the filter keeps there (d_s + 2·{ahead:.3g} m)"
            raise InputError(
                f"robots {min(i, j)} and {max(i, j)} start {dist:.3g} m apart ({what}), closer "
                f"than the safety distance {ds:g} m{keeps}; move them apart first"
            )

    def _command(self, q: np.ndarray, leader_velocity, centres=None, headings=None) -> np.ndarray:
        f, lead, dt = self._f, self._lead, self.dt
        sigma = self.reference_time
        if self._held is not None and self.reference is not None:
            v = np.zeros(2, dtype=complex)  # the reference is held where it ended
        elif self._path is not None:
            here = self._leader_path(sigma)
            if self.reference is None:
                self.reference = here
            v = (self._leader_path(sigma + dt) - here) / dt
        else:
            if self.reference is None:
                self.reference = q[lead].copy()
            if leader_velocity is None:
                v = self._v_of(sigma)
            else:
                from ._simulate import _schedule

                v = _schedule(leader_velocity, "leader_velocity", pair=True)[0](0.0)
        gam = self.estimates
        nominal = np.empty_like(q)
        nominal[f] = gam[f] - self.system.d[f] * (self._lap @ q)[f]
        vmax = self.max_speed
        held = self.last.get("safety")
        # robots held back by the filter: the plan waits for them
        wait = 1.0
        if self.governor and vmax is not None and held is not None and held.active:
            if not self._wait_off:
                wait = max(0.0, 1.0 - held.change / vmax)
        team = self._mode == "team" and vmax is not None
        if team:
            # everyone, leaders' reference included, slows by one factor: the nominal
            # loop in slower time, so the shape is kept exactly
            nominal[lead] = v + self.leader_gain * (self.reference - q[lead])
            # a robot the filter holds (at a wall, against another) does not set the pace:
            # its command is cut anyway, and the rest would crawl behind it
            free = ~self._held_robots
            top = float(np.abs(nominal[free]).max()) if free.any() else 0.0
            g = (min(1.0, vmax / top) if top > 0 else 1.0) * (wait if self.governor else 1.0)
            broadcast, advance = v, g * v
        else:
            g = 1.0
            if self.governor and vmax is not None and f.size:
                # the followers' commands already carry the governed speed through their
                # estimates, so the factor is kept and corrected: cut at once by the load
                # ratio, restored smoothly (at most 1/GOVERNOR_RECOVERY per second, less
                # near the limit); it settles with the most loaded follower just below
                # the limit, so the law stays linear and the formation exact
                ratio = float(np.abs(nominal[f]).max()) / ((1 - GOVERNOR_HEADROOM) * vmax)
                if ratio > 1:
                    self._pace /= ratio
                else:
                    self._pace = min(1.0, self._pace + dt / GOVERNOR_RECOVERY * (1 - ratio))
                g = self._pace * wait
            broadcast = advance = g * v
            nominal[lead] = advance + self.leader_gain * (self.reference - q[lead])
        gam = gam.copy()
        gam[lead] = broadcast
        nxt = gam.copy()
        nxt[f] = gam[f] - dt * (self._hlap @ gam)[f]
        self.estimates = nxt
        if self._held is None:
            self.reference_time += g * dt
            if self._path is not None:
                self.reference = self._leader_path(self.reference_time)
            else:
                self.reference = self.reference + dt * advance
        self.steps += 1
        info = None
        sent = g * nominal if team else nominal
        if self.safety is not None and self.roundabout:
            sent = self._roundabout(q if centres is None else centres, sent)
        acc = self.max_acceleration
        if self.safety is not None:
            if centres is None:
                u, info = self.safety.filter(q, sent, dt=dt, previous=self._sent)
            else:
                u, info = self.safety.filter(
                    centres,
                    sent,
                    dt=dt,
                    headings=headings,
                    sideways=self.sideways,
                    previous=self._sent,
                )
        elif vmax is not None:
            u = limit_speed(sent, vmax)
        else:
            u = sent
        if acc is not None and self.safety is None:
            u = self._sent + limit_speed(u - self._sent, acc * dt)
        self._sent = u
        if info is not None and info.active:
            self._held_robots = np.abs(u) < HELD_SHARE * np.abs(sent)
        else:
            self._held_robots = np.zeros(u.size, dtype=bool)
        sat = (
            np.flatnonzero(np.abs(nominal) > vmax * (1 + 1e-12))
            if vmax is not None
            else np.zeros(0, dtype=np.int64)
        )
        events = self._watch(g, sat, info)
        self.last = {
            "governor": g,
            "saturated": sat,
            "safety": info,
            "nominal": nominal,
            "commands": u,
            "events": events,
        }
        return u

    def _roundabout(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Turn the commands of robots closing on each other to their right.

        Two robots that drive at each other (or a robot at a standing one) would meet
        at their barrier and hold each other for ever; each gets, in addition, its
        closing speed turned to the right of the line to the other, weighted from 0 at
        :data:`ROUNDABOUT_REACH` times the filter's distance to 1 at the distance, so the
        two pass left to left instead (every pair turns the same way, as on a
        roundabout).
        """
        ds = self.safety.safety_distance
        reach = ROUNDABOUT_REACH * ds
        from scipy.spatial import cKDTree

        pairs = cKDTree(np.column_stack([z.real, z.imag])).query_pairs(reach, output_type="ndarray")
        if pairs.size == 0:
            return u
        i, j = pairs[:, 0], pairs[:, 1]
        d = z[i] - z[j]
        r = np.abs(d)
        n = d / np.maximum(r, 1e-12)  # from j to i
        weight = np.clip((reach - r) / (reach - ds), 0.0, 1.0)
        close_i = np.maximum(-(np.conj(n) * u[i]).real, 0.0)
        close_j = np.maximum((np.conj(n) * u[j]).real, 0.0)
        out = u.copy()
        np.add.at(out, i, weight * close_i * (1j * n))
        np.add.at(out, j, weight * close_j * (-1j * n))
        return out

    def _watch(self, g: float, sat: np.ndarray, info) -> list:
        """Turn the step's governor factor, saturation and filter status into events;
        resolve a stall. Returns this step's (time, kind, message) events."""
        t = (self.steps - 1) * self.dt
        out = []
        streak = self._streaks

        def track(kind, on, start_msg, end_msg, after=EVENT_TIME):
            since = streak[kind]
            if on:
                if since is None:
                    since = streak[kind] = [t, False]
                if not since[1] and t - since[0] >= after - 1e-9:
                    since[1] = True
                    out.append((t, kind, start_msg(t - since[0])))
                    return True
            elif since is not None:
                if since[1] and end_msg is not None:
                    out.append((t, kind, end_msg(t - since[0])))
                streak[kind] = None
            return False

        track(
            "governor",
            self.governor and g < GOVERNOR_HOLD,
            lambda d: (
                f"governor hold: the leaders' reference runs at g = {g:.3g} "
                f"(< {GOVERNOR_HOLD:g}) for {d:.3g} s"
            ),
            lambda d: f"governor hold ended after {d:.3g} s (g = {g:.3g})",
        )
        if track(
            "stall",
            self.governor and g < STALL_LEVEL,
            lambda d: (
                f"governor stall: the leaders' reference all but frozen (g = {g:.3g} < "
                f"{STALL_LEVEL:g}) for {d:.3g} s at reference time {self.reference_time:.4g} s"
            ),
            lambda d: f"governor stall ended after {d:.3g} s",
            after=STALL_TIME,
        ):
            if self._mode == "robot" and self.max_speed is not None:
                self._mode = "team"
                out.append(
                    (
                        t,
                        "stall",
                        "stall resolved: per-robot saturation switched to team saturation "
                        "(the nominal loop in slower time, which is stable whenever the "
                        "design is)",
                    )
                )
            elif not self._wait_off and info is not None:
                self._wait_off = True
                out.append(
                    (
                        t,
                        "stall",
                        "stall resolved: the governor no longer waits for robots the "
                        "safety filter holds back",
                    )
                )
        who = sat[:8].tolist()
        track(
            "saturation",
            sat.size > 0,
            lambda d: (
                f"saturation: robots {who}{' ...' if sat.size > 8 else ''} at the speed "
                f"limit for {d:.3g} s"
            ),
            lambda d: f"saturation streak ended after {d:.3g} s",
        )
        stopped = info is not None and info.status == "stopped"
        track(
            "safety",
            stopped,
            lambda d: f"safety filter stop: {info.message}",
            lambda d: f"safety filter let go after {d:.3g} s of stops",
            after=0.0,
        )
        self.events.extend(out)
        return out

    # -- a whole run

    def run(
        self,
        positions,
        *,
        duration: float,
        headings=None,
        velocities=None,
        wait_for_reference: bool = False,
        max_duration: float | None = None,
        settle: float = 0.0,
    ) -> DeployRun:
        """Simulate the sampled (saturated, filtered) team from given positions.

        Single integrators move p[k+1] = p[k] + dt·u[k]; unicycles move on exact arcs
        under constant (v, ω). The controller is reset first.

        Parameters
        ----------
        positions : array_like
            Initial positions (as for :meth:`step`).
        duration : float
            Length of the run (s); ``ceil(duration / dt)`` steps.
        headings : array_like, optional
            Initial headings (unicycles).
        velocities : array_like, optional
            Initial velocity estimates (default 0).
        wait_for_reference : bool
            Run until the governed reference time reaches ``duration`` (the governor may
            have slowed it), at most ``max_duration`` (default 4·duration) of time; a run
            cut by that cap records an event.
        max_duration : float, optional
        settle : float
            Seconds run on after the reference ends (its ``duration`` of reference time
            with ``wait_for_reference``, else ``duration``) with the leaders' reference
            held where it ended, for the team to settle (``DeployRun.settle_from``).

        Returns
        -------
        DeployRun
        """
        n = self.system.n
        z, th, _ = _team_positions(positions, n)
        if headings is not None:
            if self.unicycle is None:
                raise InputError(
                    "headings= is for unicycles; these robots are single integrators (give "
                    "unicycle= or a unicycle robot, or leave headings out)"
                )
            th = as_angles(headings, n)
        if self.unicycle is not None and th is None:
            raise InputError("unicycles need headings: pass headings= or (3, n) poses")
        duration = as_float(duration, "duration", positive=True)
        cap = duration
        if max_duration is not None and not wait_for_reference:
            raise InputError(
                "max_duration caps a run that waits for the reference: give "
                "wait_for_reference=True, or leave max_duration out (the run lasts duration)"
            )
        if wait_for_reference:
            cap = 4 * duration if max_duration is None else max_duration
            cap = as_float(cap, "max_duration", positive=True)
        settle = as_float(settle, "settle", minimum=0.0)
        # refuse before counting: at a tiny dt the step count is not even a finite float
        if settle > 0:
            _check_run_size(settle / self.dt, n, self.dt, settle, "settle")
        _check_run_size((cap + settle) / self.dt, n, self.dt, cap + settle)
        settle_steps = math.ceil(settle / self.dt - 1e-9)
        steps = math.ceil(cap / self.dt - 1e-9) + settle_steps
        _check_run_size(steps, n, self.dt, cap + settle)
        self.reset(velocities)
        uni = self.unicycle
        pos = np.empty((steps + 1, n), dtype=complex)
        pts = np.empty((steps + 1, n), dtype=complex)
        heads = None if uni is None else np.empty((steps + 1, n))
        cmd = np.empty((steps, n), dtype=complex)
        nominal = np.empty((steps, n), dtype=complex)
        gov = np.empty(steps)
        ref_time = np.empty(steps + 1)
        status = np.empty(steps, dtype=object)
        change = np.zeros(steps)
        pos[0] = z
        if heads is not None:
            heads[0] = th
        ref_time[0] = 0.0
        # the delay: a command acts from τ after it is computed; over one step the
        # robots move (dt − r) on u[k − m] after r on u[k − m − 1], τ = m·dt + r
        m_steps = math.floor(self.delay / self.dt + 1e-9)
        r = self.delay - m_steps * self.dt
        r = 0.0 if r < 1e-12 * self.dt else r
        depth = m_steps + 2
        hist_u = np.zeros((depth, n), dtype=complex)
        hist_v = np.zeros((depth, n))
        hist_w = np.zeros((depth, n))
        done = steps
        for k in range(steps):
            ended = (
                self.reference_time >= duration - 1e-9 * duration
                if wait_for_reference
                else k * self.dt >= duration - 1e-9 * duration
            )
            if ended and self._held is None:
                if settle_steps == 0:
                    done = k
                    break
                self._held = k
            if self._held is not None and k - self._held >= settle_steps:
                done = k
                break
            u, v, w = self._step(pos[k], None if uni is None else heads[k], None)
            pts[k] = self.last["points"]
            hist_u = np.roll(hist_u, 1, axis=0)
            hist_u[0] = u
            if uni is not None:
                hist_v, hist_w = np.roll(hist_v, 1, axis=0), np.roll(hist_w, 1, axis=0)
                hist_v[0], hist_w[0] = v, w
            # hist[i] is u[k − i]
            late, older = m_steps, m_steps + 1
            if uni is not None:
                p1, h1 = pos[k], heads[k]
                if r > 0:
                    p1, h1 = Unicycle.integrate(p1, h1, hist_v[older], hist_w[older], r)
                pos[k + 1], heads[k + 1] = Unicycle.integrate(
                    p1, h1, hist_v[late], hist_w[late], self.dt - r
                )
                # the velocity the controlled point actually got
                cmd[k] = (uni.points(pos[k + 1], heads[k + 1]) - pts[k]) / self.dt
            else:
                if r == 0:
                    cmd[k] = hist_u[late]
                else:
                    cmd[k] = ((self.dt - r) * hist_u[late] + r * hist_u[older]) / self.dt
                pos[k + 1] = pos[k] + self.dt * cmd[k]
            last = self.last
            nominal[k] = last["nominal"]
            gov[k] = last["governor"]
            ref_time[k + 1] = self.reference_time
            info = last["safety"]
            if info is not None:
                status[k] = info.status
                change[k] = info.change
            else:
                status[k] = "off"
        events = list(self.events)
        settle_from = None if self._held is None else self._held * self.dt
        self._held = None
        short = self.reference_time < duration * (1 - 1e-9)
        if wait_for_reference and settle_from is None and short:
            events.append(
                (
                    steps * self.dt,
                    "reference",
                    f"the reference reached only {self.reference_time:.4g} s of {duration:g} s "
                    f"within max_duration = {cap:g} s",
                )
            )
        steps = done
        pos, cmd, nominal, gov = pos[: steps + 1], cmd[:steps], nominal[:steps], gov[:steps]
        pts, status, change = pts[: steps + 1], status[:steps], change[:steps]
        ref_time = ref_time[: steps + 1]
        if heads is not None:
            heads = heads[: steps + 1]
        pts[steps] = pos[steps] if uni is None else uni.points(pos[steps], heads[steps])
        from ._simulate import _shape_of as shape_of

        return DeployRun(
            timepts=self.dt * np.arange(steps + 1),
            positions=pos,
            points=pts,
            headings=heads,
            commands=cmd,
            nominal=nominal,
            governor=gov,
            safety_status=status,
            safety_change=change,
            events=events,
            formation=shape_of(self.system),
            leaders=self.system.leaders,
            max_speed=self.max_speed,
            safety_distance=None if self.safety is None else self.safety_promise,
            lookahead=None if uni is None else uni.lookahead,
            dt=self.dt,
            reference_time=ref_time,
            saturation=self.saturation,
            settle_from=settle_from,
        )

    # -- files

    def to_dict(self) -> dict:
        """JSON-safe form: the team's settings and every robot's :meth:`Agent.to_dict`.

        The leaders' reference is stored as a constant velocity; a schedule, a callable or
        a path is the leaders' own business and is not stored (a warning says so).
        """
        if not self._v_constant or self._path is not None:
            import warnings

            from .exceptions import LapformWarning

            warnings.warn(
                "the leaders' reference is not a constant velocity; the controller file "
                "stores its value at t = 0 only",
                LapformWarning,
                stacklevel=2,
            )
        sysm = self.system
        v0 = self._v_of(0.0)
        return {
            "format": CONTROLLER_FORMAT,
            "n": sysm.n,
            "leaders": list(sysm.leaders),
            "dt": self.dt,
            "max_speed": self.max_speed,
            "leader_gain": self.leader_gain,
            "governor": self.governor,
            "saturation": self.saturation,
            "leader_velocity": [[v.real, v.imag] for v in v0.tolist()],
            "max_sample_period": self.limits["max_dt"],
            "formation": None
            if sysm.formation is None
            else [[z.real, z.imag] for z in sysm.formation.points.tolist()],
            "unicycle": None
            if self.unicycle is None
            else {
                "lookahead": self.unicycle.lookahead,
                "max_speed": self.unicycle.max_speed,
                "max_turn_rate": self.unicycle.max_turn_rate,
            },
            "safety": None
            if self.safety is None
            else {
                "safety_distance": self.safety.safety_distance,
                "max_speed": self.safety.max_speed,
                "sensing_radius": self.safety.sensing_radius,
                "gamma": self.safety.gamma,
                "wall_distance": self.safety.wall_distance,
                "solver": self.safety.solver,
                "walls_per_robot": self.safety.walls_per_robot,
                "max_acceleration": self.safety.max_acceleration,
                "arena": None if self.safety.arena is None else list(self.safety.arena),
                "walls": self.safety.grid_map is not None,
            },
            "robot": None if self.robot is None else self.robot.to_dict(),
            "agents": [a.to_dict() for a in self.agents],
        }

    @classmethod
    def from_dict(cls, data: dict, *, grid_map=None, names=None) -> Controller:
        """Rebuild from :meth:`to_dict`; what it holds is checked again.

        Every robot entry must agree with the team (dt, speed limit, leader gain, role,
        robot description), the Laplacian rebuilt from the robots' weights must pass its
        own checks (L·1 = 0, L·ξ = 0 for the stored formation, rank n − 2), the stored
        largest stable sample period must be the design's, and dt must be below it. A
        safety filter that had walls needs its ``grid_map`` again (maps are not stored).
        ``names`` (the files the entries came from) only makes the messages name them.
        """
        from .system import FormationSystem
        from .weights import laplacian_from_matrix

        if not isinstance(data, dict) or data.get("format") != CONTROLLER_FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise InputError(f"controller format {got!r}; expected {CONTROLLER_FORMAT!r}")
        try:
            _no_unknown_keys(data, _TEAM_KEYS, "the team")
            n = as_int(data["n"], "n", minimum=3)
            # the team's own values first: a robot file is compared with valid ones only
            as_float(data["dt"], "dt", positive=True)
            as_float(data["leader_gain"], "leader_gain", positive=True)
            if data["max_speed"] is not None:
                as_float(data["max_speed"], "max_speed", positive=True, maximum=LARGEST_LENGTH)
            entries = data["agents"]
            if not isinstance(entries, list) or not all(isinstance(a, dict) for a in entries):
                raise InputError("agents must be a list of robot objects ({...} per robot)")
            agents = []
            for k, a in enumerate(entries):
                try:
                    agents.append(Agent.from_dict(a))
                except InputError as err:
                    where = f"robots[{k}]" if names is None else names[k]
                    raise InputError(f"{where}: {err}") from None
            if sorted(a.index for a in agents) != list(range(n)):
                raise InputError(f"the controller needs one entry per robot 0..{n - 1}")
            _check_agents(data, entries, agents, names)
            agents.sort(key=lambda a: a.index)
            lmat = np.zeros((n, n), dtype=complex)
            hmat = np.zeros((n, n))
            d = np.ones(n, dtype=complex)
            for a in agents:
                for kind, nb in (("", a.neighbours), ("velocity ", a.velocity_neighbours)):
                    if np.any((nb < 0) | (nb >= n)) or np.any(nb == a.index):
                        raise InputError(
                            f"robot {a.index} names a {kind}neighbour outside 0..{n - 1} or "
                            f"itself: {nb.tolist()}"
                        )
                    if np.unique(nb).size != nb.size:
                        raise InputError(f"robot {a.index} names a {kind}neighbour twice")
                lmat[a.index, a.neighbours] = -a.weights
                lmat[a.index, a.index] = a.weights.sum()
                hmat[a.index, a.velocity_neighbours] = -a.velocity_weights
                hmat[a.index, a.index] = a.velocity_weights.sum()
                d[a.index] = a.gain
            leaders = as_leaders(data["leaders"], n)
            shape = data["formation"]
            if shape is not None:
                shape = as_complex_vector(
                    _pairs(data, "formation"), "formation", length=n, largest=LARGEST_LENGTH
                )
            lap = laplacian_from_matrix(lmat, shape, leaders=leaders)
            if shape is not None:
                check = lap.verify()
                if not check.ok:
                    raise InputError(
                        "the controller's weights and formation disagree (tampered or mixed "
                        f"files?): {'; '.join(check.problems)} (max |L·ξ| = "
                        f"{check.max_shape_residual:.3g})"
                    )
            system = FormationSystem(lap, d, hmat)
            stored = data["max_sample_period"]
            if stored is not None:
                actual = sampled_limits(system)["max_dt"]
                stored = as_float(stored, "max_sample_period", positive=True)
                if not math.isclose(stored, actual, rel_tol=1e-6, abs_tol=1e-12):
                    raise InputError(
                        f"max_sample_period = {stored!r} is not this design's largest stable "
                        f"sample period ({actual:.6g} s): the gains or weights were edited"
                    )
            uni = data["unicycle"]
            if uni is not None:
                uni = _exact_keys(uni, "unicycle", _UNICYCLE_KEYS)
            safety = data["safety"]
            if safety is None:
                safety = False  # saved without a filter (not "the robot's default filter")
            else:
                from .safety import SafetyFilter

                safety = _exact_keys(safety, "safety", _SAFETY_KEYS)
                if safety.pop("walls", False) and grid_map is None:
                    raise InputError(
                        "this controller's safety filter kept robots off walls: pass its "
                        "grid_map= to load it"
                    )
                safety = SafetyFilter(**safety, grid_map=grid_map)
            robot = data.get("robot")
            return cls(
                system,
                robot=None if robot is None else _as_robot(robot),
                dt=data["dt"],
                max_speed=data["max_speed"],
                leader_velocity=tuple(
                    as_complex_vector(
                        _pairs(data, "leader_velocity"),
                        "leader_velocity",
                        length=2,
                        noun="velocities",
                    )
                ),
                leader_gain=data["leader_gain"],
                governor=as_bool(data["governor"], "governor"),
                saturation=data["saturation"],
                unicycle=None if uni is None else Unicycle(**uni),
                safety=safety,
            )
        except (KeyError, TypeError) as err:
            raise InputError(f"malformed controller: missing or wrong entry {err}") from None

    def save(self, folder) -> list[Path]:
        """Write ``team.json`` and one ``robot_<i>.json`` per robot into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        data = self.to_dict()
        written = []
        width = len(str(self.system.n - 1))
        names = []
        for a in data["agents"]:
            if data.get("robot") is not None:
                a = {**a, "robot_description": data["robot"]}
            name = f"robot_{a['robot']:0{width}d}.json"
            names.append(name)
            written.append(_write_json(folder / name, a))
        team = {k: v for k, v in data.items() if k != "agents"}
        team["robots"] = names
        written.insert(0, _write_json(folder / "team.json", team))
        return written

    @classmethod
    def load(cls, folder, *, grid_map=None) -> Controller:
        """Read a folder written by :meth:`save` (or ``lapform deploy``)."""
        folder = Path(folder)
        if not folder.is_dir():
            what = "no such folder" if not folder.exists() else "not a folder"
            raise InputError(f"{folder}: {what} (Controller.load reads what lapform deploy writes)")
        try:
            team = _read_json(folder / "team.json")
            if not isinstance(team, dict):
                raise InputError(
                    f"{folder / 'team.json'}: holds a JSON {type(team).__name__}, not the "
                    "team's object {...}"
                )
            names = team.pop("robots")
            if not isinstance(names, list):
                raise TypeError("'robots' must be a list of file names")
            for i, name in enumerate(names):
                # only files of this folder: an entry like "../other/robot_0.json" is refused
                if not isinstance(name, str) or name in ("", ".", "..") or Path(name).name != name:
                    raise InputError(
                        f"{folder / 'team.json'}: robots[{i}] = {name!r} is not the name of a "
                        "file in this folder"
                    )
            team["agents"] = [_read_json(folder / name) for name in names]
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as err:
            raise InputError(
                f"{folder / 'team.json'}: not a controller's team file ({err})"
            ) from None
        try:
            return cls.from_dict(team, grid_map=grid_map, names=names)
        except InputError as err:
            # name the file the error is in: a robot file's own, else team.json
            message = str(err)
            name, sep, rest = message.partition(": ")
            if not (sep and name in names):
                name, rest = "team.json", message
            raise InputError(f"{folder / name}: {rest}") from None


_AGENT_KEYS = (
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
    "robot_description",
)
_TEAM_KEYS = (
    "format",
    "n",
    "leaders",
    "dt",
    "max_speed",
    "leader_gain",
    "governor",
    "saturation",
    "leader_velocity",
    "max_sample_period",
    "formation",
    "unicycle",
    "safety",
    "robot",
    "agents",
)


def _no_unknown_keys(table: dict, keys: tuple, what: str) -> None:
    """Refuse keys the format does not have (a typo or a file of another kind)."""
    unknown = sorted((k for k in table if k not in keys), key=str)
    if unknown:
        raise InputError(
            f"{what} has unknown {'keys' if len(unknown) > 1 else 'key'} "
            f"{', '.join(map(repr, unknown))}; the format has {', '.join(keys)}"
        )


_UNICYCLE_KEYS = ("lookahead", "max_speed", "max_turn_rate")
_SAFETY_KEYS = (
    "safety_distance",
    "max_speed",
    "sensing_radius",
    "gamma",
    "wall_distance",
    "solver",
    "walls_per_robot",
    "max_acceleration",
    "arena",
    "walls",
)


def _exact_keys(table, name: str, keys: tuple) -> dict:
    """A stored object with exactly ``keys`` (what to_dict writes), as a new dict."""
    if not isinstance(table, dict):
        raise InputError(f"{name} must be an object {{...}} or null, got {_given(table)}")
    missing = [k for k in keys if k not in table]
    unknown = sorted(set(table) - set(keys), key=str)
    if missing or unknown:
        parts = [f"missing {', '.join(missing)}"] if missing else []
        parts += [f"unknown {', '.join(map(str, unknown))}"] if unknown else []
        raise InputError(
            f"{name}: {'; '.join(parts)} (a saved controller stores {', '.join(keys)})"
        )
    return dict(table)


def _check_agents(team: dict, entries: list, agents: list, names=None) -> None:
    """Every robot entry agrees with the team: dt, speed limit, leader gain, role and
    robot description (a file edited on its own is caught, naming it)."""
    leaders = set(team.get("leaders") or ())
    for k, (raw, a) in enumerate(zip(entries, agents, strict=True)):
        where = f"robots[{k}]" if names is None else names[k]
        for key in ("dt", "max_speed", "leader_gain"):
            mine, theirs = raw.get(key), team[key]
            if mine is not None:
                mine = as_float(mine, f"{where}: {key}")
            if theirs is not None:
                theirs = as_float(theirs, f"the team's {key}")
            if (mine is None) != (theirs is None) or (
                mine is not None and not math.isclose(mine, theirs, rel_tol=1e-12)
            ):
                raise InputError(
                    f"{where}: {key} = {mine!r} disagrees with team.json's {key} = {theirs!r}; "
                    "the files come from different deployments (or one was edited)"
                )
        role = "leader" if a.index in leaders else "follower"
        if a.role != role:
            raise InputError(
                f"{where}: robot {a.index} says role {a.role!r}, but team.json makes it a {role}"
            )
        desc = raw.get("robot_description")
        if desc is not None and desc != team.get("robot"):
            raise InputError(
                f"{where}: its robot description disagrees with team.json's robot; the files "
                "come from different deployments (or one was edited)"
            )


def _read_json(path: Path):
    """A JSON file's content; InputError naming the file when it cannot be read."""
    text = read_text(path, "controller file", missing="a folder from lapform deploy?")
    try:
        return json.loads(text, object_pairs_hook=unique_keys)
    except json.JSONDecodeError as err:
        raise InputError(f"{path}: not valid JSON ({err})") from None
    except RecursionError:
        raise InputError(f"{path}: nested too deeply for a controller file") from None
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def _write_json(path: Path, data) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class DeployRun:
    """A sampled run of the deployed controller.

    Attributes
    ----------
    timepts : ndarray, shape (T,)
    positions : ndarray of complex, shape (T, n)
        Robot positions (unicycles: the axle centres).
    points : ndarray of complex, shape (T, n)
        The controlled points (look-ahead points for unicycles, else the positions).
    headings : ndarray or None, shape (T, n)
    commands : ndarray of complex, shape (T − 1, n)
        The velocity each controlled point got.
    nominal : ndarray of complex, shape (T − 1, n)
        The law's command before the speed limit and the safety filter.
    governor : ndarray, shape (T − 1,)
        The reference governor's factor g.
    safety_status : ndarray of str, shape (T − 1,)
        ``"off"``, ``"inactive"``, ``"solved"`` or ``"stopped"``.
    safety_change : ndarray, shape (T − 1,)
        max_i |u_i − u_i,nominal| the filter applied (m/s).
    events : list of (float, str, str)
        (time, kind, message) of every governor hold, stall (and how it was resolved),
        saturation streak and safety-filter stop (``Controller.events``), and
        ``"reference"`` when ``wait_for_reference`` ran out of time.
    safety_distance : float or None
        The distance the filter keeps between robot centres (unicycles' centres move
        on arcs within a step, so they keep it up to a term of order (ω·dt)²·v·dt).
    lookahead : float or None
        l of unicycles.
    reference_time : ndarray, shape (T,)
        The leaders' governed reference time σ at every sample.
    saturation : str
        The saturation mode the run started with.
    settle_from : float or None
        When the reference ended and was held for the team to settle (``settle=``).
    """

    timepts: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    headings: np.ndarray | None = field(repr=False)
    commands: np.ndarray = field(repr=False)
    nominal: np.ndarray = field(repr=False)
    governor: np.ndarray = field(repr=False)
    safety_status: np.ndarray = field(repr=False)
    safety_change: np.ndarray = field(repr=False)
    events: list = field(repr=False)
    formation: object = field(repr=False)
    leaders: tuple[int, int] = (0, 1)
    max_speed: float | None = None
    safety_distance: float | None = None
    dt: float = 0.0
    lookahead: float | None = None
    reference_time: np.ndarray | None = field(default=None, repr=False)
    saturation: str = "robot"
    settle_from: float | None = None

    def formation_error(self) -> np.ndarray:
        """Distance of the controlled points from the similar formations, over time."""
        if self.formation is None:
            raise InputError("this run has no formation shape to measure against")
        return self.formation.fit(self.points).residual

    @cached_property
    def min_distance(self) -> np.ndarray:
        """Smallest centre-to-centre distance between two robots at every sample."""
        return np.array([_closest_pair(z)[0] for z in self.positions])

    @property
    def filter_active(self) -> np.ndarray:
        """Whether the safety filter changed the command, per step."""
        return np.isin(self.safety_status, ("solved", "stopped"))

    def converged(self, tol: float = 1e-2) -> bool:
        """The formation error ends below ``tol`` (m)."""
        return bool(self.formation_error()[-1] < tol)

    def deadlocked(self, *, tol: float = 1e-2, window: float = 5.0, speed: float = 1e-3) -> bool:
        """Stuck: error above ``tol``, every robot slower than ``speed`` m/s over the last
        ``window`` seconds, with the filter's QP solved and holding them (robots pressing
        on each other or on a wall). A team the filter *stopped* is :meth:`halted`."""
        k = max(1, round(window / self.dt))
        tail = np.abs(self.commands[-k:])
        status = self.safety_status[-k:]
        return bool(
            self.formation_error()[-1] >= tol
            and tail.max() < speed
            and np.any(status == "solved")
            and not np.all(status == "stopped")
        )

    def halted(self, *, window: float = 5.0) -> bool:
        """The filter stopped the team (infeasible or unsafe QP) on every one of the last
        ``window`` seconds of steps."""
        k = max(1, round(window / self.dt))
        return bool(np.all(self.safety_status[-k:] == "stopped"))

    @property
    def stop_events(self) -> list:
        """(time, message) of every stretch of safety-filter stops, at its start."""
        stop = "safety filter stop"
        return [(t, m) for t, k, m in self.events if k == "safety" and m.startswith(stop)]

    @property
    def stops(self) -> int:
        """Steps on which the safety filter stopped (or braked) the team."""
        return int(np.count_nonzero(self.safety_status == "stopped"))

    def verdict(self, *, tol: float = 1e-2) -> tuple[str, str]:
        """(``"converged"`` or what went wrong, why), judged on the run itself.

        In this order: ``"distance undercut"`` (two robots closer than the filter's
        safety distance, by more than 1 mm), ``"diverged"`` (the formation error grew
        above its start and tol), ``"halted"`` (the filter stopped the team for the last
        5 s), ``"deadlocked"`` (:meth:`deadlocked`), ``"frozen governor"`` (the leaders'
        reference held for 5 s or more at the end), ``"not converged"`` (error still
        above ``tol``), else ``"converged"``.
        """
        err = self.formation_error()
        close = float(self.min_distance.min())
        if self.safety_distance is not None and close < self.safety_distance - 1e-3:
            return "distance undercut", (
                f"two robots came {close:.3f} m apart, closer than the safety distance "
                f"{self.safety_distance:g} m"
            )
        if err[-1] >= tol and err[-1] > 1.5 * err[0]:
            return "diverged", (
                f"the formation error grew from {err[0]:.3g} m to {err[-1]:.3g} m"
                + (
                    ""
                    if self.max_speed is None
                    else f" (saturated on {100 * self.saturated_share:.0f} % of steps)"
                )
            )
        if self.safety_distance is not None and self.halted():
            return "halted", "the safety filter stopped the team for the last 5 s"
        if self.safety_distance is not None and self.deadlocked(tol=tol):
            return "deadlocked", "the robots hold each other at their barriers"
        k = max(1, round(5.0 / self.dt))
        sigma = self.reference_time
        if sigma is not None and self.settle_from is not None:
            sigma = sigma[: round(self.settle_from / self.dt) + 1]  # before it was held
        if sigma is not None and sigma.size > k:
            tail = sigma[-1] - sigma[-1 - k]
            if tail < 0.05 * 5.0 and err[-1] >= tol:
                return "frozen governor", (
                    f"the leaders' reference advanced {tail:.3g} s in the last 5 s"
                )
        if err[-1] >= tol:
            return "not converged", f"the formation error ends at {err[-1]:.3g} m (tol {tol:g})"
        return "converged", f"the formation error ends at {err[-1]:.3g} m"

    def ok(self, *, tol: float = 1e-2) -> bool:
        """The run converged within ``tol`` and kept the promised distances."""
        return self.verdict(tol=tol)[0] == "converged"

    @property
    def saturated_share(self) -> float:
        """Share of steps on which some command met the speed limit."""
        if self.max_speed is None or self.nominal.size == 0:
            return 0.0
        return float(np.mean(np.abs(self.nominal).max(axis=1) > self.max_speed))

    def summary(self) -> str:
        """A few lines: convergence, spacing, saturation, filter activity, events."""
        err = self.formation_error()[-1] if self.formation is not None else float("nan")
        lines = [
            f"deployed run: {self.timepts.size - 1} steps of {self.dt:g} s; final formation "
            f"error {err:.3g} m; min distance between robots {self.min_distance.min():.3f} m",
        ]
        if self.max_speed is not None:
            lines.append(
                f"  speed limit {self.max_speed:g} m/s ({self.saturation} saturation): "
                f"saturated on {100 * self.saturated_share:.1f} % of steps; governor min "
                f"{self.governor.min():.3f}"
            )
        if self.safety_distance is not None:
            lines.append(
                f"  safety filter (d_s = {self.safety_distance:g} m between centres): active "
                f"on {100 * self.filter_active.mean():.1f} % of steps, max change "
                f"{self.safety_change.max():.3g} m/s, {self.stops} stopped steps"
            )
        kinds: dict = {}
        for _, kind, _ in self.events:
            kinds[kind] = kinds.get(kind, 0) + 1
        if kinds:
            lines.append("  events: " + ", ".join(f"{v} x {k}" for k, v in sorted(kinds.items())))
        return "\n".join(lines)

    def to_dict(self, *, every: int = 1) -> dict:
        """JSON-safe form (every ``every``-th sample)."""
        sl = slice(None, None, every)
        return {
            "timepts": self.timepts[sl].tolist(),
            "positions": [[[z.real, z.imag] for z in row] for row in self.positions[sl].tolist()],
            "min_distance": self.min_distance[sl].tolist(),
            "governor": self.governor[sl].tolist(),
            "filter_active": self.filter_active[sl].tolist(),
            "filter_change": self.safety_change[sl].tolist(),
            "events": [[t, k, m] for t, k, m in self.events],
        }


# --------------------------------------------------------------------------- arenas


@dataclass(frozen=True)
class ArenaFit:
    """A formation placed in an arena.

    Attributes
    ----------
    positions : ndarray of complex
        The robots' positions c + s·e^{jθ}·ξ.
    scale, rotation : float
        s and θ (rad).
    centre : complex
    closest_pair : float
        Smallest distance between two robots (m).
    extent : float
        The largest distance between two robots (m).
    ratio : float
        closest_pair / extent: the shape's spacing, independent of the arena.
    """

    positions: np.ndarray = field(repr=False)
    scale: float
    rotation: float
    centre: complex
    closest_pair: float
    extent: float
    ratio: float

    def summary(self) -> str:
        """One line."""
        return (
            f"scale {self.scale:.4g}, rotation {math.degrees(self.rotation):.1f} deg: closest "
            f"pair {self.closest_pair:.3f} m, extent {self.extent:.3f} m (ratio {self.ratio:.3g})"
        )


def _stiffest_follower(system) -> float:
    """max_i |d_i·ℓ_ii| over the followers (1/s): the fastest a follower returns to its
    place on its own; :class:`Controller`'s leader gain with a robot is at most this."""
    f = system.followers
    if f.size == 0:
        return math.inf
    return float(np.max(np.abs(np.asarray(system.d)[f] * system.L.diagonal()[f])))


def fit_to_arena(formation, arena, *, safety_distance: float, margin: float = 0.0) -> ArenaFit:
    """The largest placement of a formation inside a rectangular arena.

    Parameters
    ----------
    formation : Formation or array_like of complex
        The shape ξ.
    arena : (x_min, y_min, x_max, y_max) or GridMap
        The walls: a box, or a map (the box around its free cells, so walls drawn along
        its border are kept out; a placement that still comes within the margin of a
        wall, to half a cell, is refused).
    safety_distance : float
        Every pair of robots must be at least this far apart (m).
    margin : float
        Distance kept from the walls (say a body radius plus a clearance).

    Returns
    -------
    ArenaFit

    Raises
    ------
    InfeasibleError
        The arena is too small: the message gives the closest-pair to extent ratio and
        the arena size the shape needs.

    Notes
    -----
    The rotation is searched on a grid of 720 angles (0.25°), vectorised; for each angle
    the scale is the largest that keeps the bounding box inside the walls.
    """
    from .formation import as_formation

    xi = as_formation(formation).points
    safety_distance = as_float(safety_distance, "safety_distance", positive=True)
    margin = as_float(margin, "margin", minimum=0.0)
    gm = None
    if hasattr(arena, "occupied"):
        # a map: the box around its free cells (walls drawn along the border are out)
        gm = arena
        rows, cols = np.nonzero(~gm.occupied)
        if rows.size == 0:
            raise InfeasibleError("the map has no free cell to place the formation in")
        half = gm.resolution / 2
        lo = gm.origin + gm.resolution * (cols.min() + 1j * rows.min())
        hi = gm.origin + gm.resolution * (cols.max() + 1j * rows.max())
        box = (lo.real - half, lo.imag - half, hi.real + half, hi.imag + half)
    else:
        box = as_box(arena, "arena")
    width, height = box[2] - box[0] - 2 * margin, box[3] - box[1] - 2 * margin
    if width <= 0 or height <= 0:
        raise InputError(f"the arena {box} has no room inside a margin of {margin:g} m")
    theta = np.linspace(0, np.pi, 720, endpoint=False)
    rot = xi[None, :] * np.exp(1j * theta)[:, None]
    w = rot.real.max(axis=1) - rot.real.min(axis=1)
    h = rot.imag.max(axis=1) - rot.imag.min(axis=1)
    scales = np.minimum(width / np.maximum(w, 1e-300), height / np.maximum(h, 1e-300))
    best = int(np.argmax(scales))
    s = float(scales[best])
    gaps = np.abs(xi[:, None] - xi[None, :])[np.triu_indices(xi.size, 1)]
    ratio = float(gaps.min() / gaps.max())
    if s * gaps.min() < safety_distance:
        need = safety_distance / (s * gaps.min())
        raise InfeasibleError(
            f"the formation does not fit: at the largest scale that fits the arena ({s:.4g}) "
            f"the closest pair is {s * gaps.min():.3g} m apart, below the safety distance "
            f"{safety_distance:g} m (closest pair / extent = {ratio:.3g}); the arena must be "
            f"{need:.3g} times larger, or the shape's spacing wider"
        )
    r = rot[best]
    centre = complex((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
    mid = complex((r.real.max() + r.real.min()) / 2, (r.imag.max() + r.imag.min()) / 2)
    pos = centre + s * (r - mid)
    if gm is not None:
        # clearance is to occupied cells' centres, half a cell beyond their faces
        room = gm.clearance_at(pos) - 0.5 * gm.resolution
        bad = np.flatnonzero(room < margin - 0.5 * gm.resolution)
        if bad.size:
            raise InfeasibleError(
                f"the placement puts robot {int(bad[0])} {room[bad[0]]:.3g} m from a wall, "
                f"within the margin {margin:g} m: the map's free space is not a box; give "
                "the arena as (x_min, y_min, x_max, y_max) inside it"
            )
    return ArenaFit(
        positions=pos,
        scale=s,
        rotation=float(theta[best]),
        centre=centre,
        closest_pair=float(s * gaps.min()),
        extent=float(s * gaps.max()),
        ratio=ratio,
    )
