"""Campaigns: the design pipeline over a grid of random teams, run on Dask.

A campaign spec is one TOML file::

    [campaign]
    name = "faults"                  # optional: the summary's title (default: the file's)
    description = "..."              # optional
    family = ["random"]              # graph families (see FAMILIES)
    n = [8, 12]                      # team sizes, leaders included
    seeds = 4                        # per (family, n): seeds 0..3, or a list [0, 5, 9]
    bound = 10.0                     # |d_i| <= bound; a number or a list
    delay = 0.0                      # deployment region: uniform delay τ (s); 0 = none
    sample_period = 0.0              # loop period h (s); 0 = none; numbers or lists
    faults = ["none", "link"]        # none | link | robot
    seed = 0                         # the root of every case's random numbers

    [gains]                          # design_gains options, small and fast by default
    method = "auto"
    starts = 2                       # random NLP starts besides the constructive ones
    effort = 400                     # eigen-decompositions of the NLP
    slack = 0.1
    time_budget = 120.0              # wall-time safety cap (s); a case it stops says so

    [simulation]
    time_constants = 10.0            # simulated time: this many 1/decay_rate
    max_duration = 1000.0            # but at most this long (s)
    samples = 201
    tolerance = 0.01                 # converged: final error <= tolerance x initial
    leader_velocity = "0.5+0.5j"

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

The shape is n random points in a square of side 4√n m, at least 0.5 m apart, and the
robots start at random points of a square twice that size. Faults:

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
is recorded in the case's ``time_capped`` column. So an in-process run and a Dask run
give the same table, and ``CampaignSpec.run_case(id)`` (``lapform campaign SPEC --case
ID``) reproduces one row on its own.

Each case runs the pipeline on its (faulted) team: two-rootedness, least-norm weights and
their verification, gains, the numeric certificate, the deployment region when one is
set, and a simulation from random positions. A verdict that fails (a fault that leaves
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
``no convergence``, ``error``), its ``reason`` in words, and the ``error`` text of a case
that raised. A step that was not reached leaves its cells empty.

Results go to ``DIR/results.csv``, one line per case, appended and flushed as each case
finishes, so an interrupted campaign resumes where it stopped (a partial last line is
dropped, finished cases are not run again) and a rerun adds no duplicate rows. When every
case has run, the table is rewritten in grid order and ``DIR/summary.html`` (a
self-contained page with the success rate and the margin against n, per family and fault,
and the failure causes) and ``DIR/summary.json`` are written.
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
from typing import NamedTuple

from ._validation import _given, as_choice, as_float, as_int, as_point
from .exceptions import InputError, ScenarioError

__all__ = ["CampaignResult", "CampaignSpec", "campaign", "load_campaign"]

#: Bumped when a column changes meaning; a table of another format is not resumed.
TABLE_FORMAT = 1
#: Largest team size of a campaign case.
MAX_N = 1000
#: Most seeds per (family, n), and most cases in one campaign.
MAX_SEEDS = 100_000
MAX_CASES = 1_000_000
#: Seconds to wait for a scheduler (and for its first worker) by default.
CONNECT_TIMEOUT = 5.0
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
        """Run one case here and return its row (typed; see ``COLUMNS``)."""
        case = self.case(case_id)
        return _typed(_run_case(self.settings(), tuple(case)))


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


def _build(data: dict, source: str) -> CampaignSpec:
    from .gains._design import MAX_STARTS, METHODS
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
    bounds = read("bound", (10.0,), lambda v, k: as_float(v, k, positive=True))
    delays = read("delay", (0.0,), lambda v, k: as_float(v, k, minimum=0.0))
    periods = read("sample_period", (0.0,), lambda v, k: as_float(v, k, minimum=0.0))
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
        "slack": lambda v, k: as_float(v, k, minimum=0.0),
        "time_budget": lambda v, k: as_float(v, k, positive=True),
    }
    for sub, value in data.get("gains", {}).items():
        with _at(source, f"gains.{sub}"):
            gains[sub] = checks[sub](value, f"gains.{sub}")
    sim = dict(_SIM_DEFAULTS)
    checks = {
        "time_constants": lambda v, k: as_float(v, k, positive=True),
        "max_duration": lambda v, k: as_float(v, k, positive=True),
        "samples": lambda v, k: as_int(v, k, minimum=2, maximum=100_000),
        "tolerance": lambda v, k: as_float(v, k, positive=True),
        "leader_velocity": as_point,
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
    while True:  # distinct points, at least 0.5 m apart (a shape robots can hold)
        shape = rng.uniform(-side, side, case.n) + 1j * rng.uniform(-side, side, case.n)
        gaps = np.abs(shape[:, None] - shape[None, :]) + np.eye(case.n) * 1e9
        if gaps.min() >= 0.5:
            break
    positions = rng.uniform(-2 * side, 2 * side, case.n) + 1j * rng.uniform(
        -2 * side, 2 * side, case.n
    )
    gain_seed = int(rng.integers(0, 2**31))
    return edges, shape, positions, gain_seed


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
    """One case's row as table cells; never raises for an error inside the pipeline.

    It runs on Dask worker threads, so it touches no process-wide state: numpy's
    floating-point warnings are turned off with ``np.errstate`` (per thread), and the
    warnings module's filters are left alone (``catch_warnings`` swaps them for the
    whole process). The local cluster's workers ignore warnings from the start instead
    (``_quiet_warnings_plugin``); a scheduler's own workers log them.
    """
    import numpy as np
    from threadpoolctl import threadpool_limits

    case = Case(*case)
    row = _case_row(case)
    try:
        with threadpool_limits(limits=1), np.errstate(all="ignore"):
            _pipeline(settings, case, row)
    except Exception as err:
        row["cause"] = "error"
        row["error"] = f"{type(err).__name__}: {err}"
    if row["cause"] is None:
        row["cause"] = ""
    row["ok"] = row["cause"] == ""
    return [_text(row[name]) for name in NAMES]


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


def _pipeline(settings: dict, case: Case, row: dict) -> None:
    import numpy as np

    from . import _build
    from ._certify import certify
    from ._simulate import simulate
    from .exceptions import DegenerateDesignError, GraphConditionError, InfeasibleError
    from .gains import design_gains
    from .graph import check_two_rooted

    edges, shape, positions, gain_seed = _team(settings, case)
    edges, shape, positions, detail = _apply_fault(settings, case, edges, shape, positions)
    n = shape.size
    row.update(fault_detail=detail, robots=n, edges=int(edges.shape[0]))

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

    try:
        # one design per worker thread already: its starts run on this thread only
        gains = design_gains(lap, **{**_build._gain_options(scenario), "workers": 1})
    except (DegenerateDesignError, InfeasibleError) as err:
        row.update(cause="gains", reason=str(err))
        return
    row.update(
        gain_method=gains.method, margin=float(gains.margin), time_capped=gains.stats.time_capped
    )

    system = _build._system(scenario, lap, gains, h)
    cert = certify(system)
    row.update(
        stable=bool(cert.stable),
        formation_margin=float(cert.formation_margin),
        velocity_margin=float(cert.velocity_margin),
        decay_rate=float(cert.decay_rate),
        delay_margin=float(cert.delay_margin),
        max_sample_period=float(cert.max_sample_period),
    )
    if not cert.stable:
        row.update(cause="unstable", reason="a closed-loop pole with Re >= 0")
        return
    if case.delay or case.sample_period:
        short = []
        if case.delay and not cert.delay_margin > case.delay:
            short.append(f"delay margin {cert.delay_margin:.4g} s <= τ = {case.delay:g} s")
        if case.sample_period and not cert.max_sample_period > case.sample_period:
            short.append(
                f"max sample period {cert.max_sample_period:.4g} s <= h = {case.sample_period:g} s"
            )
        row["in_region"] = not short
        if short:
            row.update(cause="region", reason="; ".join(short))

    s = settings["simulation"]
    duration = min(s["max_duration"], s["time_constants"] / cert.decay_rate)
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


# --------------------------------------------------------------------------- the folder


class _Folder:
    """``results.csv`` and ``campaign.json`` of an output folder: read first, then written."""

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
        """Load the finished cases; refuse a folder of another campaign (InputError)."""
        out = self.out
        if os.path.lexists(out) and not out.is_dir():
            raise InputError(f"{out}: exists and is not a folder; give a folder for the campaign")
        if self.meta.is_file():
            try:
                meta = json.loads(self.meta.read_text(encoding="utf-8"))
                theirs = meta["fingerprint"]
            except (ValueError, KeyError, TypeError, UnicodeDecodeError):
                raise InputError(
                    f"{self.meta}: not a lapform campaign record; remove it or choose "
                    f"another folder"
                ) from None
            if theirs != self.spec.fingerprint:
                raise InputError(
                    f"{out}: holds a campaign with other settings ([gains], [simulation] or "
                    f"seed differ: {json.dumps(meta.get('settings'), sort_keys=True)}); its "
                    f"rows would not match this spec's, so choose another folder"
                )
        if not self.table.is_file():
            if os.path.lexists(self.table):
                raise InputError(f"{self.table}: is not a regular file")
            return
        data = self.table.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            self.cut = end  # an interrupted write: the partial last line goes
        lines = data[:end].decode("utf-8", errors="replace").splitlines()
        if not lines:
            return
        header = next(csv.reader([lines[0]]))
        if header != list(NAMES):
            raise InputError(
                f"{self.table}: its columns are not those of this lapform's campaign table "
                f"(format {TABLE_FORMAT}); choose another folder"
            )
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
        if self.rows and not self.meta.is_file():
            raise InputError(
                f"{self.table}: has finished cases but {self.meta.name} is missing, so the "
                f"settings they were computed with are unknown; restore it, or choose "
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
        self._fh = open(self.table, "ab")  # kept open for the appends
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
        Run the cases one after another in this process, without Dask.
    progress : bool or callable, optional
        ``True``: a progress bar on stderr; a callable is called as
        ``progress(done, total, row)`` after each case.
    connect_timeout : float
        Seconds to wait for the scheduler and its first worker.

    Returns
    -------
    CampaignResult

    Raises
    ------
    InputError
        A bad spec, a folder holding a campaign of other settings, conflicting options,
        or a scheduler that cannot be reached (nothing is written then).

    Notes
    -----
    A local cluster has one single-threaded worker process per core; each case is one
    task. The table is appended to as cases finish, so on Ctrl-C (``KeyboardInterrupt``)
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
    connect_timeout = as_float(connect_timeout, "connect_timeout", positive=True)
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
            folder.open()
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
