"""The ``"nlp"`` method: multi-start nonsmooth search from the constructive candidates.

Local searches (BFGS on a soft-min continuation, ``_bfgs``, or CasADi/IPOPT, ``_ipopt``)
from the constructive candidates (``_ballantine.candidates``) and random starting
points, within a count of eigen-decompositions (:func:`default_effort`). A damping
sector does not change with the scale of D, so BFGS first searches without it; where
that design leaves the sector, the sector stage (:func:`sector_stage`) finds starts
inside it and the search runs again there. ``"auto"`` runs the same search
(:func:`search`) and chooses among every candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from . import _ballantine, _bfgs, _ipopt, _slp
from ._problem import BlockProblem, Candidate, Candidates, DesignOptions, Method, in_region
from ._spectrum import margin as _margin

__all__: list[str] = []

#: Random starting points of ``"nlp"`` besides the constructive candidates.
DEFAULT_STARTS = 6
#: Followers from which the random starts centre their phases on the conjugate phase
#: (d_i L_ii real), spread CENTRED_SPREAD rad: there the default effort falls with k and
#: a start with uniform phases is far from stable for its short screening. On 24 seeded
#: teams of 90, 120 and 150 robots (blocks of 56-122 followers) the mean margin rose
#: 5.5 % (62.58 to 66.01 in sum; ten higher, six lower, eight equal, where a
#: constructive start won; the gains reach +0.78 and +1.01, the losses -0.45): n = 90
#: +6.7 % (six teams, none lower), n = 120 +7.0 % (twelve teams; on six of them spreads
#: 0.3 and 0.8 gave +8.7 % and +9.2 % against +11 % for 0.5), n = 150 -0.9 % (six
#: teams). On eight 60-robot teams (43-49 followers) the same starts lost 4.4 % (4.559
#: to 4.357), so smaller blocks keep uniform phases. Alternating the two kinds gave
#: +3.4 % over eighteen of the teams.
CENTRED_MIN_FOLLOWERS = 64
CENTRED_SPREAD = 0.5

#: Followers above which the trust-region LP polish is skipped: each of its steps is an
#: LP of 8k + 1 rows in 2k variables. After BFGS it raised no margin measurably: on
#: eight seeded 60-robot teams (blocks of 36-49 followers) it accepted no step, and on
#: eight 45-robot teams one, by 1.3e-5; on blocks of 34 to 93 followers it cost 0.2-0.9 s
#: a design. Below, it is cheap (0.1-0.2 s) and gained up to 0.004 on 30-robot teams.
SLP_MAX_FOLLOWERS = 31


#: Screened starts polished on blocks below PARALLEL_MIN_FOLLOWERS followers: the second
#: polish runs only on the evaluations the first leaves (a BFGS run that stops at a
#: nonsmooth point), so it never lowers the margin. On eight seeded 30-robot teams it
#: raised it on four (mean +2.3 %, up to +16 %) for 0.2-0.9 s; a third polish found
#: nothing more. On five 60-robot teams a second polish gained nothing and took the
#: design from 3.5-6.5 s to 5.2-9.9 s, so larger blocks polish one start.
SMALL_BLOCK_SURVIVORS = 2
#: Share of the nlp evaluations spent screening the starts, on blocks of at least
#: PARALLEL_MIN_FOLLOWERS followers and below. The polish temperatures (0.004, 0.001,
#: 0) of the median |λ| take POLISH_SHARES of the rest, each passing on what it leaves.
#: On four seeded 60-robot teams (a 43-follower block) the first polish temperature
#: was still improving when an equal third of the polish ran out; with these shares the
#: default margins rose by 16 % on average (3.654 to 4.234; seed 0: 3.433 to 3.799) and
#: on three 120-robot teams by 7 % (2.301 to 2.454). On 30-robot teams (19-follower
#: blocks, whose first polish stage ends by itself) a 25 % screening lost 5 % against
#: 40 %, so small blocks keep 40 %. The later temperatures gain little: on a 120-robot
#: team the 0.001 and 0 stages of (0.85, 0.10, 0.05) raised the margin by nothing, and
#: with (0.98, 0.01, 0.01) no seeded team designed lower and most higher (8 teams: n =
#: 30 mean 5.523 to 5.534, n = 60 4.5425 to 4.5589; 3 teams at n = 120: 2.475 to 2.510;
#: 4 teams at n = 60 with delay 0.05: 3.040 to 3.064, damping 2: 3.449 to 3.461).
SCREEN_SHARE = 0.25
SCREEN_SHARE_SMALL = 0.4
POLISH_SHARES = (0.98, 0.01, 0.01)


#: Share of the effort spent raising the real-spectrum candidate
#: (``_ballantine.REAL_CANDIDATE``) inside the sector, on its own, when the design
#: without the sector could not be moved into it. Over four 30-robot and two
#: 60-robot teams at c = 0.3, 0.1, 0.01 (bound 10), the margins summed to 3.62 and 0
#: with a share of 0.001, 6.61 and 0.214 with 0.15, 7.54 and 0.394 with 0.3, 8.10 and
#: 0.271 with 0.5 (the paper's team at bound 4 and c = 0.3 ... 0.001: 21.2, 26.4, 26.4,
#: 25.7).
REAL_LIFT_SHARE = 0.3


#: Share of the effort of each of the two BFGS runs on the spectrum's distance to the
#: sector's edges (:func:`._bfgs.sector_entries`), from the design without the sector
#: and from the pivoted construction, made where the Gauss-Newton steps do not lead into
#: a damping sector (the only way in above ``_ballantine.REAL_MAX_FOLLOWERS`` followers,
#: where the real-spectrum candidate is not made); the points they
#: reach inside lead the search there, with the raised real-spectrum candidate.
SECTOR_ENTRY_SHARE = 0.3
#: What the InfeasibleError calls the starts of those two runs.
ENTRY_NAMES = ("the design without the sector", "the pivoted Ballantine design")


#: Most eigen-decompositions of the Gauss-Newton steps that move the design without a
#: damping sector into it (9-29 on the paper's team for sectors c = 0.01-0.3).
SECTOR_RESTORE_EVALS = 60


def default_effort(k: int) -> int:
    """Eigen-decompositions ``"nlp"`` may spend on k followers by default.

    4000 up to k = 64, then 4000·64/k up to k = 128 (so the default design of a 60-robot
    team takes a few seconds and a 120-robot team about 20 s on one core), then
    2000·(128/k)^3.75, at least 24: each evaluation costs O(k³), so the evaluations'
    total falls like k^-0.75; a strongly connected block of 250 followers spends about
    15 s in them, and a 300-robot team with one extra edge per robot designs in 21-24 s
    on one core (with ^3.5 it took 30-32 s, over the half-minute target).
    """
    if k <= 64:
        return 4000
    if k <= 128:
        return int(4000 * 64 / k)
    return max(24, int(2000 * (128 / k) ** 3.75))


def default_starts(k: int) -> int:
    """Random starting points of ``"nlp"`` by default: DEFAULT_STARTS, none above 200
    followers (where the budget of :func:`default_effort` is better spent on the
    constructive starts)."""
    return DEFAULT_STARTS if k <= 200 else 0


def polish_steps(budget: int, k: int = 0) -> int:
    """Trust-region LP steps after BFGS: 100, fewer when the evaluation budget is small,
    none above SLP_MAX_FOLLOWERS followers."""
    if k > SLP_MAX_FOLLOWERS:
        return 0
    return min(100, max(10, budget // 8))


#: What the InfeasibleError suggests when the IPOPT search misses a damping sector.
IPOPT_HINT = "use nlp_solver='bfgs', which moves its design into the sector"


def design_block(problem: BlockProblem, options: DesignOptions) -> Candidates:
    """The ``"nlp"`` method: :func:`search` from the constructive candidates.

    Parameters
    ----------
    problem : BlockProblem
    options : DesignOptions
        ``effort``, ``starts`` and ``nlp_solver``; ``seed`` and ``workers``, and the
        robust objective's ``relative_error`` and ``min_scaling``.

    Returns
    -------
    Candidates
        The constructive candidates (with the baselines) and ``"nlp"``, which alone is
        chosen; every candidate where the search reached no point.
    """
    found = search(problem, options, _ballantine.candidates(problem, baselines=True))
    pool = ("nlp",) if "nlp" in found.points else tuple(found.points)
    return replace(found, pool=pool)


def search(problem: BlockProblem, options: DesignOptions, found: Candidates) -> Candidates:
    """``found`` with the design of the local search as the candidate ``"nlp"``.

    The starts are the constructive candidates, best first (:func:`_start_points`;
    the real-spectrum construction only through the sector stage), then ``starts``
    random points (:func:`_random_starts`, seeded by ``seed``); the search spends
    ``effort`` eigen-decompositions (:func:`default_effort` by default).

    Parameters
    ----------
    problem : BlockProblem
    options : DesignOptions
    found : Candidates
        The candidate stage's result.

    Returns
    -------
    Candidates
        ``found`` with ``"nlp"`` (where the search reached a point), the search's
        counts, status and notes, the points it reached off a damping sector, and the
        solver the stats name.
    """
    a, bound, k = problem.a, problem.bound, problem.k
    rng = np.random.default_rng(options.seed)
    starts = default_starts(k) if options.starts is None else options.starts
    randoms = _random_starts(a, bound, starts, rng)
    values = {c: v for c, v in found.values.items() if c != _ballantine.REAL_CANDIDATE}
    pts = _start_points(a, found.points, values) + randoms
    budget = default_effort(k) if options.effort is None else options.effort
    if options.nlp_solver == "bfgs":
        run, near = _search_bfgs(problem, options, found, pts, randoms, budget)
        solver, hint = "BFGS", ""
    else:
        run = _ipopt.design(a, bound, pts[: 2 + starts], deadline=problem.deadline)
        near, solver, hint = {}, "IPOPT", IPOPT_HINT
    return found.add(
        problem, "nlp", run, status=run.status, solvers={"nlp": solver}, hint=hint, near=near
    )


def _search_bfgs(
    problem: BlockProblem,
    options: DesignOptions,
    found: Candidates,
    pts: list,
    randoms: list,
    budget: int,
) -> tuple[Candidate, dict[str, np.ndarray]]:
    """BFGS from ``pts`` in the region, within ``budget`` evaluations, then the LP polish.

    With a damping sector, the search without it first (:func:`_search_without_sector`),
    whose design is kept when it lies inside; otherwise the sector stage
    (:func:`sector_stage`) gives the points inside the sector that lead the search in
    it, and the best of them is kept when the search ends below it. A robust design
    (``relative_error`` or ``min_scaling``) searches on the robust objective and skips
    the LP polish, which raises only the nominal margin.

    Returns
    -------
    Candidate
        The design (None when no evaluation succeeded), the LP steps, the evaluations
        and the status.
    near : dict of str to ndarray
        The stable points the sector stage reached off the sector.
    """
    a, bound, region, deadline = problem.a, problem.bound, problem.region, problem.deadline
    k = problem.k
    small = k < _bfgs.PARALLEL_MIN_FOLLOWERS
    run = {
        "evals": budget,
        "deadline": deadline,
        "survivors": SMALL_BLOCK_SURVIVORS if small else 1,
        "workers": 1 if small else options.workers,
        "screen_share": SCREEN_SHARE_SMALL if small else SCREEN_SHARE,
        "polish_shares": POLISH_SHARES,
    }
    # the LP polish raises the nominal margin only, which a robust design trades
    lp_steps = 0 if options.robust else polish_steps(budget, k)
    scalings_capped = False
    if options.robust:
        scalings, scalings_capped = _bfgs.initial_scalings(
            a, found.points, found.values, options.min_scaling, deadline
        )
        run["objective"] = partial(
            _bfgs.RobustObjective,
            relative_error=options.relative_error,
            min_scaling=options.min_scaling,
            scalings=scalings,
        )
    iterations, spent, timed_out = 0, 0, scalings_capped
    notes: list[str] = []
    near: dict[str, np.ndarray] = {}
    d_n = None
    restored = None  # the best point inside the sector the sector stage found, if any
    if region.damping is not None:
        free = _search_without_sector(problem, found, randoms, run, lp_steps)
        d_n, iterations, spent, timed_out = (
            free.d,
            free.iterations,
            free.evaluations,
            free.timed_out,
        )
        if d_n is not None and not in_region(a, d_n, region)[1] > 0:
            stage = sector_stage(problem, found, d_n, budget, workers=run["workers"])
            spent += stage.evaluations
            timed_out |= stage.timed_out
            near = stage.near
            restored = stage.lead[0] if stage.lead else None
            pts, d_n = [*stage.lead, d_n, *pts], None
            notes.append(stage.note)
    if d_n is None and not timed_out:
        d_n, _, obj = _bfgs.optimise(a, bound, region, pts, **run)
        spent += obj.evals
        timed_out |= obj.timed_out
        if options.robust and not timed_out:
            d_n = _most_robust(problem, options, [d_n, *obj.ends_d])
    if restored is not None and (
        d_n is None or in_region(a, restored, region)[1] > in_region(a, d_n, region)[1]
    ):
        # the search starts from its variables, d = bound·sin(u)·e^{jφ}, which
        # move d by about 1e-6 of the bound: in a sector narrow enough that is
        # outside it, and the search never sees its own start as inside
        d_n = restored
    if d_n is not None and not region.active and lp_steps:
        d_n, _, steps = _slp.slp_polish(a, bound, d_n, deadline=deadline, max_iter=lp_steps)
        iterations += steps
    if timed_out:
        status = "BFGS: stopped by the time cap"
    else:
        status = "BFGS: effort spent" if spent >= budget else "BFGS: converged"
    return Candidate(
        d_n,
        iterations=iterations,
        evaluations=spent,
        status=status,
        notes=tuple(notes),
        timed_out=timed_out,
    ), near


def _most_robust(problem: BlockProblem, options: DesignOptions, points: list):
    """Of the search's points (its best and each start's best, inside the region), the
    one with the best robust score (:func:`~lapform.gains._robust.robust_score`, what
    the design's candidates are ranked by): the search's own objective holds only the
    newest saturation scalings, so its best can be one an older scaling destabilises.
    Ties go to the earlier point (the search's best first): deterministic."""
    from ._robust import robust_score

    best, top = None, -math.inf
    for d in points:
        if d is None or not in_region(problem.a, d, problem.region)[1] > 0:
            continue
        score = robust_score(d[:, None] * problem.a, options.relative_error, options.min_scaling)
        if score > top:
            best, top = d, score
    return points[0] if best is None else best


def _search_without_sector(
    problem: BlockProblem, found: Candidates, randoms: list, run: dict, lp_steps: int
) -> Candidate:
    """BFGS in the region less its damping sector, the LP polish where nothing else is left.

    The sector does not change with scale: the design made without it is kept when it
    lies inside (a sector that does not bind then costs nothing), and otherwise starts
    the search in the sector. The starts leave out the real-spectrum construction, so a
    sector that does not bind gives the design made without it.

    Returns
    -------
    Candidate
        The design (None when no evaluation succeeded), the LP steps and the evaluations.
    """
    a, bound, region = problem.a, problem.bound, problem.region
    loose = replace(region, damping=None)
    points = found.points
    values = {
        c: in_region(a, points[c], loose)[1] for c in points if c != _ballantine.REAL_CANDIDATE
    }
    d_n, _, obj = _bfgs.optimise(a, bound, loose, _start_points(a, points, values) + randoms, **run)
    steps = 0
    if d_n is not None and not loose.active and lp_steps:
        d_p, _, steps = _slp.slp_polish(a, bound, d_n, deadline=problem.deadline, max_iter=lp_steps)
        if in_region(a, d_p, region)[1] > 0:
            d_n = d_p
    return Candidate(d_n, iterations=steps, evaluations=obj.evals, timed_out=obj.timed_out)


@dataclass(frozen=True, eq=False)
class SectorStart:
    """What the sector stage gives the search inside a damping sector.

    Attributes
    ----------
    lead : tuple of ndarray
        The points inside the sector that lead the starts, the best first (none when
        nothing reached it).
    evaluations : int
        The eigen-decompositions the stage spent.
    timed_out : bool
        Whether the wall-time cap stopped one of its runs.
    note : str
        What the design's notes say about the search inside the sector.
    near : dict of str to ndarray
        The stable points it reached off the sector, for the InfeasibleError.
    """

    lead: tuple[np.ndarray, ...]
    evaluations: int
    timed_out: bool
    note: str
    near: dict[str, np.ndarray] = field(default_factory=dict)


def sector_stage(
    problem: BlockProblem, found: Candidates, d_free: np.ndarray, budget: int, *, workers: int
) -> SectorStart:
    """The sector stage: starts inside the damping sector that ``d_free`` leaves.

    Gauss-Newton steps from ``d_free`` towards the sector (``_slp.sector_restore``, at
    most SECTOR_RESTORE_EVALS eigen-decompositions); where they reach it, that point
    leads. Where they do not, a run of REAL_LIFT_SHARE of ``budget`` raises the margin
    of the real-spectrum construction inside the sector (:func:`_lift_real`), and two
    runs of SECTOR_ENTRY_SHARE each raise the spectrum's distance to the sector's edges
    from ``d_free`` and from the pivoted construction (:func:`_enter_sector`); the
    points of these that reach the sector lead, the best first.

    Parameters
    ----------
    problem : BlockProblem
        The block; its region has a damping sector.
    found : Candidates
        The candidate stage's result (the real-spectrum and pivoted constructions).
    d_free : ndarray of complex
        The design made without the sector, which leaves it.
    budget : int
        The search's evaluations, which the shares are of.
    workers : int
        Threads for the two runs on the distance to the edges.

    Returns
    -------
    SectorStart
    """
    a, bound, damping = problem.a, problem.bound, problem.region.damping
    # Gauss-Newton steps from that design into the sector: a start inside it for the
    # search (where they fail from it, on one seeded 60-robot team, they failed from
    # the constructive starts too)
    d_r, ratio, evals = _slp.sector_restore(
        a, bound, d_free, damping, max_evals=SECTOR_RESTORE_EVALS
    )
    near = {"the design without the sector": d_free, "it moved towards the sector": d_r}
    if ratio <= damping:
        note = _sector_note(budget, 0, 0, inside=True, entries=0, lifted=False)
        return SectorStart((d_r,), evals, False, note, near)
    lift = _lift_real(problem, found, budget)
    entered, raised, entry = _enter_sector(problem, found, d_free, budget, workers)
    near.update(raised)
    if lift.d is not None:
        entered.append((in_region(a, lift.d, problem.region)[1], 0, lift.d))
    # the points inside the sector lead the starts, the best first (on four 30-robot
    # teams at c = 0.3, 0.1, 0.01 the margins summed to 7.54 with the lifted point
    # leading, against 7.17 with it only kept as a candidate)
    ranked = sorted(entered, key=lambda e: (-e[0], e[1]))
    entries = sum(1 for _, i, _ in entered if i > 0)
    note = _sector_note(
        budget,
        lift.evaluations,
        entry.evaluations,
        inside=False,
        entries=entries,
        lifted=lift.d is not None,
    )
    return SectorStart(
        tuple(d for _, _, d in ranked),
        evals + lift.evaluations + entry.evaluations,
        lift.timed_out or entry.timed_out,
        note,
        near,
    )


def _lift_real(problem: BlockProblem, found: Candidates, budget: int) -> Candidate:
    """The real-spectrum construction's margin raised inside the sector, on its own.

    Its margin is small and the search from it slow to start (shared with the other
    starts, it raised nothing on two of four 30-robot teams): a run of REAL_LIFT_SHARE of
    ``budget`` raises it first. The point is None where that candidate is not in the
    sector or the run did not raise it.
    """
    real = _ballantine.REAL_CANDIDATE
    if not math.isfinite(found.values.get(real, -math.inf)):
        return Candidate(None)
    d_l, v_l, obj = _bfgs.optimise(
        problem.a,
        problem.bound,
        problem.region,
        [found.points[real]],
        evals=max(4, int(REAL_LIFT_SHARE * budget)),
        deadline=problem.deadline,
        screen_share=SCREEN_SHARE_SMALL,
        polish_shares=POLISH_SHARES,
    )
    lifted = d_l if d_l is not None and v_l > found.values[real] else None
    return Candidate(lifted, evaluations=obj.evals, timed_out=obj.timed_out)


def _enter_sector(
    problem: BlockProblem, found: Candidates, d_free: np.ndarray, budget: int, workers: int
) -> tuple[list, dict[str, np.ndarray], Candidate]:
    """BFGS on the spectrum's distance to the sector's edges, into the sector.

    From the design without the sector and from the pivoted construction: the only way
    in above REAL_MAX_FOLLOWERS followers, and below often a start with a larger margin
    than the real spectrum's. Each run spends SECTOR_ENTRY_SHARE of ``budget``.

    Returns
    -------
    entered : list of (float, int, ndarray)
        The margin kept in the region, the run's number (from 1) and the point, for
        each run that reached the sector.
    near : dict of str to ndarray
        The stable points of the runs that did not, named by their starts.
    counts : Candidate
        No point: the evaluations of both runs and whether the time cap stopped one.
    """
    a, bound, region = problem.a, problem.bound, problem.region
    jobs = [(d_free, _bfgs.ENTRY_TEMPERATURES)]
    if "ballantine" in found.points:
        jobs.append((found.points["ballantine"], _bfgs.ENTRY_HOT_TEMPERATURES))
    runs = _bfgs.sector_entries(
        a,
        bound,
        jobs,
        region.damping * (1 - _bfgs.DAMPING_TIGHTEN),
        evals=max(4, int(SECTOR_ENTRY_SHARE * budget)),
        deadline=problem.deadline,
        workers=workers,
    )
    entered, near = [], {}
    evaluations, timed_out = 0, False
    for i, (d_e, dist, obj) in enumerate(runs):
        evaluations += obj.evals
        timed_out |= obj.timed_out
        if d_e is None:
            continue
        value = in_region(a, d_e, region)[1]
        if dist > 0 and value > 0:
            entered.append((value, i + 1, d_e))
        elif _margin(a, d_e) > 0:
            near[ENTRY_NAMES[i] + " raised towards the sector"] = d_e
    return entered, near, Candidate(None, evaluations=evaluations, timed_out=timed_out)


def _sector_note(
    budget: int, lift_evals: int, entry_evals: int, *, inside: bool, entries: int, lifted: bool
) -> str:
    """The note of a search made again inside the sector, and from which starts."""
    return (
        f"the design without the damping sector leaves it: searched again "
        f"inside the sector ({budget + lift_evals + entry_evals} more "
        f"evaluations), from "
        + ("that design moved into the sector, " if inside else "")
        + (
            f"{'two points' if entries > 1 else 'a point'} brought into the "
            f"sector by BFGS on the spectrum's distance to its edges "
            f"({entry_evals} of them), "
            if entries
            else ""
        )
        + (
            f"the real-spectrum Ballantine design raised in it ({lift_evals} of them), "
            if lifted
            else ""
        )
        + "that design and the other starts"
    )


def _random_starts(a, bound: float, count: int, rng) -> list:
    """``count`` random starts of ``"nlp"``, |d_i| = bound/2: uniform phases below
    CENTRED_MIN_FOLLOWERS followers, above it phases spread CENTRED_SPREAD (rad, normal)
    around the conjugate phase's, which makes the diagonal of D_f L_ff real."""
    k = a.shape[0]
    if k < CENTRED_MIN_FOLLOWERS:
        return [0.5 * bound * np.exp(2j * np.pi * rng.random(k)) for _ in range(count)]
    centre = -np.angle(np.diagonal(a))
    return [
        0.5 * bound * np.exp(1j * (centre + CENTRED_SPREAD * rng.standard_normal(k)))
        for _ in range(count)
    ]


def _start_points(a, points, values) -> list:
    """The constructive candidates as starts of ``"nlp"``: best ``values`` first (ties
    keep their order), then the stable ones with no finite value (off a damping
    sector); a candidate equal to an earlier one adds no start."""
    names = [c for c in values if math.isfinite(values[c])]
    names.sort(key=lambda c: -values[c])
    names += [c for c in values if c not in names and _margin(a, points[c]) > 0]
    pts: list = []
    for c in names:
        if not any(np.array_equal(points[c], q) for q in pts):
            pts.append(points[c])
    return pts


#: The ``"nlp"`` method reads the effort, the random starts and the local solver.
METHOD = Method("nlp", design_block, options=("effort", "starts", "nlp_solver"))
