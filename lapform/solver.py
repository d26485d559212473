"""Solver metadata shared by every optimisation-based design."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["INACCURATE", "INFEASIBLE", "OPTIMAL", "SolverStats"]

# solve_quietly is shared by the SDP designs and the robust margin, not re-exported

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


def solve_quietly(prob, solver: str) -> None:
    """``prob.solve(solver=solver)`` in its documented steps, without the inaccuracy warning.

    ``Problem.solve`` ends in ``unpack_results``, which warns (UserWarning) on an
    inaccurate or infeasible-or-unbounded status. Its callers (the SDP gain design, the
    diagonal-Lyapunov saturation bound) read the status and re-verify the point from
    eigenvalues anyway, and only a process-wide warnings filter could hide that warning,
    which is not thread-safe; so the solution is inverted and unpacked directly, and a
    solver error is raised as ``unpack_results`` raises it.
    """
    import cvxpy as cp

    opts: dict = {}  # the solver options prob.solve(solver=solver) passes on: none
    data, chain, inverse = prob.get_problem_data(solver, solver_opts=opts)
    raw = chain.solve_via_data(prob, data, solver_opts=opts)
    solution = chain.invert(raw, inverse)
    if solution.status in cp.settings.ERROR:
        raise cp.error.SolverError(f"solver {solver!r} failed")
    prob.unpack(solution)
