"""Scenario files: one TOML file describes a team, its graphs, its shape and its motion.

Schema (every key outside this list is an error)::

    name = "my-team"                 # required
    description = "..."              # optional
    leaders = [0, 1]                 # optional, default [0, 1]

    [formation]
    points = [[0, 0], [4, 0], "-1-5j", ...]      # required: [x, y] pairs or "x+yj"

    [graph]
    position = [[j, i], ...]         # edges: i receives from j (or give a Laplacian)
    velocity = [[j, i], ...]         # default: the position graph
    position_laplacian = [[...], ...]  # optional explicit complex L (rows)
    position_weights = [[j, i, w], ...]  # optional explicit complex weights
    velocity_laplacian = [[...], ...]  # optional explicit real H (rows)
    velocity_weights = [[j, i, h], ...]  # optional explicit positive weights

    [weights]                        # optional design options for the weights
    method = "least-norm"            # or "socp"
    bound = 5.0                      # socp: |w_ij| <= bound
    sparsity = 0.0                   # socp: l1 penalty

    [gains]
    d = ["1", "1", "-4j", ...]       # explicit gains, and/or design options:
    method = "auto"                  # auto, ballantine, sdp, nlp
    bound = 10.0                     # |d_i| <= bound (default: max |d| of the given gains)
    seed = 0
    effort = 4000                    # eigen-decompositions of the NLP (default by size)
    starts = 6                       # random NLP starts besides the constructive ones
    time_budget = 300.0              # wall-time safety cap (s); results never depend on it
    workers = 2                      # threads of the NLP (default: CPUs, at most 4); same D
    delay = 0.05                     # deployment region: uniform feedback delay (s)
    sample_period = 0.033            # forward-Euler / ZOH loop period (s)
    damping = 2.0                    # |Im λ| <= damping · Re λ
    max_modulus = 20.0               # |λ| <= max_modulus
    slack = 0.1                      # stable up to (1 + slack) x delay and sample period
                                     # (designs: 0.1 by default; given d: 0 unless set)
    relative_error = 0.01            # robust to per-robot gain errors |δ_i| <= 0.01
    min_scaling = 0.1                # and to saturation scalings s_i in [0.1, 1]

    [initial]
    positions = [...]                # one point per agent
    velocities = [...]               # followers' initial velocity estimates

    [motion]
    leader_velocity = "0.5+0.5j"
    duration = 20.0

    [navigation]                     # optional: drive the formation through a map
    map = "room.txt"                 # ASCII map ('#' obstacle, '.' free), relative to
                                     # the scenario file; or width/height/rectangles:
    width = 80.0
    height = 50.0
    rectangles = [[38, 0, 42, 22]]   # obstacles (x0, y0, x1, y1) in metres
    resolution = 0.25                # metres per cell
    start = [8, 25]
    goal = [72, 25]
    radius = 5.0                     # the formation's full radius (robots included)
    min_radius = 2.6                 # the smallest radius it may shrink to
    speed = 1.0                      # cruise speed of the formation's centre
    robot_radius = 0.2
    safety = true                    # run the deployed loop with the safety filter:
    clearance = 0.1                  # the gap kept between two robots' bodies (m),
    max_speed = 2.0                  # the robots' speed limit (default 2 x speed) and
    control_period = 0.01            # the loop's sample period (default from the design)

    [robot]                          # optional: the robots (lapform.Robot); its keys are
    sample_period = 0.033            # lapform.robot.ROBOT_KEYS. Required: the period (s)
    max_speed = 0.2                  # and the speed limit (m/s); optional: delay,
    lookahead = 0.05                 # kinematics, lookahead, radius, clearance,
    radius = 0.055                   # max_acceleration, max_turn_rate, point_speed,
    max_acceleration = 1.0           # max_angular_acceleration, arena, ...

The ``[robot]`` table is read by :meth:`lapform.Robot.from_dict`: limits that contradict
each other (a ``point_speed`` the wheels cannot give, a ``lookahead`` on a point robot)
are errors naming the key and a value that works. Commands that take ``--robot FILE``
replace the table with that file's robot.

Every value is checked where it is read: integer keys take integers (not ``3.0``, not
``true``), number keys take finite numbers, and counts and sizes have ranges. A team has
two leaders and at least one follower (three points or more); a map's grid has at most
10⁸ cells (the planner needs about 50 bytes a cell); ``[gains] starts`` is at most
10 000. Every error is a :class:`~lapform.exceptions.ScenarioError` naming the file and
the key.

A scenario is named either by a path (a ``pathlib.Path``, or a string with a path
separator or a suffix such as ``"my-team.toml"`` or ``"./team"``), which must be an
existing file, or by a built-in name: a plain identifier such as ``"paper-six"``, which
only ever resolves to the package's own ``data/<name>.toml``.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ._validation import (
    LARGEST_LENGTH,
    _given,
    as_choice,
    as_complex_vector,
    as_float,
    as_int,
    as_leaders,
    as_point,
    as_within,
    check_grid_size,
    check_row_sums,
    read_text,
)
from .exceptions import InputError, ScenarioError
from .formation import Formation
from .gains._bfgs import MAX_WORKERS
from .gains._design import MAX_BOUND, MAX_STARTS, METHODS, MIN_BOUND
from .gains._region import MAX_SLACK, VALUE_RANGE
from .gains._robust import check_min_scaling, check_relative_error
from .graph import EdgeList, as_edge_list
from .robot import LIMITS as ROBOT_LIMITS
from .robot import ROBOT_KEYS, Robot
from .weights import laplacian_from_matrix

__all__ = ["Scenario", "builtin_scenarios", "load_scenario", "scenario_to_toml"]

#: Weight design methods of ``[weights] method``.
_WEIGHT_METHODS = ("least-norm", "socp")
#: What a built-in scenario name looks like: letters, digits, ``-`` and ``_``.
_BUILTIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


_Check = Callable[[object, str], object]


def _string(value, name: str) -> str:
    if not isinstance(value, str):
        raise InputError(f"{name} must be a string in quotes, got {_given(value)}")
    return value


def _array(value, name: str) -> list:
    if not isinstance(value, list):
        raise InputError(f"{name} must be an array [...], got {_given(value)}")
    return value


def _boolean(value, name: str) -> bool:
    if not isinstance(value, bool):
        raise InputError(f"{name} must be true or false, got {_given(value)}")
    return value


def _positive(value, name: str) -> float:
    return as_float(value, name, positive=True)


def _non_negative(value, name: str) -> float:
    return as_float(value, name, minimum=0.0)


def _within(low: float, high: float, unit: str = "", *, zero: bool = False) -> _Check:
    """A number in [low, high] (``zero``: or 0), what the stage that reads it accepts."""

    def check(value, name: str) -> float:
        return as_within(value, name, low, high, unit, zero=zero)

    return check


#: Lengths (m) a scenario may hold: a map, a radius, a clearance.
_LENGTH = (1e-9, 1e9)
#: Speeds (m/s).
_SPEED = (1e-9, 1e4)
#: Sample and control periods (s): a robot's.
_PERIOD = ROBOT_LIMITS["sample_period"][:2]


def _velocity(value, name: str) -> complex:
    """A planar velocity no faster than the largest speed."""
    v = as_point(value, name)
    if abs(v) > _SPEED[1]:
        raise InputError(f"{name}: |v| = {abs(v):.3g} m/s is above {_SPEED[1]:g} m/s")
    return v


def _count(minimum: int, maximum: int | None = None) -> Callable[[object, str], int]:
    def check(value, name: str) -> int:
        return as_int(value, name, minimum=minimum, maximum=maximum)

    return check


def _method(choices) -> Callable[[object, str], str]:
    def check(value, name: str) -> str:
        return as_choice(value, name, choices)

    return check


def _unchecked(value, name: str):
    """A value :class:`~lapform.Robot` checks itself (with the other limits)."""
    return value


#: The type checks of the ``[robot]`` keys; :meth:`Robot.from_dict` checks them together.
#: A key of ROBOT_KEYS without an entry here is checked by the Robot alone.
_ROBOT_CHECKS: dict[str, Callable[[object, str], object]] = {
    "sample_period": _positive,
    "max_speed": _positive,
    "delay": _non_negative,
    "kinematics": _method(("point", "unicycle")),
    "lookahead": _positive,
    "radius": _positive,
    "clearance": _non_negative,
    "max_acceleration": _positive,
    "max_turn_rate": _positive,
    "max_angular_acceleration": _positive,
    "point_speed": _positive,
    "arena": _array,
    "position_noise": _non_negative,
}
#: The keys a ``[robot]`` table needs.
_ROBOT_REQUIRED = ("sample_period", "max_speed")


# Each key's check returns the value in its canonical type; arrays whose meaning depends
# on the team size (points, edges, matrices) are only type-checked here and read later.
_SCHEMA: dict[str, dict[str, _Check] | _Check] = {
    "name": _string,
    "description": _string,
    "leaders": _array,
    "formation": {"points": _array},
    "graph": {
        "position": _array,
        "velocity": _array,
        "position_laplacian": _array,
        "position_weights": _array,
        "velocity_laplacian": _array,
        "velocity_weights": _array,
    },
    "weights": {"method": _method(_WEIGHT_METHODS), "bound": _positive, "sparsity": _non_negative},
    "gains": {
        "d": _array,
        "method": _method(METHODS),
        "bound": _within(MIN_BOUND, MAX_BOUND),
        "seed": _count(0),
        "time_budget": _positive,
        "starts": _count(0, MAX_STARTS),
        "effort": _count(1),
        "workers": _count(1, MAX_WORKERS),
        "delay": _within(*VALUE_RANGE, "s"),
        "sample_period": _within(*VALUE_RANGE, "s"),
        "damping": _within(*VALUE_RANGE),
        "max_modulus": _within(*VALUE_RANGE, "1/s"),
        "slack": _within(0.0, MAX_SLACK, zero=True),
        "relative_error": check_relative_error,
        "min_scaling": check_min_scaling,
    },
    "initial": {"positions": _array, "velocities": _array},
    "motion": {"leader_velocity": _velocity, "duration": _positive},
    "navigation": {
        "map": _string,
        "width": _within(*_LENGTH, "m"),
        "height": _within(*_LENGTH, "m"),
        "resolution": _within(*_LENGTH, "m"),
        "rectangles": _array,
        "start": as_point,
        "goal": as_point,
        "radius": _within(*_LENGTH, "m"),
        "min_radius": _within(*_LENGTH, "m"),
        "speed": _within(*_SPEED, "m/s"),
        "robot_radius": _within(*_LENGTH, "m", zero=True),
        "safety": _boolean,
        "clearance": _within(*_LENGTH, "m", zero=True),
        "max_speed": _within(*_SPEED, "m/s"),
        "control_period": _within(*_PERIOD, "s"),
    },
    "robot": {key: _ROBOT_CHECKS.get(key, _unchecked) for key in ROBOT_KEYS},
}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: everything needed to design, certify and simulate a team.

    Attributes
    ----------
    name, description : str
    leaders : tuple of int
    formation : Formation
    position_graph, velocity_graph : EdgeList
    position_laplacian : ndarray of complex or None
        An explicit L (e.g. the paper's), used instead of designed weights.
    velocity_laplacian : ndarray of float or None
        An explicit H; by default H has unit weights on the velocity graph.
    weight_options, gain_options : dict
        Design options from ``[weights]`` and ``[gains]``.
    gains : ndarray of complex or None
        Explicit gains d (one per agent).
    initial_positions, initial_velocities : ndarray of complex or None
    leader_velocity : complex
    duration : float
    navigation : dict or None
        The ``[navigation]`` options.
    robot : Robot or None
        The robots of the ``[robot]`` table (:class:`~lapform.Robot`): the design
        region, the certified period and delay, the navigation's spacing and speed and
        the deployed controller come from it.
    source : str
        The file path or built-in name it was read from.
    """

    name: str
    leaders: tuple[int, int]
    formation: Formation
    position_graph: EdgeList = field(repr=False)
    velocity_graph: EdgeList = field(repr=False)
    description: str = ""
    position_laplacian: np.ndarray | None = field(default=None, repr=False)
    velocity_laplacian: np.ndarray | None = field(default=None, repr=False)
    weight_options: dict = field(default_factory=dict, repr=False)
    gain_options: dict = field(default_factory=dict, repr=False)
    gains: np.ndarray | None = field(default=None, repr=False)
    initial_positions: np.ndarray | None = field(default=None, repr=False)
    initial_velocities: np.ndarray | None = field(default=None, repr=False)
    leader_velocity: complex = 0j
    duration: float = 20.0
    navigation: dict | None = field(default=None, repr=False)
    robot: Robot | None = field(default=None, repr=False)
    source: str = ""

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.formation.n

    def to_dict(self) -> dict:
        """JSON-safe form (points as ``[x, y]`` pairs)."""

        def pairs(z):
            return None if z is None else [[float(v.real), float(v.imag)] for v in np.ravel(z)]

        def rows(mat):
            if mat is None:
                return None
            return [pairs(r) for r in np.asarray(mat, dtype=complex)]

        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "leaders": list(self.leaders),
            "formation": self.formation.to_pairs(),
            "position_graph": [list(e) for e in self.position_graph.pairs()],
            "velocity_graph": [list(e) for e in self.velocity_graph.pairs()],
            "position_laplacian": rows(self.position_laplacian),
            "velocity_laplacian": rows(self.velocity_laplacian),
            "weight_options": dict(self.weight_options),
            "gain_options": dict(self.gain_options),
            "gains": pairs(self.gains),
            "initial_positions": pairs(self.initial_positions),
            "initial_velocities": pairs(self.initial_velocities),
            "leader_velocity": [self.leader_velocity.real, self.leader_velocity.imag],
            "duration": self.duration,
            "robot": None if self.robot is None else self.robot.to_dict(),
        }


def _builtin_files() -> list:
    data = resources.files("lapform").joinpath("data")
    return sorted((e for e in data.iterdir() if e.name.endswith(".toml")), key=lambda e: e.name)


def builtin_scenarios() -> dict[str, str]:
    """The built-in scenarios: ``{name: description}``."""
    out = {}
    for entry in _builtin_files():
        with entry.open("rb") as fh:
            out[entry.name[:-5]] = tomllib.load(fh).get("description", "")
    return out


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file, or a built-in scenario by name.

    Parameters
    ----------
    path : str or os.PathLike
        A built-in name (a plain identifier such as ``"paper-five"`` or ``"paper-six"``,
        see :func:`builtin_scenarios`), or the path of an existing TOML file. A
        ``pathlib.Path``, and a string with a path separator or a suffix
        (``"team.toml"``, ``"./team"``), is a path.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Missing file, unknown built-in name, TOML syntax error (with its line), unknown
        key, wrong type, a value out of range, or content that fails validation (e.g.
        coinciding formation points); the message names the file and the key.

    Examples
    --------
    >>> from lapform import load_scenario
    >>> s = load_scenario("paper-six")
    >>> s.n, s.leaders
    (6, (0, 1))
    """
    text, source, folder = _read(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"not valid TOML: {err}", source=source) from None
    return _build(data, source, folder)


def _read(path) -> tuple[str, str, Path]:
    """The text, the source name and the folder relative paths inside it start from."""
    if isinstance(path, str) and _BUILTIN_NAME.fullmatch(path):
        for entry in _builtin_files():
            if entry.name == f"{path}.toml":
                return entry.read_text(encoding="utf-8"), path, Path()
        names = ", ".join(builtin_scenarios())
        raise ScenarioError(
            f"no built-in scenario of this name; built-in scenarios are: {names}. To read a "
            f"file, give its path (e.g. ./{path}.toml)",
            source=path,
        )
    if not isinstance(path, (str, os.PathLike)):
        raise ScenarioError(
            f"expected a file path or a built-in scenario name, got {_given(path)}",
        )
    p, source = Path(path), os.fspath(path)
    if p.is_dir():
        raise ScenarioError("is a directory, not a scenario file", source=source)
    if not p.exists():
        raise ScenarioError("file not found", source=source)
    try:
        return read_text(p, "scenario file"), source, p.parent
    except InputError as err:
        # read_text names the file first; the ScenarioError names it itself
        raise ScenarioError(str(err).removeprefix(f"{p}: "), source=source) from None


@contextmanager
def _at(source: str, key: str) -> Iterator[None]:
    """Turn an InputError raised while reading ``key`` into a ScenarioError naming it.

    The validation helpers start their messages with the name they were given (the
    key); that prefix is dropped, since the ScenarioError names the key itself.
    """
    try:
        yield
    except ScenarioError:
        raise
    except InputError as err:
        message = str(err)
        for prefix in (f"{key}: ", f"{key} "):
            if message.startswith(prefix):
                message = message[len(prefix) :]
                break
        raise ScenarioError(message, source=source, key=key) from None


def _check_schema(data: dict, source: str) -> dict:
    """Every key known, every table a table, every scalar checked and converted."""
    out: dict = {}
    for key, value in data.items():
        spec = _SCHEMA.get(key)
        if spec is None:
            allowed = ", ".join(_SCHEMA)
            raise ScenarioError(
                f"unknown key; allowed top-level keys: {allowed}", source=source, key=key
            )
        if not isinstance(spec, dict):
            with _at(source, key):
                out[key] = spec(value, key)
            continue
        if not isinstance(value, dict):
            raise ScenarioError(
                f"must be a table (a [{key}] section with keys {', '.join(spec)}), got "
                f"{_given(value)}",
                source=source,
                key=key,
            )
        table = {}
        for sub, subval in value.items():
            check = spec.get(sub)
            if check is None:
                allowed = ", ".join(spec)
                raise ScenarioError(
                    f"unknown key; allowed in [{key}]: {allowed}",
                    source=source,
                    key=f"{key}.{sub}",
                )
            with _at(source, f"{key}.{sub}"):
                table[sub] = check(subval, f"{key}.{sub}")
        out[key] = table
    return out


def _points(value, source, key, *, length=None, noun="points") -> np.ndarray:
    with _at(source, key):
        return as_complex_vector(value, key, length=length, noun=noun, largest=LARGEST_LENGTH)


def _matrix(value, source, key, n, *, real=False) -> np.ndarray:
    if len(value) != n or not all(isinstance(r, list) and len(r) == n for r in value):
        raise ScenarioError(
            f"must be {n} rows of {n} entries (one per agent)", source=source, key=key
        )
    mat = np.empty((n, n), dtype=complex)
    with _at(source, key):
        for i, row in enumerate(value):
            for j, entry in enumerate(row):
                mat[i, j] = as_point(entry, f"{key}: entry [{i}][{j}]")
    if real and np.any(mat.imag != 0):
        i, j = np.argwhere(mat.imag != 0)[0]
        raise ScenarioError(f"entry [{i}][{j}] is complex; H is real", source=source, key=key)
    return mat.real.copy() if real else mat


def _agent_pair(item, n: int) -> bool:
    """Whether ``item`` holds two agent indices (integers, not booleans)."""
    return all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < n for v in item)


def _weights_matrix(value, source, key, n, *, real=False) -> np.ndarray:
    mat = np.zeros((n, n), dtype=complex)
    for k, item in enumerate(value):
        if not (isinstance(item, list) and len(item) == 3):
            raise ScenarioError(
                f"entry {k} must be [j, i, w] (i receives from j with weight w), got "
                f"{_given(item)}",
                source=source,
                key=key,
            )
        j, i, w = item
        if not _agent_pair((j, i), n):
            raise ScenarioError(
                f"entry {k}: j and i must be agent indices 0..{n - 1}, got {_given([j, i])}",
                source=source,
                key=key,
            )
        if j == i:
            raise ScenarioError(f"entry {k}: ({j}, {i}) is a self-loop", source=source, key=key)
        with _at(source, key):
            wv = as_point(w, f"{key}: entry {k}")
        if mat[i, j] != 0:
            raise ScenarioError(f"edge ({j}, {i}) has two weights", source=source, key=key)
        mat[i, j] = -wv
        mat[i, i] += wv
    if real and np.any(mat.imag != 0):
        raise ScenarioError("velocity weights must be real", source=source, key=key)
    return mat.real.copy() if real else mat


def _edges(value, source, key, n) -> EdgeList:
    for k, item in enumerate(value):
        if not (isinstance(item, list) and len(item) == 2):
            raise ScenarioError(
                f"entry {k} must be an edge [j, i] (i receives from j), got {_given(item)}",
                source=source,
                key=key,
            )
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in item):
            raise ScenarioError(
                f"entry {k}: an edge holds two agent indices (integers 0..{n - 1}), got "
                f"{_given(item)}",
                source=source,
                key=key,
            )
    with _at(source, key):
        graph = as_edge_list(value if value else np.zeros((0, 2), dtype=np.int64), n=n)
    dup = graph.duplicate_edge()
    if dup is not None:
        raise ScenarioError(
            f"edge {dup} is listed twice; list each sensing edge once", source=source, key=key
        )
    return graph


def _pattern(mat: np.ndarray, n: int) -> EdgeList:
    off = mat != 0
    np.fill_diagonal(off, False)
    rows, cols = np.nonzero(off)
    return EdgeList(n, cols.astype(np.int64), rows.astype(np.int64))


def _same_edges(a: EdgeList, b: EdgeList) -> tuple[int, int] | None:
    sa, sb = set(a.pairs()), set(b.pairs())
    diff = sorted(sa ^ sb)
    return diff[0] if diff else None


def _graph_and_matrix(graph: dict, kind: str, source: str, n: int, *, default):
    """The ``kind`` ("position" or "velocity") edges and explicit Laplacian, if any.

    The Laplacian comes from ``{kind}_laplacian`` rows or ``{kind}_weights`` triples; the
    edges from ``{kind}``, which must then match the Laplacian's pattern, or from the
    pattern alone. Without either, ``default`` (an error when it is ``None``).
    """
    real = kind == "velocity"
    lap_key, w_key = f"{kind}_laplacian", f"{kind}_weights"
    if lap_key in graph and w_key in graph:
        raise ScenarioError(f"give {lap_key} or {w_key}, not both", source=source, key="graph")
    mat = None
    if lap_key in graph:
        mat = _matrix(graph[lap_key], source, f"graph.{lap_key}", n, real=real)
    elif w_key in graph:
        mat = _weights_matrix(graph[w_key], source, f"graph.{w_key}", n, real=real)
    if kind in graph:
        edges = _edges(graph[kind], source, f"graph.{kind}", n)
        if mat is not None:
            diff = _same_edges(edges, _pattern(mat, n))
            if diff is not None:
                raise ScenarioError(
                    f"the explicit {kind} Laplacian and the edge list disagree on edge {diff}; "
                    f"make them match or drop one",
                    source=source,
                    key=f"graph.{kind}",
                )
        return edges, mat
    if mat is not None:
        return _pattern(mat, n), mat
    if default is None:
        raise ScenarioError(
            f"missing the {kind} graph: give graph.{kind} (edges) or an explicit graph.{lap_key}",
            source=source,
            key=f"graph.{kind}",
        )
    return default, None


def _check_velocity_laplacian(h: np.ndarray, leaders, source: str, key: str) -> None:
    """Leader rows zero and zero row sums, as :class:`~lapform.FormationSystem` needs."""
    for r in leaders:
        if np.any(h[r] != 0):
            raise ScenarioError(
                f"row {r} is nonzero, but {r} is a leader and leaders receive nothing; zero "
                f"the row or choose other leaders",
                source=source,
                key=key,
            )
    off = h - np.diag(np.diag(h))
    if np.any(off > 0):
        i, j = (int(v) for v in np.argwhere(off > 0)[0])
        raise ScenarioError(
            f"robot {i} weighs robot {j}'s velocity by {-off[i, j]:g}: velocity weights must "
            "be positive (H's off-diagonal entries -h_ij <= 0)",
            source=source,
            key=key,
        )
    try:
        check_row_sums(h, "H")
    except InputError as err:
        raise ScenarioError(str(err), source=source, key=key) from None


def _build(data: dict, source: str, folder: Path) -> Scenario:
    data = _check_schema(data, source)
    if "name" not in data:
        raise ScenarioError("missing required key 'name'", source=source, key="name")
    form = data.get("formation", {})
    if "points" not in form:
        raise ScenarioError(
            "missing required key: one point per agent, e.g. points = [[0, 0], [1, 0], [0.5, 1]]",
            source=source,
            key="formation.points",
        )
    points = _points(form["points"], source, "formation.points")
    if points.size < 3:
        raise ScenarioError(
            f"a team needs two leaders and at least one follower: give at least 3 points, "
            f"got {points.size}",
            source=source,
            key="formation.points",
        )
    with _at(source, "formation.points"):
        formation = Formation(points)
    n = formation.n
    with _at(source, "leaders"):
        leaders = as_leaders(data.get("leaders", [0, 1]), n, "leaders")

    graph = data.get("graph", {})
    pos, lap = _graph_and_matrix(graph, "position", source, n, default=None)
    vel, hmat = _graph_and_matrix(graph, "velocity", source, n, default=pos)
    if lap is not None:
        # the checks the pipeline makes when it builds L, made here to name the key
        key = "position_laplacian" if "position_laplacian" in graph else "position_weights"
        with _at(source, f"graph.{key}"):
            laplacian_from_matrix(lap, formation, leaders=leaders)
    if hmat is not None:
        key = "velocity_laplacian" if "velocity_laplacian" in graph else "velocity_weights"
        _check_velocity_laplacian(hmat, leaders, source, f"graph.{key}")

    wopts = data.get("weights", {})
    if wopts.get("method", "least-norm") == "least-norm":
        for key in ("bound", "sparsity"):
            if wopts.get(key):
                raise ScenarioError(
                    "is an option of the convex design: add method = 'socp' to [weights] or "
                    "drop the key",
                    source=source,
                    key=f"weights.{key}",
                )
    gains_tab = data.get("gains", {})
    gains = None
    if "d" in gains_tab:
        gains = _points(gains_tab.pop("d"), source, "gains.d", length=n, noun="gains")
        for r in leaders:
            if gains[r] != 1:
                raise ScenarioError(
                    f"the gain of leader {r} is {gains[r]}; leaders' gains are 1",
                    source=source,
                    key="gains.d",
                )

    init = data.get("initial", {})
    p0 = (
        _points(init["positions"], source, "initial.positions", length=n)
        if "positions" in init
        else None
    )
    v0 = (
        _points(init["velocities"], source, "initial.velocities", length=n)
        if "velocities" in init
        else None
    )
    if p0 is not None and p0[leaders[0]] == p0[leaders[1]]:
        raise ScenarioError(
            f"leaders {leaders[0]} and {leaders[1]} start at the same point; the similar "
            f"formation they define is undefined, move one",
            source=source,
            key="initial.positions",
        )
    motion = data.get("motion", {})
    robot = _robot(data.get("robot"), source)
    return Scenario(
        name=data["name"],
        description=data.get("description", ""),
        leaders=leaders,
        formation=formation,
        position_graph=pos,
        velocity_graph=vel,
        position_laplacian=lap,
        velocity_laplacian=hmat,
        weight_options=wopts,
        gain_options=gains_tab,
        gains=gains,
        initial_positions=p0,
        initial_velocities=v0,
        leader_velocity=motion.get("leader_velocity", 0j),
        duration=motion.get("duration", 20.0),
        navigation=_navigation(data.get("navigation"), source, folder, robot),
        robot=robot,
        source=source,
    )


def _robot(table: dict | None, source: str) -> Robot | None:
    """The :class:`~lapform.Robot` of a ``[robot]`` table (its keys type-checked by the
    schema); contradictory limits are a ScenarioError naming the key."""
    if table is None:
        return None
    missing = [k for k in _ROBOT_REQUIRED if k not in table]
    if missing:
        raise ScenarioError(
            "missing required key: a robot needs sample_period (s, how often it runs its "
            "law) and max_speed (m/s)",
            source=source,
            key=f"robot.{missing[0]}",
        )
    try:
        return Robot.from_dict(dict(table), name="robot")
    except InputError as err:
        message = str(err).removeprefix("robot: ")
        # the Robot's messages start with the limit they are about
        word = re.match(r"[a-z_]+", message)
        key = word[0] if word is not None and word[0] in ROBOT_KEYS else None
        raise ScenarioError(
            message, source=source, key="robot" if key is None else f"robot.{key}"
        ) from None


_NAV_REQUIRED = ("start", "goal", "radius", "min_radius", "speed", "robot_radius")
_CORNERS = ("x0", "y0", "x1", "y1")


def _navigation(
    nav: dict | None, source: str, folder: Path, robot: Robot | None = None
) -> dict | None:
    """Validated ``[navigation]`` options; the map is resolved to a file path or shapes.

    The scalars were checked by the schema; here the keys are checked together. With a
    ``[robot]``, ``robot_radius`` may be left out (the robot's radius is used).
    """
    if nav is None:
        return None
    required = [k for k in _NAV_REQUIRED if not (k == "robot_radius" and robot is not None)]
    missing = [k for k in required if k not in nav]
    if missing:
        raise ScenarioError(
            f"missing required key (needs {', '.join(required)})",
            source=source,
            key=f"navigation.{missing[0]}",
        )
    if nav["min_radius"] > nav["radius"]:
        raise ScenarioError(
            f"{nav['min_radius']:g} exceeds radius = {nav['radius']:g}; the formation "
            f"shrinks from radius down to min_radius",
            source=source,
            key="navigation.min_radius",
        )
    body = nav["robot_radius"] if "robot_radius" in nav else robot.radius
    if body >= nav["min_radius"]:
        raise ScenarioError(
            f"{body:g} is not below min_radius = {nav['min_radius']:g}; the formation's "
            "disk must hold the robots' bodies",
            source=source,
            key="navigation.robot_radius" if "robot_radius" in nav else "robot.radius",
        )
    if nav.get("safety") is False and "clearance" in nav:
        raise ScenarioError(
            "is the safety filter's extra distance, but safety = false: set safety = true "
            "or drop clearance",
            source=source,
            key="navigation.clearance",
        )
    if "map" in nav:
        if "rectangles" in nav or "width" in nav or "height" in nav:
            raise ScenarioError(
                "give map or width/height/rectangles, not both", source=source, key="navigation.map"
            )
        if not nav["map"].strip():
            raise ScenarioError(
                "is empty; give the path of an ASCII map file", source=source, key="navigation.map"
            )
        # absolute, so the scenario means the same map wherever it is written back
        path = (folder / nav["map"]).absolute()
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "does not exist"
            raise ScenarioError(
                f"the map file {nav['map']!r} {what} (read relative to the scenario's "
                "folder); give the path of an ASCII map file",
                source=source,
                key="navigation.map",
            )
        nav["map"] = str(path)
        return nav
    for key in ("width", "height"):
        if key not in nav:
            raise ScenarioError(
                "missing: give map (an ASCII file) or width and height",
                source=source,
                key=f"navigation.{key}",
            )
    with _at(source, "navigation.resolution"):
        check_grid_size(
            nav["width"], nav["height"], nav.get("resolution", 1.0), "navigation.resolution"
        )
    rects = []
    for k, rect in enumerate(nav.get("rectangles", [])):
        if not (isinstance(rect, list) and len(rect) == 4):
            raise ScenarioError(
                f"entry {k} must be a rectangle [x0, y0, x1, y1] in metres, got {_given(rect)}",
                source=source,
                key="navigation.rectangles",
            )
        with _at(source, "navigation.rectangles"):
            rects.append(
                tuple(as_float(v, f"entry {k}: {c}") for v, c in zip(rect, _CORNERS, strict=True))
            )
        x0, y0, x1, y1 = rects[-1]
        if (
            max(x0, x1) < 0
            or max(y0, y1) < 0
            or min(x0, x1) > nav["width"]
            or (min(y0, y1) > nav["height"])
        ):
            raise ScenarioError(
                f"entry {k} {list(rect)} lies wholly outside the {nav['width']:g} m x "
                f"{nav['height']:g} m map (x from 0 to width, y from 0 to height); move it "
                "inside or drop it",
                source=source,
                key="navigation.rectangles",
            )
    if "rectangles" in nav:
        nav["rectangles"] = rects
    return nav


# TOML basic strings: escape the quote, the backslash and every control character
_TOML_ESCAPES = {c: f"\\u{c:04X}" for c in (*range(0x20), 0x7F)} | {
    ord('"'): '\\"',
    ord("\\"): "\\\\",
    ord("\b"): "\\b",
    ord("\t"): "\\t",
    ord("\n"): "\\n",
    ord("\f"): "\\f",
    ord("\r"): "\\r",
}


def _toml_str(text: str) -> str:
    """``text`` as a TOML basic string, which ``tomllib`` reads back unchanged."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(
            f"{text!r} holds a lone surrogate, which TOML cannot store; write valid Unicode"
        ) from None
    return '"' + text.translate(_TOML_ESCAPES) + '"'


def _toml_complex(z) -> str:
    z = complex(z)
    if not z.imag:
        return _toml_str(repr(z.real))
    sign = "-" if z.imag < 0 else "+"
    return _toml_str(f"{z.real!r}{sign}{abs(z.imag)!r}j")


def _toml_points(values) -> str:
    return "[" + ", ".join(_toml_complex(z) for z in np.ravel(values)) + "]"


def _toml_edges(graph: EdgeList) -> str:
    return "[" + ", ".join(f"[{j}, {i}]" for j, i in graph.pairs()) + "]"


def scenario_to_toml(scenario: Scenario, *, weights=None, gains=None) -> str:
    """The scenario as TOML text, optionally with designed weights and gains filled in.

    Parameters
    ----------
    scenario : Scenario
    weights : ComplexLaplacian, optional
        Written as ``[graph] position_weights`` triples (replacing an explicit Laplacian).
    gains : array_like of complex, optional
        Written as ``[gains] d``.

    Returns
    -------
    str
        Text that :func:`load_scenario` reads back into an equal scenario. Numbers are
        written with full precision (``repr``), so nothing is rounded.
    """
    lines = [f"name = {_toml_str(scenario.name)}"]
    if scenario.description:
        lines.append(f"description = {_toml_str(scenario.description)}")
    lines.append(f"leaders = [{scenario.leaders[0]}, {scenario.leaders[1]}]")
    lines += ["", "[formation]", f"points = {_toml_points(scenario.formation.points)}"]
    lines += ["", "[graph]", f"position = {_toml_edges(scenario.position_graph)}"]
    lines.append(f"velocity = {_toml_edges(scenario.velocity_graph)}")
    if weights is not None:
        g = weights.edge_list
        triples = ", ".join(
            f"[{j}, {i}, {_toml_complex(w)}]"
            for j, i, w in zip(g.sources.tolist(), g.targets.tolist(), weights.values, strict=True)
        )
        lines.append(f"position_weights = [{triples}]")
    elif scenario.position_laplacian is not None:
        rows = ",\n    ".join(_toml_points(r) for r in scenario.position_laplacian)
        lines.append(f"position_laplacian = [\n    {rows},\n]")
    if scenario.velocity_laplacian is not None:
        rows = ",\n    ".join(
            "[" + ", ".join(repr(float(v)) for v in r) + "]" for r in scenario.velocity_laplacian
        )
        lines.append(f"velocity_laplacian = [\n    {rows},\n]")
    if scenario.weight_options and weights is None:
        lines += ["", "[weights]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in scenario.weight_options.items()]
    d = gains if gains is not None else scenario.gains
    if d is not None or scenario.gain_options:
        lines += ["", "[gains]"]
        if d is not None:
            lines.append(f"d = {_toml_points(d)}")
        lines += [f"{k} = {_toml_value(v)}" for k, v in scenario.gain_options.items()]
    if scenario.initial_positions is not None or scenario.initial_velocities is not None:
        lines += ["", "[initial]"]
        if scenario.initial_positions is not None:
            lines.append(f"positions = {_toml_points(scenario.initial_positions)}")
        if scenario.initial_velocities is not None:
            lines.append(f"velocities = {_toml_points(scenario.initial_velocities)}")
    lines += [
        "",
        "[motion]",
        f"leader_velocity = {_toml_complex(scenario.leader_velocity)}",
        f"duration = {scenario.duration!r}",
    ]
    if scenario.navigation is not None:
        lines += ["", "[navigation]"]
        for key, value in scenario.navigation.items():
            if key in ("start", "goal"):
                lines.append(f"{key} = {_toml_complex(value)}")
            elif key == "rectangles":
                rects = ", ".join("[" + ", ".join(repr(v) for v in r) + "]" for r in value)
                lines.append(f"rectangles = [{rects}]")
            else:
                lines.append(f"{key} = {_toml_value(value)}")
    if scenario.robot is not None:
        lines += ["", "[robot]"]
        for key, value in scenario.robot.to_dict().items():
            if value is None:
                continue
            if key == "arena":
                lines.append("arena = [" + ", ".join(repr(float(v)) for v in value) + "]")
            else:
                lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)
