"""What the gain-design methods share: the block problem, the results, the declaration.

Every method is one :class:`Method`: ``design(problem, options)`` on a
:class:`BlockProblem` under the checked :class:`DesignOptions`, returning the
:class:`Candidates` it evaluated and the pool it chooses among, the way
``scipy.optimize.minimize`` dispatches to one private function per method. The
constructions and solvers inside a method return one :class:`Candidate` each.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..exceptions import LapformError
from ._region import Region

__all__: list[str] = []


@dataclass(frozen=True, eq=False)
class Candidate:
    """One design point that a construction or a solver returned, with what it cost.

    Attributes
    ----------
    d : ndarray of complex, shape (k,), or None
        The follower gains of the block, within the bound; None when the solver reached
        no usable point.
    iterations : int
        Eigen-solves of a construction, solver iterations, SDP solves or LP steps.
    evaluations : int
        Counted eigen-decompositions of a search (a polish inside a construction).
    order : ndarray of int or None
        The follower order of the pivoted construction (positions in the block).
    status : str
        The solver's final status ("" for a construction).
    notes : tuple of str
        What the design's notes should say about this run.
    timed_out : bool
        Whether the wall-time cap stopped the run before its counts ran out.
    lower_bound : float or None
        A certified lower bound on the margin of ``d`` (an LMI certificate).
    """

    d: np.ndarray | None
    iterations: int = 0
    evaluations: int = 0
    order: np.ndarray | None = None
    status: str = ""
    notes: tuple[str, ...] = ()
    timed_out: bool = False
    lower_bound: float | None = None


#: Relative distance kept from the region's boundary when D is scaled into it.
SCALE_SAFETY = 1e-7
#: What the InfeasibleError of a method that does not search inside the region suggests.
AUTO_HINT = "use method='auto', which searches inside the region"


def in_region(a: np.ndarray, d: np.ndarray, region: Region) -> tuple[np.ndarray, float]:
    """d scaled down into the region's scaling conditions, and the margin it keeps.

    −inf when d is unstable or breaks the damping sector (which scaling cannot mend).
    """
    try:
        lam = np.linalg.eigvals(d[:, None] * a)
    except np.linalg.LinAlgError:
        return d, -math.inf
    if not np.all(np.isfinite(lam)):
        return d, -math.inf
    m = float(lam.real.min())
    if m <= 0 or not region.active:
        return d, m
    # a hair inside the boundary: the rescaled spectrum is recomputed, with rounding
    s = region.scale_factor(lam, safety=SCALE_SAFETY)
    if s is None:
        return d, -math.inf
    return d * s, m * s


@dataclass(frozen=True, eq=False)
class BlockProblem:
    """One strongly connected block of L_ff whose followers' gains are designed.

    Attributes
    ----------
    a : ndarray of complex, shape (k, k)
        The block L_bb, dense.
    bound : float
        The bound |d_i| <= bound.
    region : Region
        The deployment region every eigenvalue of D_b L_bb is designed into.
    deadline : float
        The wall-time safety cap, as a reading of ``time.perf_counter``.
    """

    a: np.ndarray
    bound: float
    region: Region
    deadline: float

    @property
    def k(self) -> int:
        """The block's followers."""
        return self.a.shape[0]


@dataclass(frozen=True)
class DesignOptions:
    """The checked settings of one design, shared by the whole and block-wise paths.

    The arguments of :func:`~lapform.design_gains` of the same names, checked; ``effort``
    is the block's share on the block-wise path and ``time_cap`` the time left (s).
    """

    method: str
    bound: float
    seed: int
    effort: int | None
    starts: int | None
    region: Region
    nlp_solver: str
    sdp_iterations: int
    solver: str
    time_cap: float
    workers: int = 1
    relative_error: float = 0.0
    min_scaling: float = 1.0

    @property
    def robust(self) -> bool:
        """Whether the design is made to survive gain errors or saturation."""
        return self.relative_error > 0 or self.min_scaling < 1


@dataclass(frozen=True, eq=False)
class Candidates:
    """What a method found on one block: every candidate it evaluated, and its choice.

    Attributes
    ----------
    points : dict of str to ndarray
        Each candidate's follower gains, scaled into the region (:func:`in_region`).
    values : dict of str to float
        The margin each keeps in the region (−inf: unstable, or off the damping sector).
    pool : tuple of str
        The candidates the method chooses among, in the order ties are broken.
    iterations, evaluations : int
        Eigen-solves and solver iterations, and counted eigen-decompositions, in all.
    status : str
        The status the design's stats report.
    timed_out : bool
        Whether the wall-time cap stopped a run before its counts ran out.
    notes : tuple of str
        What the design's notes say about the runs.
    order : ndarray of int or None
        The pivoted Ballantine follower order (positions in the block).
    lower_bound : float or None
        A certified lower bound on the margin of the ``"sdp"`` candidate.
    solvers : dict of str to str
        The solver the stats name when a candidate is chosen (default "constructive").
    hint : str
        What the InfeasibleError suggests when no candidate of the pool is usable.
    degenerate : LapformError or None
        Why the pivoted construction failed, raised when nothing at all is stable.
    near : dict of str to ndarray
        Further points the search reached off the damping sector, which that error
        quotes when they are the closest to it.
    """

    points: dict[str, np.ndarray]
    values: dict[str, float]
    pool: tuple[str, ...] = ()
    iterations: int = 0
    evaluations: int = 0
    status: str = "optimal"
    timed_out: bool = False
    notes: tuple[str, ...] = ()
    order: np.ndarray | None = None
    lower_bound: float | None = None
    solvers: dict[str, str] = field(default_factory=dict)
    hint: str = ""
    degenerate: LapformError | None = None
    near: dict[str, np.ndarray] = field(default_factory=dict)

    def add(self, problem: BlockProblem, name: str, run: Candidate, **changes) -> Candidates:
        """These candidates with ``run``'s point as the candidate ``name``.

        Parameters
        ----------
        problem : BlockProblem
            The block, whose region the point is scaled into.
        name : str
            The candidate's name.
        run : Candidate
            The point (none added when it has none), whose iterations, evaluations,
            notes and time cap are added to these.
        **changes
            Further fields replaced (``status``, ``solvers``, ``hint``, ...).

        Returns
        -------
        Candidates
        """
        points, values = dict(self.points), dict(self.values)
        if run.d is not None:
            points[name], values[name] = in_region(problem.a, run.d, problem.region)
        return replace(
            self,
            points=points,
            values=values,
            iterations=self.iterations + run.iterations,
            evaluations=self.evaluations + run.evaluations,
            notes=self.notes + run.notes,
            timed_out=self.timed_out or run.timed_out,
            **changes,
        )


@dataclass(frozen=True)
class Method:
    """A gain-design method: its implementation and the options it reads.

    Attributes
    ----------
    name : str
        The ``method`` of :func:`~lapform.design_gains`.
    design : callable
        ``design(problem, options)``: the :class:`Candidates` of one
        :class:`BlockProblem` under the :class:`DesignOptions`.
    options : tuple of str
        The options of :func:`~lapform.design_gains` that only some methods read
        (``effort``, ``starts``, ``nlp_solver``, ``sdp_iterations``, ``solver``) which
        this one reads; the others, given away from their defaults, are named ignored.
    checks : tuple of (str, callable)
        The method's own checks of its options, ``check(value) -> value``, run after
        the checks every method shares (an SDP solver must be installed).
    """

    name: str
    design: Callable[[BlockProblem, DesignOptions], Candidates]
    options: tuple[str, ...] = ()
    checks: tuple[tuple[str, Callable[[Any], Any]], ...] = ()

    def check(self, option: str, value: Any) -> Any:
        """``value`` of ``option`` through the method's own checks of it (InputError)."""
        for name, check in self.checks:
            if name == option:
                value = check(value)
        return value
