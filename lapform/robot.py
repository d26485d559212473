"""The declared robot: one description of the robots a design is for
(:ref:`concepts-robot`).

A :class:`Robot` says what every robot of the team can do: how often it runs its law
(sample period), how late its commands take effect (delay), how it moves (a point, or a
unicycle driven through a point ahead of its axle), its body, and its speed,
acceleration and turn-rate limits, with an optional box arena. Everything lapform does
for robots reads it: :func:`~lapform.design_gains` derives the deployment region from it
(:meth:`Robot.region`), :func:`~lapform.certify` proves the loop at its period and delay,
:func:`~lapform.navigation.navigate` takes its spacing and speed, and
:class:`~lapform.Controller` its period, limits, safety distance and walls.

What the law controls is a point q: the robot itself (``kinematics="point"``), or
q = p + l·e^{jθ} for a unicycle (ṗ = v·e^{jθ}, θ̇ = ω). The unicycle's point moves at
u = (v + j·l·ω)·e^{jθ}, so a point speed s needs |v| <= s <= v_max and
|ω| <= s / l <= ω_max; its acceleration, in the robot's frame,
(v̇ − l·ω², l·ω̇ + v·ω), adds the turning terms of size s²/l to what the point asks. The
derived limits keep both inside what the wheels can do (:attr:`Robot.speed`,
:attr:`Robot.acceleration`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

from ._validation import as_box, as_choice, as_within, down_text, read_text
from .exceptions import InputError

__all__ = ["Robot", "load_robot"]

#: The keys of a ``[robot]`` table, in the order of :class:`Robot`'s fields.
ROBOT_KEYS = (
    "sample_period",
    "max_speed",
    "delay",
    "kinematics",
    "lookahead",
    "radius",
    "clearance",
    "max_acceleration",
    "max_turn_rate",
    "max_angular_acceleration",
    "point_speed",
    "arena",
    "position_noise",
)

#: Body radius (m) of a robot that does not declare one: a small laboratory robot.
DEFAULT_RADIUS = 0.05
#: Standard deviation (m) of a measured coordinate of a robot that does not declare one.
DEFAULT_POSITION_NOISE = 0.005
#: The filter keeps this many standard deviations of the measured distance on top of the
#: safety distances (a pair's distance errs by σ·√2).
NOISE_SIGMAS = 3.0
#: The law's response to measurement noise, |λ|·NOISE_SIGMAS·σ, may take at most this
#: share of the point speed.
NOISE_SHARE = 0.1

#: What a robot description may hold, per field: (smallest, largest, unit). Beyond these
#: a number is a slip of units (or of the keyboard), and derived limits (the design
#: region, the filter's distances) would overflow or vanish.
LIMITS = {
    "sample_period": (1e-6, 60.0, "s"),
    "delay": (0.0, 60.0, "s"),
    "max_speed": (1e-6, 1e4, "m/s"),
    "point_speed": (1e-6, 1e4, "m/s"),
    "radius": (1e-6, 1e3, "m"),
    "lookahead": (1e-6, 1e3, "m"),
    "clearance": (0.0, 1e3, "m"),
    "position_noise": (0.0, 1e3, "m"),
    "max_acceleration": (1e-6, 1e6, "m/s²"),
    "max_turn_rate": (1e-6, 1e4, "rad/s"),
    "max_angular_acceleration": (1e-6, 1e6, "rad/s²"),
}
#: Largest |coordinate| (m) of an arena wall.
ARENA_REACH = 1e9


def _limit(value, name: str) -> float:
    """A robot field as a float within :data:`LIMITS`, else InputError naming the range."""
    low, high, unit = LIMITS[name]
    hint = f", what a robot description holds; give it in {unit}"
    return as_within(value, name, low, high, unit, hint=hint)


def _point_speed_bounds(
    max_speed: float | None,
    lookahead: float | None = None,
    *,
    max_turn_rate: float | None = None,
    max_acceleration: float | None = None,
    max_angular_acceleration: float | None = None,
    speed_name: str = "max_speed",
) -> list[tuple[float, str]]:
    """(bound on the controlled point's speed, why) for every limit that bounds it.

    ``lookahead`` None: a point robot, bounded by ``max_speed`` alone. A unicycle's
    point moving sideways at s needs ω = s / l, and turning at s costs s²/l of the
    acceleration, held to half of ``max_acceleration`` and of l·``max_angular_acceleration``.
    ``speed_name`` is how the reasons name ``max_speed``.
    """
    out = [] if max_speed is None else [(max_speed, f"{speed_name} = {max_speed:g} m/s")]
    if lookahead is None:
        return out
    ahead = lookahead
    if max_turn_rate is not None:
        out.append(
            (
                ahead * max_turn_rate,
                f"lookahead·max_turn_rate = {ahead:g} m x {max_turn_rate:g} rad/s (a "
                "sideways point speed s needs ω = s / l)",
            )
        )
    if max_acceleration is not None:
        out.append(
            (
                math.sqrt(max_acceleration * ahead / 2),
                f"sqrt(max_acceleration·lookahead / 2) = sqrt({max_acceleration:g} "
                f"x {ahead:g} / 2) (turning at s costs s²/l of the acceleration)",
            )
        )
    if max_angular_acceleration is not None:
        out.append(
            (
                ahead * math.sqrt(max_angular_acceleration / 2),
                f"lookahead·sqrt(max_angular_acceleration / 2) = {ahead:g} x sqrt("
                f"{max_angular_acceleration:g} / 2) (turning at s costs s²/l of l·ω̇)",
            )
        )
    return out


@dataclass(frozen=True)
class Robot:
    """What every robot of the team can do.

    Parameters
    ----------
    sample_period : float
        h (s): the robots run their law once per h.
    max_speed : float
        |v| limit of the robot (m/s).
    delay : float, optional
        τ (s) from a measurement to the command taking effect; default one sample period
        (a command computed from the positions at step k acts from step k + 1). 0 for a
        robot whose commands act at once.
    kinematics : {"point", "unicycle"}, optional
        Default: ``"unicycle"`` when ``lookahead`` or ``max_turn_rate`` is given, else
        ``"point"``.
    lookahead : float, optional
        l (m) of a unicycle's controlled point; default the body radius.
    radius : float
        Body radius (m); default 0.05.
    clearance : float, optional
        Gap kept between two bodies and between a body and a wall (m); default half the
        radius. Robot centres keep :attr:`safety_distance` = 2·radius + clearance.
    max_acceleration : float, optional
        |v̇| limit (m/s²).
    max_turn_rate : float, optional
        |ω| limit (rad/s), unicycles.
    max_angular_acceleration : float, optional
        |ω̇| limit (rad/s²), unicycles.
    point_speed : float, optional
        The controlled point's speed limit (m/s); default the largest the limits allow
        (:attr:`speed`). A larger value is refused, naming the limit it breaks.
    arena : (x_min, y_min, x_max, y_max), optional
        A box the robots stay in (m): the safety filter keeps every body off its walls.
    position_noise : float
        σ (m): standard deviation of each measured coordinate (default 0.005; 0 for
        exact positions). The filter keeps 3·σ·√2 on top of the safety distance between
        measured centres and 3·σ on top of the wall distance, so the true bodies keep
        them; and the design keeps the law's answer to noise, |λ|·3σ, within a tenth of
        the point speed.

    Raises
    ------
    InputError
        A value that is not a positive finite number, or limits that contradict each
        other (the message names the limit and the value that would work).

    Examples
    --------
    >>> r = Robot(0.1, 1.0, max_acceleration=1.0, max_turn_rate=2.0, radius=0.2)
    >>> r.kinematics, r.lookahead, round(r.speed, 3)
    ('unicycle', 0.2, 0.316)
    """

    sample_period: float
    max_speed: float
    delay: float | None = None
    kinematics: str | None = None
    lookahead: float | None = None
    radius: float = DEFAULT_RADIUS
    clearance: float | None = None
    max_acceleration: float | None = None
    max_turn_rate: float | None = None
    max_angular_acceleration: float | None = None
    point_speed: float | None = None
    arena: tuple[float, float, float, float] | None = None
    position_noise: float = DEFAULT_POSITION_NOISE

    def __post_init__(self):
        put = object.__setattr__
        for name in ("sample_period", "max_speed", "radius"):
            put(self, name, _limit(getattr(self, name), name))
        for name in (
            "lookahead",
            "max_acceleration",
            "max_turn_rate",
            "max_angular_acceleration",
            "point_speed",
        ):
            value = getattr(self, name)
            if value is not None:
                put(self, name, _limit(value, name))
        put(self, "position_noise", _limit(self.position_noise, "position_noise"))
        delay = self.sample_period if self.delay is None else self.delay
        put(self, "delay", _limit(delay, "delay"))
        clearance = self.radius / 2 if self.clearance is None else self.clearance
        put(self, "clearance", _limit(clearance, "clearance"))
        kin = self.kinematics
        if kin is None:
            turning = self.lookahead is not None or self.max_turn_rate is not None
            kin = "unicycle" if turning else "point"
        kin = as_choice(kin, "kinematics", ("point", "unicycle"))
        put(self, "kinematics", kin)
        if kin == "point":
            for name in ("lookahead", "max_turn_rate", "max_angular_acceleration"):
                if getattr(self, name) is not None:
                    raise InputError(
                        f"{name} is for unicycles, but kinematics = 'point'; drop {name} or "
                        "set kinematics = 'unicycle'"
                    )
        elif self.lookahead is None:
            put(self, "lookahead", self.radius)
        if self.arena is not None:
            put(self, "arena", self._arena(self.arena))
        self._check_limits()

    # ------------------------------------------------------------------ checks

    def _arena(self, arena) -> tuple[float, float, float, float]:
        box = as_box(arena, "arena", reach=ARENA_REACH)
        room = 2 * self.wall_distance
        if box[2] - box[0] <= room or box[3] - box[1] <= room:
            raise InputError(
                f"arena {list(box)} has no room for a robot: a body keeps {self.wall_distance:g} "
                f"m (radius + clearance) from each wall, so each side must exceed {room:g} m"
            )
        return box

    def _speed_limits(self) -> list[tuple[float, str]]:
        """(bound on the point speed, why) for every limit that bounds it."""
        return _point_speed_bounds(
            self.max_speed,
            self.lookahead if self.kinematics == "unicycle" else None,
            max_turn_rate=self.max_turn_rate,
            max_acceleration=self.max_acceleration,
            max_angular_acceleration=self.max_angular_acceleration,
        )

    def _check_limits(self) -> None:
        bound, why = min(self._speed_limits())
        if self.point_speed is not None and self.point_speed > bound * (1 + 1e-12):
            top = down_text(bound)
            raise InputError(
                f"point_speed = {self.point_speed:g} m/s is more than the robot can do: "
                f"{why} allows at most {top} m/s; set point_speed <= {top} or leave it out"
            )
        if self.delay > 10 * self.sample_period + 10:
            raise InputError(
                f"delay = {self.delay:g} s is implausible for a sample period of "
                f"{self.sample_period:g} s; give it in seconds"
            )

    # ------------------------------------------------------------------ derived

    @property
    def point_speed_limit(self) -> tuple[float, str]:
        """(the point speed the limits allow, the limit that sets it)."""
        return min(self._speed_limits())

    @property
    def speed(self) -> float:
        """The controlled point's speed limit s (m/s): ``point_speed`` or the largest the
        limits allow."""
        return self.point_speed if self.point_speed is not None else self.point_speed_limit[0]

    @property
    def acceleration(self) -> float | None:
        """The controlled point's acceleration limit (m/s²), None when unlimited.

        Point robots: ``max_acceleration``. Unicycles: the smaller of ``max_acceleration``
        and l·``max_angular_acceleration`` less the turning term s²/l.
        """
        caps = []
        if self.max_acceleration is not None:
            caps.append(self.max_acceleration)
        if self.kinematics == "unicycle" and self.max_angular_acceleration is not None:
            caps.append(self.lookahead * self.max_angular_acceleration)
        if not caps:
            return None
        if self.kinematics == "point":
            return min(caps)
        return min(caps) - self.speed**2 / self.lookahead

    @property
    def safety_distance(self) -> float:
        """Smallest centre-to-centre distance between two robots (m): 2·radius + clearance."""
        return 2 * self.radius + self.clearance

    @property
    def wall_distance(self) -> float:
        """Smallest distance from a robot's centre to a wall (m): radius + clearance."""
        return self.radius + self.clearance

    @property
    def filter_distances(self) -> tuple[float, float]:
        """(pair, wall) distances the safety filter keeps between *measured* centres:
        the safety and wall distances plus 3σ√2 and 3σ of measurement noise."""
        sigma = NOISE_SIGMAS * self.position_noise
        return self.safety_distance + math.sqrt(2.0) * sigma, self.wall_distance + sigma

    def region(self) -> tuple[dict, list[str]]:
        """The deployment region the robot needs, and why each bound is there.

        Returns
        -------
        (options, reasons) : (dict, list of str)
            ``options`` has ``sample_period``, ``delay`` (when positive) and
            ``max_modulus`` (when an acceleration limit is declared), as
            :func:`~lapform.design_gains` takes them; ``reasons`` one line per bound.
        """
        opts: dict = {"sample_period": self.sample_period}
        reasons = [
            f"sample period h = {self.sample_period:g} s: the robots run the law once per "
            "period, so every eigenvalue needs |1 − hλ| < 1"
        ]
        if self.delay > 0:
            opts["delay"] = self.delay
            reasons.append(
                f"delay τ = {self.delay:g} s: a command acts τ after its measurement, so "
                "every eigenvalue needs |arg λ| + τ|λ| < π/2"
            )
        bounds = []
        acc = self.acceleration
        if acc is not None:
            rho = acc / self.speed
            bounds.append(
                (
                    rho,
                    f"|λ| <= a / s = {acc:.4g} / {self.speed:.4g} = {rho:.4g} 1/s: a mode "
                    "moving at the point speed s changes its command by |λ|·s per second, "
                    "within the acceleration a",
                )
            )
        if self.position_noise > 0:
            rho = NOISE_SHARE * self.speed / (NOISE_SIGMAS * self.position_noise)
            bounds.append(
                (
                    rho,
                    f"|λ| <= {NOISE_SHARE:g}·s / (3σ) = {NOISE_SHARE:g} x {self.speed:.4g} / "
                    f"(3 x {self.position_noise:g}) = {rho:.4g} 1/s: the law's answer to "
                    f"measurement noise σ stays within a tenth of the point speed",
                )
            )
        if bounds:
            rho, why = min(bounds)
            opts["max_modulus"] = rho
            reasons.append(why)
        return opts, reasons

    def summary(self) -> str:
        """A few lines: kinematics, limits and what they imply."""
        kind = (
            "point robots"
            if self.kinematics == "point"
            else f"unicycles driven through a point {self.lookahead:g} m ahead of the axle"
        )
        why = self.point_speed_limit[1]
        lines = [
            f"robot: {kind}; sample period {self.sample_period:g} s, delay {self.delay:g} s",
            f"  body radius {self.radius:g} m, clearance {self.clearance:g} m: centres keep "
            f"{self.safety_distance:g} m apart, {self.wall_distance:g} m from walls",
            f"  position noise σ = {self.position_noise:g} m; the filter keeps "
            f"{self.filter_distances[0]:.4g} m between measured centres",
            f"  point speed {self.speed:.4g} m/s"
            + ("" if self.point_speed is not None else f" (set by {why})"),
        ]
        acc = self.acceleration
        if acc is not None:
            lines.append(f"  point acceleration {acc:.4g} m/s²")
        if self.arena is not None:
            lines.append(f"  arena {list(self.arena)}")
        return "\n".join(lines)

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict:
        """JSON-safe form: every field (derived defaults filled in)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if self.arena is not None:
            out["arena"] = list(self.arena)
        return out

    @classmethod
    def from_dict(cls, data, *, name: str = "robot") -> Robot:
        """Build from a mapping of the field names (a ``[robot]`` table, a JSON object).

        Unknown keys and missing ``sample_period`` / ``max_speed`` are refused, naming
        the key.
        """
        if isinstance(data, Robot):
            return data
        if not isinstance(data, dict):
            raise InputError(f"{name} must be a table of robot limits, got {type(data).__name__}")
        unknown = sorted(set(data) - set(ROBOT_KEYS))
        if unknown:
            raise InputError(
                f"{name}: unknown key {unknown[0]!r}; a robot has {', '.join(ROBOT_KEYS)}"
            )
        for key in ("sample_period", "max_speed"):
            if key not in data:
                raise InputError(f"{name}: {key} is required (the robots' {key.replace('_', ' ')})")
        try:
            return cls(**data)
        except InputError as err:
            raise InputError(f"{name}: {err}") from None


def load_robot(path) -> Robot:
    """Read a robot file: TOML with a ``[robot]`` table (or its keys at the top level).

    Raises
    ------
    InputError
        Naming the file: missing, unreadable, not TOML, or limits that contradict each
        other.
    """
    import tomllib

    if not isinstance(path, (str, Path)):
        raise InputError(
            f"load_robot needs the path of a robot file (str or Path), got {type(path).__name__}"
        )
    path = Path(path)
    try:
        data = tomllib.loads(read_text(path, "robot file"))
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{path}: not valid TOML ({err})") from None
    if "robot" in data:
        extra = sorted(set(data) - {"robot"})
        if extra:
            kind = "table" if isinstance(data[extra[0]], dict) else "key"
            raise InputError(
                f"{path}: unknown {kind} {extra[0]!r} beside [robot]; a robot file holds "
                "[robot] (or its keys alone, without the table)"
            )
        data = data["robot"]
    return Robot.from_dict(data, name=str(path))
