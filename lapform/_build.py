"""One way to build a scenario's closed loop: weights → H → gains → FormationSystem.

:func:`~lapform.design` returns the system :func:`build_system` builds; the pipeline
(``lapform.pipeline.analyse``, behind the command line) and the campaign run the same
steps one at a time, so that they can time each one and record a failure instead of
raising it. The rules:

- Weights: the least-norm design on the scenario's graph and shape. A scenario that also
  gives its Laplacian uses that one, unless it equals the design to 1e-12 relative (a
  file written by ``lapform design``): then the designed object is used, so that an exact
  proof rebuilds the exact least-norm weights rather than the rounded floats.
- H: the scenario's velocity Laplacian, else unit weights on its velocity graph, dense.
- Gains: the scenario's ``d``, else :func:`~lapform.design_gains` with its ``[gains]``
  options. Gains designed next to the scenario's own are bounded by ``[gains] bound``,
  else by the largest |d| the scenario gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exceptions import InputError

__all__ = ["SystemBuild", "build_system"]

#: Relative tolerance under which a given Laplacian is taken for the least-norm design.
SAME_AS_DESIGN = 1e-12


@dataclass(frozen=True, eq=False)
class SystemBuild:
    """What :func:`build_system` built, step by step.

    Attributes
    ----------
    laplacian : ComplexLaplacian
        The position Laplacian L the system uses: the scenario's own, or the least-norm
        design (when the scenario gives none, or gives one equal to it).
    designed : ComplexLaplacian
        The least-norm design on the scenario's graph and shape.
    gain_design : GainDesign or None
        The designed gains, when a design was run.
    gains : ndarray of complex, shape (n,)
        The gains d the system uses (the scenario's own when it gives them).
    velocity_laplacian : ndarray of float, shape (n, n)
        The velocity Laplacian H the system uses.
    system : FormationSystem
        The closed loop.
    notes : tuple of str
        How the pieces were chosen (e.g. the given weights replaced by the design).
    """

    laplacian: object
    designed: object
    gain_design: object
    gains: np.ndarray
    velocity_laplacian: np.ndarray
    system: object
    notes: tuple[str, ...] = ()


def build_system(scenario, *, design_gains: bool | None = None) -> SystemBuild:
    """Build a scenario's closed loop, designing what the scenario does not give.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario, or a file path / built-in name for :func:`~lapform.load_scenario`.
    design_gains : bool, optional
        ``None`` (default): design gains only when the scenario gives none. ``True``:
        design them even when it gives its own, bounded as the module notes say (the
        system still uses the scenario's gains; the design is ``gain_design``, to compare
        with them). ``False``: never design; the scenario must give its gains.

    Returns
    -------
    SystemBuild

    Raises
    ------
    NotTwoRootedError
        The position graph is not two-rooted from the scenario's leaders.
    DegenerateDesignError
        The graph and shape admit no Laplacian of rank n − 2, or no follower order lets
        the gain design start.
    GraphConditionError
        A follower the leaders do not reach in the velocity graph.
    InfeasibleError
        No stabilising gains (in the ``[gains]`` region), or ``[weights]`` constraints
        no weights meet.
    InputError
        ``design_gains=False`` for a scenario that gives no gains; bad design options.

    Examples
    --------
    >>> import lapform
    >>> b = lapform.build_system("paper-five")
    >>> b.gain_design is None, b.laplacian is b.designed, b.system.n
    (True, False, 5)
    """
    from ._validation import as_bool
    from .gains import design_gains as run_gain_design

    if design_gains is not None:
        design_gains = as_bool(design_gains, "design_gains")
    scenario = _scenario(scenario)
    laplacian, designed, notes = _weights(scenario)
    h = _velocity(scenario)
    gain_design = None
    if _wants_gain_design(scenario, design_gains):
        gain_design = run_gain_design(laplacian, **_gain_options(scenario))
    system = _system(scenario, laplacian, gain_design, h)
    return SystemBuild(
        laplacian=laplacian,
        designed=designed,
        gain_design=gain_design,
        gains=system.d,
        velocity_laplacian=system.H,
        system=system,
        notes=notes,
    )


# ------------------------------------------------------------------- the steps, one by one


def _scenario(scenario):
    import os

    from ._validation import _given
    from .scenario import Scenario, load_scenario

    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        raise InputError(
            f"expected a Scenario, a scenario file path or a built-in scenario name, got "
            f"{_given(scenario)}; a Laplacian with its gains is "
            f"lapform.FormationSystem(L, gains, H)"
        )
    return load_scenario(scenario)


def _weights(scenario) -> tuple[object, object, tuple[str, ...]]:
    """``(laplacian used, least-norm design, notes)``; raises what the design raises."""
    from .weights import design_weights, laplacian_from_matrix

    designed = design_weights(
        scenario.position_graph,
        scenario.formation,
        leaders=scenario.leaders,
        **scenario.weight_options,
    )
    if scenario.position_laplacian is None:
        return designed, designed, ()
    given = laplacian_from_matrix(
        scenario.position_laplacian, scenario.formation, leaders=scenario.leaders
    )
    dev = float(np.abs(given.dense() - designed.dense()).max())
    if dev <= SAME_AS_DESIGN * max(1.0, float(np.abs(designed.values).max())):
        # a file written by `lapform design`: its floats are the least-norm weights
        note = (
            f"the scenario's weights are the least-norm design to {dev:.1e}; the "
            f"exact least-norm weights are used for the proofs"
        )
        return designed, designed, (note,)
    return given, designed, ()


def _velocity(scenario) -> np.ndarray:
    """The dense H; GraphConditionError for a follower the leaders do not reach."""
    from .weights import velocity_laplacian

    if scenario.velocity_laplacian is not None:
        return np.asarray(scenario.velocity_laplacian)
    h = velocity_laplacian(scenario.velocity_graph, n=scenario.n, leaders=scenario.leaders)
    return h.toarray() if hasattr(h, "toarray") else np.asarray(h)


def _wants_gain_design(scenario, design_gains: bool | None) -> bool:
    if design_gains is None:
        return scenario.gains is None
    if not design_gains and scenario.gains is None:
        raise InputError(
            f"{scenario.source or scenario.name}: the scenario gives no gains [gains] d, so "
            f"they must be designed; pass design_gains=None or True"
        )
    return bool(design_gains)


def _gain_options(scenario) -> dict:
    """The ``design_gains`` keywords: ``[gains]``, bounded by the given gains by default."""
    opts = dict(scenario.gain_options)
    if scenario.gains is not None and "bound" not in opts:
        opts["bound"] = float(np.abs(scenario.gains).max())
    return opts


def _deployed_gains(scenario, gain_design, use_designed: bool = False):
    """``(gains, whose)``: the scenario's own gains, else (or with ``use_designed``) the
    GainDesign; ``whose`` is ``"scenario"`` or ``"designed"``."""
    if gain_design is not None and (use_designed or scenario.gains is None):
        return gain_design, "designed"
    return scenario.gains, "scenario"


def _system(scenario, laplacian, gain_design, h):
    """The FormationSystem of the scenario's gains, else of the designed ones."""
    from .system import FormationSystem

    return FormationSystem(laplacian, _deployed_gains(scenario, gain_design)[0], h)
