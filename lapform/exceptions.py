"""The lapform exception hierarchy.

Every error raised on purpose by lapform derives from :class:`LapformError`, and also
from the built-in exception a caller would naturally catch (``ValueError`` for bad input,
``RuntimeError`` for a computation that could not be completed, ``ArithmeticError`` for
numerical trouble), so ``except ValueError`` keeps working in generic code.
"""

from __future__ import annotations

__all__ = [
    "DegenerateDesignError",
    "GraphConditionError",
    "InfeasibleError",
    "InputError",
    "InvalidFormationError",
    "InvalidGraphError",
    "LapformError",
    "LapformWarning",
    "NoPathError",
    "NotTwoRootedError",
    "NumericalError",
    "ScenarioError",
]


class LapformError(Exception):
    """Base class of every error lapform raises on purpose."""


class InputError(LapformError, ValueError):
    """The input is malformed: wrong shape, type, range or a non-finite value."""


class InvalidGraphError(InputError):
    """A graph description is malformed (bad node index, self-loop, duplicate edge)."""


class InvalidFormationError(InputError):
    """A formation shape is malformed (non-finite or coinciding points)."""


class ScenarioError(InputError):
    """A scenario file cannot be read or does not follow the scenario schema.

    Attributes
    ----------
    source : str or None
        The file (or built-in scenario name) the error comes from.
    key : str or None
        The dotted key path inside the file, e.g. ``"formation.points"``.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        where = ""
        if source is not None:
            where = f"{source}: "
        if key is not None:
            where += f"[{key}] "
        super().__init__(where + message)


class GraphConditionError(LapformError, ValueError):
    """A sensing graph lacks a property the control law needs (e.g. reachability)."""


class NotTwoRootedError(GraphConditionError):
    """The sensing graph is not two-rooted from the chosen leaders.

    Attributes
    ----------
    result : TwoRootedResult or None
        The failed check, with its witness, when one was computed.
    """

    def __init__(self, message: str, *, result=None):
        self.result = result
        super().__init__(message)


class DegenerateDesignError(LapformError, ValueError):
    """The graph and shape admit no Laplacian with the required rank (a degenerate pair)."""


class InfeasibleError(LapformError, RuntimeError):
    """An optimisation problem has no solution under the requested constraints."""


class NoPathError(LapformError, RuntimeError):
    """A path planner found no route for the formation's radius.

    Attributes
    ----------
    radius : float
        The formation radius (metres) that was planned for.
    max_radius : float or None
        The largest radius for which a route between the same start and goal exists (the
        clearance of the widest route's narrowest point), or ``None`` when start and goal
        are not connected through free space at all.
    """

    def __init__(self, message: str, *, radius: float, max_radius: float | None):
        self.radius = radius
        self.max_radius = max_radius
        super().__init__(message)


class NumericalError(LapformError, ArithmeticError):
    """A computation lost accuracy (rank loss, ill-conditioning, an inaccurate solver)."""


class LapformWarning(UserWarning):
    """Something was accepted but deserves the user's attention."""
