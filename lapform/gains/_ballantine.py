"""Ballantine's constructive induction for a stabilising diagonal D.

If every leading principal minor of A = L_ff is nonzero, there is a diagonal D with
every eigenvalue of DA in the open right half-plane [1]_: add followers one at a time;
the new gain, small and with the phase that makes det(B_m)/det(B_{m−1}) positive, adds
one eigenvalue near d_m·det(B_m)/det(B_{m−1}) while the others barely move.

Two variants: the plain construction in the natural follower order (unit gains halved
until the leading block is stable), and the pivoted one (follower order by symmetric
pivoting on the largest Schur complement, gains balanced with the current margin).
Ballantine's theorem says more: some D makes every eigenvalue of DA positive *real*
and simple, so every damping sector |Im λ| <= c·Re λ (c > 0) can be met; :func:`real`
constructs such a D, the start of a design in a damping sector.

:func:`candidates` is the candidate stage of every method: the constructions of a
block, and for the methods that search, the two simple baselines; the ``"ballantine"``
method (:func:`design_block`) chooses the best construction.

References
----------
.. [1] C. S. Ballantine, "Stabilization by a diagonal matrix", Proc. AMS 25, 1970.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..exceptions import DegenerateDesignError, InfeasibleError
from ._problem import (
    AUTO_HINT,
    BlockProblem,
    Candidate,
    Candidates,
    DesignOptions,
    Method,
    in_region,
)
from ._spectrum import eig_and_gradients
from ._spectrum import margin as _margin

__all__: list[str] = []


def pivot_order(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric pivoting: the order maximising each |leading-minor ratio| greedily.

    Returns ``(order, pivots)`` with ``pivots[m] = det B_{m+1} / det B_m`` for the
    reordered matrix B (the Schur complements).
    """
    k = a.shape[0]
    m = a.copy()
    remaining = np.arange(k)
    order = np.empty(k, dtype=np.int64)
    pivots = np.empty(k, dtype=complex)
    scale = max(float(np.abs(a).max()), np.finfo(float).tiny)
    for step in range(k):
        diag = np.abs(np.diagonal(m))
        p = int(np.argmax(diag))
        if diag[p] <= 1e-12 * scale:
            fixed = order[:step].tolist()
            raise DegenerateDesignError(
                f"Ballantine's construction needs nonzero leading principal minors, but after "
                f"ordering followers {fixed} every remaining follower's Schur complement is zero "
                f"(e.g. follower position {int(remaining[0])} of L_ff); no follower order works, "
                f"so L_ff is not stabilisable this way (check rank L = n − 2)"
            )
        order[step] = remaining[p]
        pivots[step] = m[p, p]
        col = np.delete(m[:, p], p)
        row = np.delete(m[p, :], p)
        m = np.delete(np.delete(m, p, axis=0), p, axis=1) - np.outer(col, row) / pivots[step]
        remaining = np.delete(remaining, p)
    return order, pivots


#: Followers above which the constructions check stability once per chunk of followers
#: instead of after each one (each check is an eigenvalue problem of the leading block,
#: so per-follower checks cost O(k⁴)).
CHUNKED_ABOVE = 200
#: Number of chunks (so of checks, when every chunk passes) of a chunked construction.
CHUNKS = 32


#: Smallest gain, relative to the largest so far, the induction tries before giving up:
#: below it the eigenvalues it adds are lost in the others' roundoff.
TINY_GAIN = 1e-13

#: Eigen-solve budget of a chunked construction (above CHUNKED_ABOVE followers), in
#: eigenvalue problems of a block of BUDGET_REFERENCE followers (a check of the leading
#: m-block of k costs (m/k)³ of k's own). 32 chunk checks cost about 8 whole-block
#: solves; a construction whose chunks keep failing (its margins decaying towards
#: roundoff) is stopped at this count instead of redoing hundreds of followers one
#: eigen-solve at a time. Measured: the plain construction on blocks of 229 and 249
#: followers needs 190 and 139 of their own solves (about 2 and 1.5 at the reference
#: size, 10 s); on 816 followers it ran for over ten minutes before this budget.
CHUNKED_BUDGET = 16.0
#: The block size CHUNKED_BUDGET is counted in.
BUDGET_REFERENCE = 1000


def chunk_size(k: int) -> int:
    """Followers added between two stability checks: 1 up to CHUNKED_ABOVE, then k/CHUNKS."""
    return 1 if k <= CHUNKED_ABOVE else -(-k // CHUNKS)


def _induction(block_of, k: int, first, propose, tries: int, what: str, deadline: float):
    """Ballantine's induction with one stability check per chunk of followers.

    ``propose(m, mu)`` gives follower m's gain and its halving factor from the current
    margin estimate; ``block_of(m)`` the leading (m+1)-block. A chunk is accepted when the
    leading block at its end is stable; otherwise it is redone one follower at a time,
    halving each gain until its leading block is stable. Returns ``(d, margin, solves)``.
    """
    d = np.zeros(k, dtype=complex)
    solves = 0
    d[0], mu = first
    size = chunk_size(k)
    cost = 0.0  # in whole-block eigen-solves; only counted for chunked constructions
    budget = CHUNKED_BUDGET * max(1.0, (BUDGET_REFERENCE / k) ** 3)

    def spend(m):
        nonlocal cost
        if time.perf_counter() > deadline:
            raise InfeasibleError(f"{what} stopped at follower {m + 1} of {k} by the time cap")
        if size == 1:
            return
        cost += ((m + 1) / k) ** 3
        if cost > budget:
            raise InfeasibleError(
                f"{what} stopped at follower {m + 1} of {k}: its chunk checks kept failing "
                f"and it spent its budget of {budget:.3g} whole-block eigen-solves"
            )

    m = 1
    while m < k:
        end = min(k, m + size)
        if end - m > 1:
            for j in range(m, end):
                d[j] = propose(j, mu)
            spend(end - 1)
            new = _margin(block_of(end - 1), d[:end])
            solves += 1
            if new > 0:
                mu, m = new, end
                continue
        for j in range(m, end):
            g = propose(j, mu)
            for _ in range(tries):
                if abs(g) < TINY_GAIN * float(np.abs(d[:j]).max()):
                    raise InfeasibleError(
                        f"{what} needs a gain below {TINY_GAIN:.0e} of the largest one at "
                        f"follower {j + 1} of {k}: its margins have decayed below roundoff, "
                        f"so the construction cannot continue in floating point"
                    )
                d[j] = g
                spend(j)
                new = _margin(block_of(j), d[: j + 1])
                solves += 1
                if new > 0:
                    break
                g *= 0.5
            else:
                raise InfeasibleError(
                    f"{what} could not stabilise the leading {j + 1}×{j + 1} block of L_ff "
                    f"even with a gain of {abs(g):.1e}; L_ff is numerically ill-conditioned"
                )
            mu = new
        m = end
    return d, mu, solves


def pivoted(a: np.ndarray, bound: float, *, deadline: float = float("inf")) -> Candidate:
    """Follower gains by Ballantine's induction in the pivoted order.

    Returns a ``Candidate`` with the gains, the follower order and the
    eigen-solves (``iterations``).
    """
    k = a.shape[0]
    order, pivots = pivot_order(a)
    b = a[np.ix_(order, order)]
    phases = np.conj(pivots) / np.abs(pivots)

    def propose(m, mu):
        # the new eigenvalue ≈ t·|pivot|: balance it with the rest
        return (mu / abs(pivots[m])) * phases[m]

    d, _, solves = _induction(
        lambda m: b[: m + 1, : m + 1],
        k,
        (phases[0], abs(pivots[0])),
        propose,
        80,
        f"Ballantine's construction (follower order {order[:8].tolist()}...)",
        deadline,
    )
    out = np.empty(k, dtype=complex)
    out[order] = d
    return Candidate(out * (bound / np.abs(out).max()), iterations=solves, order=order)


def plain(a: np.ndarray, bound: float, *, deadline: float = float("inf")) -> Candidate:
    """The textbook construction: natural order, d_m = e·phase, e = 1 halved until stable.

    Returns a ``Candidate`` with the gains and the eigen-solves
    (``iterations``); raises DegenerateDesignError on a zero leading minor.
    """
    k = a.shape[0]
    m = a.copy()
    pivots = np.empty(k, dtype=complex)
    scale = max(float(np.abs(a).max()), np.finfo(float).tiny)
    for s in range(k):  # Gaussian elimination without pivoting: det B_{s+1} / det B_s
        pivots[s] = m[s, s]
        if abs(pivots[s]) <= 1e-12 * scale:
            raise DegenerateDesignError(
                f"the leading principal minor of order {s + 1} of L_ff vanishes in the "
                f"natural follower order; use the pivoted construction"
            )
        m[s + 1 :, s + 1 :] -= np.outer(m[s + 1 :, s], m[s, s + 1 :]) / pivots[s]
    phases = np.conj(pivots) / np.abs(pivots)
    # the first gain is stable as it is: d_0·a_00 = |a_00| > 0
    d, _, solves = _induction(
        lambda s: a[: s + 1, : s + 1],
        k,
        (phases[0], 1.0),
        lambda s, mu: phases[s],
        200,
        "the plain Ballantine construction",
        deadline,
    )
    return Candidate(d * (bound / np.abs(d).max()), iterations=solves)


#: Relative imaginary part |Im λ|/|λ| below which :func:`real` counts an eigenvalue real.
REAL_TOL = 1e-9
#: Newton steps :func:`real` takes to make a leading block's spectrum real again after
#: adding a follower (before it halves that follower's gain and tries again), and to
#: place a spectrum on its compressed target.
REAL_STEPS = 12
#: Halvings of a follower's gain :func:`real` tries.
REAL_TRIES = 40
#: Spread max Re λ / min Re λ above which :func:`real` moves the real spectrum onto one
#: of this spread (the same order, log-spacings shrunk alike). Each follower enters
#: below the others, so without it the spread doubles per follower and the margins
#: reach roundoff (on seeded 60-robot teams, blocks of 43-47 followers, at follower 30
#: to 46); with it those blocks end at spreads of 1e7-1e9.
REAL_SPREAD = 1e5


def real(
    a: np.ndarray, bound: float, *, deadline: float = float("inf"), tol: float = REAL_TOL
) -> Candidate:
    """A D whose every eigenvalue of DA is positive real, to ``tol`` (Ballantine's theorem).

    The pivoted induction, each new follower's gain placing its eigenvalue near half the
    current margin, with the spectrum made real again after each follower by
    Gauss-Newton steps on Im λ_j = 0 (least-norm over Re d and Im d of the leading block;
    the m eigenvalues are simple, so the m equations have full rank near the real
    spectrum); where those steps do not converge, the gain is halved. When the real
    spectrum spreads over more than REAL_SPREAD, Newton steps on the m complex equations
    λ_j(d) = μ_j move it onto a compressed real target μ (kept only where they converge).
    A damping sector |Im λ| <= c·Re λ does not change with the scale of D, so the result
    lies inside every sector c > ``tol``, however narrow: a start for a design in one.
    Its margin is small; the design raises it.

    Returns a ``Candidate`` with the gains and the eigen-decompositions
    (``iterations``); raises DegenerateDesignError on a zero leading minor and
    InfeasibleError where the steps fail at every gain tried (a spectrum too
    ill-conditioned to be made real in floating point) or at the time cap.
    """
    k = a.shape[0]
    order, pivots = pivot_order(a)
    b = a[np.ix_(order, order)]
    phases = np.conj(pivots) / np.abs(pivots)
    d = np.zeros(k, dtype=complex)
    d[0] = phases[0] / abs(pivots[0])  # its eigenvalue is 1
    solves = 0

    def spectrum(m, trial):
        nonlocal solves
        if time.perf_counter() > deadline:
            raise InfeasibleError(
                f"the real-spectrum construction was stopped at follower {m} of {k} by the time cap"
            )
        solves += 1
        try:
            lam, g = eig_and_gradients(b[:m, :m], trial)
        except np.linalg.LinAlgError:
            return None, None
        return (lam, g) if np.all(np.isfinite(lam)) else (None, None)

    def is_real(lam):
        return lam.real.min() > 0 and float(np.max(np.abs(lam.imag) / np.abs(lam))) <= tol

    def straighten(m, trial):
        """Gauss-Newton on Im λ(trial·B_m) = 0: (the real point, its λ), or None."""
        for _ in range(REAL_STEPS + 1):
            lam, g = spectrum(m, trial)
            if lam is not None and is_real(lam):
                return trial, lam
            if g is None:
                return None
            jac = np.hstack([g.T.imag, g.T.real])  # ∂ Im λ_j / ∂(Re d, Im d)
            step = np.linalg.lstsq(jac, lam.imag, rcond=None)[0]
            trial = trial - (step[:m] + 1j * step[m:])
        return None

    def place(m, trial, target):
        """Newton on λ_j(trial·B_m) = target_j (both in increasing order): the point."""
        target = np.sort(target)
        for _ in range(REAL_STEPS):
            lam, g = spectrum(m, trial)
            if g is None:
                return None
            rank = np.argsort(lam.real)
            res = np.empty(m, dtype=complex)
            res[rank] = target - lam[rank]
            if is_real(lam) and float(np.max(np.abs(res) / np.abs(lam))) <= tol:
                return trial
            try:
                trial = trial + np.linalg.solve(g.T, res)  # G[i, j] = ∂λ_j/∂d_i
            except np.linalg.LinAlgError:
                return None
        return None

    mu = 1.0
    for m in range(1, k):
        gain = 0.5 * mu / abs(pivots[m])
        top = float(np.abs(d[:m]).max())
        done = None
        for _ in range(REAL_TRIES):
            if gain < TINY_GAIN * top:
                break
            trial = d[: m + 1].copy()
            trial[m] = gain * phases[m]
            done = straighten(m + 1, trial)
            if done is not None:
                break
            gain *= 0.5
        if done is None:
            raise InfeasibleError(
                f"the real-spectrum construction could not make the spectrum of the leading "
                f"{m + 1}×{m + 1} block real (follower {m + 1} of {k}, order "
                f"{order[:8].tolist()}...): L_ff is too ill-conditioned for it in floating "
                f"point"
            )
        d[: m + 1], lam = done
        re = lam.real
        lo, hi = float(re.min()), float(re.max())
        if hi > REAL_SPREAD * lo:
            alpha = math.log(REAL_SPREAD) / math.log(hi / lo)
            placed = place(m + 1, d[: m + 1].copy(), hi * (re / hi) ** alpha)
            if placed is not None:
                d[: m + 1] = placed
                lo = hi * (lo / hi) ** alpha
        mu = lo
    out = np.empty(k, dtype=complex)
    out[order] = d
    return Candidate(out * (bound / np.abs(out).max()), iterations=solves)


#: Largest block the nested construction polishes after joining its two halves.
NESTED_POLISH_MAX = 256
#: Eigen-decompositions of each such polish (BFGS on the margin, see ``_bfgs``).
NESTED_POLISH_EVALS = 100


def nested(a: np.ndarray, bound: float, *, deadline: float) -> Candidate:
    """Ballantine's induction by halves over Schur complements; for large blocks.

    Splits the followers into a leading half S and the rest T. With gains
    diag(D_S, ε·D_T) the spectrum of DA tends, as ε → 0, to that of D_S A_SS together
    with ε times that of D_T (A_TT − A_TS A_SS⁻¹ A_ST); so D_S stabilising A_SS and D_T
    stabilising the Schur complement give a stable whole for ε small enough, found by
    halving from min(1, margin_S / margin_T). Each half is made stable the same way
    unless its conjugate-phase diagonal already is, and every joined block up to
    NESTED_POLISH_MAX followers is polished by a counted BFGS run, so the gains do not
    decay follower by follower as in the one-at-a-time induction. Returns a
    ``Candidate`` with the gains, the eigen-solves (``iterations``) and
    the polish's evaluations; raises DegenerateDesignError on a singular leading block
    and InfeasibleError when the scales fall below roundoff.
    """
    from ._bfgs import optimise
    from ._region import Region

    counts = [0, 0]
    free = Region()

    def margin(m, d):
        if time.perf_counter() > deadline:
            raise InfeasibleError("the nested Ballantine construction was stopped by the time cap")
        counts[0] += 1
        return _margin(m, d)

    def rec(m: np.ndarray) -> tuple[np.ndarray, float]:
        n = m.shape[0]
        dg = np.diagonal(m)
        if np.all(np.abs(dg) > 0):
            d = np.conj(dg) / np.abs(dg)
            val = margin(m, d)
            if val > 0:
                return d, val
        if n == 1:
            raise DegenerateDesignError(
                "a Schur complement of L_ff is zero, so a leading principal minor vanishes "
                "(check rank L = n − 2)"
            )
        h = n // 2
        d_s, m_s = rec(m[:h, :h])
        try:
            sch = m[h:, h:] - m[h:, :h] @ np.linalg.solve(m[:h, :h], m[:h, h:])
        except np.linalg.LinAlgError:
            raise DegenerateDesignError(
                f"a leading {h}×{h} block of L_ff is singular (check rank L = n − 2)"
            ) from None
        d_t, m_t = rec(sch)
        eps = min(1.0, m_s / m_t)
        top = float(np.abs(d_s).max())
        while True:
            if eps * float(np.abs(d_t).max()) < TINY_GAIN * top:
                raise InfeasibleError(
                    f"the nested Ballantine construction needs a gain scale below "
                    f"{TINY_GAIN:.0e} to join two halves of {h} and {n - h} followers: the "
                    f"margins have decayed below roundoff"
                )
            d = np.concatenate([d_s, eps * d_t])
            val = margin(m, d)
            if val > 0:
                break
            eps *= 0.5
        if n <= NESTED_POLISH_MAX:
            scale = float(np.abs(d).max())
            d, val = d / scale, val / scale
            d_p, v_p, f = optimise(m, 1.0, free, [d], evals=NESTED_POLISH_EVALS, deadline=deadline)
            counts[1] += f.evals
            if d_p is not None and v_p > val:
                d, val = d_p, v_p
        return d, val

    d, _ = rec(np.asarray(a, dtype=complex))
    return Candidate(d * (bound / np.abs(d).max()), iterations=counts[0], evaluations=counts[1])


#: The constructive candidate whose spectrum is real (:func:`real`), made only for a
#: damping sector and for blocks of at most REAL_MAX_FOLLOWERS followers: on seeded
#: 120-robot teams (blocks of 93-98) its Newton steps failed at follower 65-78 after
#: 0.4-1.3 s, the margins having spread beyond what floating point keeps real. The
#: search without the sector does not start from it, so a sector that does not bind
#: gives the design made without it.
REAL_CANDIDATE = "ballantine-real"
REAL_MAX_FOLLOWERS = 64
#: The candidates the ``"ballantine"`` method chooses among, ties to the first.
CONSTRUCTIONS = ("ballantine", "ballantine-plain", "ballantine-nested", REAL_CANDIDATE)


def candidates(problem: BlockProblem, *, baselines: bool) -> Candidates:
    """The candidate stage: every constructive candidate of a block, scaled into its region.

    The pivoted construction (``"ballantine"``, which also gives the follower order) and
    the plain one (``"ballantine-plain"``); with ``baselines``, D = bound·I
    (``"uniform"``) and, where no diagonal entry is zero, the conjugate phase
    bound·conj(a_ii)/|a_ii| (``"conjugate-phase"``); with a damping sector, on blocks of
    at most REAL_MAX_FOLLOWERS followers, the real-spectrum construction
    (REAL_CANDIDATE), which lies in every sector; and where none of these is stable,
    the nested construction by halves (``"ballantine-nested"``). A construction that
    fails adds a note instead (the pivoted one's failure is kept, to be raised when
    nothing is stable).

    Parameters
    ----------
    problem : BlockProblem
        The block, its bound, region and time cap.
    baselines : bool
        Whether to add the two baselines (every method but ``"ballantine"`` does).

    Returns
    -------
    Candidates
        The candidates in the order above, with the eigen-solves (``iterations``), the
        nested construction's polish evaluations, the notes, the follower order and the
        pivoted construction's failure; the pool is empty (the method sets it).
    """
    a, bound, region, deadline = problem.a, problem.bound, problem.region, problem.deadline
    points: dict[str, np.ndarray] = {}
    values: dict[str, float] = {}
    notes: list[str] = []
    runs: list[Candidate] = []
    order = degenerate = None

    def offer(name: str, run: Candidate) -> None:
        points[name], values[name] = in_region(a, run.d, region)
        runs.append(run)

    try:
        built = pivoted(a, bound, deadline=deadline)
        order = built.order
        offer("ballantine", built)
    except (DegenerateDesignError, InfeasibleError) as err:
        degenerate = err
        notes.append(f"pivoted Ballantine: {err}")
    try:
        offer("ballantine-plain", plain(a, bound, deadline=deadline))
    except (DegenerateDesignError, InfeasibleError):
        pass
    if baselines:
        offer("uniform", Candidate(np.full(problem.k, bound, dtype=complex)))
        diag = np.diagonal(a)
        if np.all(np.abs(diag) > 0):
            offer("conjugate-phase", Candidate(bound * np.conj(diag) / np.abs(diag)))
    if region.damping is not None and problem.k <= REAL_MAX_FOLLOWERS:
        # Ballantine's theorem: some D makes every eigenvalue positive real, so every
        # sector can be met; this construction is inside it (see real)
        try:
            tol = min(REAL_TOL, 0.5 * region.damping)
            offer(REAL_CANDIDATE, real(a, bound, deadline=deadline, tol=tol))
        except (DegenerateDesignError, InfeasibleError) as err:
            notes.append(f"real-spectrum Ballantine: {err}")
    if not any(v > 0 or _margin(a, points[c]) > 0 for c, v in values.items()):
        # nothing simple is stable (large blocks, where the one-at-a-time inductions
        # lose their margins in roundoff): the induction by halves
        try:
            offer("ballantine-nested", nested(a, bound, deadline=deadline))
        except (DegenerateDesignError, InfeasibleError) as err:
            notes.append(f"nested Ballantine: {err}")
    return Candidates(
        points=points,
        values=values,
        iterations=sum(run.iterations for run in runs),
        evaluations=sum(run.evaluations for run in runs),
        notes=tuple(notes),
        order=order,
        degenerate=degenerate,
    )


def design_block(problem: BlockProblem, options: DesignOptions) -> Candidates:
    """The ``"ballantine"`` method: the constructions, without the baselines.

    Parameters
    ----------
    problem : BlockProblem
    options : DesignOptions
        Read for nothing beyond the problem: the constructions have no options.

    Returns
    -------
    Candidates
        Those of :func:`candidates`, choosing among CONSTRUCTIONS.
    """
    found = candidates(problem, baselines=False)
    pool = tuple(c for c in CONSTRUCTIONS if c in found.points)
    return replace(found, pool=pool, hint=AUTO_HINT)


#: The ``"ballantine"`` method reads none of the options only some methods read.
METHOD = Method("ballantine", design_block, options=())
