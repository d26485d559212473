"""Bad-input campaign for the deploy, safety and certificate paths.

The contract: for hostile but well-typed-looking input (shapes that disagree, NaN and
infinities, huge numbers, zero or negative periods, strings where numbers belong,
mutated or truncated files) the public API either returns its documented result or
raises :class:`~lapform.InputError` (a :class:`~lapform.LapformError`), never a bare
``ValueError``, ``TypeError``, ``KeyError``, ``IndexError``, ``ZeroDivisionError``,
``MemoryError``, ``OverflowError``, ``UnicodeDecodeError`` or ``OSError``, and never
hangs. Four paths are fuzzed:

1. :class:`~lapform.SafetyFilter`: its constructor and :meth:`~lapform.SafetyFilter.filter`.
2. :class:`~lapform.Controller` on ``paper-six``: constructor, ``robot=``, :meth:`step`
   in every position layout, and :meth:`run`, whose huge durations are refused at once.
3. :meth:`Controller.load` of a saved folder whose files are then mutated.
4. :func:`lapform.recheck` of a whole exact certificate (as ``lapform certify paper-six
   --exact -o cert.json`` writes it) with one field changed, naively and with the digests
   forged, and the ``lapform recheck FILE`` command on corrupted bytes.

Every example is derandomized (CI draws the same ones on every run) and small: the file
runs in about 30 s on two busy cores, the designed system and the certificate are built
once per module. Time is bounded by the inputs (runs of at most 0.5 s at a sample period
of at least 5 ms, or refused) and by :func:`bounded`, which fails a call that runs for
more than :data:`HANG_SECONDS`. ``--hypothesis-show-statistics`` shows how the examples
end (refused where, filter statuses, layouts stepped, files loaded, recheck verdicts).

Every defect this campaign found is fixed; each keeps its minimal reproducer, under its
number (``D2`` ...), in :func:`test_fixed_defect_stays_fixed`, and the strategies draw
its class again.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import shutil
import signal
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

import lapform
from lapform import Controller, InputError, LapformError, Robot, SafetyFilter, Unicycle
from lapform.cli import main
from lapform.robot import ROBOT_KEYS

NAN, INF = math.nan, math.inf
#: A call that runs longer than this is a hang (every call here takes milliseconds).
HANG_SECONDS = 30.0
#: A refused run must be refused within this (it takes microseconds) ...
REFUSE_SECONDS = 2.0
#: ... and before allocating its record: the refusal may trace at most this many bytes.
REFUSE_BYTES = 16 * 2**20
#: The safety filter's and the controller's speed limits hold to this relative slack.
SPEED_SLACK = 1 + 1e-6
STATUSES = {"inactive", "solved", "stopped"}
#: Huge but finite coordinates: squared differences of up to 1e150 stay finite; beyond
#: that (to 1e308) lengths are refused as InputError (D3, D6).
HUGE = 1e150

FUZZ = settings(
    max_examples=50,
    deadline=None,
    derandomize=True,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
    ],
)


class Hang(BaseException):
    """A call ran past :data:`HANG_SECONDS` (a BaseException: ``except Exception`` in the
    library cannot swallow it)."""


@contextlib.contextmanager
def bounded(seconds: float = HANG_SECONDS):
    """Fail the enclosed call with :class:`Hang` if it runs longer than ``seconds``
    (SIGALRM; a no-op where there is none or off the main thread)."""
    armed = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()

    def fire(signum, frame):
        raise Hang(f"the call ran longer than {seconds:g} s")

    if armed:
        old = signal.signal(signal.SIGALRM, fire)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        with np.errstate(all="ignore"):  # hostile numbers overflow on purpose
            yield
    finally:
        if armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)


def outcome(what: str) -> None:
    """Count an outcome in hypothesis' statistics (``--hypothesis-show-statistics``)."""
    if currently_in_test_context():
        event(what)


def refused(err: LapformError, where: str = "") -> None:
    """A deliberate refusal: a LapformError with a message."""
    assert isinstance(err, LapformError)
    assert str(err).strip(), "an InputError needs a message"
    outcome(f"{where} refused ({type(err).__name__})")


# ------------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def paper():
    """paper-six and its designed system, built once (design takes a second or two)."""
    s = lapform.load_scenario("paper-six")
    return s, lapform.design(s)


@pytest.fixture(scope="module")
def system(paper):
    """``lapform.design(lapform.load_scenario("paper-six"))``."""
    return paper[1]


@pytest.fixture(scope="module")
def spread(paper):
    """paper-six's initial positions scaled so every pair is at least 0.9 m apart."""
    return 3 * paper[0].initial_positions


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder for the module's files (hypothesis examples share it)."""
    return tmp_path_factory.mktemp("fuzz-deploy")


# ------------------------------------------------------------------ shared values

#: Numbers every numeric parameter is tried with (positive, tiny, huge, non-finite).
HOSTILE = [0, 0.0, -0.0, -1, -1e-3, 1e-300, 5e-324, 1e-12, 1e12, HUGE, 1e308, 10**400]
HOSTILE += [NAN, INF, -INF]
#: Values of the wrong type for a number.
NOT_NUMBERS = [True, False, "0.5", "", b"1", [0.5], (1, 2), {"x": 1}, 1j, object()]


def number(good, *, hostile=HOSTILE):
    """(plausible values, hostile ones): a number parameter for :func:`options`."""
    return (
        st.sampled_from(good),
        st.one_of(st.sampled_from(hostile), st.sampled_from(NOT_NUMBERS)),
    )


def choice(good, bad):
    """(plausible values, hostile ones) of any kind, for :func:`options`."""
    return st.sampled_from(good), st.sampled_from(bad)


@st.composite
def options(draw, spec: dict, required=()):
    """Keyword arguments from ``spec`` = {name: (plausible, hostile)}: the ``required``
    ones and about a third of the others; in two examples of three up to two of them are
    hostile, so each refusal is met on its own as well as in company."""
    keys = [k for k in spec if k in required or draw(st.integers(0, 2)) == 0]
    bad = set()
    if keys and draw(st.integers(0, 2)):
        bad = draw(st.sets(st.sampled_from(keys), max_size=2))
    return {k: draw(spec[k][1] if k in bad else spec[k][0]) for k in keys}


def mostly(spec):
    """A value of ``spec`` = (plausible, hostile): plausible three times in four."""
    good, bad = spec
    return st.one_of(good, good, good, bad)


@st.composite
def spoiled(draw, good: list, hostile):
    """``good`` with one entry (when it has one) drawn from ``hostile``."""
    out = list(good)
    if out:
        out[draw(st.integers(0, len(out) - 1))] = draw(hostile)
    return out


# ============================================================ 1. the safety filter

FILTER_OPTIONS = {
    "safety_distance": number([0.1, 0.3, 0.5, 1.0]),
    "max_speed": number([0.2, 1.0, 3.0]),
    "gamma": number([0.05, 0.3, 1.0], hostile=[*HOSTILE, 1.5]),
    "sensing_radius": number([0.5, 1.0, 5.0]),
    "wall_distance": number([0.05, 0.25]),
    "walls_per_robot": number([1, 4, 8], hostile=[0, -1, 1.0, 10**30, "8", None]),
    "max_acceleration": number([0.5, 2.0, 20.0]),
    "arena": choice(
        [(-10, -10, 10, 10), (-1, -1, 1, 1), [0, 0, 5, 5], (-1e308, -1e308, 1e308, 1e308)],
        [
            (0, 0, 0, 0),
            (5, 5, -5, -5),
            (0, 0, 1),
            (0, 0, 1, 1, 2),
            (0, 0, NAN, 1),
            (0, 0, INF, 1),
            "abcd",
            5,
            {"x": 1},
            [[0], 0, 1, 1],
            (True, 0, 1, 1),
        ],
    ),
    "solver": choice(["proxqp", "osqp", "clarabel"], ["OSQP", "", None, 1]),
}
#: Robots in a 3 m box: some pairs inside the safety distance, some near it, some apart.
coordinates = st.floats(-1.5, 1.5)
bad_coordinates = st.sampled_from(
    [1e-300, HUGE, -HUGE, 1e154, -1e308, NAN, INF, -INF, complex(NAN, 0)]
)
bad_velocities = st.sampled_from([1e-300, HUGE, 1e308, -1e308, NAN, INF, complex(0, -INF)])


def points(n: int):
    """n complex points in the box of :data:`coordinates`."""
    return st.lists(st.builds(complex, coordinates, coordinates), min_size=n, max_size=n)


@st.composite
def layout(draw, values: list, hostile: bool):
    """``values`` (complex) in one of the layouts the filter accepts or, when
    ``hostile``, a wrong shape, type or length."""
    n = len(values)
    if not hostile:
        how = draw(st.sampled_from(["complex", "complex", "rows", "list", "pairs", "text"]))
        if how == "complex":
            return np.array(values, dtype=complex)
        if how == "rows":
            return np.array([[v.real, v.imag] for v in values]).reshape(n, 2)
        if how == "list":
            return values
        if how == "pairs":
            return [[v.real, v.imag] for v in values]
        return [str(v) for v in values]
    return draw(
        st.sampled_from(
            [
                np.zeros((n, 3)),
                np.zeros((2, n + 3)),
                np.zeros((n, 2, 2)),
                np.array(["a"] * n),
                np.ones(n, dtype=bool),
                [*values, 0j],
                values[:-1],
                ["x"] * n,
                [True] * n,
                [[0, 1, 2]] * n,
                None,
                3.0,
                "0,1",
            ]
        )
    )


bad_headings = st.sampled_from(
    [
        [1e308] * 3,
        [NAN] * 3,
        [INF] * 3,
        [1j] * 3,
        np.array([1j, 0, 0]),
        np.zeros((3, 1)),
        np.zeros(3),
        0.5,
        [],
        None,
        ["a"] * 3,
        {},
        [[1], [1, 2], 1],
    ]
)
sideways_of = st.sampled_from([-0.1, 1.5, NAN, INF, "0.5", None, True, 1e308])
#: The arguments of SafetyFilter.filter one of which an example may make hostile
#: ("... values": one non-finite or huge entry; else a wrong layout or value).
FILTER_ARGUMENTS = ("position values", "nominal values", "positions", "nominal", "dt")
FILTER_ARGUMENTS += ("headings", "sideways", "previous")


@settings(FUZZ, max_examples=150)
@given(st.data())
def test_safety_filter_returns_a_safe_command_or_refuses(data):
    """SafetyFilter(...) and .filter(...) either refuse with InputError or return a
    command that is finite, within the speed limit, with a known status; a stopped step
    says why."""
    kw = data.draw(options(FILTER_OPTIONS, ("safety_distance", "max_speed")), label="filter")
    try:
        with bounded():
            fil = SafetyFilter(**kw)
    except LapformError as err:
        refused(err, "SafetyFilter()")
        return
    n = data.draw(st.integers(0, 5), label="n")
    # one argument hostile (or none, three examples in eleven)
    bad = data.draw(st.sampled_from([None] * 3 + list(FILTER_ARGUMENTS)), label="hostile")
    p = data.draw(points(n), label="p")
    if bad == "position values":
        p = data.draw(spoiled(p, bad_coordinates), label="bad p")
    positions = data.draw(layout(p, bad == "positions"), label="positions")
    if data.draw(st.booleans()):
        u0 = [-z / 0.5 for z in p]  # every robot to the origin in 0.5 s: barriers bind
    else:
        u0 = data.draw(points(n), label="u0")
    if bad == "nominal values":
        u0 = data.draw(spoiled(u0, bad_velocities), label="bad u0")
    nominal = data.draw(layout(u0, bad == "nominal"), label="nominal")
    dt = data.draw(st.sampled_from([0.01, 0.05, 0.1, 0.5]), label="dt")
    if bad == "dt":
        dt = data.draw(st.sampled_from(HOSTILE + NOT_NUMBERS), label="bad dt")
    call = {"dt": dt}
    if bad in ("headings", "sideways") or data.draw(st.booleans()):
        th = data.draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n), label="headings")
        call["headings"] = data.draw(bad_headings) if bad == "headings" else th
        call["sideways"] = data.draw(sideways_of if bad == "sideways" else st.floats(0, 1))
    if bad == "previous" or data.draw(st.booleans()):
        kind = "hostile" if bad == "previous" else data.draw(st.sampled_from(["within", "faster"]))
        if kind == "within":
            share = data.draw(st.floats(0, 1))
            call["previous"] = share * fil.max_speed * np.exp(1j * np.arange(n))
        elif kind == "faster":
            call["previous"] = 3 * fil.max_speed * np.ones(n)
        elif kind == "hostile":
            prev = data.draw(spoiled(data.draw(points(n)), bad_velocities), label="previous")
            call["previous"] = data.draw(layout(prev, data.draw(st.booleans())))
    try:
        with bounded():
            u, info = fil.filter(positions, nominal, **call)
    except LapformError as err:
        refused(err, "filter()")
        return
    assert isinstance(u, np.ndarray) and u.shape == (n,) and np.iscomplexobj(u)
    assert np.all(np.isfinite(u)), u
    assert np.all(np.abs(u) <= fil.max_speed * SPEED_SLACK), (np.abs(u).max(), fil.max_speed)
    assert info.status in STATUSES
    assert isinstance(info.constraints, int) and info.constraints >= 0
    assert info.change >= 0 and not math.isnan(info.change)
    assert info.active == (info.status != "inactive")
    if info.status == "stopped":
        assert info.message.strip(), "a stopped step must say why"
    outcome(f"filter() {info.status}")


# ============================================================= 2. the controller

#: Sample periods: at least 5 ms (a 0.5 s run is then at most 100 steps) up to just
#: below paper-six's largest stable one (0.02295 s), or extreme enough to be refused.
PERIODS = [0.005, 0.01, 0.02, 0.0229]
HOSTILE_PERIODS = [0, -0.01, 0.023, 0.05, 1.0, 1e-300, 5e-324, 1e308, 10**400, NAN, INF]
HOSTILE_PERIODS += NOT_NUMBERS
SPEEDS = [0.2, 0.5, 1.0, 2.0]

ROBOT_OPTIONS = {
    "sample_period": choice(PERIODS, HOSTILE_PERIODS),
    "max_speed": number(SPEEDS),
    "delay": number([0.0, 0.01, 0.02, 0.05], hostile=[*HOSTILE, 1000.0]),
    "kinematics": choice(["point", "unicycle", None], ["Point", "", 1, ["point"]]),
    "lookahead": number([0.05, 0.1, 0.3], hostile=[*HOSTILE, 1e4]),
    "radius": number([0.02, 0.05, 0.1]),
    "clearance": number([0.0, 0.01, 0.05]),
    "max_acceleration": number([0.5, 2.0, 10.0]),
    "max_turn_rate": number([5.0, 20.0]),
    "max_angular_acceleration": number([5.0, 50.0]),
    "point_speed": number([0.1, 0.3], hostile=[*HOSTILE, 1e6]),
    "arena": choice(
        [(-20, -20, 20, 20), [-50, -50, 50, 50]],
        [(0, 0, 0.1, 0.1), (0, 0, 1), "box", 5, (0, 0, NAN, 1), {"x": 1}],
    ),
    "position_noise": number([0.0, 0.005, 0.02]),
}


@st.composite
def robot_fields(draw):
    """A table of Robot fields, each plausible, hostile or of the wrong type; now and
    then with an unknown key or without a required one."""
    table = draw(options(ROBOT_OPTIONS, ("sample_period", "max_speed")))
    if draw(st.integers(0, 9)) == 0:
        table[draw(st.sampled_from(["colour", "Max_speed", "x y"]))] = 1.0
    if draw(st.integers(0, 9)) == 0:
        del table[draw(st.sampled_from(["sample_period", "max_speed"]))]
    return table


unicycles = (
    st.tuples(
        st.sampled_from([0.1, 0.3]), st.sampled_from([None, 5.0]), st.sampled_from([None, 20.0])
    ),
    st.one_of(
        st.tuples(
            st.sampled_from([0, -1, 1e4, NAN, INF, 1e-300, "0.1", None]),
            st.sampled_from([None, 5.0, 0.1]),
            st.sampled_from([None, 20.0, 0.5]),
        ),
        st.tuples(st.just(0.1), st.sampled_from([0, -1, NAN, "1"]), st.just(None)),
        st.sampled_from(["unicycle", 0.1, {"lookahead": 0.1}]),
    ),
)
CONTROLLER_OPTIONS = {
    "dt": choice(PERIODS, HOSTILE_PERIODS),
    "max_speed": number(SPEEDS),
    "leader_gain": number([1.0, 5.0, 20.0], hostile=[*HOSTILE, 50.0, 1000.0]),
    "saturation": choice(["auto", "robot", "team"], ["Team", None, 1, ""]),
    "governor": choice([True, False], [1, "yes", None]),
    "leader_velocity": choice(
        [0j, 0.1 + 0.05j, [0.1, 0.05], (0.1, 0.2j)],
        [1e308, NAN, "x", [1, 2, 3], {}, (INF, 0), ([0, 1], [0.1])],
    ),
    "unicycle": unicycles,
    "safety": choice([0.1, 0.2, False, None], [*HOSTILE, True, "0.2", [0.2]]),
}


@st.composite
def controller_kwargs(draw):
    """Controller keyword arguments: a robot (a Robot or a table of its fields, now and
    then with a dt too) or a sample period, and the other options, each possibly
    hostile."""
    if draw(st.booleans()):
        kw = draw(options({k: v for k, v in CONTROLLER_OPTIONS.items() if k != "dt"}))
        fields = draw(robot_fields())
        # Robot(**fields) needs exactly its keywords; a table goes through from_dict
        known = set(fields) <= set(ROBOT_KEYS) and {"sample_period", "max_speed"} <= set(fields)
        kw["robot"] = ("Robot", fields) if known and draw(st.booleans()) else fields
        if draw(st.integers(0, 4)) == 0:
            kw["dt"] = draw(mostly(CONTROLLER_OPTIONS["dt"]))
        return kw
    return draw(options(CONTROLLER_OPTIONS, ("dt",)))


def build(system, kw: dict) -> Controller:
    """Controller(system, **kw), with a ("Robot", fields) or ("Unicycle", ...) built first
    (their own refusals are InputErrors too)."""
    kw = dict(kw)
    if isinstance(kw.get("robot"), tuple):
        kw["robot"] = Robot(**kw["robot"][1])
    if isinstance(kw.get("unicycle"), tuple):
        look, vmax, turn = kw["unicycle"]
        kw["unicycle"] = Unicycle(look, max_speed=vmax, max_turn_rate=turn)
    return Controller(system, **kw)


@st.composite
def team_positions(draw, base: np.ndarray, unicycle: bool):
    """(positions, headings=, layout) in one of step's layouts, or with one entry
    hostile, or of a hostile shape or type; headings= given, wrong or left out."""
    n = base.size
    p = base + draw(st.sampled_from([0.0, 0.01, -0.02j]))
    theta = np.array(draw(st.lists(st.floats(-4, 4), min_size=n, max_size=n)))
    kind = draw(st.sampled_from(["good", "good", "good", "bad value", "bad shape"]))
    if kind == "bad value":
        k = draw(st.integers(0, n - 1))
        if draw(st.booleans()):
            p = p.copy()
            p[k] = draw(
                st.sampled_from([NAN, INF, complex(HUGE, 0), complex(-HUGE, HUGE), 1e308, -1e200j])
            )
        else:
            theta = theta.copy()
            theta[k] = draw(st.sampled_from([NAN, INF, 1e308, -1e-300]))
    layout = draw(st.sampled_from(["complex", "rows", "columns", "poses", "pose rows"]))
    if layout == "complex":
        pos = p
    elif layout == "rows":
        pos = np.column_stack([p.real, p.imag])
    elif layout == "columns":
        pos = np.vstack([p.real, p.imag])
    elif layout == "poses":
        pos = np.vstack([p.real, p.imag, theta])
    else:
        pos = np.column_stack([p.real, p.imag, theta])
    if kind == "bad shape":
        layout = "complex"  # the layout of the two lists of numbers below that step reads
        pos = draw(
            st.sampled_from(
                [
                    p[:-1],
                    np.append(p, 0j),
                    np.zeros((n, 4)),
                    np.zeros((4, n)),
                    np.zeros((n, 3), dtype=complex),
                    np.zeros((2, n, 1)),
                    np.array(["a"] * n),
                    np.ones((n, 2), dtype=bool),
                    ["1+1j"] * (n - 1) + ["x"],
                    [str(z) for z in p],
                    [[z.real, z.imag] for z in p],
                    [[z.real, z.imag, 0.0] for z in p],
                    None,
                    1.5,
                    "0, 1",
                    np.array([list(p.real), list(p.imag), ["a"] * n], dtype=object),
                ]
            )
        )
    headings = None
    if draw(st.integers(0, 2)) == 0 or (unicycle and layout in ("complex", "rows", "columns")):
        headings = draw(
            st.one_of(
                st.just(theta),
                st.just(list(theta)),
                st.sampled_from(
                    [
                        np.zeros(n - 1),
                        np.zeros((n, 1)),
                        np.full(n, NAN),
                        np.full(n, 1e308),
                        theta + 1j,
                        ["a"] * n,
                        {},
                        None,
                        [[1], [1, 2]] + [1] * (n - 2),
                    ]
                ),
            )
        )
    return pos, headings, layout


def check_commands(ctl: Controller, out, layout: str, n: int) -> None:
    """step's documented result: the layout of the positions, finite, within limits."""
    if ctl.unicycle is not None:
        vw = np.asarray(out, dtype=float)
        assert vw.shape == ((n, 2) if layout == "pose rows" else (2, n)), vw.shape
        v, w = (vw[:, 0], vw[:, 1]) if layout == "pose rows" else (vw[0], vw[1])
        assert np.all(np.isfinite(v)) and np.all(np.isfinite(w)), vw
        if ctl.unicycle.max_speed is not None:
            assert np.all(np.abs(v) <= ctl.unicycle.max_speed * SPEED_SLACK)
        if ctl.unicycle.max_turn_rate is not None:
            assert np.all(np.abs(w) <= ctl.unicycle.max_turn_rate * SPEED_SLACK)
        u = ctl.last["commands"]
    else:
        if layout in ("rows", "pose rows"):
            assert out.shape == (n, 2) and not np.iscomplexobj(out)
            u = out[:, 0] + 1j * out[:, 1]
        elif layout in ("columns", "poses"):
            assert out.shape == (2, n) and not np.iscomplexobj(out)
            u = out[0] + 1j * out[1]
        else:
            assert out.shape == (n,) and np.iscomplexobj(out)
            u = out
    assert np.all(np.isfinite(u)), u
    if ctl.max_speed is not None:
        assert np.all(np.abs(u) <= ctl.max_speed * SPEED_SLACK), (np.abs(u).max(), ctl.max_speed)
    info = ctl.last["safety"]
    if info is not None:
        assert info.status in STATUSES
        assert info.status != "stopped" or info.message.strip()


@settings(FUZZ, max_examples=70)
@given(st.data())
def test_controller_steps_or_refuses(system, spread, data):
    """Controller(system, ...) with hostile options and robots refuses with InputError
    or steps: from every accepted position layout it returns commands in that layout,
    finite and within the speed limits; hostile positions and headings are InputErrors."""
    kw = data.draw(controller_kwargs(), label="controller")
    try:
        with bounded():
            ctl = build(system, kw)
    except LapformError as err:
        refused(err, "Controller()")
        return
    n = system.n
    for _ in range(data.draw(st.integers(2, 5), label="steps")):
        pos, headings, layout = data.draw(
            team_positions(spread, ctl.unicycle is not None), label="step"
        )
        lv = data.draw(st.sampled_from([None, None, 0.05j, [0.1, 0.1], NAN, "x"]), label="V")
        try:
            with bounded():
                out = ctl.step(pos, headings=headings, leader_velocity=lv)
        except LapformError as err:
            refused(err, "step()")
            continue
        check_commands(ctl, out, layout, n)
        outcome(f"step() {'unicycle' if ctl.unicycle else 'point'} {layout}")


#: Durations a run must refuse at once, before allocating its record.
HUGE_DURATIONS = [1e300, 1e15, 1e9, 10**400]
#: Controllers that run (half the run examples; the other half is controller_kwargs).
RUNNABLE = [
    {"dt": 0.01, "max_speed": 1.0},
    {"dt": 0.005, "max_speed": 0.5, "safety": 0.2, "saturation": "robot"},
    {"dt": 0.02, "unicycle": (0.1, None, 20.0), "max_speed": 1.0},
    {"robot": {"sample_period": 0.01, "max_speed": 1.0, "max_acceleration": 2.0}},
    {"robot": ("Robot", {"sample_period": 0.02, "max_speed": 0.5, "lookahead": 0.1})},
    {"robot": {"sample_period": 0.01, "max_speed": 1.0, "delay": 0.025, "arena": [-9, -9, 9, 9]}},
]


@settings(FUZZ, max_examples=40)
@given(st.data())
def test_controller_run_is_short_or_refused_at_once(system, spread, data):
    """Controller.run(...) of at most 0.5 s (duration, cap and settle together) returns
    a finite run within the speed limit;
    huge durations, settles or caps are refused quickly, before their record is
    allocated; hostile durations are InputErrors."""
    kw = data.draw(st.one_of(st.sampled_from(RUNNABLE), controller_kwargs()), label="controller")
    try:
        with bounded():
            ctl = build(system, kw)
    except LapformError as err:
        refused(err, "Controller()")
        return
    headings = np.zeros(system.n) if ctl.unicycle is not None else None
    run_kw = {
        "duration": data.draw(
            st.one_of(
                st.sampled_from([0.02, 0.05, 0.1]),
                st.sampled_from([0.02, 0.05, 0.1]),
                st.sampled_from(HUGE_DURATIONS),
                st.sampled_from([0, -1, NAN, INF, "1", None]),
            ),
            label="duration",
        )
    }
    extra = data.draw(st.sampled_from(["none", "wait", "settle"]), label="extra")
    if extra == "wait":
        run_kw["wait_for_reference"] = True
        run_kw["max_duration"] = data.draw(
            st.sampled_from([None, 0.3, 0.5, *HUGE_DURATIONS, 0, NAN, "x"]), label="max_duration"
        )
    elif extra == "settle":
        run_kw["settle"] = data.draw(
            st.sampled_from([0.0, 0.1, 0.25, *HUGE_DURATIONS, -1, INF]), label="settle"
        )
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with bounded():
            result = ctl.run(spread, headings=headings, **run_kw)
    except LapformError as err:
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        refused(err, "run()")
        assert seconds < REFUSE_SECONDS, f"refused only after {seconds:.2f} s"
        assert peak < REFUSE_BYTES, f"refused after allocating {peak / 2**20:.0f} MiB"
        return
    finally:
        tracemalloc.stop()
    # what was run: the duration, or with wait_for_reference its cap, and the settle
    cap = run_kw["duration"]
    if extra == "wait":
        cap = 4 * cap if run_kw["max_duration"] is None else run_kw["max_duration"]
    cap += run_kw.get("settle", 0.0)
    assert cap <= 0.5 + 1e-9, f"a run of {cap:g} s was not refused"
    if extra == "wait" and result.reference_time[-1] < run_kw["duration"] * (1 - 1e-9):
        assert any(kind == "reference" for _, kind, _ in result.events)  # cut short: said
    steps = result.commands.shape[0]
    assert steps <= math.ceil(cap / ctl.dt) + 2, (steps, cap, ctl.dt)
    assert result.positions.shape == (steps + 1, system.n) == result.points.shape
    assert result.timepts.shape == (steps + 1,)
    assert np.all(np.isfinite(result.positions)) and np.all(np.isfinite(result.commands))
    if ctl.unicycle is None and ctl.max_speed is not None:
        assert np.all(np.abs(result.commands) <= ctl.max_speed * SPEED_SLACK)
    assert set(result.safety_status.tolist()) <= STATUSES | {"off"}
    outcome(f"run() {'ran' if steps else 'no step'}")


@pytest.mark.parametrize(
    "run_kw",
    [
        {"duration": 1e300},
        {"duration": 1e9},
        {"duration": 10**400},
        {"duration": 0.1, "settle": 1e12},
        {"duration": 0.1, "wait_for_reference": True, "max_duration": 1e12},
        {"duration": 1e12, "wait_for_reference": True},
    ],
    ids=["1e300", "1e9", "10**400", "settle", "max_duration", "wait"],
)
def test_huge_runs_are_refused_before_allocating(system, spread, run_kw):
    """Every way of asking for a huge run (duration, settle, the cap of
    wait_for_reference) is refused with InputError at once, before its record is
    allocated (the fuzz above meets these only now and then)."""
    ctl = Controller(system, dt=0.01, max_speed=1.0, safety=0.2)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(InputError, match=r"duration|settle"), bounded():
            ctl.run(spread, **run_kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < REFUSE_SECONDS
    assert peak < REFUSE_BYTES


# ========================================================= 3. controller folders


@pytest.fixture(scope="module")
def saved(system, scratch):
    """Two saved controller folders, as ``{kind: (folder, {file: document})}``: one of
    point robots from a Robot (its filter, acceleration limit and arena), one of
    unicycles with an explicit SafetyFilter and team saturation."""
    made = {
        "robot": Controller(
            system,
            robot=Robot(0.01, 1.0, max_acceleration=2.0, arena=(-30, -30, 30, 30)),
            leader_velocity=0.1 + 0.05j,
        ),
        "unicycle": Controller(
            system,
            dt=0.01,
            max_speed=0.5,
            unicycle=Unicycle(0.1, max_speed=1.0, max_turn_rate=10.0),
            safety=SafetyFilter(0.2, 0.5, gamma=0.5, sensing_radius=1.0, walls_per_robot=4),
            saturation="team",
            leader_velocity=(0.1, 0.05j),
        ),
    }
    out = {}
    for kind, ctl in made.items():
        folder = scratch / f"saved-{kind}"
        ctl.save(folder)
        docs = {p.name: json.loads(p.read_text(encoding="utf-8")) for p in folder.glob("*.json")}
        out[kind] = (folder, docs)
    return out


#: Values a field of a controller file is replaced with.
JSON_VALUES = st.one_of(
    st.sampled_from([None, True, False, 0, 1, -1, 7, 2**63, 10**30, 10**400]),
    st.sampled_from([0.0, -0.5, 0.7, 1.9, 1e-300, 1e308, NAN, INF, -INF]),
    st.sampled_from(["", "x", "0.01", "robot", "team", "auto", "lapform-controller/1", "é"]),
    st.sampled_from([[], [0, 1], [1, 0], [[0, 1]], [[1, 2, 3]], ["a", "b"], [None]]),
    st.sampled_from([{}, {"x": 1}, {"lookahead": 0.1}, [[0.1, 0.0], [0.1, 0.0]]]),
)
EXTRA_KEYS = st.sampled_from(["colour", "Dt", "robots2", "x y", "é"])
BAD_BYTES = [b"\xff", b"\xfe\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\x80abc", b"\x00"]


def json_paths(node, prefix=(), depth=4):
    """Every key and list index of a document, down to ``depth`` levels."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        here = (*prefix, key)
        out.append(here)
        if depth > 1 and isinstance(value, dict | list) and value:
            out += json_paths(value, here, depth - 1)
    return out


@st.composite
def grouped_path(draw, doc, field, depth: int = 4):
    """A path of ``doc``: a field first (``field(path)``, e.g. its top-level key), then a
    path inside it, so that a long list does not crowd out the scalar settings."""
    groups: dict = {}
    for p in json_paths(doc, depth=depth):
        groups.setdefault(field(p), []).append(p)
    names = sorted(groups, key=str)
    paths = groups[names[draw(st.integers(0, len(names) - 1))]]
    return paths[draw(st.integers(0, len(paths) - 1))]


def at(doc, path):
    """The value at ``path`` of a document."""
    for key in path:
        doc = doc[key]
    return doc


@st.composite
def folder_mutations(draw, saved):
    """(kind, {file: new bytes}, description): one file of a saved folder with one value
    replaced or deleted, a key added, or its bytes truncated or made non-UTF-8."""
    kind = draw(st.sampled_from(sorted(saved)))
    _, docs = saved[kind]
    names = sorted(docs)
    # team.json as often as all robot files together
    name = "team.json" if draw(st.booleans()) else draw(st.sampled_from(names))
    doc = copy.deepcopy(docs[name])
    text = json.dumps(doc, indent=1).encode()
    how = draw(st.sampled_from(["replace", "replace", "delete", "add", "bytes"]))
    if how == "bytes":
        cut = draw(st.integers(0, len(text) - 1))
        junk = draw(st.sampled_from(BAD_BYTES))
        new = draw(st.sampled_from([text[:cut], text[:cut] + junk + text[cut:], junk]))
        return kind, {name: new}, f"{name}: bytes ({len(new)})"
    if how == "add":
        tables = [p for p in json_paths(doc) if isinstance(at(doc, p), dict)]
        where = draw(st.sampled_from([(), *tables]))
        key, value = draw(EXTRA_KEYS), draw(JSON_VALUES)
        at(doc, where)[key] = value
        return kind, {name: json.dumps(doc).encode()}, f"{name}: add {(*where, key)} = {value!r}"
    path = draw(grouped_path(doc, lambda p: p[:1]))
    value = draw(JSON_VALUES) if how == "replace" else None
    parent = at(doc, path[:-1])
    if how == "delete":
        del parent[path[-1]]
    else:
        parent[path[-1]] = copy.deepcopy(value)
    return kind, {name: json.dumps(doc).encode()}, f"{name}: {how} {path} = {value!r}"


def resaved(ctl: Controller, folder: Path) -> dict:
    """``ctl`` saved into ``folder``, as ``{file: document}``."""
    ctl.save(folder)
    return {p.name: json.loads(p.read_text(encoding="utf-8")) for p in folder.glob("*.json")}


def same_value(key, got, want) -> bool:
    """Whether a re-saved value is what the file said (numbers by value; the documented
    normalisations: "auto" saturation resolved, one leader velocity for both, the
    stored max_sample_period to its check's tolerance)."""
    if key == "saturation" and want == "auto":
        return got in ("robot", "team")
    if key == "max_sample_period" and isinstance(want, int | float) and got is not None:
        return math.isclose(got, want, rel_tol=1e-6, abs_tol=1e-12)
    if key == "leader_velocity" and isinstance(want, list) and len(want) == 1:
        want = want * 2
    if isinstance(want, bool) or isinstance(got, bool):
        return type(got) is type(want) and got == want
    if isinstance(want, int | float) and isinstance(got, int | float):
        # numbers load as floats: an integer the file holds comes back as its float
        return got == want or (isinstance(want, int) and abs(want) < 1e308 and got == float(want))
    if isinstance(want, list) and isinstance(got, list):
        return len(got) == len(want) and all(
            same_value(None, g, w) for g, w in zip(got, want, strict=True)
        )
    if isinstance(want, dict) and isinstance(got, dict):
        return all(k not in want or same_value(k, got[k], want[k]) for k in got)
    return got == want


def by_neighbour(doc):
    """A robot file with its (neighbours, weights) lists as one sorted list of pairs
    (their order means nothing; the loader stores them in index order)."""
    if not isinstance(doc, dict):
        return doc
    out = dict(doc)
    for nb, w in (("neighbours", "weights"), ("velocity_neighbours", "velocity_weights")):
        a, b = out.get(nb), out.get(w)
        if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
            try:
                out[nb] = sorted(zip(a, b, strict=True), key=lambda pair: pair[0])
            except TypeError:  # not comparable: leave it as it is
                continue
            del out[w]
    return out


def differences(got: dict, mutated: dict, original: dict, where: str = "") -> list[str]:
    """Where a re-saved document differs from the mutated file: a key the file holds
    must have its value, a key the file lost must have the saved value (or have been
    null: null and absent mean the same); keys the format does not know are ignored."""
    out = []
    for key, value in got.items():
        here = f"{where}.{key}" if where else key
        if key in mutated:
            want = mutated[key]
            if isinstance(value, dict) and isinstance(want, dict):
                out += differences(value, want, original.get(key) or {}, here)
            elif not same_value(key, value, want):
                out.append(f"{here}: file says {want!r}, loaded {value!r}")
        elif original.get(key) is not None and not same_value(key, value, original[key]):
            out.append(f"{here}: deleted from the file, loaded {value!r} not {original[key]!r}")
    return out


@settings(FUZZ, max_examples=90)
@given(st.data())
def test_controller_load_is_faithful_or_names_the_file(saved, scratch, data):
    """Controller.load of a saved folder with one file mutated either raises InputError
    naming the folder (and the file, when its bytes are not JSON) or loads the controller
    the files describe: saved again, every value the files hold comes back."""
    kind, files, what = data.draw(folder_mutations(saved), label="mutation")
    folder0, docs = saved[kind]
    with tempfile.TemporaryDirectory(dir=scratch) as tmp:
        folder = Path(tmp) / "team"
        shutil.copytree(folder0, folder)
        for name, content in files.items():
            (folder / name).write_bytes(content)
        try:
            with bounded():
                ctl = Controller.load(folder)
        except LapformError as err:
            refused(err, "load()")
            message = str(err)
            # it names the file it is in: the mutated one, or team.json for what only
            # the whole team shows (weights against the formation, a stored limit)
            # (or a robot file that disagrees with an edited team.json, saying so)
            named = [f for f in docs if message.startswith(f"{folder / f}: ")]
            assert named, message
            assert set(files) & {*named, "team.json"} or "team.json" in message, message
            (name,) = files
            try:
                json.loads(files[name].decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError):
                assert str(folder / name) in message, message  # a broken file is named
            return
        again = resaved(ctl, Path(tmp) / "again")
    assert sorted(again) == sorted(docs), what
    problems = []
    for name in docs:
        mutated = json.loads(files[name]) if name in files else docs[name]
        got, want, saved_doc = (by_neighbour(d) for d in (again[name], mutated, docs[name]))
        problems += [f"{name}: {p}" for p in differences(got, want, saved_doc)]
    assert not problems, f"{what}: the loaded controller is not what the files say: {problems}"
    outcome("load() loaded")


def test_saved_folders_load_back_unchanged(saved, scratch):
    """The unmutated folders load to the controllers that wrote them (the baseline of the
    faithfulness check above)."""
    for kind, (folder, docs) in saved.items():
        again = resaved(Controller.load(folder), scratch / f"again-{kind}")
        assert again == docs


# ============================================================ 4. certificates

#: Fields recheck documents as not re-derived (python-control's floating-point
#: by-products: "the digest covers them, recheck does not recompute them").
NOT_REDERIVED = {
    ("seconds",),
    ("lyapunov", "min_eig_P"),
    ("lyapunov", "max_eig_AtP_PA"),
    ("lyapunov", "residual"),
    ("dcgain_error",),
}
#: Proof data rather than claims: any P that proves the claim is as good (a nudged
#: Lyapunov matrix may still prove it), and the precision recheck encloses the
#: eigenvalues at. Also gain_digits: a claim about the gains' decimals that stays true
#: for every other digit count paper-six's integer gains satisfy.
WITNESSES = {
    ("exact", "P_formation"),
    ("exact", "P_velocity"),
    ("exact", "delay", "precision"),
    ("exact", "gain_digits"),
}


@pytest.fixture(scope="module")
def certificate(system, scratch):
    """The whole exact certificate of paper-six as ``lapform certify paper-six --exact
    -o cert.json`` writes it: (its dict, the file)."""
    whole = lapform.certify(system, exact=True).to_dict()
    path = scratch / "cert.json"
    path.write_text(json.dumps(whole, indent=1), encoding="utf-8")
    assert lapform.recheck(path.read_text(encoding="utf-8")).ok
    return whole, path


def forge(doc: dict) -> dict:
    """Recompute both digests, as anyone editing a certificate can."""
    from lapform._certify import _digest, _whole_digest

    if isinstance(doc.get("exact"), dict):
        with contextlib.suppress(Exception):
            doc["exact"]["digest"] = _digest(doc["exact"])
    with contextlib.suppress(Exception):
        doc["digest"] = _whole_digest(doc)
    return doc


def canonical(value):
    """``value`` with integers as floats (so 0 and 0.0 are the same number)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return float(value) if abs(value) < 1e308 else ("int", value)
    if isinstance(value, dict):
        return {k: canonical(v) for k, v in value.items()}
    return [canonical(v) for v in value]


def _rational(text: str):
    from fractions import Fraction

    try:
        return Fraction(text)
    except (ValueError, ZeroDivisionError):
        return None


@st.composite
def nudges(draw, old):
    """A changed version of ``old`` far beyond any documented tolerance (1e-3 relative):
    a number scaled or shifted, a rational p/q likewise, a text edited, a flag flipped."""
    if isinstance(old, bool):
        return not old
    if old is None:
        return draw(st.sampled_from([0.5, "1/2", 0, True, []]))
    if isinstance(old, int | float):
        how = draw(st.sampled_from(["grow", "shrink", "negate", "shift"]))
        new = {"grow": old * 1.5 + 0.5, "shrink": old * 0.5 - 0.5, "negate": -old - 1}.get(
            how, old + 1
        )
        return int(new) if isinstance(old, int) and how in ("negate", "shift") else new
    if isinstance(old, list):  # one entry fewer, or the first repeated
        return draw(st.sampled_from([old[:-1], [*old, *old[:1]]]))
    if isinstance(old, dict):  # one key fewer
        return {k: v for k, v in list(old.items())[:-1]}
    q = _rational(old)
    if q is not None and draw(st.booleans()):
        from fractions import Fraction

        return str(draw(st.sampled_from([q * 3 / 2 + Fraction(1, 3), q / 2 - 1, -q - 1, q + 7])))
    at_ = draw(st.integers(0, max(len(old) - 1, 0)))
    edit = draw(st.sampled_from(["Y", " ", "0", "/", ""]))
    new = old[:at_] + edit + old[at_ + 1 :]
    return new if new != old else old + "Y"


@st.composite
def cert_mutations(draw, whole: dict):
    """(mutated certificate, changed path, op, old value): one field nudged, replaced by
    another JSON value or deleted, or a key added (its old value ``None``)."""
    doc = copy.deepcopy(whole)
    # a field first (a top-level one, or one of the exact part), then a path inside it:
    # the Lyapunov matrices' hundred entries would otherwise crowd out the figures
    path = draw(grouped_path(doc, lambda p: p[:2] if p[0] == "exact" and len(p) > 1 else p[:1], 6))
    parent, key = at(doc, path[:-1]), path[-1]
    old = copy.deepcopy(parent[key])
    op = draw(st.sampled_from(["nudge", "nudge", "nudge", "replace", "delete", "add"]))
    if op == "add":
        where = path[:-1] if isinstance(parent, dict) else ()
        name = draw(EXTRA_KEYS)
        at(doc, where)[name] = draw(JSON_VALUES)
        return doc, (*where, name), op, None
    if op == "delete":
        del parent[key]
    elif op == "replace":
        value = draw(JSON_VALUES)
        parent[key] = value
    else:
        parent[key] = draw(nudges(old))
    return doc, path, op, old


def _real_number(v) -> bool:
    """A JSON number (not a boolean)."""
    return isinstance(v, int | float) and not isinstance(v, bool)


def changes_a_claim(path: tuple, op: str, old, doc: dict, base: dict) -> bool:
    """Whether a forged change must fail recheck: the field is re-derived (not in
    NOT_REDERIVED or WITNESSES, not a digest the forgery rewrites) and its value
    changed. The transient bound may move within its documented range (K >= 1,
    0 < α <= the decay rate; null withdraws the bound, and a null entry is read as
    infinite, as for every figure)."""
    if canonical(doc) == canonical(base) or path[-1] == "digest":
        return False
    if any(path[: len(p)] == p for p in NOT_REDERIVED | WITNESSES):
        return False
    if op == "delete" and old is None:
        return False  # null and absent mean the same (delay.tau)
    if path[0] == "transient_bound":
        bound = doc.get("transient_bound")
        if bound is None and "transient_bound" in doc:
            return False  # no bound claimed
        if isinstance(bound, list) and len(bound) == 2:
            k_bound, alpha = (INF if v is None else v for v in bound)
            if _real_number(k_bound) and _real_number(alpha):
                return not (k_bound >= 1 and 0 < alpha <= base["decay_rate"] * (1 + 1e-3))
    return True


def check_recheck(text, *, must_fail: bool) -> None:
    """recheck(text) raises InputError naming "certificate: ", or returns a result
    (ok False with reasons when ``must_fail``)."""
    try:
        with bounded():
            result = lapform.recheck(text)
    except LapformError as err:
        refused(err, "recheck()")
        assert str(err).startswith("certificate: "), str(err)
        return
    if must_fail:
        assert not result.ok, "recheck accepted a changed stored claim or number"
    if not result.ok:
        assert result.problems and all(p.strip() for p in result.problems)
    outcome(f"recheck() ok={result.ok} (must fail: {must_fail})")


@settings(FUZZ, max_examples=50)
@given(st.data())
def test_recheck_catches_a_naive_edit(certificate, data):
    """One field of the certificate file changed, the digests left as issued: recheck
    raises InputError (malformed) or gives ok False, unless the text is unchanged."""
    whole, _ = certificate
    doc, *_ = data.draw(cert_mutations(whole), label="mutation")
    text = json.dumps(doc, indent=1)
    check_recheck(text, must_fail=json.dumps(doc) != json.dumps(whole))


@settings(FUZZ, max_examples=90)
@given(st.data())
def test_recheck_catches_a_forged_edit(certificate, data):
    """One field changed and both digests recomputed (anyone can): every re-derived
    claim and number is still compared with what recheck proves, so recheck raises
    InputError or gives ok False; only the documented exceptions (NOT_REDERIVED,
    WITNESSES, the transient bound's range) may recheck ok."""
    whole, _ = certificate
    doc, path, op, old = data.draw(cert_mutations(whole), label="mutation")
    forge(doc)
    check_recheck(json.dumps(doc, indent=1), must_fail=changes_a_claim(path, op, old, doc, whole))


@settings(FUZZ, max_examples=20)
@given(cut=st.integers(0, 10**6), junk=st.sampled_from(BAD_BYTES), how=st.integers(0, 2))
def test_recheck_command_on_corrupt_bytes(certificate, scratch, cut, junk, how):
    """``lapform recheck FILE`` of a truncated or non-UTF-8 certificate exits 2 with one
    error line naming the file (no traceback), or 0 when the cut left the JSON intact;
    recheck of the same bytes raises InputError."""
    _, path = certificate
    raw = path.read_bytes()
    cut %= len(raw)
    new = [raw[:cut], raw[:cut] + junk + raw[cut:], junk + raw][how]
    bad = scratch / "corrupt.json"
    bad.write_bytes(new)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), bounded():
        code = main(["recheck", str(bad)])
    assert "Traceback" not in err.getvalue()
    try:
        intact = json.loads(new.decode("utf-8")) == json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError):
        intact = False
    if intact:
        assert code == 0
        return
    assert code == 2, (code, err.getvalue())
    lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("lapform: error:")]
    assert len(lines) == 1 and str(bad) in lines[0], err.getvalue()
    with pytest.raises(InputError), bounded():
        lapform.recheck(new)


def test_recheck_takes_the_text_not_the_path(certificate):
    """recheck reads a certificate's JSON text; a path (as text or a Path) is refused
    with InputError, not opened (``lapform recheck FILE`` opens files)."""
    _, path = certificate
    for given_path in (str(path), path):
        with pytest.raises(InputError, match=r"^certificate: "):
            lapform.recheck(given_path)
    assert lapform.recheck(path.read_text(encoding="utf-8")).ok
    assert lapform.recheck(path.read_bytes()).ok


# ============================================ the defects found, kept fixed


def _saved_copy(saved, scratch, kind: str, name: str, edit) -> Path:
    """A fresh copy of a saved folder with ``edit(document)`` applied to one file."""
    folder0, docs = saved[kind]
    folder = Path(tempfile.mkdtemp(dir=scratch)) / "team"
    shutil.copytree(folder0, folder)
    doc = copy.deepcopy(docs[name])
    edit(doc)
    (folder / name).write_text(json.dumps(doc), encoding="utf-8")
    return folder


def _d5(**_):
    u, info = SafetyFilter(0.5, 1.0, max_acceleration=1.0).filter(
        [0, 0.55], [1, -1], dt=0.1, previous=[2, -2]
    )
    assert np.abs(u).max() <= 1.0 * SPEED_SLACK, (u, info.status)


def _d6(system, **_):
    with pytest.raises(InputError, match=r"beyond ±1e\+150"):
        Controller(system, dt=0.01, max_speed=1.0).step(np.full(6, 1e308))


def _d13(saved, scratch, **_):
    folder = _saved_copy(saved, scratch, "robot", "team.json", lambda d: d.update(governor="false"))
    with pytest.raises(InputError, match=r"team\.json: governor must be True or False"):
        Controller.load(folder)


def _d14(saved, scratch, **_):
    folder = _saved_copy(saved, scratch, "unicycle", "team.json", lambda d: d.pop("safety"))
    with pytest.raises(InputError, match=r"team\.json: .*'safety'"):
        Controller.load(folder)
    cut = _saved_copy(
        saved, scratch, "unicycle", "team.json", lambda d: d.update(unicycle={"lookahead": 0.1})
    )
    with pytest.raises(InputError, match=r"unicycle: missing max_speed, max_turn_rate"):
        Controller.load(cut)


def _d15(certificate, **_):
    doc = copy.deepcopy(certificate[0])
    doc["poles"][0][0] = 1e155
    check_recheck(json.dumps(doc), must_fail=True)


def _d16(certificate, **_):
    doc = copy.deepcopy(certificate[0])
    doc["exact"]["numeric_gains"][0] = ["7", "-3"]
    check_recheck(json.dumps(forge(doc)), must_fail=True)


def _d17(saved, scratch, **_):
    folder = _saved_copy(saved, scratch, "robot", "robot_2.json", lambda d: d.pop("weights"))
    with pytest.raises(InputError, match=r"robot_2\.json"):
        Controller.load(folder)


def _d18(system, scratch, **_):
    folder = Path(tempfile.mkdtemp(dir=scratch)) / "team"
    Controller(system, robot=Robot(0.01, 1.0), safety=False).save(folder)
    assert Controller.load(folder).safety is None


def _raises_input_error(call):
    """A reproducer that asserts ``call(**fixtures)`` raises InputError."""

    def run(**fixtures):
        with pytest.raises(InputError):
            call(**fixtures)

    return run


def _load_edit(kind, name, edit):
    """A reproducer: loading a saved folder with one file edited raises InputError."""
    return _raises_input_error(
        lambda saved, scratch, **_: Controller.load(_saved_copy(saved, scratch, kind, name, edit))
    )


_P = [0, 0.8]
#: (id, what went wrong, reproducer asserting the contract).
FIXED = [
    (
        "D2",
        "SafetyFilter: safety_distance 1e155 overflowed d_s**2 (OverflowError)",
        _raises_input_error(lambda **_: SafetyFilter(1e155, 1.0).filter([0, 1], [0, 0], dt=0.1)),
    ),
    (
        "D3",
        "SafetyFilter.filter: positions ±1e154 overflowed the k-d tree (bare ValueError)",
        _raises_input_error(
            lambda **_: SafetyFilter(0.5, 1.0).filter([1e154, -1e154], [0, 0], dt=0.1)
        ),
    ),
    (
        "D4",
        "SafetyFilter.filter: a·dt/v_max underflowed to γ = 0 (ZeroDivisionError)",
        _raises_input_error(
            lambda **_: SafetyFilter(0.5, 1.0, max_acceleration=1e-300).filter(
                _P, [1, -1], dt=1e-30
            )
        ),
    ),
    (
        "D5",
        "SafetyFilter.filter: a stopped, acceleration-limited step braked from previous "
        "commands above max_speed and returned |u| = 1.9 > max_speed = 1",
        _d5,
    ),
    ("D6", "Controller.step: positions 1e308 gave NaN commands", _d6),
    (
        "D9",
        "Controller.run: dt = 5e-324 overflowed ceil(duration / dt) (OverflowError)",
        _raises_input_error(
            lambda system, spread, **_: Controller(system, dt=5e-324).run(spread, duration=1.0)
        ),
    ),
    (
        "D10",
        "Controller.load: a team.json formation entry [1, 2, 3] raised a bare ValueError",
        _load_edit("robot", "team.json", lambda d: d.update(formation=[[1, 2, 3]] * 6)),
    ),
    (
        "D11",
        'Controller.load: team.json dt = "x" raised a bare ValueError',
        _load_edit("robot", "team.json", lambda d: d.update(dt="x")),
    ),
    (
        "D11b",
        "Controller.load: team.json max_sample_period = 10**400 raised OverflowError",
        _load_edit("robot", "team.json", lambda d: d.update(max_sample_period=10**400)),
    ),
    (
        "D12",
        "Controller.load: a robot file's neighbour 10**30 raised OverflowError",
        _load_edit("robot", "robot_2.json", lambda d: d.update(neighbours=[10**30, 3])),
    ),
    (
        "D12b",
        "Controller.load: a robot file's neighbours [1.9, 3] loaded as [1, 3] without a word",
        _load_edit("robot", "robot_2.json", lambda d: d.update(neighbours=[1.9, 3])),
    ),
    ("D13", 'Controller.load: team.json governor = "false" loaded with the governor on', _d13),
    (
        "D14",
        "Controller.load: team.json without its safety key loaded with no safety filter, "
        "and a unicycle without its limits loaded with none",
        _d14,
    ),
    ("D15", "recheck: a stored pole coordinate 1e155 raised a bare IndexError", _d15),
    (
        "D16",
        "recheck: a forged certificate with a leader's numeric_gains changed rechecked ok",
        _d16,
    ),
    ("D17", "Controller.load: an error inside a robot file named the folder, not the file", _d17),
    (
        "D18",
        "Controller.save/load: a robot controller saved with safety=False loaded with the "
        "robot's safety filter (the file stores null, which load read as the default)",
        _d18,
    ),
]


@pytest.mark.parametrize("reproduce", [pytest.param(r, id=k) for k, _, r in FIXED])
def test_fixed_defect_stays_fixed(reproduce, system, spread, saved, scratch, certificate):
    """Each minimal reproducer of a defect this campaign found asserts the contract."""
    with bounded():
        reproduce(
            system=system, spread=spread, saved=saved, scratch=scratch, certificate=certificate
        )
