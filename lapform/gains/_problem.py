"""The types the gain-design methods share: what a construction or a solver returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
