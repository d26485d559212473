"""The gain-design dispatcher: one public function, one private module per method.

:func:`design_gains` checks its arguments, splits L_ff into its strongly connected
blocks and designs each block with its method's implementation (a ``Method`` of
``_problem``: ``design(problem, options)``, declaring the options it reads):
``_ballantine``, ``_nlp``, ``_sdp`` and ``_auto``. Then it chooses the block's best
candidate among those the method offers, and verifies it from its recomputed spectrum.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from .._validation import _given, as_choice, as_float, as_int
from ..exceptions import DegenerateDesignError, InfeasibleError, InputError, LapformError
from ..solver import SolverStats
from . import _auto, _ballantine, _nlp, _sdp
from ._bfgs import MAX_WORKERS, default_workers
from ._nlp import default_effort, default_starts  # noqa: F401 (default_starts: analysis)
from ._problem import SCALE_SAFETY, BlockProblem, Candidates, DesignOptions, Method
from ._region import Region, as_region, spectrum_limits
from ._robust import (
    DEFAULT_MIN_SCALING,
    DEFAULT_RELATIVE_ERROR,
    RobustMargin,
    check_min_scaling,
    check_relative_error,
    robust_margin,
    robust_score,
)
from ._spectrum import follower_block, loop_eigvals
from ._spectrum import margin as _margin

__all__ = ["METHODS", "GainDesign", "default_effort", "design_gains"]

#: The implementation of each method and the options it declares, by name.
_IMPLEMENTATIONS: dict[str, Method] = {
    m.name: m for m in (_auto.METHOD, _ballantine.METHOD, _nlp.METHOD, _sdp.METHOD)
}
#: Gain design methods.
METHODS = tuple(_IMPLEMENTATIONS)
#: Local solvers of ``"nlp"``.
NLP_SOLVERS = ("bfgs", "ipopt")
#: Most random starting points accepted (each one is built before the search starts).
MAX_STARTS = 10_000
#: Largest gain bound: beyond it the spectrum's limits (delay margin, sample period)
#: underflow.
MAX_BOUND = 1e12
#: Smallest gain bound: below it the spectrum's limits overflow (the delay margin and the
#: sample period grow like 1/bound).
MIN_BOUND = 1e-12
#: Wall-time safety cap (s); results never depend on it unless it fires.
DEFAULT_TIME_CAP = 300.0


#: Above this many followers design_gains warns of its dense memory and time.
DENSE_WARN_FOLLOWERS = 1500
#: Bytes per entry of the k x k follower block the dense design holds at once: one
#: evaluation of the optimiser peaks at about 54 bytes per entry beyond the block
#: (measured at k = 1000), plus the block and the dense Laplacian it is cut from.
DENSE_BYTES_PER_ENTRY = 96


#: Margins below this fraction of the spectrum's radius are compared with the rounding
#: error of their eigenvalue (and the design is refused when they do not exceed it).
FRAGILE_MARGIN = 1e-8


@dataclass(frozen=True, eq=False)
class GainDesign:
    """A verified stabilising gain design.

    Attributes
    ----------
    d : ndarray of complex, shape (n,)
        The gains, one per agent; the leaders' entries are 1.
    margin : float
        min Re λ(D_f L_ff), recomputed from the eigenvalues.
    method : str
        The method (for ``"auto"``, the winning candidate: ``"nlp"``, ``"ballantine"``,
        ``"ballantine-plain"``, ``"uniform"``, ``"conjugate-phase"`` or ``"sdp"``).
    bound : float
        The bound |d_i| <= bound the design respects.
    leaders : tuple of int
    eigenvalues : ndarray of complex
        The spectrum of D_f L_ff, sorted by real part.
    stats : SolverStats
        Time, iterations, eigen-evaluations, status, and whether the time cap fired.
    region : Region
        The deployment region the spectrum was designed into (possibly empty).
    delay_margin, max_sample_period, damping, max_modulus : float
        The deployment numbers of the spectrum (see :func:`~lapform.deployment_limits`).
    lower_bound : float or None
        A certified lower bound on the margin from an LMI certificate (``"sdp"``).
    candidates : dict
        ``{candidate: margin kept in the region}`` for every candidate evaluated; for a
        robust design (``relative_error`` > 0 or ``min_scaling`` < 1) the robust score
        the choice was made by: the least of the worst margin found at the relative
        error and the worst scaled margin found divided by ``min_scaling``.
    order : tuple of int or None
        The pivoted Ballantine follower order (agent indices).
    notes : tuple of str
        What the user should know (an infeasible relaxation, a time cap that fired, a
        velocity loop outside the region, a fragile design).
    relative_error, min_scaling : float
        The gain errors |δ_i| <= relative_error and saturation scalings in
        [min_scaling, 1] the design was made to survive (0 and 1: the nominal design).
    robust : RobustMargin or None
        What survives them (:func:`~lapform.robust_margin`), for a robust design.
    """

    d: np.ndarray = field(repr=False)
    margin: float
    method: str
    bound: float
    leaders: tuple[int, int]
    eigenvalues: np.ndarray = field(repr=False)
    stats: SolverStats = field(repr=False)
    region: Region = field(default_factory=Region, repr=False)
    delay_margin: float = math.inf
    max_sample_period: float = math.inf
    damping: float = 0.0
    max_modulus: float = 0.0
    lower_bound: float | None = None
    candidates: dict = field(default_factory=dict, repr=False)
    order: tuple[int, ...] | None = field(default=None, repr=False)
    notes: tuple[str, ...] = field(default=(), repr=False)
    relative_error: float = 0.0
    min_scaling: float = 1.0
    robust: RobustMargin | None = field(default=None, repr=False)

    def __bool__(self) -> bool:
        return self.margin > 0

    @property
    def fragile(self) -> bool:
        """Whether the robust check found the design fragile (False for a nominal
        design, whose margin was already checked against its rounding error)."""
        return self.robust is not None and self.robust.fragile

    @property
    def ok(self) -> bool:
        """Stable, and not fragile under the errors it was designed for."""
        return self.stable and not self.fragile

    @property
    def stable(self) -> bool:
        """Whether the margin is positive."""
        return self.margin > 0

    def summary(self) -> str:
        """A short human-readable account."""
        lines = [
            f"gains ({self.method}, |d| <= {self.bound:g}): formation margin "
            f"min Re λ(D_f L_ff) = {self.margin:.6g} "
            f"({'stable' if self.stable else 'NOT stable'}), {self.stats.solve_time:.2f} s",
            f"  delay margin {self.delay_margin:.4g} s, max sample period "
            f"{self.max_sample_period:.4g} s, damping {self.damping:.3g}, max |λ| "
            f"{self.max_modulus:.4g}",
        ]
        if self.region.active:
            lines.append(f"  region: {self.region.describe()}")
        for i, z in enumerate(self.d):
            tag = " (leader)" if i in self.leaders else ""
            lines.append(f"  d[{i}] = {z.real:+.4f} {z.imag:+.4f}j{tag}")
        if self.lower_bound is not None:
            lines.append(f"  certified lower bound (LMI): {self.lower_bound:.6g}")
        if self.robust is not None:
            lines.extend("  " + line for line in self.robust.summary().splitlines())
        if len(self.candidates) > 1:
            lines.append(
                "  candidates: " + ", ".join(f"{k} {v:.4g}" for k, v in self.candidates.items())
            )
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form."""

        def num(v):
            return None if not math.isfinite(v) else float(v)

        return {
            "d": [[float(z.real), float(z.imag)] for z in self.d],
            "margin": self.margin,
            "method": self.method,
            "bound": self.bound,
            "leaders": list(self.leaders),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "stats": self.stats.to_dict(),
            "region": self.region.to_dict(),
            "delay_margin": num(self.delay_margin),
            "max_sample_period": num(self.max_sample_period),
            "damping": num(self.damping),
            "max_modulus": num(self.max_modulus),
            "lower_bound": self.lower_bound,
            "candidates": {k: num(v) for k, v in self.candidates.items()},
            "order": None if self.order is None else list(self.order),
            "notes": list(self.notes),
            "relative_error": self.relative_error,
            "min_scaling": self.min_scaling,
            "robust": None if self.robust is None else self.robust.to_dict(),
        }


def design_gains(
    laplacian,
    *,
    leaders=None,
    method: str = "auto",
    bound: float = 10.0,
    seed: int = 0,
    effort: int | None = None,
    starts: int | None = None,
    delay: float | None = None,
    sample_period: float | None = None,
    damping: float | None = None,
    max_modulus: float | None = None,
    slack: float | None = None,
    region: Region | dict | None = None,
    velocity_laplacian=None,
    nlp_solver: str = "bfgs",
    sdp_iterations: int = 5,
    solver: str = "CLARABEL",
    time_budget: float | None = DEFAULT_TIME_CAP,
    workers: int | None = None,
    relative_error: float = DEFAULT_RELATIVE_ERROR,
    min_scaling: float = DEFAULT_MIN_SCALING,
    robot=None,
) -> GainDesign:
    """Choose diagonal gains D that stabilise the follower loop with the largest margin.

    The margin min Re λ(D_f L_ff) is maximised under |d_i| <= bound and, when given, a
    deployment region for every eigenvalue λ of D_f L_ff: a uniform feedback delay τ
    (|arg λ| + τ'|λ| <= π/2), a sample period h (|1 − h'λ| <= 1), with τ' and h' the
    delay and period times (1 + slack); a damping sector (|Im λ| <= c·Re λ) and a speed
    limit (|λ| <= ρ). See :ref:`concepts-region`. By default the margin maximised is the
    one that survives what robots add: relative gain errors of 1 % on every robot and
    per-robot saturation down to a tenth of the command (``relative_error=0.01,
    min_scaling=0.1``, see :ref:`concepts-robust`); ``relative_error=0,
    min_scaling=1`` gives the nominal design, with the largest margin and no such
    guarantee.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like
        The complex Laplacian L (leader rows zero).
    leaders : pair of int, optional
        Default: the Laplacian's own leaders, or (0, 1) for a plain matrix.
    method : {"auto", "ballantine", "nlp", "sdp"}
        ``"ballantine"``: the better of the plain and the pivoted construction (and,
        when neither stabilises, the nested construction by halves; with a damping
        sector, also the construction whose spectrum is real, which meets any sector);
        ``"nlp"``: multi-start nonsmooth optimisation (``nlp_solver``) from the
        constructive candidates and ``starts`` random points; ``"sdp"``: the convex
        relaxation and Lyapunov iterations (small teams); ``"auto"``: every constructive
        candidate and ``"nlp"``, the best verified one.
    bound : float
        |d_i| <= bound for every follower (at most 1e12).
    seed : int
        Seed of the random starting points; the same inputs and seed give the same D
        where the eigenvalues are computed the same to the last bit (another LAPACK
        build can round the search to another local optimum, see the concepts guide).
    effort : int, optional
        Eigen-decompositions ``"nlp"`` may spend (default :func:`default_effort`); twice
        that with a damping sector the design without it does not meet, up to 2.9 times
        where that design cannot be moved into the sector (see Notes).
    starts : int, optional
        Random starting points of ``"nlp"`` besides the constructive candidates (default
        6, none above 200 followers): half the bound in modulus, with uniform phases
        below 64 followers and phases about the conjugate phase's above.
    delay, sample_period, damping, max_modulus : float, optional
        The deployment region (see :class:`~lapform.gains.Region`): τ and h in seconds,
        the slope c, ρ in 1/s; each from 1e-12 to 1e12.
    slack : float, optional
        Relative robustness for delay and sample period: the design stays stable up to
        (1 + slack) times them. Default 0.1 (or the slack of ``region``), at most 100.
    region : Region or dict, optional
        The region as one object instead of the four keywords.
    velocity_laplacian : (n, n) array_like, optional
        H; when given, the notes say whether H_ff alone (which D does not change) meets
        the region. It must have L's size, finite entries and zero leader rows.
    nlp_solver : {"bfgs", "ipopt"}
        BFGS with weak-Wolfe line search on a soft-min continuation (default), or
        CasADi/IPOPT on the soft-min (ignores the region until the final scaling).
    sdp_iterations : int
        Lyapunov iterations of ``"sdp"``.
    solver : str
        cvxpy solver for the SDP steps (Clarabel by default).
    time_budget : float or None
        A wall-time safety cap in seconds (default 300). Results depend only on the
        counts above; if the cap fires, ``notes`` and ``stats.time_capped`` say so.
    workers : int, optional
        Threads that run ``"nlp"``'s independent starts side by side (default: the CPUs
        this process may use, at most 4). Each start counts its own evaluations, so the
        result is the same for any number of workers; pass 1 where the caller already
        runs one design per core (a campaign).
    relative_error : float
        ε in [0, 1): design for the worst margin under complex relative gain errors
        d_i -> d_i(1 + δ_i), |δ_i| <= ε (calibration, rounding). ``"nlp"``'s BFGS then
        maximises the worst first-order margin min_k [Re λ_k − ε c_k |λ_k|] (c_k the
        structured condition number) and every candidate is ranked by the worst margin
        an error search finds. Default 0.01; 0 (with ``min_scaling=1``) designs for the
        nominal margin alone.
    min_scaling : float
        s_min in (0, 1]: keep the loop stable under constant per-robot scalings s_i in
        [s_min, 1] of the command (per-robot saturation): the worst scalings found are
        added to the objective as the search goes, and candidates are ranked by the worst
        scaled margin found too. Default 0.1; 1: no saturation. The result's ``robust`` holds
        what the design keeps (:func:`~lapform.robust_margin`); a design that a found
        error or scaling destabilises is ``fragile`` and says so in its notes.
    robot : Robot, optional
        The robots the design is for (:class:`~lapform.Robot`): the region comes from
        it (:meth:`~lapform.Robot.region`: its sample period, its delay, and |λ| <= a/s
        from its point's acceleration and speed), except the bounds given here, and
        the notes say which limit set which bound and why.

    Returns
    -------
    GainDesign

    Raises
    ------
    DegenerateDesignError
        L_ff is singular (so no D stabilises it), or no follower order gives nonzero
        leading principal minors and nothing else stabilises.
    InfeasibleError
        No D found with its spectrum in the region (the message names the binding
        condition and the best value reached), or no stabilising D at all.
    InputError
        Unknown method, bad bound, region or counts, malformed Laplacian (a plain matrix
        whose leader rows are not zero or whose rows do not sum to zero among them).

    Notes
    -----
    L_ff is split into the strongly connected components of the follower graph (in
    their order it is block triangular) and each block is designed on its own; only a
    block is ever held dense, so a sparse team of 10^5 robots whose blocks are small
    designs in seconds (its spectrum is checked block by block as well above 2000
    followers, by one dense eigen-decomposition below). The costs
    below are per block of k followers.

    Ballantine: O(k³) elimination plus one eigenvalue problem per follower and halving
    step (per chunk of k/32 followers above 200, within a counted budget). The nested
    construction costs O(k³ log k) plus its short polishes. Each ``"nlp"`` evaluation
    is one O(k³) eigen-decomposition with left and right vectors, so the default effort
    costs O(k³·effort). A damping sector is not changed by scaling D, so ``"nlp"`` first
    searches without it and keeps that design when it lies inside the sector (a sector
    that does not bind costs nothing); otherwise it searches again inside the sector,
    from that design and the other starts, with the same effort once more (the notes
    say so), after Gauss-Newton steps (at most 60 eigen-decompositions) that move that
    design into the sector to give the search a start inside it. Every sector can be
    met (Ballantine's theorem: some D makes every eigenvalue positive real), so on
    blocks of up to 64 followers the candidate ``"ballantine-real"`` has a real
    spectrum. Where those steps fail, a run of 30 % of the effort raises its margin in
    the sector, and two more runs of 30 % each, from that design and from the pivoted
    construction, raise the spectrum's least signed distance to the sector's two
    edges (positive inside); the points that reach the sector lead the search in it,
    the best first. Above 64 followers those two runs are the only way into a sector
    the design without it leaves, and narrow sectors there are often refused although
    a D exists (see the concepts guide). BLAS runs on one
    thread inside the design (threadpoolctl): small eigenproblems gain nothing from
    threads and a busy machine would slow them many times over. From 32 followers the
    starts are screened on ``workers`` threads and the polish computes each line-search
    trial together with the next one, counting only the trials a one-thread search
    uses: the same D, in about two thirds of the time on two cores.

    A margin below SLOW_MARGIN (1e-3) of the spectrum's median |λ| is stable but slow:
    the notes give the settling times of the slowest and the median modes.

    References
    ----------
    .. [1] C. S. Ballantine, "Stabilization by a diagonal matrix", Proc. AMS 25, 1970.
    .. [2] J. V. Burke, A. S. Lewis, M. L. Overton, "A robust gradient sampling
       algorithm for nonsmooth, nonconvex optimization", SIAM J. Optim. 15(3), 2005.
    .. [3] Z. Lin, L. Wang, Z. Han, M. Fu, "Distributed formation control of multi-agent
       systems using complex Laplacian", IEEE TAC 59(7), 2014.

    Examples
    --------
    >>> import lapform
    >>> L2 = lapform.load_scenario("paper-six").position_laplacian
    >>> g = lapform.design_gains(L2, method="ballantine", bound=4)
    >>> bool(g.margin > 0 and max(abs(g.d)) <= 4 + 1e-9)
    True
    >>> g = lapform.design_gains(L2, bound=4, sample_period=0.05, delay=0.03)
    >>> bool(g.max_sample_period >= 0.055 and g.delay_margin >= 0.033)
    True
    """
    implementation = _IMPLEMENTATIONS[as_choice(method, "method", METHODS)]
    method = implementation.name
    nlp_solver = as_choice(nlp_solver, "nlp_solver", NLP_SOLVERS)
    bound = as_float(bound, "bound", positive=True, minimum=MIN_BOUND, maximum=MAX_BOUND)
    seed = as_int(seed, "seed", minimum=0)
    if starts is not None:
        starts = as_int(starts, "starts", minimum=0, maximum=MAX_STARTS)
    sdp_iterations = as_int(sdp_iterations, "sdp_iterations", minimum=0)
    if not isinstance(solver, str):
        raise InputError(f"solver must be a cvxpy solver's name (a str), got {_given(solver)}")
    solver = implementation.check("solver", solver)
    if effort is not None:
        effort = as_int(effort, "effort", minimum=1)
    if time_budget is not None:
        time_budget = as_float(time_budget, "time_budget", positive=True)
    if workers is not None:
        workers = as_int(workers, "workers", minimum=1, maximum=MAX_WORKERS)
    relative_error = check_relative_error(relative_error)
    min_scaling = check_min_scaling(min_scaling)
    robot_note = None
    if robot is not None:
        sample_period, delay, max_modulus, robot_note = _robot_region(
            robot, region, sample_period=sample_period, delay=delay, max_modulus=max_modulus
        )
    region = as_region(
        region,
        delay=delay,
        sample_period=sample_period,
        damping=damping,
        max_modulus=max_modulus,
        slack=slack,
    )
    _warn_ignored(
        implementation,
        region,
        slack,
        effort=effort,
        starts=starts,
        nlp_solver=nlp_solver,
        sdp_iterations=sdp_iterations,
        solver=solver,
    )
    a, f, leaders = follower_block(laplacian, leaders, sparse=True)
    if f.size == 0:
        raise InputError("the team has no followers: there are no gains to design")
    h_ff = (
        None
        if velocity_laplacian is None
        else _velocity_block(velocity_laplacian, f.size + 2, leaders)
    )
    options = DesignOptions(
        method=method,
        bound=float(bound),
        seed=int(seed),
        effort=effort,
        starts=starts,
        region=region,
        nlp_solver=nlp_solver,
        sdp_iterations=int(sdp_iterations),
        solver=solver,
        time_cap=math.inf if time_budget is None else float(time_budget),
        workers=default_workers() if workers is None else int(workers),
        relative_error=relative_error,
        min_scaling=min_scaling,
    )
    design = _dispatch(a, f, leaders, options, h_ff)
    slow = _slow_note(design)
    if slow is not None:
        design = replace(design, notes=(*design.notes, slow))
    if robot_note is not None:
        design = replace(design, notes=(robot_note, *design.notes))
    return _with_robust(design, laplacian, leaders, relative_error, min_scaling, seed)


def _robot_region(robot, region, **given):
    """(sample_period, delay, max_modulus, note) from a robot, the given ones kept."""
    from ..deploy import _as_robot

    robot = _as_robot(robot)
    if region is not None:
        raise InputError(
            "give the deployment region as robot= or as region=, not both (the robot "
            "derives it; keywords such as sample_period= override single bounds)"
        )
    derived, reasons = robot.region()
    keys = ("sample_period", "delay", "max_modulus")
    lines = []
    for key, why in zip([k for k in keys if k in derived], reasons, strict=True):
        if given[key] is None:
            given[key] = derived[key]
            lines.append(why)
        else:
            lines.append(
                f"{key} = {given[key]:g} as given (the robot alone would ask {derived[key]:.4g})"
            )
    note = "deployment region from the robot: " + "; ".join(lines)
    return given["sample_period"], given["delay"], given["max_modulus"], note


def _warn_ignored(method: Method, region: Region, slack, **given) -> None:
    """Warn of the options given that the design does not use (LapformWarning).

    Parameters
    ----------
    method : Method
        The method, whose declared options are used.
    region : Region
        The checked region: without a delay or a sample period, ``slack`` is unused.
    slack : float or None
        The ``slack`` given.
    **given
        The options only some methods read, as checked.
    """
    unused = _unused_options(method, **given)
    ignored = []
    if unused:
        them = "them" if len(unused) > 1 else "it"
        ignored.append(f"{', '.join(unused)} (method={method.name!r} does not use {them})")
    if region.delay is None and region.sample_period is None and slack is not None:
        ignored.append(f"slack={slack!r} (no delay or sample_period)")
    if ignored:
        import warnings

        from ..exceptions import LapformWarning

        warnings.warn("ignored: " + "; ".join(ignored), LapformWarning, stacklevel=3)


def _unused_options(method: Method, **given) -> list[str]:
    """The options given away from their defaults that ``method`` does not declare."""
    import inspect

    params = inspect.signature(design_gains).parameters
    return [
        f"{name}={value!r}"
        for name, value in given.items()
        if name not in method.options and value != params[name].default
    ]


def _dispatch(a, f, leaders, options: DesignOptions, h_ff) -> GainDesign:
    """The design of L_ff: block by block where it is reducible, else as one block.

    Parameters
    ----------
    a : sparse array, shape (k, k)
        L_ff.
    f : ndarray of int
        The followers' agent indices.
    leaders : tuple of int
    options : DesignOptions
    h_ff : sparse array or None
        The velocity loop's block, for the notes.

    Returns
    -------
    GainDesign
        Without the notes on a slow or fragile design (:func:`design_gains` adds them).
        BLAS runs on one thread inside the design; a warning (LapformWarning) tells of
        the memory a large dense block takes.
    """
    from threadpoolctl import threadpool_limits

    from ..graph import strong_blocks

    singles, _, blocks = strong_blocks(a)
    # only a strongly connected block is ever held dense: the largest one sets the memory
    largest = max((p.size for p in blocks), default=1)
    if largest > DENSE_WARN_FOLLOWERS:
        import warnings

        from ..exceptions import LapformWarning

        gib = DENSE_BYTES_PER_ENTRY * largest**2 / 2**30
        whole = largest == f.size
        warnings.warn(
            f"design_gains works on the dense {largest} x {largest} "
            + ("follower block" if whole else "strongly connected block of the followers")
            + f": about {gib:.1f} GiB of memory and O(k³) time per eigen-decomposition",
            LapformWarning,
            stacklevel=3,
        )
    with threadpool_limits(limits=1, user_api="blas"):
        if singles.size + len(blocks) > 1:
            return _design_by_blocks(a, f, leaders, (singles, blocks), options, h_ff)
        return _design_block(a.toarray(), f, leaders, options, h_ff)


def _with_robust(design, laplacian, leaders, eps: float, s_min: float, seed: int):
    """The design with what it keeps under its errors, and a note where it is fragile."""
    if eps == 0 and s_min == 1:
        return design
    r = robust_margin(
        laplacian, design, relative_error=eps, min_scaling=s_min, leaders=leaders, seed=seed
    )
    notes = design.notes
    if r.fragile:
        import warnings

        from ..exceptions import LapformWarning

        why = (
            r.fragile_reasons() + "; no candidate the design ranked survives them (the "
            "notes say what it kept): a team-wide saturation (Controller(saturation='team')) "
            "scales every robot alike and keeps the spectrum's shape"
        )
        notes = (*notes, "FRAGILE: " + why)
        warnings.warn(f"the gain design is fragile: {why}", LapformWarning, stacklevel=3)
    kept = (
        f"robust: {100 * r.kept:.1f} % of the margin kept at relative gain error {eps:g} "
        f"(worst found {r.worst:.4g})"
        + (
            f", worst margin under saturation scalings in [{s_min:g}, 1] {r.scaled_worst:.4g}"
            if s_min < 1
            else ""
        )
        + f"; it trades nominal margin (here {r.margin:.4g}) for these: relative_error=0, "
        "min_scaling=1 designs for the largest nominal margin without them"
    )
    return replace(
        design,
        notes=(*notes, kept),
        relative_error=eps,
        min_scaling=s_min,
        robust=r,
    )


#: Margins below this fraction of the median |λ| of D_f L_ff get a note: the slowest
#: follower mode then settles over a thousand times slower than the typical one.
SLOW_MARGIN = 1e-3


def _slow_note(design: GainDesign) -> str | None:
    """A note when the design's margin is tiny beside its spectrum's median modulus."""
    lam = np.asarray(design.eigenvalues)
    median = float(np.median(np.abs(lam)))
    m = design.margin
    if not m < SLOW_MARGIN * median:
        return None
    return (
        f"slow: the margin {m:.3g} is {m / median:.1g} of the median |λ| ({median:.3g}), so "
        f"the slowest follower mode decays like exp(−{m:.3g} t) and settles (to 2 %) in "
        f"about {4 / m:.3g} s against {4 / median:.3g} s for the median one: stable, but "
        f"slow; more effort or weights whose L_ff is better conditioned may raise it"
    )


def _design_by_blocks(a, f, leaders, parts, options: DesignOptions, h_ff):
    """Design each strongly connected block of L_ff on its own.

    In the components' order L_ff is block triangular, so the spectrum of D_f L_ff is
    the union of the spectra of its diagonal blocks D_b L_bb, and each depends only on
    that block's gains: the margin is the least of the blocks' margins, and a region
    holds for the whole when it holds for each block. A one-follower block has the
    eigenvalue d_i·a_ii, largest in real part at d_i = bound·conj(a_ii)/|a_ii| (exactly
    optimal), scaled down into the region when it needs. Larger blocks get the whole
    design (``method``) on their own, with the default effort of their size (or
    ``effort`` split in proportion to size³).
    """
    method, bound, effort, region = options.method, options.bound, options.effort, options.region
    t0 = time.perf_counter()
    k = a.shape[0]
    d_f = np.empty(k, dtype=complex)
    singles, blocks = parts
    d1, diag = _single_gains(a, f, singles, bound, region)
    d_f[singles] = d1
    cubes = np.array([p.size**3 for p in blocks], dtype=float)
    designs = []
    notes: list[str] = []
    deadline = t0 + options.time_cap
    for p, cube in zip(blocks, cubes, strict=True):
        share = None if effort is None else max(1, round(effort * cube / cubes.sum()))
        sub = a[p][:, p].toarray()
        try:
            g = _design_block(
                sub,
                np.arange(2, p.size + 2),
                (0, 1),
                replace(options, effort=share, time_cap=max(deadline - time.perf_counter(), 0.0)),
                None,
            )
        except LapformError as err:
            agents = f[p]
            raise type(err)(
                f"in the strongly connected block of {p.size} followers "
                f"{agents[:8].tolist()}{'...' if p.size > 8 else ''}: {err}"
            ) from None
        d_f[p] = g.d[2:]
        designs.append((p, g))
        notes.extend(n for n in g.notes if n not in notes)
    # recomputed from the gains (block by block for large teams: never densified)
    lam = loop_eigvals(a, d_f)
    lam = lam[np.argsort(lam.real)]
    if not lam[0].real > 0:  # pragma: no cover - each block was verified
        raise InfeasibleError("the block-wise design is not stable; numerical trouble")
    bad = region.violations(lam)
    if bad:
        raise InfeasibleError(
            f"the design's recomputed spectrum leaves the region ({'; '.join(bad)}); "
            f"numerical trouble, result discarded"
        )
    single_margin = float((d1 * diag).real.min()) if singles.size else math.inf
    worst = min(designs, key=lambda pg: pg[1].margin, default=None)
    binding = worst[1] if worst is not None and worst[1].margin < single_margin else None
    notes.insert(0, _blocks_note(singles.size, blocks, None if binding is None else worst[0]))
    if h_ff is not None:
        notes += _velocity_notes(h_ff, region)
    d = np.ones(k + 2, dtype=complex)
    d[f] = d_f
    subs = [g.stats for _, g in designs]
    timed_out = any(st.time_capped for st in subs)
    stats = SolverStats(
        solver="constructive" if binding is None else binding.stats.solver,
        status="; ".join(dict.fromkeys(st.status for st in subs)) or "closed form",
        solve_time=time.perf_counter() - t0,
        iterations=sum(st.iterations for st in subs),
        problems=sum(st.problems for st in subs) + (1 if singles.size else 0),
        evaluations=sum(st.evaluations for st in subs),
        time_capped=timed_out,
    )
    return GainDesign(
        d=d,
        margin=float(lam[0].real),
        method=(
            binding.method
            if binding is not None
            else ("conjugate-phase" if method == "auto" else method)
        ),
        bound=bound,
        leaders=leaders,
        eigenvalues=lam,
        stats=stats,
        region=region,
        lower_bound=None,
        candidates={} if binding is None else dict(binding.candidates),
        order=None,
        notes=tuple(notes),
        **spectrum_limits(lam),
    )


def _single_gains(a, f, singles, bound: float, region: Region) -> tuple[np.ndarray, np.ndarray]:
    """The gains of the single followers (one-follower blocks), in closed form.

    Follower i's eigenvalue d_i·a_ii is largest in real part at
    d_i = bound·conj(a_ii)/|a_ii|, scaled down into the region where it needs.

    Parameters
    ----------
    a : sparse array
        L_ff.
    f : ndarray of int
        The followers' agent indices (for the error).
    singles : ndarray of int
        The single followers' positions in L_ff.
    bound : float
    region : Region

    Returns
    -------
    d : ndarray of complex
        Their gains.
    diag : ndarray of complex
        Their diagonal entries a_ii.

    Raises
    ------
    DegenerateDesignError
        A single follower's diagonal entry is zero (L_ff is singular).
    """
    diag = a.diagonal()[singles]
    if np.any(diag == 0):
        i = int(f[singles[np.flatnonzero(diag == 0)[0]]])
        raise DegenerateDesignError(
            f"follower {i} hears no follower that hears it back and its diagonal entry of "
            f"L_ff is zero, so L_ff is singular (check rank L = n − 2)"
        )
    d1 = bound * np.conj(diag) / np.abs(diag)
    if region.active and singles.size:
        caps = region.scale_caps(bound * np.abs(diag) + 0j, each=True)
        if caps:
            low = np.minimum.reduce([np.asarray(c, dtype=float) for c in caps.values()])
            d1 = d1 * np.minimum(1.0, low * (1 - SCALE_SAFETY))
    return d1, diag


def _blocks_note(singles: int, blocks, binding) -> str:
    """The note of a block-wise design: its components, and which one sets the margin
    (``binding``: the block's positions, or None for a single follower)."""
    sizes = sorted((p.size for p in blocks), reverse=True)
    return (
        f"designed block by block over the {singles + len(blocks)} strongly connected "
        f"components of "
        f"the follower graph ({singles} single followers"
        + (
            f", blocks of {', '.join(map(str, sizes[:5]))}{'...' if len(sizes) > 5 else ''}"
            if sizes
            else ""
        )
        + "); the margin is set by "
        + ("a single follower" if binding is None else f"the block of {binding.size}")
    )


#: Largest block whose singularity is decided exactly (an integer determinant of size
#: 2k: 0.24 s at k = 93, 3 s at k = 200) when its singular values say it may be singular.
EXACT_RANK_MAX = 200


def _check_rank(a: np.ndarray) -> None:
    """Refuse a singular block: det(D·A) = det(D)·det(A), so when A is singular every D
    leaves an eigenvalue at 0 and no D stabilises it.

    A block whose singular values pass numpy.linalg.matrix_rank's test (σ_min > k·ε·σ_max)
    is invertible. One that fails it need not be singular: a non-normal block can have
    σ_min far below roundoff and well-separated eigenvalues (a chain with weights 1e9),
    so the determinant of its exact entries decides, up to EXACT_RANK_MAX followers;
    above, the design goes on and the margin's own rounding-error test judges it.
    """
    k = a.shape[0]
    if k < 2:
        return  # a single follower: its zero diagonal is caught by the structure check
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] > sv[0] * k * np.finfo(float).eps or k > EXACT_RANK_MAX:
        return
    from .. import _exact

    if _exact.singular(a):
        raise DegenerateDesignError(
            "L_ff is singular: the determinant of its entries is exactly 0, so every D "
            "leaves an eigenvalue at 0 and none stabilises it (check rank L = n − 2: the "
            "weights must make L_ff invertible, as design_weights does)"
        )


def _design_block(a, f, leaders, options: DesignOptions, h_ff) -> GainDesign:
    """Design the gains of one strongly connected block with the method of ``options``.

    The method's implementation gives the candidates (the candidate stage and its
    search), the best of its pool is chosen (:func:`_choose`) and verified from its
    recomputed spectrum (:func:`_verified`).

    Parameters
    ----------
    a : ndarray of complex, shape (k, k)
        The block, dense.
    f : ndarray of int
        Its followers' agent indices.
    leaders : tuple of int
    options : DesignOptions
    h_ff : sparse array or None
        The velocity loop's block, for the notes.

    Returns
    -------
    GainDesign

    Raises
    ------
    DegenerateDesignError
        The block is singular, or no follower order gives nonzero leading minors and
        nothing else is stable.
    InfeasibleError
        No candidate of the pool is usable (:func:`_raise_infeasible`), or the chosen
        one's recomputed spectrum leaves the region.
    """
    _check_rank(a)
    t0 = time.perf_counter()
    problem = BlockProblem(a, options.bound, options.region, t0 + options.time_cap)
    found = _IMPLEMENTATIONS[options.method].design(problem, options)
    timed_out = found.timed_out or time.perf_counter() > problem.deadline
    notes = list(found.notes)
    if timed_out:
        notes.append(
            f"the wall-time safety cap ({options.time_cap:g} s) stopped the design before "
            f"its counts ran out: this result depends on the machine's speed; raise "
            f"time_budget or lower effort"
        )
    values = dict(found.values)
    best = _choose(problem, found, values, options)
    if best is None:
        _raise_infeasible(
            a,
            found.points,
            values,
            found.pool,
            problem.region,
            problem.bound,
            found.degenerate,
            notes,
            found.near,
            found.hint,
        )
    return _verified(problem, f, leaders, found, values, best, notes, h_ff, t0, timed_out)


def _choose(
    problem: BlockProblem, found: Candidates, values: dict[str, float], options: DesignOptions
) -> str | None:
    """The best candidate of the pool, or None where none is stable.

    By the margin kept in the region; for a robust design, among the stable candidates
    by their robust score, which replaces their ``values`` (the best one even where every
    one is destabilised by some error: its robust check then names it fragile; an
    unstable candidate keeps its margin). Candidates are scored in the order of their
    margins; past the time cap no further one is (at least one always is).
    """
    pool = found.pool
    if options.robust:
        stable = [c for c in pool if values[c] > 0]
        scored = []
        for c in sorted(stable, key=lambda c: -values[c]):
            if scored and time.perf_counter() > problem.deadline:
                break  # the time cap (the design says so): the best scored so far
            m = found.points[c][:, None] * problem.a
            values[c] = robust_score(m, options.relative_error, options.min_scaling)
            scored.append(c)
        return max(scored, key=lambda c: values[c], default=None)
    best = max(pool, key=lambda c: values[c], default=None)
    return best if best is not None and values[best] > 0 else None


def _verified(
    problem: BlockProblem,
    f,
    leaders,
    found: Candidates,
    values: dict[str, float],
    best: str,
    notes: list[str],
    h_ff,
    t0: float,
    timed_out: bool,
) -> GainDesign:
    """The design of the chosen candidate, its spectrum recomputed and checked.

    Raises InfeasibleError where the recomputed spectrum leaves the region, or where the
    margin is within its eigenvalue's rounding error (:func:`_fragility_note`).
    """
    a, bound, region = problem.a, problem.bound, problem.region
    d_f = found.points[best]
    over = float(np.abs(d_f).max()) / bound
    if over > 1:
        d_f = d_f / over
    lam = np.linalg.eigvals(d_f[:, None] * a)
    lam = lam[np.argsort(lam.real)]
    bad = region.violations(lam)
    if bad:
        raise InfeasibleError(
            f"the design's recomputed spectrum leaves the region ({'; '.join(bad)}); "
            f"numerical trouble, result discarded"
        )
    if lam[0].real < FRAGILE_MARGIN * float(np.abs(lam).max()):
        notes.append(_fragility_note(a, d_f, lam[0]))
    if h_ff is not None:
        notes += _velocity_notes(h_ff, region)
    d = np.ones(f.size + 2, dtype=complex)
    d[f] = d_f
    stats = SolverStats(
        solver=found.solvers.get(best, "constructive"),
        status=found.status,
        solve_time=time.perf_counter() - t0,
        iterations=found.iterations,
        problems=len(values),
        evaluations=found.evaluations,
        time_capped=timed_out,
    )
    return GainDesign(
        d=d,
        margin=float(lam[0].real),
        method=best,
        bound=bound,
        leaders=leaders,
        eigenvalues=lam,
        stats=stats,
        region=region,
        lower_bound=found.lower_bound if best == "sdp" else None,
        candidates=values,
        order=None if found.order is None else tuple(int(v) for v in f[found.order]),
        notes=tuple(notes),
        **spectrum_limits(lam),
    )


def _fragility_note(a, d_f, lam0) -> str:
    """Compare a tiny margin with the rounding error of its eigenvalue; raise if below."""
    import scipy.linalg

    m = d_f[:, None] * a
    w, vl, vr = scipy.linalg.eig(m, left=True, right=True)
    j = int(np.argmin(np.abs(w - lam0)))
    x, y = vr[:, j], vl[:, j]
    kappa = float(np.linalg.norm(x) * np.linalg.norm(y) / max(abs(np.vdot(y, x)), 1e-300))
    err = kappa * np.finfo(float).eps * float(np.linalg.norm(m))
    mags = np.abs(d_f)
    if not lam0.real > err:
        raise InfeasibleError(
            f"the best design's margin {lam0.real:.3g} is within the rounding error "
            f"{err:.2g} of its eigenvalue (condition {kappa:.3g}): stability cannot be "
            f"decided in floating point; design weights whose L_ff is better conditioned"
        )
    return (
        f"numerically fragile: the margin {lam0.real:.3g} is only {lam0.real / err:.3g} "
        f"times the rounding-error bound κ·ε·‖D L_ff‖ = {err:.2g} of its eigenvalue "
        f"(κ = {kappa:.3g}), and the gains span |d| = {mags.min():.2g} to "
        f"{mags.max():.2g}: stable, but too slow to use; better-conditioned weights help"
    )


def _raise_infeasible(
    a, points, candidates, pool, region, bound, degenerate, notes=(), near=None, hint=""
):
    """Raise the InfeasibleError that names why no candidate of ``pool`` is usable.

    ``near`` holds further stable points the search reached off the damping sector (the
    design without it, its Gauss-Newton continuation), to quote the closest.
    """
    raw = {c: _margin(a, points[c]) for c in points}
    near = {c: d for c, d in (near or {}).items() if _margin(a, d) > 0}
    method_of = "; ".join(notes)
    if not any(v > 0 for v in raw.values()) and not near:
        if degenerate is not None and isinstance(degenerate, DegenerateDesignError):
            raise degenerate
        best = max(raw.values(), default=-math.inf)
        raise InfeasibleError(
            f"no stabilising gains found with |d| <= {bound:g} (best margin {best:.3g}). "
            f"Every leading principal minor of L_ff is nonzero in the pivot order, so a "
            f"stabilising D exists in exact arithmetic (Ballantine 1970), but the "
            f"constructions lost it in floating point"
            + (f" ({method_of})" if method_of else "")
            + "; raise time_budget or effort, or design weights whose L_ff is better "
            "conditioned"
        )
    where = f"in the region ({region.describe()})" if region.active else "that is stable"
    others = {c: v for c, v in candidates.items() if c not in pool and v > 0}
    if others:
        name = max(others, key=others.get)
        raise InfeasibleError(
            f"the chosen method found no D with |d| <= {bound:g} {where}; the candidate "
            f"{name!r} {'lies in it' if region.active else 'is stable'} (margin "
            f"{others[name]:.3g}): use method='auto' to get the best of every candidate"
        )
    stable = {c: points[c] for c in points if raw[c] > 0} | near
    if region.damping is not None:
        ratios = {}
        for c, d in stable.items():
            lam = np.linalg.eigvals(d[:, None] * a)
            ratios[c] = float(np.max(np.abs(lam.imag) / lam.real))
        name = min(ratios, key=ratios.get)
        if ratios[name] > region.damping:
            k = a.shape[0]
            exists = ""
            if _ballantine.REAL_CANDIDATE not in points:
                exists = (
                    "; some D makes every eigenvalue positive real, inside any sector "
                    "(Ballantine's theorem), but lapform constructs one only on blocks of at "
                    f"most {_ballantine.REAL_MAX_FOLLOWERS} followers (this one has {k})"
                    if k > _ballantine.REAL_MAX_FOLLOWERS
                    else "; some D makes every eigenvalue positive real, inside any sector "
                    "(Ballantine's theorem), but its construction failed here in floating "
                    "point (see the notes)"
                )
            raise InfeasibleError(
                f"found no D with |d| <= {bound:g} that puts every eigenvalue in the damping "
                f"sector |Im λ| <= {region.damping:g} Re λ: the closest design reached "
                f"max |Im λ|/Re λ = {ratios[name]:.3g} ({name}, margin "
                f"{_margin(a, stable[name]):.3g}){exists}; allow a larger damping slope, or "
                + (hint or "raise effort or starts")
            )
    margins = {c: _margin(a, d) for c, d in stable.items()}
    name = max(margins, key=margins.get)
    lam = np.linalg.eigvals(stable[name][:, None] * a)
    caps = region.scale_caps(lam)
    binding = min(caps, key=caps.get) if caps else "stability"
    raise InfeasibleError(
        f"found no D with |d| <= {bound:g} {where}: binding condition {binding} at the "
        f"best stable design ({name}, margin {margins[name]:.3g} before scaling into it)"
    )


def _velocity_block(h, n: int, leaders):
    """H_ff of a given velocity Laplacian, checked against the team (InputError)."""
    if hasattr(h, "blocks") and hasattr(h, "leaders"):
        shape = (h.n, h.n)
    else:
        try:
            shape = h.shape if sp.issparse(h) else np.shape(np.asarray(h, dtype=complex))
        except (TypeError, ValueError):
            raise InputError("velocity_laplacian: H must be a numeric (complex) matrix") from None
    if shape != (n, n):
        raise InputError(
            f"velocity_laplacian: H must be {n} x {n} like L (one row per agent), got {shape}"
        )
    try:
        hff, _, _ = follower_block(h, leaders, sparse=True, name="H")
    except InputError as err:
        raise InputError(f"velocity_laplacian: {err}") from None
    return hff


def _velocity_notes(hff, region: Region) -> list[str]:
    lam = loop_eigvals(hff)
    lim = spectrum_limits(lam)
    out = [
        f"velocity loop H_ff (not changed by D): margin {lam.real.min():.4g}, delay margin "
        f"{lim['delay_margin']:.4g} s, max sample period {lim['max_sample_period']:.4g} s"
    ]
    bad = region.violations(lam) if region.active else []
    if bad:
        out.append("H_ff alone violates the region: " + "; ".join(bad) + " (rescale H)")
    return out
