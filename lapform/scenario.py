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
    delay = 0.05                     # deployment region: uniform feedback delay (s)
    sample_period = 0.033            # forward-Euler / ZOH loop period (s)
    damping = 2.0                    # |Im λ| <= damping · Re λ
    max_modulus = 20.0               # |λ| <= max_modulus
    slack = 0.1                      # stable up to (1 + slack) x delay and sample period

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
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ._validation import _parse_complex, as_leaders
from .exceptions import InputError, ScenarioError
from .formation import Formation
from .graph import EdgeList, as_edge_list

__all__ = ["Scenario", "builtin_scenarios", "load_scenario", "scenario_to_toml"]

_SCHEMA: dict[str, dict[str, str] | str] = {
    "name": "str",
    "description": "str",
    "leaders": "list",
    "formation": {"points": "list"},
    "graph": {
        "position": "list",
        "velocity": "list",
        "position_laplacian": "list",
        "position_weights": "list",
        "velocity_laplacian": "list",
        "velocity_weights": "list",
    },
    "weights": {"method": "str", "bound": "number", "sparsity": "number"},
    "gains": {
        "d": "list",
        "method": "str",
        "bound": "number",
        "seed": "int",
        "time_budget": "number",
        "starts": "int",
        "effort": "int",
        "delay": "number",
        "sample_period": "number",
        "damping": "number",
        "max_modulus": "number",
        "slack": "number",
    },
    "initial": {"positions": "list", "velocities": "list"},
    "motion": {"leader_velocity": "point", "duration": "number"},
    "navigation": {
        "map": "str",
        "width": "number",
        "height": "number",
        "resolution": "number",
        "rectangles": "list",
        "start": "point",
        "goal": "point",
        "radius": "number",
        "min_radius": "number",
        "speed": "number",
        "robot_radius": "number",
    },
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
        }


def builtin_scenarios() -> dict[str, str]:
    """The built-in scenarios: ``{name: description}``."""
    out = {}
    for entry in sorted(
        resources.files("lapform").joinpath("data").iterdir(), key=lambda p: p.name
    ):
        if entry.name.endswith(".toml"):
            with entry.open("rb") as fh:
                out[entry.name[:-5]] = tomllib.load(fh).get("description", "")
    return out


def load_scenario(path) -> Scenario:
    """Read and validate a scenario file, or a built-in scenario by name.

    Parameters
    ----------
    path : str or pathlib.Path
        A TOML file, or a built-in name (``"paper-five"``, ``"paper-six"``).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Missing file, TOML syntax error (with its line), unknown key, wrong type, or
        content that fails validation (e.g. coinciding formation points); the message
        names the file and the key.

    Examples
    --------
    >>> from lapform import load_scenario
    >>> s = load_scenario("paper-six")
    >>> s.n, s.leaders
    (6, (0, 1))
    """
    text, source = _read(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"not valid TOML: {err}", source=source) from None
    return _build(data, source)


def _read(path) -> tuple[str, str]:
    p = Path(path)
    if p.suffix != ".toml" and not p.exists():
        name = str(path)
        res = resources.files("lapform").joinpath("data", f"{name}.toml")
        if res.is_file():
            return res.read_text(encoding="utf-8"), name
        names = ", ".join(builtin_scenarios())
        raise ScenarioError(
            f"no such file or built-in scenario; built-in scenarios are: {names}", source=name
        )
    try:
        return p.read_text(encoding="utf-8"), str(path)
    except FileNotFoundError:
        raise ScenarioError("file not found", source=str(path)) from None
    except IsADirectoryError:
        raise ScenarioError("is a directory, not a scenario file", source=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"cannot read the file: {err}", source=str(path)) from None


def _check_type(value, kind: str) -> bool:
    if kind == "str":
        return isinstance(value, str)
    if kind == "list":
        return isinstance(value, list)
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "point":
        return isinstance(value, (str, list, int, float)) and not isinstance(value, bool)
    raise AssertionError(kind)


_KIND_WORDS = {
    "str": "a string",
    "list": "an array",
    "int": "an integer",
    "number": "a number",
    "point": "a complex number ('1-2j') or an [x, y] pair",
}


def _check_schema(data: dict, source: str) -> None:
    for key, value in data.items():
        spec = _SCHEMA.get(key)
        if spec is None:
            allowed = ", ".join(_SCHEMA)
            raise ScenarioError(
                f"unknown key; allowed top-level keys: {allowed}", source=source, key=key
            )
        if isinstance(spec, dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"must be a table [{key}]", source=source, key=key)
            for sub, subval in value.items():
                kind = spec.get(sub)
                if kind is None:
                    allowed = ", ".join(spec)
                    raise ScenarioError(
                        f"unknown key; allowed in [{key}]: {allowed}",
                        source=source,
                        key=f"{key}.{sub}",
                    )
                if not _check_type(subval, kind):
                    raise ScenarioError(
                        f"must be {_KIND_WORDS[kind]}, got {type(subval).__name__}",
                        source=source,
                        key=f"{key}.{sub}",
                    )
        elif not _check_type(value, spec):
            raise ScenarioError(
                f"must be {_KIND_WORDS[spec]}, got {type(value).__name__}", source=source, key=key
            )


def _points(value, source, key, *, length=None) -> np.ndarray:
    from ._validation import as_complex_vector

    try:
        return as_complex_vector(value, key, length=length)
    except InputError as err:
        raise ScenarioError(str(err).removeprefix(f"{key}: "), source=source, key=key) from None


def _matrix(value, source, key, n, *, real=False) -> np.ndarray:
    if len(value) != n or not all(isinstance(r, list) and len(r) == n for r in value):
        raise ScenarioError(
            f"must be {n} rows of {n} entries (one per agent)", source=source, key=key
        )
    mat = np.empty((n, n), dtype=complex)
    for i, row in enumerate(value):
        for j, entry in enumerate(row):
            try:
                mat[i, j] = _parse_complex(entry, f"{key}[{i}][{j}]")
            except InputError as err:
                raise ScenarioError(str(err), source=source, key=key) from None
    if not np.all(np.isfinite(mat)):
        raise ScenarioError("has non-finite entries", source=source, key=key)
    if real:
        if np.any(mat.imag != 0):
            i, j = np.argwhere(mat.imag != 0)[0]
            raise ScenarioError(f"entry [{i}][{j}] is complex; H is real", source=source, key=key)
        return mat.real.copy()
    return mat


def _weights_matrix(value, source, key, n, *, real=False) -> np.ndarray:
    mat = np.zeros((n, n), dtype=complex)
    for k, item in enumerate(value):
        if not (isinstance(item, list) and len(item) == 3):
            raise ScenarioError(f"entry {k} must be [j, i, w]", source=source, key=key)
        j, i, w = item
        if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < n for v in (j, i)):
            raise ScenarioError(
                f"entry {k}: j and i must be agent indices 0..{n - 1}", source=source, key=key
            )
        if j == i:
            raise ScenarioError(f"entry {k}: ({j}, {i}) is a self-loop", source=source, key=key)
        try:
            wv = _parse_complex(w, f"{key}[{k}]")
        except InputError as err:
            raise ScenarioError(str(err), source=source, key=key) from None
        if mat[i, j] != 0:
            raise ScenarioError(f"edge ({j}, {i}) has two weights", source=source, key=key)
        mat[i, j] = -wv
        mat[i, i] += wv
    if real:
        if np.any(mat.imag != 0):
            raise ScenarioError("velocity weights must be real", source=source, key=key)
        return mat.real.copy()
    return mat


def _edges(value, source, key, n) -> EdgeList:
    try:
        return as_edge_list(value if value else np.zeros((0, 2), dtype=np.int64), n=n)
    except InputError as err:
        raise ScenarioError(str(err), source=source, key=key) from None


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


def _build(data: dict, source: str) -> Scenario:
    _check_schema(data, source)
    if "name" not in data:
        raise ScenarioError("missing required key 'name'", source=source, key="name")
    form = data.get("formation", {})
    if "points" not in form:
        raise ScenarioError("missing required key", source=source, key="formation.points")
    try:
        formation = Formation(_points(form["points"], source, "formation.points"))
    except InputError as err:
        raise ScenarioError(str(err), source=source, key="formation.points") from None
    n = formation.n
    try:
        leaders = as_leaders(data.get("leaders", [0, 1]), n)
    except InputError as err:
        raise ScenarioError(str(err), source=source, key="leaders") from None

    graph = data.get("graph", {})
    pos, lap = _graph_and_matrix(graph, "position", source, n, default=None)
    vel, hmat = _graph_and_matrix(graph, "velocity", source, n, default=pos)

    wopts = dict(data.get("weights", {}))
    if wopts.get("method", "least-norm") not in ("least-norm", "socp"):
        raise ScenarioError(
            f"must be 'least-norm' or 'socp', got {wopts['method']!r}",
            source=source,
            key="weights.method",
        )
    gains_tab = dict(data.get("gains", {}))
    gains = None
    if "d" in gains_tab:
        gains = _points(gains_tab.pop("d"), source, "gains.d", length=n)
        for r in leaders:
            if gains[r] != 1:
                raise ScenarioError(
                    f"the gain of leader {r} is {gains[r]}; leaders' gains are 1",
                    source=source,
                    key="gains.d",
                )
    for key in (
        "bound",
        "time_budget",
        "delay",
        "sample_period",
        "damping",
        "max_modulus",
        "effort",
    ):
        if key in gains_tab and not gains_tab[key] > 0:
            raise ScenarioError("must be positive", source=source, key=f"gains.{key}")
    for key in ("slack", "seed", "starts"):
        if key in gains_tab and not gains_tab[key] >= 0:
            raise ScenarioError("must be >= 0", source=source, key=f"gains.{key}")
    if gains_tab.get("method", "auto") not in ("auto", "ballantine", "sdp", "nlp"):
        raise ScenarioError(
            f"must be one of auto, ballantine, sdp, nlp; got {gains_tab['method']!r}",
            source=source,
            key="gains.method",
        )
    for key in ("bound", "sparsity"):
        if key in wopts and (wopts[key] < 0 or (key == "bound" and wopts[key] == 0)):
            raise ScenarioError(
                "must be positive" if key == "bound" else "must be >= 0",
                source=source,
                key=f"weights.{key}",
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
    vel0 = 0j
    if "leader_velocity" in motion:
        try:
            vel0 = _parse_complex(motion["leader_velocity"], "motion.leader_velocity")
        except InputError as err:
            raise ScenarioError(str(err), source=source, key="motion.leader_velocity") from None
        if not np.isfinite(vel0):
            raise ScenarioError("must be finite", source=source, key="motion.leader_velocity")
    duration = float(motion.get("duration", 20.0))
    if not (np.isfinite(duration) and duration > 0):
        raise ScenarioError(
            f"must be a positive number of seconds, got {duration}",
            source=source,
            key="motion.duration",
        )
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
        leader_velocity=vel0,
        duration=duration,
        navigation=_navigation(data.get("navigation"), source),
        source=source,
    )


_NAV_REQUIRED = ("start", "goal", "radius", "min_radius", "speed", "robot_radius")


def _navigation(table, source: str) -> dict | None:
    """Validated ``[navigation]`` options; the map is resolved to a file path or shapes."""
    if table is None:
        return None
    missing = [k for k in _NAV_REQUIRED if k not in table]
    if missing:
        raise ScenarioError(
            f"missing required key (needs {', '.join(_NAV_REQUIRED)})",
            source=source,
            key=f"navigation.{missing[0]}",
        )
    nav = dict(table)
    for key in ("start", "goal"):
        try:
            nav[key] = _parse_complex(nav[key], f"navigation.{key}")
        except InputError as err:
            raise ScenarioError(str(err), source=source, key=f"navigation.{key}") from None
    for key in ("radius", "min_radius", "speed", "resolution", "width", "height"):
        if key in nav and not (np.isfinite(nav[key]) and nav[key] > 0):
            raise ScenarioError("must be positive", source=source, key=f"navigation.{key}")
    if not nav["robot_radius"] >= 0:
        raise ScenarioError("must be >= 0", source=source, key="navigation.robot_radius")
    if "map" in nav:
        if "rectangles" in nav or "width" in nav:
            raise ScenarioError(
                "give map or width/height/rectangles, not both", source=source, key="navigation.map"
            )
        base = Path(source).parent if Path(source).exists() else Path(".")
        nav["map"] = str(base / nav["map"])
    else:
        if "width" not in nav or "height" not in nav:
            raise ScenarioError(
                "give map (an ASCII file) or width and height",
                source=source,
                key="navigation.width",
            )
        rects = nav.get("rectangles", [])
        if not all(isinstance(r, list) and len(r) == 4 for r in rects):
            raise ScenarioError(
                "every rectangle is [x0, y0, x1, y1]", source=source, key="navigation.rectangles"
            )
        nav["rectangles"] = [tuple(float(v) for v in r) for r in rects]
    return nav


def _toml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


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
    return "\n".join(lines) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)
