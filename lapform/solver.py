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
    """

    solver: str
    status: str
    solve_time: float
    iterations: int | None = None
    problems: int = 1

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return asdict(self)
