"""Bad-input campaign: mutated copies of the ``paper-six`` scenario never crash lapform.

Each example deletes keys, swaps values for ones of another type (strings, booleans,
nested arrays, NaN and infinities, huge and negative numbers, inline tables) and adds
unknown keys, then reads the document. A scenario either loads, and then survives a
write-read round trip unchanged, or fails with one :class:`~lapform.ScenarioError` that
starts with the file and the key. A few documents go through ``lapform check``, which
must exit 0, 1 or 2 without a traceback.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lapform import InputError, ScenarioError, load_scenario
from lapform.cli import main
from lapform.scenario import scenario_to_toml

PAPER_SIX = tomllib.loads(
    resources.files("lapform").joinpath("data", "paper-six.toml").read_text(encoding="utf-8")
)
# the full check navigates for 15 s; without the map it takes about a second
PAPER_SIX_NO_MAP = {k: v for k, v in PAPER_SIX.items() if k != "navigation"}

_BARE = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


# ----------------------------------------------------------------- a small TOML writer


def toml_key(key: str) -> str:
    return key if key and set(key) <= _BARE else toml_string(key)


def toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\' or ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise AssertionError(type(value))


def to_toml(doc: dict) -> str:
    """Top-level values first, then one ``[table]`` per dict (nested dicts inline)."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for key, table in doc.items():
        if isinstance(table, dict):
            lines += ["", f"[{toml_key(key)}]"]
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- mutations

weird_values = st.one_of(
    st.text(alphabet='ab0-+.j "\\#\n\t\x00\x7f', max_size=6),
    st.booleans(),
    st.sampled_from([-1, 0, 1, 2, 3, 10**9, 10**18, 10**30, -(10**30), 10**400]),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.5, 0.0, 0.7, 1.9, 1e-300, 1e300]),
    st.just([]),
    st.just([[0, 1], [2, 3]]),
    st.just(["a", "b"]),
    st.just([True, False]),
    st.just({"x": 1}),
)
extra_keys = st.sampled_from(["colour", "Name", "x y", "seed2", "points ", "é"])


def paths(node, prefix=(), depth=3):
    """Every key and list index of a document, down to ``depth`` levels."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        here = (*prefix, key)
        out.append(here)
        if depth > 1 and isinstance(value, (dict, list)) and value:
            out += paths(value, here, depth - 1)
    return out


def parent_of(doc, path):
    node = doc
    for key in path[:-1]:
        node = node[key]
    return node


@st.composite
def mutated(draw, base):
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["replace", "delete", "replace", "add"]))
        if kind == "add":
            tables = [None] + [k for k, v in doc.items() if isinstance(v, dict)]
            where = draw(st.sampled_from(tables))
            target = doc if where is None else doc[where]
            target[draw(extra_keys)] = copy.deepcopy(draw(weird_values))
            continue
        every = paths(doc)
        if not every:
            continue
        # an index rather than sampled_from, which leans on the first path ("name")
        path = every[draw(st.integers(0, len(every) - 1))]
        parent = parent_of(doc, path)
        if kind == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = copy.deepcopy(draw(weird_values))
    return doc


extreme_numbers = st.sampled_from(
    [0, -1, 2, 10**30, 10**400, -(10**30), 0.0, -0.5, 1e-300, 1e300, -1e300, 1e-12, 1e12]
)


@st.composite
def extreme(draw, base):
    """One to three numbers of the document replaced by extreme (but finite) numbers."""
    doc = copy.deepcopy(base)
    numeric = [
        p
        for p in paths(doc, depth=4)
        if isinstance(parent_of(doc, p)[p[-1]], (int, float, str)) and p[0] != "name"
    ]
    for _ in range(draw(st.integers(1, 3))):
        path = numeric[draw(st.integers(0, len(numeric) - 1))]
        parent_of(doc, path)[path[-1]] = draw(extreme_numbers)
    return doc


# ------------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def same_scenario(a, b) -> bool:
    def eq(x, y):
        if x is None or y is None:
            return x is y
        return np.array_equal(np.asarray(x), np.asarray(y))

    return (
        a.name == b.name
        and a.description == b.description
        and a.leaders == b.leaders
        and eq(a.formation.points, b.formation.points)
        and sorted(a.position_graph.pairs()) == sorted(b.position_graph.pairs())
        and sorted(a.velocity_graph.pairs()) == sorted(b.velocity_graph.pairs())
        and eq(a.position_laplacian, b.position_laplacian)
        and eq(a.velocity_laplacian, b.velocity_laplacian)
        and eq(a.gains, b.gains)
        and eq(a.initial_positions, b.initial_positions)
        and eq(a.initial_velocities, b.initial_velocities)
        and a.weight_options == b.weight_options
        and a.gain_options == b.gain_options
        and a.leader_velocity == b.leader_velocity
        and a.duration == b.duration
        and a.navigation == b.navigation
    )


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(doc=st.one_of(mutated(PAPER_SIX), extreme(PAPER_SIX)))
def test_load_scenario_accepts_or_names_the_key(folder, doc):
    path = folder / "mutant.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    try:
        scenario = load_scenario(path)
    except ScenarioError as err:
        message = str(err)
        assert message.startswith(f"{path}: ")
        if err.key is not None:
            rest = message.removeprefix(f"{path}: [{err.key}] ")
            assert rest != message, message
            # file and key are named once, up front (not again as "file: [key] key: ...")
            assert not rest.startswith(err.key) and f"{err.key}: " not in rest, message
        assert message.count(str(path)) == 1, message
        assert "\n" not in message.strip() or "not valid TOML" in message
        return
    # a document that loads is a valid scenario: written back, it reads the same
    again = folder / "again.toml"
    again.write_text(scenario_to_toml(scenario), encoding="utf-8")
    assert same_scenario(load_scenario(again), scenario)
    assert all(isinstance(v, int) and not isinstance(v, bool) for v in scenario.leaders)
    assert scenario.n >= 3


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(doc=st.one_of(mutated(PAPER_SIX_NO_MAP), extreme(PAPER_SIX_NO_MAP)))
def test_check_command_exits_cleanly(folder, doc):
    path = folder / "mutant-check.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["check", str(path), "--no-exact"])
    assert code in (0, 1, 2)
    assert "Traceback" not in err.getvalue()
    if code == 2:
        # bad input is one line on stderr, naming the file
        lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("lapform: error:")]
        assert len(lines) == 1 and str(path) in lines[0]
        with pytest.raises(InputError):
            load_scenario(path)
