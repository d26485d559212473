"""The ``"auto"`` method: every constructive candidate and the ``"nlp"`` search.

The candidate stage with the baselines (``_ballantine.candidates``), the search of
``"nlp"`` from them (``_nlp.search``), and the best verified one among them all.
"""

from __future__ import annotations

from dataclasses import replace

from . import _ballantine, _nlp
from ._problem import BlockProblem, Candidates, DesignOptions, Method

__all__: list[str] = []


def design_block(problem: BlockProblem, options: DesignOptions) -> Candidates:
    """The ``"auto"`` method: the constructive candidates and the search, all chosen among.

    Parameters
    ----------
    problem : BlockProblem
    options : DesignOptions
        Those of ``"nlp"``.

    Returns
    -------
    Candidates
        The constructive candidates (with the baselines) and ``"nlp"``, every one of
        them in the pool.
    """
    found = _nlp.search(problem, options, _ballantine.candidates(problem, baselines=True))
    return replace(found, pool=tuple(found.points))


#: ``"auto"`` reads what ``"nlp"`` reads.
METHOD = Method("auto", design_block, options=_nlp.METHOD.options)
