"""Solver metadata shared by every optimisation-based design."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["INACCURATE", "INFEASIBLE", "OPTIMAL", "SolverStats"]

OPTIMAL = "optimal"
INACCURATE = "optimal_inaccurate"
INFEASIBLE = "infeasible"


@dataclass(frozen=True)
class SolverStats:
    """What a numerical solver reported, kept beside the checked result.

    Attributes
    ----------
    solver : str
        Solver name, e.g. ``"CLARABEL"`` or ``"closed-form"``.
    status : str
        The solver's final status.
    solve_time : float
        Wall time in seconds.
    iterations : int or None
        Iterations, where the solver reports them.
    problems : int
        Number of problems solved.
    evaluations : int or None
        Function evaluations (e.g. eigen-decompositions), where counted.
    time_capped : bool
        Whether a wall-time safety cap stopped the solver before its counts ran out (the
        result then depends on the machine's speed).
    """

    solver: str
    status: str
    solve_time: float
    iterations: int | None = None
    problems: int = 1
    evaluations: int | None = None
    time_capped: bool = False

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return asdict(self)
