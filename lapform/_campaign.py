"""Campaigns: the design pipeline over a grid of random teams, run on Dask.

A campaign spec is one TOML file::

    [campaign]
    name = "faults"                  # optional: the summary's title (default: the file's)
    description = "..."              # optional
    family = ["random"]              # graph families (see FAMILIES)
    n = [8, 12]                      # team sizes, leaders included
    seeds = 4                        # per (family, n): seeds 0..3, or a list [0, 5, 9]
    bound = 10.0                     # |d_i| <= bound (1e-12..1e12); a number or a list
    delay = 0.0                      # deployment region: uniform delay τ (s); 0 = none
    sample_period = 0.0              # loop period h (s); 0 = none; numbers or lists
                                     # (a nonzero delay or period: 1e-12..1e12 s)
    faults = ["none", "link"]        # none | link | robot
    seed = 0                         # the root of every case's random numbers

    [gains]                          # design_gains options, small and fast by default
    method = "auto"
    starts = 2                       # random NLP starts besides the constructive ones
    effort = 400                     # eigen-decompositions of the NLP
    slack = 0.1                      # 0..100
    time_budget = 120.0              # wall-time cap of each case (s); a case it stops says so

    [simulation]
    time_constants = 10.0            # simulated time: this many 1/decay_rate (1e-12..1e12)
    max_duration = 1000.0            # but at most this long (s; 1e-12..1e12)
    samples = 201                    # 2..100000
    tolerance = 0.01                 # converged: final error <= tolerance x initial (<= 1)
    leader_velocity = "0.5+0.5j"     # m/s; at most 1e9 in modulus

Every value is checked when the spec is read, with the ranges the case's own steps take
(``design_gains``'s bound, region values and slack, ``simulate``'s leader velocity,
times whose samples keep their precision), so a spec a case would refuse is an
``InputError`` naming the file and the key before anything runs or is written.

The grid is every combination of family, n, bound, delay, sample period, fault and seed;
each combination is a *case* with an id such as ``random-n8-b10-link-s3`` (``-tau…`` and
``-h…`` appear for a nonzero delay and sample period). The leaders are robots 0 and 1.

Families (every one two-rooted before its fault):

- ``random``: every follower hears two earlier robots, plus n random edges into
  followers that close cycles among them (:func:`~lapform.random_two_rooted`,
  ``extra = n``);
- ``sparse``: every follower hears exactly two earlier robots (no cycles, so any lost
  link cuts a follower off);
- ``dense``: as ``random`` with 3n extra edges;
- ``chain``: robot i hears robots i − 1 and i − 2, and robot 2 also hears the last one.

The shape is n random points in a square of side 4√n m, at least 0.5 m apart (drawn
whole up to ``SHAPE_TRIES`` times, then the later point of each pair too close is drawn
again, for at most ``SHAPE_ROUNDS`` rounds: a few milliseconds for small teams and a
tenth of a second at n = 1000), and the robots start at random points of a square twice
that size. Faults:

- ``none``: the team as drawn;
- ``link``: one sensing edge into a follower, chosen by the case's seed, is lost;
- ``robot``: one follower, chosen alike, is lost with all its edges (the robots above it
  are renumbered, so the team has n − 1 robots).

A case draws its team from a ``numpy.random.SeedSequence`` of the spec's ``seed``
and the case's family, n and seed only, so the faults, bounds and regions of one
(family, n, seed) act on the same team; the fault's own choice (which edge, which robot)
comes from a second sequence that adds the fault. Nothing depends on the wall clock,
on the order cases run in or on which process runs them: ``design_gains`` spends count
budgets, every case runs with one BLAS thread, and the ``time_budget`` cap, when it fires,
is recorded in the row. So an in-process run and a Dask run give the same table, and
``CampaignSpec.run_case(id)`` (``lapform campaign SPEC --case ID``) reproduces one row on
its own.

Every stage of a case does bounded work (the shape's draws above, the design's counts,
dense eigen-decompositions of at most ``MAX_N`` robots), and ``time_budget`` caps the
wall time of the whole case: it is checked before each stage, and the gain design stops
at what is left of it less ``AFTER_DESIGN_SHARE`` (a tenth) of the budget, which is kept
for the certificate and the simulation (``time_capped`` says when the design stopped).
A case whose budget runs out before a stage records the cause ``time budget`` with the
stage it did not reach, and keeps what the stages before found; the campaign goes on.
Since a stage can overrun (the design's cap is checked between its steps, and one
step of a large team can take minutes), each case runs in a helper process, one per
worker thread and kept for the next case, that is killed when the case has not
finished ``KILL_GRACE`` (5 %) past its budget; its row then records the stage it was
stopped in, with the cause ``time budget``. So no case takes longer than its budget
plus 5 % (at least half a second); a sparse case of 1000 robots takes about 1.5 s.
``CampaignSpec.run_case`` runs its case in the calling thread instead, where the budget
is checked between stages only.

Each case runs the pipeline on its (faulted) team: two-rootedness, least-norm weights and
their verification, gains, the numeric certificate, the deployment region when one is
set, and a simulation from random positions. Above ``WHOLE_LOOP_MAX`` followers (see
:func:`~lapform.certify`) the certificate's numbers come, as certify's do, from the
spectra of the loop's two blocks; the Lyapunov matrices certify adds there, which the
table does not hold, are not computed. A verdict that fails (a fault that leaves
the team not two-rooted, say) is a result, recorded with its reason; an exception is
recorded as an ``error`` with its text, and the campaign goes on.

Each row of the table holds the case (``case``, ``family``, ``n``, ``seed``, ``fault``,
``bound``, ``delay``, ``sample_period``), the faulted team (``fault_detail``, ``robots``,
``edges``), and then what each step found: ``two_rooted`` with the ``witness_node`` and
``witness_cut`` of a failure; ``weights_ok`` and the ``shape_residual`` max |L·ξ|; the
gains' ``gain_method``, ``margin`` min Re λ(D_f L_ff) and ``time_capped``; the
certificate's ``stable``, ``formation_margin``, ``velocity_margin``, ``decay_rate``,
``delay_margin`` and ``max_sample_period``; ``in_region`` (with a region); the
simulation's ``sim_duration``, ``initial_error``, ``final_error`` and ``converged``; and
the verdict: ``ok``, the ``cause`` of the first failed check (one of ``CAUSES``:
``not two-rooted``, ``weights``, ``velocity graph``, ``gains``, ``unstable``, ``region``,
``no convergence``, ``time budget``, ``error``), its ``reason`` in words, and the
``error`` text of a case that raised. A step that was not reached leaves its cells empty.

Results go to ``DIR/results.csv``, one line per case, appended and flushed as each case
finishes, so an interrupted campaign resumes where it stopped (a partial last line is
dropped, finished cases are not run again) and a rerun adds no duplicate rows. When every
case has run, the table is rewritten in grid order and ``DIR/summary.html`` (a
self-contained page with the success rate and the margin against n, per family and fault,
and the failure causes) and ``DIR/summary.json`` are written: both are rendered first,
then each replaced atomically (a temporary file, then ``os.replace``), Ctrl-C waiting for
the two. A run that finds every row in the table writes them again when either is
missing or describes other rows or settings (each records which, see
``summary_is_current``), and else leaves them as they are.

``DIR`` must be a new or empty folder, or one holding only a campaign's own files
(``OWN_FILES``: ``results.csv``, ``campaign.json``, ``summary.html``, ``summary.json``,
and the temporary files of their writes), each a plain file (not a link or a folder)
with what the campaign writes in it; ``campaign.json`` must hold this spec's settings.
Anything else (another file, a ``results.csv`` whose first line is not the table's
header, a link) is refused with an ``InputError`` before any case runs, and left as it
is.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
import tomllib
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

from ._validation import _given, as_choice, as_float, as_int, as_point
from .exceptions import InputError, ScenarioError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["CampaignResult", "CampaignSpec", "campaign", "load_campaign"]

#: Bumped when a column changes meaning or a case's team or numbers change; a table of
#: another format is not resumed. 2: the shape of a team the first SHAPE_TRIES draws
#: do not place is mended rather than drawn until it fits, and the budget covers the case.
TABLE_FORMAT = 2
#: Largest team size of a campaign case.
MAX_N = 1000
#: The shape's least distance between robots (m).
MIN_GAP = 0.5
#: Share of a case's time budget the gain design leaves to the certificate and the
#: simulation (see ``_Clock``).
AFTER_DESIGN_SHARE = 0.1
#: Draws of the whole shape before its close points are drawn again instead, and rounds
#: of drawing them again (see ``_shape``): the placement's work is bounded for every n.
SHAPE_TRIES = 100
SHAPE_ROUNDS = 64
#: Most seeds per (family, n), and most cases in one campaign.
MAX_SEEDS = 100_000
MAX_CASES = 1_000_000
#: Seconds to wait for a scheduler (and for its first worker) by default, and at most:
#: Dask tries to connect again until the wait is over, so an unreachable scheduler is
#: reported after it, and a wait longer than a day is a mistake (1e308 s never ends).
CONNECT_TIMEOUT = 5.0
MAX_CONNECT_TIMEOUT = 86400.0
#: Longest error text kept in the table.
ERROR_CHARS = 500

FAULTS = ("none", "link", "robot")


# --------------------------------------------------------------------------- families


def _random(extra_per_robot: int):
    def build(n: int, rng):
        from .graph import random_two_rooted

        return random_two_rooted(n, extra=extra_per_robot * n, seed=rng)

    return build


def _chain(n: int, rng):
    import numpy as np

    edges = [(i - 2, i) for i in range(2, n)] + [(i - 1, i) for i in range(2, n)]
    if n >= 4:
        edges.append((n - 1, 2))  # closes a cycle through every follower
    return np.array(sorted(edges), dtype=np.int64)


#: Graph families: ``name: (builder(n, rng) -> (m, 2) edges, description)``. Every family
#: is two-rooted from the leaders 0 and 1 before a fault.
FAMILIES: dict[str, tuple[Callable, str]] = {
    "random": (
        _random(1),
        "every follower hears two earlier robots, plus n random edges into followers "
        "that close cycles among them (lapform.random_two_rooted, extra = n)",
    ),
    "sparse": (_random(0), "every follower hears exactly two earlier robots (no cycles)"),
    "dense": (_random(3), "as random, with 3n extra edges"),
    "chain": (
        _chain,
        "robot i hears robots i-1 and i-2, and robot 2 also hears the last robot (a cycle)",
    ),
}


# --------------------------------------------------------------------------- the table

#: The table's columns and their types, in order.
COLUMNS: tuple[tuple[str, type], ...] = (
    ("case", str),
    ("family", str),
    ("n", int),
    ("seed", int),
    ("fault", str),
    ("bound", float),
    ("delay", float),
    ("sample_period", float),
    ("fault_detail", str),
    ("robots", int),
    ("edges", int),
    ("two_rooted", bool),
    ("witness_node", int),
    ("witness_cut", int),
    ("weights_ok", bool),
    ("shape_residual", float),
    ("gain_method", str),
    ("margin", float),
    ("time_capped", bool),
    ("stable", bool),
    ("formation_margin", float),
    ("velocity_margin", float),
    ("decay_rate", float),
    ("delay_margin", float),
    ("max_sample_period", float),
    ("in_region", bool),
    ("sim_duration", float),
    ("initial_error", float),
    ("final_error", float),
    ("converged", bool),
    ("ok", bool),
    ("cause", str),
    ("reason", str),
    ("error", str),
)
NAMES = tuple(name for name, _ in COLUMNS)
_TYPES = dict(COLUMNS)

#: What ``cause`` says, in the order the pipeline meets them ("" for a case that passes).
CAUSES = (
    "not two-rooted",
    "weights",
    "velocity graph",
    "gains",
    "unstable",
    "region",
    "no convergence",
    "time budget",
    "error",
)


def _text(value) -> str:
    """A table cell: ``repr`` for floats (exact round trip), one line for text."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    text = " ".join(str(value).split())  # newlines and tabs: one line per case
    return text[:ERROR_CHARS]


def _value(name: str, text: str):
    """A cell read back in its column's type (``None`` for an empty number or verdict)."""
    kind = _TYPES[name]
    if kind is str:
        return text
    if text == "":
        return None
    if kind is bool:
        if text not in ("true", "false"):
            raise ValueError(f"{name}: {text!r} is not true or false")
        return text == "true"
    return kind(text)


def _line(cells: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


# --------------------------------------------------------------------------- the spec


class Case(NamedTuple):
    """One case of a campaign: a team (family, n, seed), its bound, region and fault."""

    id: str
    family: str
    n: int
    seed: int
    fault: str
    bound: float
    delay: float
    sample_period: float


def _short(x: float) -> str:
    """A float as an id part: the shortest exact form, without a trailing ``.0``."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def _case_id(family, n, bound, delay, period, fault, seed) -> str:
    parts = [family, f"n{n}", f"b{_short(bound)}"]
    if delay:
        parts.append(f"tau{_short(delay)}")
    if period:
        parts.append(f"h{_short(period)}")
    return "-".join([*parts, fault, f"s{seed}"])


_GAIN_DEFAULTS = {"method": "auto", "starts": 2, "effort": 400, "slack": 0.1, "time_budget": 120.0}
_SIM_DEFAULTS = {
    "time_constants": 10.0,
    "max_duration": 1000.0,
    "samples": 201,
    "tolerance": 0.01,
    "leader_velocity": 0.5 + 0.5j,
}


@dataclass(frozen=True, eq=False)
class CampaignSpec:
    """A validated campaign spec (see the module notes for the file).

    Attributes
    ----------
    name, description : str
    families : tuple of str
    sizes : tuple of int
        The team sizes n.
    seeds : tuple of int
    bounds, delays, sample_periods : tuple of float
        The gain bounds and the deployment regions (0: no condition).
    faults : tuple of str
    seed : int
        The root of every case's random numbers.
    gains, simulation : dict
        The gain-design and simulation settings, defaults filled in.
    source : str
        The file it was read from.
    """

    name: str
    families: tuple[str, ...]
    sizes: tuple[int, ...]
    seeds: tuple[int, ...]
    bounds: tuple[float, ...] = (10.0,)
    delays: tuple[float, ...] = (0.0,)
    sample_periods: tuple[float, ...] = (0.0,)
    faults: tuple[str, ...] = ("none",)
    seed: int = 0
    gains: dict = field(default_factory=lambda: dict(_GAIN_DEFAULTS), repr=False)
    simulation: dict = field(default_factory=lambda: dict(_SIM_DEFAULTS), repr=False)
    description: str = ""
    source: str = ""

    @classmethod
    def from_dict(cls, data: dict, source: str = "<spec>") -> CampaignSpec:
        """A spec from the parsed TOML tables; every key is checked.

        Raises
        ------
        ScenarioError
            An unknown table or key, a wrong type or an impossible value; the message
            names the source and the key.
        """
        spec = _build(data, source)
        if spec.name == "":
            object.__setattr__(spec, "name", "campaign")
        return spec

    def cases(self) -> list[Case]:
        """Every case, in grid order (family, n, bound, delay, sample period, fault, seed)."""
        out = []
        for family in self.families:
            for n in self.sizes:
                for bound in self.bounds:
                    for delay in self.delays:
                        for period in self.sample_periods:
                            for fault in self.faults:
                                for seed in self.seeds:
                                    cid = _case_id(family, n, bound, delay, period, fault, seed)
                                    out.append(
                                        Case(cid, family, n, seed, fault, bound, delay, period)
                                    )
        return out

    def case(self, case_id: str) -> Case:
        """The case of this id.

        Raises
        ------
        InputError
            No case of this id in the grid (the message suggests close ones).
        """
        cases = {c.id: c for c in self.cases()}
        if case_id in cases:
            return cases[case_id]
        import difflib

        close = difflib.get_close_matches(case_id, list(cases), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise InputError(
            f"{self.source}: no case {case_id!r} in this campaign (ids look like "
            f"{next(iter(cases))}){hint}"
        )

    def settings(self) -> dict:
        """What every case's result depends on besides its coordinates (JSON-safe)."""
        sim = dict(self.simulation)
        v = complex(sim["leader_velocity"])
        sim["leader_velocity"] = [v.real, v.imag]
        return {"format": TABLE_FORMAT, "seed": self.seed, "gains": self.gains, "simulation": sim}

    @property
    def fingerprint(self) -> str:
        """A hash of :meth:`settings`: tables of the same fingerprint can be merged."""
        text = json.dumps(self.settings(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def run_case(self, case_id: str) -> dict:
        """Run one case in this thread and return its row (typed; see ``COLUMNS``).

        The row is the one the campaign records, but for a case that overruns its
        time budget: the campaign stops its helper process at the budget, while here
        the budget is checked between the case's stages only.
        """
        case = self.case(case_id)
        return _typed(_case_cells(self.settings(), case))


def _typed(cells: list[str]) -> dict:
    return {name: _value(name, text) for name, text in zip(NAMES, cells, strict=True)}


_SPEC_KEYS = {
    "campaign": (
        "name",
        "description",
        "family",
        "n",
        "seeds",
        "bound",
        "delay",
        "sample_period",
        "faults",
        "seed",
    ),
    "gains": tuple(_GAIN_DEFAULTS),
    "simulation": tuple(_SIM_DEFAULTS),
}


def load_campaign(path) -> CampaignSpec:
    """Read and validate a campaign spec file.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML file.

    Returns
    -------
    CampaignSpec

    Raises
    ------
    ScenarioError
        A missing or unreadable file, a TOML error, an unknown key, a wrong type or an
        impossible value (the message names the file and the key).

    Examples
    --------
    >>> import lapform, pathlib, tempfile
    >>> spec = pathlib.Path(tempfile.mkdtemp()) / "spec.toml"
    >>> _ = spec.write_text('[campaign]\\nn = [8, 12]\\nseeds = 4\\nfaults = ["none", "link"]')
    >>> s = lapform.load_campaign(spec)
    >>> len(s.cases()), s.cases()[0].id
    (16, 'random-n8-b10-none-s0')
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(
            f"load_campaign needs a spec file path (str or os.PathLike), got {_given(path)}"
        )
    source = os.fspath(path)
    p = Path(path)
    if p.is_dir():
        raise ScenarioError("is a directory, not a campaign spec", source=source)
    if not p.is_file():
        raise ScenarioError("file not found", source=source)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"cannot read the file: {err}", source=source) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"not valid TOML: {err}", source=source) from None
    spec = _build(data, source)
    if spec.name == "":
        object.__setattr__(spec, "name", p.stem)
    return spec


def _many(value, key, check, source) -> tuple:
    """A value or a list of values, each checked; an empty list or a repeat is an error."""
    from .scenario import _at

    items = value if isinstance(value, list) else [value]
    out = []
    with _at(source, key):
        if not items:
            raise InputError(f"{key} must not be an empty list")
        for k, item in enumerate(items):
            out.append(check(item, key if not isinstance(value, list) else f"{key}: entry {k}"))
        for k, v in enumerate(out):
            if v in out[:k]:
                raise InputError(f"{key} lists {v!r} twice")
    return tuple(out)


def _region_value(value, name: str) -> float:
    """A delay or sample period of the grid (s): 0 for none, else within the range
    :func:`~lapform.design_gains` takes (``gains._region.VALUE_RANGE``)."""
    from .gains._region import VALUE_RANGE

    out = as_float(value, name, minimum=0.0)
    low, high = VALUE_RANGE
    if out != 0 and not low <= out <= high:
        raise InputError(
            f"{name} must be 0 (none) or between {low:g} and {high:g} s, got {out:g}: "
            f"design_gains refuses a region value outside that range"
        )
    return out


def _between(low: float, high: float, why: str) -> Callable[[object, str], float]:
    """A check of a positive number in ``[low, high]``; its message adds ``why``."""

    def check(value, name: str) -> float:
        out = as_float(value, name, positive=True)
        if not low <= out <= high:
            raise InputError(f"{name} must be between {low:g} and {high:g}, got {out:g}: {why}")
        return out

    return check


def _speed(value, name: str) -> complex:
    """The leaders' velocity (m/s): a finite planar point of modulus at most
    :func:`~lapform.simulate`'s ``SCHEDULE_LARGEST`` (1e9 m/s)."""
    from ._simulate import SCHEDULE_LARGEST

    v = as_point(value, name)
    if abs(v) > SCHEDULE_LARGEST:
        raise InputError(
            f"{name} must be at most {SCHEDULE_LARGEST:g} m/s in modulus, got {abs(v):.3g}: "
            f"simulate refuses a faster leader, whose positions would overflow over a run; "
            f"give it in m/s"
        )
    return v


def _build(data: dict, source: str) -> CampaignSpec:
    from .gains._design import MAX_BOUND, MAX_STARTS, METHODS, MIN_BOUND
    from .gains._region import MAX_SLACK, VALUE_RANGE
    from .scenario import _at

    for key, value in data.items():
        if key not in _SPEC_KEYS:
            raise ScenarioError(
                f"unknown key; allowed top-level tables: {', '.join(_SPEC_KEYS)}",
                source=source,
                key=key,
            )
        if not isinstance(value, dict):
            raise ScenarioError(
                f"must be a table (a [{key}] section with keys {', '.join(_SPEC_KEYS[key])}), "
                f"got {_given(value)}",
                source=source,
                key=key,
            )
        for sub in value:
            if sub not in _SPEC_KEYS[key]:
                raise ScenarioError(
                    f"unknown key; allowed in [{key}]: {', '.join(_SPEC_KEYS[key])}",
                    source=source,
                    key=f"{key}.{sub}",
                )
    if "campaign" not in data:
        raise ScenarioError(
            "no [campaign] table: give at least [campaign] n = [...] (the team sizes)",
            source=source,
        )
    c = data["campaign"]
    if "n" not in c:
        raise ScenarioError(
            "missing: the team sizes, e.g. n = [8, 12]", source=source, key="campaign.n"
        )

    def read(name, default, check):
        return _many(c[name], f"campaign.{name}", check, source) if name in c else default

    def string(value, name):
        if not isinstance(value, str):
            raise InputError(f"{name} must be a string in quotes, got {_given(value)}")
        return value

    families = read("family", ("random",), lambda v, k: as_choice(v, k, tuple(FAMILIES)))
    faults = read("faults", ("none",), lambda v, k: as_choice(v, k, FAULTS))

    def size(value, name):
        n = as_int(value, name, minimum=3, maximum=MAX_N)
        if n < 4 and "robot" in faults:
            raise InputError(
                f"{name} must be >= 4 with the robot fault (the team that is left needs two "
                f"leaders and a follower), got {n}"
            )
        return n

    sizes = read("n", None, size)
    if "seeds" in c and isinstance(c["seeds"], list):
        seeds = read("seeds", None, lambda v, k: as_int(v, k, minimum=0, maximum=2**63 - 1))
    else:
        with _at(source, "campaign.seeds"):
            count = as_int(c.get("seeds", 1), "campaign.seeds", minimum=1, maximum=MAX_SEEDS)
        seeds = tuple(range(count))
    bounds = read(
        "bound",
        (10.0,),
        _between(MIN_BOUND, MAX_BOUND, "design_gains refuses a gain bound outside that range"),
    )
    delays = read("delay", (0.0,), _region_value)
    periods = read("sample_period", (0.0,), _region_value)
    with _at(source, "campaign.seed"):
        base = as_int(c.get("seed", 0), "campaign.seed", minimum=0, maximum=2**63 - 1)
    with _at(source, "campaign.name"):
        name = string(c.get("name", ""), "campaign.name")
    with _at(source, "campaign.description"):
        description = string(c.get("description", ""), "campaign.description")
    total = (
        len(families) * len(sizes) * len(seeds) * len(bounds) * len(delays) * len(periods)
    ) * len(faults)
    if total > MAX_CASES:
        raise ScenarioError(
            f"the grid has {total} cases; at most {MAX_CASES} are run in one campaign",
            source=source,
            key="campaign",
        )

    gains = dict(_GAIN_DEFAULTS)
    checks = {
        "method": lambda v, k: as_choice(v, k, METHODS),
        "starts": lambda v, k: as_int(v, k, minimum=0, maximum=MAX_STARTS),
        "effort": lambda v, k: as_int(v, k, minimum=1),
        "slack": lambda v, k: as_float(v, k, minimum=0.0, maximum=MAX_SLACK),
        "time_budget": lambda v, k: as_float(v, k, positive=True),
    }
    for sub, value in data.get("gains", {}).items():
        with _at(source, f"gains.{sub}"):
            gains[sub] = checks[sub](value, f"gains.{sub}")
    sim = dict(_SIM_DEFAULTS)
    # beyond 1e12 s the simulated times lose the precision the errors are measured to
    times = _between(*VALUE_RANGE, "outside it the simulated times lose their precision")
    checks = {
        "time_constants": times,
        "max_duration": times,
        "samples": lambda v, k: as_int(v, k, minimum=2, maximum=100_000),
        # above 1, an error that grows would count as converged
        "tolerance": lambda v, k: as_float(v, k, positive=True, maximum=1.0),
        "leader_velocity": _speed,
    }
    for sub, value in data.get("simulation", {}).items():
        with _at(source, f"simulation.{sub}"):
            sim[sub] = checks[sub](value, f"simulation.{sub}")
    return CampaignSpec(
        name=name,
        description=description,
        families=families,
        sizes=sizes,
        seeds=seeds,
        bounds=bounds,
        delays=delays,
        sample_periods=periods,
        faults=faults,
        seed=base,
        gains=gains,
        simulation=sim,
        source=source,
    )


def _as_spec(spec) -> CampaignSpec:
    if isinstance(spec, CampaignSpec):
        return spec
    if isinstance(spec, dict):
        return CampaignSpec.from_dict(spec)
    if isinstance(spec, (str, os.PathLike)):
        return load_campaign(spec)
    raise InputError(
        f"spec must be a CampaignSpec, a dict of TOML tables or a file path, got {_given(spec)}"
    )


# --------------------------------------------------------------------------- one case


def _code(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def _team(settings: dict, case: Case):
    """The case's team before its fault: edges, shape, initial positions, gain seed."""
    import numpy as np

    seq = np.random.SeedSequence(
        settings["seed"], spawn_key=(_code(case.family), case.n, case.seed)
    )
    rng = np.random.default_rng(seq)
    edges = np.asarray(FAMILIES[case.family][0](case.n, rng), dtype=np.int64).reshape(-1, 2)
    side = 2.0 * math.sqrt(case.n)
    shape = _shape(rng, case.n, side)
    positions = rng.uniform(-2 * side, 2 * side, case.n) + 1j * rng.uniform(
        -2 * side, 2 * side, case.n
    )
    gain_seed = int(rng.integers(0, 2**31))
    return edges, shape, positions, gain_seed


def _too_close(shape: np.ndarray) -> np.ndarray:
    """The later point of every pair of ``shape`` less than ``MIN_GAP`` apart (sorted).

    A k-d tree finds the candidate pairs in O(n log n); each is then measured as
    ``abs(z_i - z_j)``, the distance the shape is checked with everywhere.
    """
    import numpy as np
    from scipy.spatial import cKDTree

    points = np.column_stack([shape.real, shape.imag])
    pairs = cKDTree(points).query_pairs(MIN_GAP * (1 + 1e-9), output_type="ndarray")
    near = np.abs(shape[pairs[:, 0]] - shape[pairs[:, 1]]) < MIN_GAP
    return np.unique(pairs[near].max(axis=1))


def _shape(rng: np.random.Generator, n: int, side: float) -> np.ndarray:
    """n random points in the square [-side, side]², at least ``MIN_GAP`` apart.

    First up to ``SHAPE_TRIES`` draws of all n points at once (the first that has no
    close pair is the shape); then the last draw is mended: the later point of each
    close pair is drawn again, up to ``SHAPE_ROUNDS`` rounds. Two points fall within
    ``MIN_GAP`` of each other with a probability of about 0.05/n (the square's area is
    16n m²), so a draw has about 0.025·n close pairs and a round mends all but a few of
    them: at n = ``MAX_N`` every one of 200 seeds took at most three rounds. Each try
    and round costs O(n log n).

    Raises
    ------
    RuntimeError
        Still a close pair after every round (not met in practice; the case records it
        as an error rather than trying on).
    """

    def draw(k: int):
        return rng.uniform(-side, side, k) + 1j * rng.uniform(-side, side, k)

    for _ in range(SHAPE_TRIES):
        shape = draw(n)
        close = _too_close(shape)
        if close.size == 0:
            return shape
    for _ in range(SHAPE_ROUNDS):
        shape[close] = draw(close.size)
        close = _too_close(shape)
        if close.size == 0:
            return shape
    raise RuntimeError(
        f"the shape of {n} robots still has {close.size} points closer than {MIN_GAP} m "
        f"after {SHAPE_TRIES} draws and {SHAPE_ROUNDS} rounds of mending"
    )


def _apply_fault(settings: dict, case: Case, edges, shape, positions):
    """The faulted team and what the fault was (``""`` for none)."""
    import numpy as np

    if case.fault == "none":
        return edges, shape, positions, ""
    seq = np.random.SeedSequence(
        settings["seed"],
        spawn_key=(_code(case.family), case.n, case.seed, _code(case.fault)),
    )
    rng = np.random.default_rng(seq)
    if case.fault == "link":
        into_followers = np.flatnonzero(edges[:, 1] >= 2)
        k = int(into_followers[rng.integers(0, into_followers.size)])
        j, i = (int(v) for v in edges[k])
        return np.delete(edges, k, axis=0), shape, positions, f"edge {j}->{i} lost"
    # robot: a follower and its edges are gone; the robots above it are renumbered
    v = int(rng.integers(2, case.n))
    keep = (edges[:, 0] != v) & (edges[:, 1] != v)
    kept = edges[keep]
    kept = kept - (kept > v)
    return kept, np.delete(shape, v), np.delete(positions, v), f"robot {v} lost"


def _run_case(settings: dict, case: tuple) -> list[str]:
    """One case's row as table cells, as the campaign runs it; never raises for the case.

    With ``ISOLATE`` (the default) the case runs in this thread's helper process
    (:class:`_CaseProcess`), which is stopped when the case overruns its time budget;
    without, or where no helper process can be started, in this thread
    (:func:`_case_cells`), its budget checked between its stages only.
    """
    case = Case(*case)
    if ISOLATE:
        cells = _isolated(settings, case)
        if cells is not None:
            return cells
    return _case_cells(settings, case)


def _case_cells(settings: dict, case: Case, report: Callable | None = None) -> list[str]:
    """One case's row as table cells, computed in this thread; never raises for an error
    inside the pipeline.

    It runs on Dask worker threads, so it touches no process-wide state: numpy's
    floating-point warnings are turned off with ``np.errstate`` (per thread), and the
    warnings module's filters are left alone (``catch_warnings`` swaps them for the
    whole process). The local cluster's workers ignore warnings from the start instead
    (``_quiet_warnings_plugin``); a scheduler's own workers log them. ``report``, when
    given, is called as ``report(stage, cells)`` as each stage starts, with the cells
    found so far.
    """
    import numpy as np
    from threadpoolctl import threadpool_limits

    row = _case_row(case)
    clock = _Clock(settings["gains"]["time_budget"])
    if report is not None:
        clock.on_stage = lambda stage: report(stage, [_text(row[name]) for name in NAMES])
        clock.on_stage("drawing the team")
    try:
        with threadpool_limits(limits=1), np.errstate(all="ignore"):
            _pipeline(settings, case, row, clock)
    except _OutOfTime as stop:
        _stopped(row, str(stop))
    except Exception as err:
        row["cause"] = "error"
        row["error"] = f"{type(err).__name__}: {err}"
    if row["cause"] is None:
        row["cause"] = ""
    row["ok"] = row["cause"] == ""
    return [_text(row[name]) for name in NAMES]


def _stopped(row: dict, why: str) -> None:
    """Record that the case's time budget ran out: the cause, unless a check failed
    already (the region), which stays the cause."""
    if row["cause"] in (None, ""):
        row.update(cause="time budget", reason=why)
    else:
        row["reason"] = f"{row['reason']}; {why}"
    row["ok"] = False


class _OutOfTime(Exception):
    """A case's time budget ran out before one of its stages (the text says which)."""


class _Clock:
    """A case's time budget (``gains.time_budget`` seconds), from the case's start.

    Every stage of a case is bounded in work (the shape's draws, the design's counts,
    eigen-decompositions of at most ``MAX_N`` robots); the budget is the wall-time cap
    over all of them. It is checked before each stage, and the gain design, the one
    stage whose work can be large, is given what is left of it less
    ``AFTER_DESIGN_SHARE`` of the budget, kept for the certificate and the simulation.
    """

    def __init__(self, budget: float):
        self.budget = float(budget)
        self.start = time.monotonic()
        self.on_stage: Callable[[str], None] | None = None  # told each stage as it starts

    def elapsed(self) -> float:
        """Seconds since the case started."""
        return time.monotonic() - self.start

    def left(self) -> float:
        """Seconds of the budget not spent yet (negative once it has run out)."""
        return self.budget - self.elapsed()

    def check(self, stage: str, reserve: float = 0.0) -> float:
        """What is left of the budget beyond ``reserve`` seconds, before ``stage``.

        Raises
        ------
        _OutOfTime
            Nothing is left: the message names the stage, the budget and how to give
            the case more time.
        """
        left = self.left() - reserve
        if left <= 0:
            raise _OutOfTime(
                f"the case's time budget of {self.budget:g} s (gains.time_budget) ran out "
                f"after {self.elapsed():.3g} s, before {stage}; raise gains.time_budget "
                f"in the spec to run it"
            )
        if self.on_stage is not None:
            self.on_stage(stage)
        return left


def _case_row(case: Case) -> dict:
    """A result row holding the case's coordinates, every other column empty."""
    row = dict.fromkeys(NAMES)
    row.update(
        case=case.id,
        family=case.family,
        n=case.n,
        seed=case.seed,
        fault=case.fault,
        bound=case.bound,
        delay=case.delay,
        sample_period=case.sample_period,
    )
    return row


def _error_cells(case: Case, err: BaseException) -> list[str]:
    """The row of a case whose task failed outside the pipeline (a worker that died)."""
    row = _case_row(case)
    row.update(
        ok=False,
        cause="error",
        error=f"{type(err).__name__}: {err}",
    )
    return [_text(row[name]) for name in NAMES]


def _scenario(settings: dict, case: Case, edges, shape, gain_seed: int):
    """The case's team as a scenario: its graph senses positions and velocities alike."""
    from .formation import Formation
    from .graph import as_edge_list
    from .scenario import Scenario

    n = shape.size
    g = settings["gains"]
    graph = as_edge_list(edges, n=n)
    return Scenario(
        name=case.id,
        leaders=(0, 1),
        formation=Formation(shape),
        position_graph=graph,
        velocity_graph=graph,
        # verified below, so that a failed check is a recorded verdict with its residual
        weight_options={"check": False},
        gain_options=_case_gain_options(case, g, gain_seed),
        source=f"case {case.id}",
    )


def _case_gain_options(case: Case, g: dict, gain_seed: int) -> dict:
    """The case's ``design_gains`` options: the search counts only for the methods that
    search, the slack only with a delay or a sample period (design_gains warns of
    options it does not use)."""
    opts = {
        "bound": case.bound,
        "seed": gain_seed,
        "method": g["method"],
        "time_budget": g["time_budget"],
    }
    if g["method"] in ("auto", "nlp"):
        opts.update(starts=g["starts"], effort=g["effort"])
    if case.delay or case.sample_period:
        opts.update(
            slack=g["slack"], delay=case.delay or None, sample_period=case.sample_period or None
        )
    return opts


def _pipeline(settings: dict, case: Case, row: dict, clock: _Clock) -> None:
    """Run the case's stages one after another, filling ``row`` as each one finishes.

    Raises
    ------
    _OutOfTime
        The case's time budget ran out before a stage (the row keeps what the stages
        before it found).
    """
    import numpy as np

    from . import _build
    from ._simulate import simulate
    from .exceptions import DegenerateDesignError, GraphConditionError, InfeasibleError
    from .gains import design_gains
    from .graph import check_two_rooted

    edges, shape, positions, gain_seed = _team(settings, case)
    edges, shape, positions, detail = _apply_fault(settings, case, edges, shape, positions)
    n = shape.size
    row.update(fault_detail=detail, robots=n, edges=int(edges.shape[0]))

    clock.check("the two-rootedness check")
    tr = check_two_rooted(edges, roots=(0, 1), n=n)
    row["two_rooted"] = bool(tr.ok)
    if not tr.ok:
        row["witness_node"] = tr.witness.node
        row["witness_cut"] = tr.witness.cut
        row["cause"] = "not two-rooted"
        row["reason"] = tr.witness.explain(tr.roots)
        return
    # the steps of build_system one by one, each failure recorded with its cause
    scenario = _scenario(settings, case, edges, shape, gain_seed)
    clock.check("the weights")
    try:
        lap, _, _ = _build._weights(scenario)
    except (DegenerateDesignError, GraphConditionError, InfeasibleError) as err:
        row.update(weights_ok=False, cause="weights", reason=str(err))
        return
    check = lap.verify()
    row["weights_ok"] = bool(check.ok)
    row["shape_residual"] = float(check.max_shape_residual)
    if not check.ok:
        row.update(cause="weights", reason="; ".join(check.problems))
        return
    try:
        h = _build._velocity(scenario)
    except GraphConditionError as err:
        row.update(cause="velocity graph", reason=str(err))
        return

    # the design stops at what is left of the budget, less the share kept for the rest
    cap = clock.check("the gain design", reserve=AFTER_DESIGN_SHARE * clock.budget)
    try:
        # one design per worker thread already: its starts run on this thread only
        gains = design_gains(
            lap, **{**_build._gain_options(scenario), "workers": 1, "time_budget": cap}
        )
    except (DegenerateDesignError, InfeasibleError) as err:
        row.update(cause="gains", reason=str(err))
        return
    row.update(
        gain_method=gains.method, margin=float(gains.margin), time_capped=gains.stats.time_capped
    )

    clock.check("the certificate")
    system = _build._system(scenario, lap, gains, h)
    cert = _certificate(system)
    row.update(cert)
    if not cert["stable"]:
        row.update(cause="unstable", reason="a closed-loop pole with Re >= 0")
        return
    if case.delay or case.sample_period:
        short = []
        if case.delay and not cert["delay_margin"] > case.delay:
            short.append(f"delay margin {cert['delay_margin']:.4g} s <= τ = {case.delay:g} s")
        if case.sample_period and not cert["max_sample_period"] > case.sample_period:
            short.append(
                f"max sample period {cert['max_sample_period']:.4g} s <= "
                f"h = {case.sample_period:g} s"
            )
        row["in_region"] = not short
        if short:
            row.update(cause="region", reason="; ".join(short))

    clock.check("the simulation")
    s = settings["simulation"]
    duration = min(s["max_duration"], s["time_constants"] / cert["decay_rate"])
    traj = simulate(
        system,
        positions,
        timepts=np.linspace(0.0, duration, s["samples"]),
        leader_velocity=complex(*s["leader_velocity"]),
    )
    err = traj.formation_error()
    converged = bool(err[-1] <= s["tolerance"] * err[0])
    row.update(
        sim_duration=float(duration),
        initial_error=float(err[0]),
        final_error=float(err[-1]),
        converged=converged,
    )
    if not converged and row["cause"] is None:
        row.update(
            cause="no convergence",
            reason=f"formation error {err[0]:.3g} -> {err[-1]:.3g} after {duration:.3g} s",
        )


def _certificate(system) -> dict:
    """The certificate's numbers the table holds: ``stable`` and the five margins.

    Up to ``WHOLE_LOOP_MAX`` followers they are :func:`~lapform.certify`'s. Above it,
    certify reads them from the spectra of the loop's two blocks, D_f L_ff and H_ff,
    and then adds two Lyapunov matrices and the DC gain, which the table does not hold
    and which cost most of its work there (two dense k × k Lyapunov solves; at 1000
    robots they took 97 % of a sparse case); the campaign computes the spectra alone,
    as certify does.
    """
    import numpy as np

    from ._certify import WHOLE_LOOP_MAX, certify
    from .gains._region import spectrum_limits

    if system.followers.size <= WHOLE_LOOP_MAX:
        cert = certify(system)
        numbers = {
            "formation_margin": cert.formation_margin,
            "velocity_margin": cert.velocity_margin,
            "decay_rate": cert.decay_rate,
            "delay_margin": cert.delay_margin,
            "max_sample_period": cert.max_sample_period,
        }
        return {"stable": bool(cert.stable), **{k: float(v) for k, v in numbers.items()}}
    b = system.blocks(sparse=False)
    lam_f = np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"])
    lam_v = np.linalg.eigvals(b["H_ff"])
    # the real form of the block-triangular loop: −λ and its conjugate for every
    # eigenvalue of D_f L_ff, and each eigenvalue of the real H_ff twice
    poles = np.concatenate([-lam_f, -lam_f.conj(), -lam_v, -lam_v])
    lim_f, lim_v = spectrum_limits(lam_f), spectrum_limits(lam_v)
    return {
        "stable": bool(np.all(poles.real < 0) and lam_f.real.min() > 0 and lam_v.real.min() > 0),
        "formation_margin": float(lam_f.real.min()),
        "velocity_margin": float(lam_v.real.min()),
        "decay_rate": float(-poles.real.max()),
        "delay_margin": float(min(lim_f["delay_margin"], lim_v["delay_margin"])),
        "max_sample_period": float(min(lim_f["max_sample_period"], lim_v["max_sample_period"])),
    }


# --------------------------------------------------------------------------- the folder


#: The files a campaign writes into its folder; it refuses a folder holding anything else.
OWN_FILES = ("results.csv", "campaign.json", "summary.html", "summary.json")
#: The temporary names ``_write_atomic`` gives them (left behind only by a killed run).
_OWN_TEMP = re.compile(r"\.(?:results\.csv|campaign\.json|summary\.html|summary\.json)-\w+\.tmp")
#: Largest campaign.json or summary.json read (bytes); the campaign's own are far smaller.
_RECORD_BYTES = 1 << 24


def _kind(entry: os.DirEntry) -> str:
    """What a folder entry that should be a plain file is instead."""
    if entry.is_symlink():
        return "a symbolic link"
    if entry.is_dir(follow_symlinks=False):
        return "a folder"
    return "not a regular file"


def _read_record(path: Path) -> object:
    """A small JSON file's value (``None`` when it is not one: too big, not UTF-8 JSON)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(_RECORD_BYTES + 1)
    except OSError as err:
        raise InputError(f"{path}: cannot read it ({err.strerror or err})") from None
    if len(data) > _RECORD_BYTES:
        return None
    try:
        return json.loads(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        return None


class _Folder:
    """The files of an output folder: read (and checked) first, then written.

    A folder is taken only when it holds nothing but this campaign's own files
    (``OWN_FILES``, and their temporary names), each a plain file with the content the
    campaign writes; anything else is refused before a case runs and left untouched.
    """

    def __init__(self, out: Path, spec: CampaignSpec):
        self.out = out
        self.table = out / "results.csv"
        self.meta = out / "campaign.json"
        self.spec = spec
        self.rows: dict[str, list[str]] = {}  # case id -> cells, as read or written
        self.cut = None  # byte offset to truncate a partial last line at
        self.dropped = 0  # unreadable lines left out
        self.has_header = False
        self._fh = None

    def read(self) -> None:
        """Load the finished cases; refuse a folder that is not this campaign's.

        Raises
        ------
        InputError
            The path is not a folder (or cannot be created), or the folder holds a file
            this campaign did not write (another name, a link or folder of one of its
            names, a table or summary that is not a campaign's), or a campaign of other
            settings. Nothing is written then.
        """
        out = self.out
        if not os.path.lexists(out):
            above = out.absolute().parent
            while not os.path.lexists(above):
                above = above.parent
            if not above.is_dir():
                raise InputError(
                    f"{out}: cannot be created, since {above} is not a folder; give a "
                    f"folder path whose parents are folders"
                )
            return
        if not out.is_dir():
            raise InputError(f"{out}: exists and is not a folder; give a folder for the campaign")
        self._check_entries()
        self._read_meta()
        self._read_table()
        self._check_summaries()

    def _check_entries(self) -> None:
        out = self.out
        try:
            entries = sorted(os.scandir(out), key=lambda e: e.name)
        except OSError as err:
            raise InputError(
                f"{out}: cannot list the folder ({err.strerror or err}); give a folder "
                f"the campaign can read and write"
            ) from None
        foreign = []
        for entry in entries:
            if entry.name in OWN_FILES or _OWN_TEMP.fullmatch(entry.name):
                if not entry.is_file(follow_symlinks=False):
                    raise InputError(
                        f"{out / entry.name}: is {_kind(entry)}, not the file the campaign "
                        f"writes under this name; move it away or choose another folder"
                    )
            else:
                foreign.append(entry.name)
        if foreign:
            shown = ", ".join(repr(name) for name in foreign[:3])
            more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            raise InputError(
                f"{out}: holds {shown}{more}, which this campaign did not write; a campaign "
                f"folder holds only {', '.join(OWN_FILES)}, so move them away or give a new "
                f"or empty folder"
            )

    def _read_meta(self) -> None:
        if not self.meta.exists():
            return
        meta = _read_record(self.meta)
        if not (
            isinstance(meta, dict)
            and isinstance(meta.get("fingerprint"), str)
            and isinstance(meta.get("settings"), dict)
            and isinstance(meta.get("columns"), list)
        ):
            raise InputError(
                f"{self.meta}: not a lapform campaign record; move it away or choose another folder"
            )
        if meta["fingerprint"] == self.spec.fingerprint:
            return
        theirs = meta["settings"].get("format")
        if theirs != TABLE_FORMAT:
            raise InputError(
                f"{self.out}: holds a campaign table of format {theirs!r}, written by another "
                f"lapform version (this one writes format {TABLE_FORMAT}, whose rows differ); "
                f"run the campaign in another folder"
            )
        raise InputError(
            f"{self.out}: holds a campaign with other settings ([gains], [simulation] or "
            f"seed differ: {json.dumps(meta['settings'], sort_keys=True)}); its rows would "
            f"not match this spec's, so choose another folder"
        )

    def _read_table(self) -> None:
        if not self.table.exists():
            return
        header = _line(list(NAMES)).encode("utf-8")
        try:
            with open(self.table, "rb") as fh:
                head = fh.read(len(header))
                data = head + fh.read() if head == header else head
        except OSError as err:
            raise InputError(f"{self.table}: cannot read it ({err.strerror or err})") from None
        partial = len(head) < len(header) and header.startswith(head)
        if head != header and not partial:
            raise InputError(
                f"{self.table}: its columns are not those of this lapform's campaign table "
                f"(format {TABLE_FORMAT}): its first line is not the table's header, so "
                f"the campaign did not write it; move it away or choose another folder"
            )
        if not self.meta.exists():
            what = "holds finished cases" if len(data) > len(header) else "is there"
            raise InputError(
                f"{self.table}: {what} but {self.meta.name} is missing, so the settings its "
                f"rows were computed with are unknown; restore it, or choose another folder"
            )
        if partial:  # the header's write was interrupted: the table starts again
            self.cut = 0 if head else None
            return
        end = data.rfind(b"\n") + 1
        if end < len(data):
            self.cut = end  # an interrupted write: the partial last line goes
        lines = data[:end].decode("utf-8", errors="replace").splitlines()
        self.has_header = True
        for text in lines[1:]:
            try:
                cells = next(csv.reader([text]))
                if len(cells) != len(NAMES):
                    raise ValueError("wrong number of cells")
                _typed(cells)
            except (ValueError, StopIteration, csv.Error):
                self.dropped += 1
                continue
            self.rows.setdefault(cells[0], cells)  # a duplicate keeps the first row

    def _check_summaries(self) -> None:
        from ._campaign_report import PAGE_START

        path = self.out / "summary.json"
        if path.exists():
            data = _read_record(path)
            if not (isinstance(data, dict) and "grid" in data and "fingerprint" in data):
                raise InputError(
                    f"{path}: not a lapform campaign summary; move it away or choose another folder"
                )
            if data["fingerprint"] != self.spec.fingerprint:
                raise InputError(
                    f"{path}: the summary of a campaign with other settings, not this "
                    f"one's; move it away or choose another folder"
                )
        path = self.out / "summary.html"
        if path.exists():
            start = PAGE_START.encode("utf-8")
            try:
                with open(path, "rb") as fh:
                    head = fh.read(len(start))
            except OSError as err:
                raise InputError(f"{path}: cannot read it ({err.strerror or err})") from None
            if head != start:
                raise InputError(
                    f"{path}: not a lapform campaign summary page; move it away or choose "
                    f"another folder"
                )

    def open(self) -> None:
        """Create the folder, record the settings, mend the table and open it for rows."""
        self.out.mkdir(parents=True, exist_ok=True)
        if not self.meta.is_file():
            meta = {
                "fingerprint": self.spec.fingerprint,
                "settings": self.spec.settings(),
                "columns": list(NAMES),
            }
            _write_atomic(self.meta, json.dumps(meta, indent=1) + "\n")
        if self.dropped:
            self.rewrite(list(self.rows.values()))
        elif self.cut is not None:
            os.truncate(self.table, self.cut)
        self.cut = None
        # kept open for the appends; never through a link (read refused one already)
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
        self._fh = os.fdopen(os.open(self.table, flags, 0o666), "ab")
        if not self.has_header:
            self._write(_line(list(NAMES)))
            self.has_header = True

    def _write(self, text: str) -> None:
        # one write call per line, flushed and synced: an interrupt leaves whole lines
        # (and at worst a partial last one, which the next run drops)
        self._fh.write(text.encode("utf-8"))
        self._fh.flush()
        with contextlib.suppress(OSError):
            os.fsync(self._fh.fileno())

    def append(self, cells: list[str]) -> None:
        if cells[0] in self.rows:
            return
        self.rows[cells[0]] = cells
        self._write(_line(cells))

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def rewrite(self, rows: list[list[str]]) -> None:
        """The whole table, replaced atomically (header and ``rows`` in this order)."""
        self.close()
        _write_atomic(self.table, "".join(_line(r) for r in [list(NAMES), *rows]))
        self.has_header = True


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


# --------------------------------------------------------------------------- helper processes

#: Run each campaign case in a helper process that is stopped when the case overruns its
#: time budget (``_CaseProcess``); off, cases run in the calling thread, their budget
#: checked between their stages only.
ISOLATE = True
#: How long past its budget a case's helper process is stopped: this share of the
#: budget, and at least KILL_AFTER_MIN seconds (the time to answer at all).
KILL_GRACE = 0.05
KILL_AFTER_MIN = 0.5
#: Seconds a helper process may take to start (import lapform and its libraries).
HELPER_START = 120.0
#: Seconds an idle helper process waits for its next case before it ends.
HELPER_IDLE = 120.0
#: The helper's program: ``_helper_main`` of this module.
HELPER = "from lapform._campaign import _helper_main; _helper_main()"

_helpers = threading.local()  # each thread's _CaseProcess
_no_helpers: list[str] = []  # why no helper process could be started here, once known


class _CaseProcess:
    """A helper process that runs one case at a time and is stopped when one overruns.

    The helper (``python -c HELPER``, in its own session so that the terminal's Ctrl-C
    does not reach it) reads one JSON request a line on stdin and answers on stdout with
    JSON lines: ``{"ready": true}`` once started, ``{"stage": ..., "cells": [...]}``
    as each stage of a case starts, and ``{"cells": [...]}`` with the row. A case that
    has not answered within its budget and grace (``KILL_GRACE``) is stopped by killing
    the helper, and its row records the stage it was in with the cause ``time budget``.
    The helper kills itself a little later too (if this process is gone), and ends when
    its stdin closes or after ``HELPER_IDLE`` seconds without a case.

    Parameters
    ----------
    command : list of str, optional
        The helper's command line (default: this Python running ``HELPER``).

    Raises
    ------
    RuntimeError
        The helper did not start (its last error output is in the message).
    """

    def __init__(self, command: list[str] | None = None):
        import collections
        import queue
        import subprocess

        env = dict(os.environ)
        root = str(Path(__file__).resolve().parent.parent)  # the lapform this one is
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        if os.name == "posix":
            detach = {"start_new_session": True}
        else:
            detach = {"creationflags": getattr(subprocess, "CREATE_NEW_PROCESS_GROUP", 0)}
        self.proc = subprocess.Popen(
            command or [sys.executable, "-c", HELPER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            **detach,
        )
        self.lines: queue.Queue = queue.Queue()
        self.errors: collections.deque = collections.deque(maxlen=20)
        for stream, put in ((self.proc.stdout, self.lines.put), (self.proc.stderr, None)):
            threading.Thread(target=self._pump, args=(stream, put), daemon=True).start()
        answer = self._next(time.monotonic() + HELPER_START)
        if not (isinstance(answer, dict) and answer.get("ready")):
            self.close(kill=True)
            raise RuntimeError(f"the helper process did not start: {self._last_error()}")

    def _pump(self, stream, put) -> None:
        for raw in stream:
            text = raw.decode("utf-8", errors="replace").strip()
            if put is None:
                if text:
                    self.errors.append(text)
            else:
                put(text)
        if put is not None:
            put(None)  # end of output: the helper ended

    def _next(self, deadline: float):
        """The helper's next message; ``None`` when it ended, ``"timeout"`` at
        ``deadline``."""
        import queue

        while True:  # waits of at most a day: a budget may be longer than a wait can be
            wait = min(deadline - time.monotonic(), 86400.0)
            try:
                text = self.lines.get(timeout=max(wait, 0.0))
                break
            except queue.Empty:
                if time.monotonic() >= deadline:
                    return "timeout"
        if text is None:
            return None
        try:
            return json.loads(text)
        except ValueError:
            self.errors.append(f"unreadable answer {text[:200]!r}")
            return None

    def _last_error(self) -> str:
        return self.errors[-1] if self.errors else f"exit code {self.proc.poll()}"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self, kill: bool = False) -> None:
        """End the helper: close its stdin (it ends when idle), or kill it."""
        import subprocess

        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        if kill:
            with contextlib.suppress(OSError):
                self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)

    def run(self, settings: dict, case: Case) -> list[str] | None:
        """The case's cells; ``None`` when the helper ended before it took the case."""
        budget = float(settings["gains"]["time_budget"])
        limit = budget + max(KILL_GRACE * budget, KILL_AFTER_MIN)
        request = {"settings": settings, "case": list(case), "limit": limit}
        t0 = time.monotonic()
        try:
            self.proc.stdin.write((json.dumps(request) + "\n").encode("utf-8"))
            self.proc.stdin.flush()
        except OSError:
            return None
        stage, cells = None, None
        try:
            while True:
                answer = self._next(t0 + limit)
                if answer == "timeout":
                    self.close(kill=True)
                    row = _typed(cells) if cells else _case_row(case)
                    _stopped(
                        row,
                        f"the case's time budget of {budget:g} s (gains.time_budget) ran "
                        f"out during {stage or 'drawing the team'}, which was stopped after "
                        f"{time.monotonic() - t0:.3g} s; raise gains.time_budget in the "
                        f"spec to run it",
                    )
                    return [_text(row[name]) for name in NAMES]
                if answer is None:
                    self.close(kill=True)
                    if stage is None:
                        return None  # it ended before it took the case (idle, say)
                    row = _typed(cells) if cells else _case_row(case)
                    row.update(
                        ok=False,
                        cause="error",
                        error=f"the case's helper process ended during {stage}: "
                        f"{self._last_error()}",
                    )
                    return [_text(row[name]) for name in NAMES]
                if "stage" in answer:
                    stage, cells = answer["stage"], answer["cells"]
                else:
                    return answer["cells"]
        except BaseException:  # Ctrl-C, say: the case is left, and so is its helper
            self.close(kill=True)
            raise


def _isolated(settings: dict, case: Case) -> list[str] | None:
    """The case's cells from this thread's helper process (started when needed);
    ``None`` when no helper process can be started here."""
    if _no_helpers:
        return None
    for _ in range(2):  # a helper that ended while idle is started again, once
        helper = getattr(_helpers, "process", None)
        if helper is None or not helper.alive():
            try:
                helper = _helpers.process = _CaseProcess()
            except (OSError, RuntimeError) as err:
                _no_helpers.append(str(err))
                return None
        cells = helper.run(settings, case)
        if not helper.alive():
            _helpers.process = None
        if cells is not None:
            return cells
    return None


def _close_helper() -> None:
    """End this thread's helper process, if it has one."""
    helper = getattr(_helpers, "process", None)
    if helper is not None:
        _helpers.process = None
        helper.close()


def _helper_main() -> None:
    """A helper process's loop (see :class:`_CaseProcess`)."""
    import queue
    import warnings

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    answers = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # whatever a library prints goes to stderr, not among the answers
    warnings.simplefilter("ignore")  # the process is the campaign's, as a worker's is

    def send(message: dict) -> None:
        answers.write(json.dumps(message) + "\n")
        answers.flush()

    requests: queue.Queue = queue.Queue()

    def pump() -> None:
        for line in sys.stdin:
            requests.put(line)
        requests.put(None)

    threading.Thread(target=pump, daemon=True).start()
    send({"ready": True})
    while True:
        try:
            line = requests.get(timeout=HELPER_IDLE)
        except queue.Empty:
            return
        if line is None:
            return
        request = json.loads(line)
        # the campaign kills this process when the case overruns; should it be gone
        # itself, the process ends a little later on its own
        wait = min(request["limit"] + 2.0, threading.TIMEOUT_MAX)
        watchdog = threading.Timer(wait, os._exit, args=(70,))
        watchdog.daemon = True
        watchdog.start()
        try:
            cells = _case_cells(
                request["settings"],
                Case(*request["case"]),
                report=lambda stage, cells: send({"stage": stage, "cells": cells}),
            )
        finally:
            watchdog.cancel()
        send({"cells": cells})


# --------------------------------------------------------------------------- executors


@contextlib.contextmanager
def _quiet_sigint() -> Iterator[None]:
    """Processes started in this block ignore Ctrl-C; the campaign stops them itself.

    An ignored signal stays ignored across ``exec`` (a Python started so installs no
    handler for it), so the Dask workers do not print their own tracebacks when the
    terminal's Ctrl-C reaches the whole process group; this process closes them.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Ctrl-C waits for the block: it takes effect (``KeyboardInterrupt``) once it ends.

    For the few milliseconds of writes that must happen together (the two summaries).
    Signal handlers belong to the main thread, so elsewhere the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if caught:
            if callable(old):
                old(signal.SIGINT, None)  # Python's own handler raises KeyboardInterrupt
            elif old == signal.SIG_DFL:
                signal.raise_signal(signal.SIGINT)


@contextlib.contextmanager
def _quiet_logs() -> Iterator[None]:
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "tornado", "bokeh")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _quiet_warnings_plugin():
    """A Dask worker plugin that ignores every warning in the worker's process.

    Set once when the worker starts, before it runs a case, and never restored: the
    process belongs to the campaign's local cluster and ends with it.
    """
    from distributed.diagnostics.plugin import WorkerPlugin

    class QuietWarnings(WorkerPlugin):
        def setup(self, worker):
            import warnings

            warnings.simplefilter("ignore")

    return QuietWarnings()


@contextlib.contextmanager
def _dask_client(workers, scheduler, timeout, info: dict) -> Iterator[object]:
    """A Dask client: on a new LocalCluster, or connected to ``scheduler``.

    ``info`` gets ``where`` (``"local cluster"``, ``"scheduler ADDRESS"``) and ``workers``
    (the most workers seen). An unreachable scheduler, or one with no worker within
    ``timeout`` seconds, is an InputError.
    """
    import logging

    from distributed import Client, LocalCluster

    cluster = None
    with _quiet_logs():
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout=f"{timeout}s", set_as_default=False)
            except (OSError, TimeoutError, ValueError, TypeError) as err:
                reason = str(err).strip() or type(err).__name__
                raise InputError(
                    f"--scheduler {scheduler}: cannot reach a Dask scheduler there within "
                    f"{timeout:g} s ({reason}); start one with 'dask scheduler', or run "
                    f"without --scheduler for a local cluster"
                ) from None
            try:
                client.wait_for_workers(1, timeout=timeout)
            except (TimeoutError, OSError):
                client.close()
                raise InputError(
                    f"--scheduler {scheduler}: the scheduler has no worker after {timeout:g} s; "
                    f"start some with 'dask worker {scheduler}'"
                ) from None
            info.update(where=f"scheduler {scheduler}", workers=len(client.nthreads()))
        else:
            count = workers or _cores()
            with _quiet_sigint():
                cluster = LocalCluster(
                    n_workers=count,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            client = Client(cluster, set_as_default=False)
            # the campaign's own worker processes: warnings off once, for every worker
            # (a restarted one too), so no case has to swap the warnings filters
            client.register_plugin(_quiet_warnings_plugin(), name="lapform-quiet-warnings")
            info.update(where="local cluster", workers=count)
        try:
            yield client
        finally:
            with contextlib.suppress(Exception):
                info["workers"] = max(info["workers"], len(client.nthreads()))
            with contextlib.suppress(Exception):
                client.close()
            if cluster is not None:
                with contextlib.suppress(Exception):
                    cluster.close()


#: A scheduler address: an optional protocol, a host name, IPv4 or [IPv6] address, a port.
ADDRESS = re.compile(
    r"(?:(?:tcp|tls|ws|wss|ucx)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):\d{1,5}"
)


def check_address(address) -> str:
    """A Dask scheduler address such as ``tcp://127.0.0.1:8786`` (InputError otherwise)."""
    if not isinstance(address, str) or not ADDRESS.fullmatch(address):
        raise InputError(
            f"--scheduler {_given(address)}: not a scheduler address; give one such as "
            f"tcp://127.0.0.1:8786 (what 'dask scheduler' prints)"
        )
    return address


def _cores() -> int:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _on_dask(client, settings: dict, cases: list[Case], fingerprint: str) -> Iterator[list[str]]:
    """Each case's cells, in the order the cluster finishes them."""
    from distributed import as_completed

    futures = {
        client.submit(_run_case, settings, tuple(c), key=f"lapform-case-{fingerprint}-{c.id}"): c
        for c in cases
    }
    try:
        for fut in as_completed(list(futures), loop=client.loop):
            case = futures[fut]
            if fut.status == "finished":
                cells = fut.result()
            else:
                try:
                    err = fut.exception()
                except BaseException as e:  # a cancelled future raises instead
                    err = e
                cells = _error_cells(case, err)
            fut.release()
            yield cells
    finally:
        with contextlib.suppress(Exception):
            client.cancel(list(futures))


def _in_process(settings: dict, cases: list[Case]) -> Iterator[list[str]]:
    for c in cases:
        yield _run_case(settings, tuple(c))


# --------------------------------------------------------------------------- progress


class _Bar:
    """A plain-text progress bar on stderr: redrawn in place on a terminal, else a line
    every tenth of the run."""

    def __init__(self, total: int, done: int, stream=None):
        self.total, self.done, self.start_done = total, done, done
        self.failed = self.errors = 0
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = -1
        self.open = False  # a line drawn on a terminal without its newline

    def close(self) -> None:
        """End a line left open on a terminal (an interrupted run)."""
        if self.tty and self.open:
            print(file=self.stream, flush=True)
            self.open = False

    def __call__(self, done: int, total: int, row: dict) -> None:
        self.done = done
        if not row["ok"]:
            self.failed += 1
        if row["cause"] == "error":
            self.errors += 1
        ran = done - self.start_done
        rate = ran / max(time.perf_counter() - self.t0, 1e-9)
        eta = (total - done) / rate if rate > 0 else math.inf
        width = 30
        fill = int(width * done / max(total, 1))
        text = (
            f"lapform: campaign [{'#' * fill}{'.' * (width - fill)}] {done}/{total} cases, "
            f"{self.failed} failed ({self.errors} errors), {rate:.2f} cases/s"
            + (f", {eta:.0f} s left" if math.isfinite(eta) and done < total else "")
        )
        if self.tty:
            end = "\n" if done == total else ""
            print("\r" + text, end=end, file=self.stream, flush=True)
            self.open = done < total
        else:
            step = int(10 * done / max(total, 1))
            if step != self.last or done == total:
                self.last = step
                print(text, file=self.stream, flush=True)


# --------------------------------------------------------------------------- the result


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """What a campaign run produced.

    Attributes
    ----------
    spec : CampaignSpec
    rows : list of dict
        One typed row per case of the spec, in grid order (see ``COLUMNS``).
    table : Path or None
        ``results.csv``.
    summary_html, summary_json : Path or None
        The summary page and its numbers (written when every case has run).
    ran : int
        Cases run by this call.
    resumed : int
        Cases found finished in the table and not run again.
    wall_time : float
        Seconds this call took (cluster start and summary included).
    where : str
        ``"in-process"``, ``"local cluster"`` or ``"scheduler ADDRESS"``.
    workers : int
    """

    spec: CampaignSpec
    rows: list = field(repr=False)
    table: Path | None
    summary_html: Path | None
    summary_json: Path | None
    ran: int
    resumed: int
    wall_time: float
    where: str
    workers: int

    @property
    def errors(self) -> list[dict]:
        """The rows of cases that raised."""
        return [r for r in self.rows if r["cause"] == "error"]

    @property
    def ok(self) -> int:
        """How many cases passed every verdict."""
        return sum(1 for r in self.rows if r["ok"])

    def groups(self) -> list[dict]:
        """Per (family, fault, n): cases, two-rooted, stable and ok counts, margins."""
        from ._campaign_report import groups

        return groups(self.rows)

    def summary(self) -> str:
        """A short account: counts, rates per group, failure causes, where it ran."""
        from ._campaign_report import text_summary

        return text_summary(self)

    def to_dict(self) -> dict:
        """JSON-safe numbers of the run (the summary's ``summary.json``)."""
        from ._campaign_report import summary_dict

        return summary_dict(self)


# --------------------------------------------------------------------------- the run


def campaign(
    spec,
    out_dir,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    in_process: bool = False,
    progress=None,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> CampaignResult:
    """Run every case of a campaign spec and write its table and summary.

    Parameters
    ----------
    spec : CampaignSpec, dict or path
        The spec (see the module notes), its parsed TOML tables, or its file.
    out_dir : str or os.PathLike
        The folder for ``results.csv``, ``campaign.json``, ``summary.html`` and
        ``summary.json`` (created when missing). Cases already in its table are not run
        again.
    workers : int, optional
        Processes of the local Dask cluster (default: every core this process may use).
    scheduler : str, optional
        The address of a running Dask scheduler (``tcp://host:8786``) to use instead.
    in_process : bool
        Run the cases one after another from this process, without Dask (each in the
        helper process that stops a case at its time budget, see the module notes).
    progress : bool or callable, optional
        ``True``: a progress bar on stderr; a callable is called as
        ``progress(done, total, row)`` after each case.
    connect_timeout : float
        Seconds to wait for the scheduler and its first worker (at most
        ``MAX_CONNECT_TIMEOUT``, a day; used with ``scheduler`` only).

    Returns
    -------
    CampaignResult

    Raises
    ------
    InputError
        A bad spec, a folder holding a campaign of other settings or anything the
        campaign did not write (see the module notes), conflicting options, or a
        scheduler that cannot be reached (nothing is written then).

    Notes
    -----
    A local cluster has one single-threaded worker process per core; each case is one
    task, run in the worker's helper process (started with its first case, ended when
    the worker ends or after ``HELPER_IDLE`` seconds without a case). The table is
    appended to as cases finish, so on Ctrl-C (``KeyboardInterrupt``)
    it holds every finished case and the next call resumes; the summary is written
    only once every case has run.

    Examples
    --------
    >>> import lapform, tempfile
    >>> spec = {"campaign": {"n": [5], "seeds": 2, "faults": ["none", "link"]}}
    >>> out = lapform.campaign(spec, tempfile.mkdtemp(), in_process=True)
    >>> len(out.rows), out.ran, [r["fault"] for r in out.rows]
    (4, 4, ['none', 'none', 'link', 'link'])
    >>> out.rows[0]["two_rooted"], out.rows[0]["stable"]
    (True, True)
    """
    t0 = time.perf_counter()
    spec = _as_spec(spec)
    chosen = [
        name
        for name, on in (
            ("workers", workers is not None),
            ("scheduler", scheduler is not None),
            ("in_process", bool(in_process)),
        )
        if on
    ]
    if len(chosen) > 1:
        raise InputError(
            f"give one of workers, scheduler and in_process, not {' and '.join(chosen)}"
        )
    if workers is not None:
        workers = as_int(workers, "workers", minimum=1, maximum=1024)
    if scheduler is not None:
        check_address(scheduler)
    connect_timeout = as_float(
        connect_timeout, "connect_timeout", positive=True, maximum=MAX_CONNECT_TIMEOUT
    )
    if progress is True:
        bar = None  # made once the totals are known
    elif progress is None or progress is False:
        progress = None
    elif not callable(progress):
        raise InputError(
            f"progress must be True, False, None or a callable, got {_given(progress)}"
        )

    folder = _Folder(Path(out_dir), spec)
    folder.read()
    cases = spec.cases()
    pending = [c for c in cases if c.id not in folder.rows]
    total = len(cases)
    resumed = total - len(pending)
    if progress is True:
        bar = _Bar(total, resumed)
        progress = bar
    settings = spec.settings()
    done = resumed
    info = {"where": "in-process", "workers": 1}

    @contextlib.contextmanager
    def runner():
        if in_process or not pending:
            yield _in_process(settings, pending)
            return
        with _dask_client(workers, scheduler, connect_timeout, info) as client:
            yield _on_dask(client, settings, pending, spec.fingerprint)

    try:
        with runner() as results:
            try:
                folder.open()
            except OSError as err:
                raise InputError(
                    f"{folder.out}: cannot write the campaign there ({err.strerror or err}); "
                    f"give a folder it can write in"
                ) from None
            for cells in results:
                folder.append(cells)
                done += 1
                if progress is not None:
                    progress(done, total, _typed(cells))
    finally:
        folder.close()
        if isinstance(progress, _Bar):
            progress.close()
    order = {c.id: k for k, c in enumerate(cases)}
    rows = sorted(folder.rows.values(), key=lambda r: (order.get(r[0], len(order)), r[0]))
    folder.rewrite(rows)
    typed = [_typed(r) for r in rows if r[0] in order]
    result = CampaignResult(
        spec=spec,
        rows=typed,
        table=folder.table,
        summary_html=folder.out / "summary.html",
        summary_json=folder.out / "summary.json",
        ran=len(pending),
        resumed=resumed,
        wall_time=0.0,
        where=info["where"],
        workers=info["workers"],
    )
    object.__setattr__(result, "wall_time", time.perf_counter() - t0)
    from ._campaign_report import summary_is_current, write_summary

    # a rerun with nothing left to run keeps the summary of the run that finished the grid
    if pending or not summary_is_current(result):
        write_summary(result)
    return result
