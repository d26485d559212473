"""Nonsmooth quasi-Newton design of D: BFGS on a soft-min of the spectrum, with a region.

The margin min Re λ(D_f L_ff) is nonsmooth where eigenvalues cross and locally
non-Lipschitz where they coalesce. Following Burke, Lewis and Overton [1]_ and Lewis and
Overton [2]_, BFGS with a weak-Wolfe line search copes with such functions; it is run on
a soft-min of the eigenvalues whose temperature falls towards zero (so that eigenvalues
about to cross are all pushed), ending on the exact (nonsmooth) objective.

With a deployment region (delay, sample period, speed; see ``_region``) the objective is
the margin the design keeps once D is scaled down into the region,
V(D) = min Re λ · min(1, caps(λ)), and a damping sector enters as the factor
min(1, 1 + β·q(λ)), with q the sine of the angle by which λ lies inside the sector's
edge less min(0, Re λ)/|λ| (the part of it that instability alone accounts for, so that
a sector wide enough not to bind leaves the search as it is without one). Where that
factor s is negative (outside the sector) or the spectrum unstable, the objective is
min(m, 0.1·|λ|_med·s) instead: continuous across both boundaries, and rising towards the
sector rather than towards a smaller margin, which the product m·s would reward. Every
quantity is a smooth function of one eigenvalue, so its gradient follows from the
eigenvalue derivatives ∂λ_j/∂d_i = (X⁻¹)_{ji}(A X)_{ij}; while polishing a block of
SELECTED_MIN_FOLLOWERS or more, from the weighted eigenvalues' own left and right
eigenvectors instead (``_hessenberg``: faster, and accurate where X is ill-conditioned).

The bound |d_i| <= bound is built into the variables, d_i = bound·sin(u_i)·e^{jφ_i}, so
the problem is unconstrained and the bound holds exactly.

Every budget is a count of eigen-decompositions, so results do not depend on the clock.

References
----------
.. [1] J. V. Burke, A. S. Lewis, M. L. Overton, "A robust gradient sampling algorithm for
   nonsmooth, nonconvex optimization", SIAM J. Optim. 15(3), 2005.
.. [2] A. S. Lewis, M. L. Overton, "Nonsmooth optimization via quasi-Newton methods",
   Math. Programming 141, 2013.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np

from . import _hessenberg
from ._region import HALF_PI, Region
from ._spectrum import eig_and_gradients

__all__: list[str] = []

#: Weight of the damping-sector term: an eigenvalue 1/β outside the sector zeroes V.
DAMPING_WEIGHT = 10.0
#: The sector is aimed at c·(1 − DAMPING_TIGHTEN) so the result lies inside c.
DAMPING_TIGHTEN = 0.01
#: Outside the damping sector the objective is min(m, SECTOR_PULL·scale·s), with s the
#: (negative) region factor and scale the spectrum's median |λ|.
SECTOR_PULL = 0.1
#: Eigenvalues whose weight in a gradient term is below this fraction of the term's
#: largest are left out of it (the weights of a soft-min fall like e^{−Δ/τ}).
SELECT_RTOL = 1e-16
#: The derivatives come from the chosen eigenvalues' own eigenvectors
#: (:mod:`._hessenberg`) on blocks of at least SELECTED_MIN_FOLLOWERS followers, at
#: temperatures up to SELECTED_MAX_TEMPERATURE (the polish). Per evaluation, at the
#: polish's ~20 weighted eigenvalues: 14.0 ms against 20.4 ms at 93 followers, 2.8 ms
#: against 3.6 ms at 43; at 19 followers the calls through ctypes cost more than they
#: save (0.57 ms against 0.44 ms). At the screening's temperatures nearly every
#: eigenvalue is weighted and the two cost about the same (19.1 against 20.5 ms at 93
#: followers, 3.9 against 3.7 ms at 43), so the screening keeps numpy's eig.
SELECTED_MIN_FOLLOWERS = 32
SELECTED_MAX_TEMPERATURE = 0.004
#: Followers from which :func:`bfgs` starts each line search from the step it last
#: accepted and goes on from a kick where the line search fails. The BFGS steps there
#: are far too long (the median accepted step on a 93-follower block is 1/32 of the
#: quasi-Newton step, 5.4 trials a line search), and runs stopped at a nonsmooth point
#: with up to half the count unspent. On six seeded 60-robot and six 120-robot teams
#: (bound 10, default effort) the margins summed to 27.33 and 19.14 against 26.31 and
#: 17.39 (+3.9 %, +10.1 %; every 120-robot team higher, one 60-robot team 4 % lower).
#: On 30-robot teams (blocks under 32) the two summed 1.8 % higher over eight teams but
#: four of them lower: the polish there ends by itself and the spare count goes to the
#: second survivor, so small blocks keep the plain search.
ADAPTIVE_MIN_FOLLOWERS = 32
#: The first trial of a line search is STEP_GROWTH times the last accepted step (4
#: gave 19.35 on the six 120-robot teams but 25.84 on the 60-robot ones).
STEP_GROWTH = 2.0
#: Standard deviation of the kick in x = (u, φ) (radians) where the line search finds no
#: step, the seed of its generator, and the most kicks in one run (1e-2 gave 27.00 and
#: 19.28 on the twelve teams).
KICK = 1e-3
KICK_SEED = 12345
MAX_KICKS = 50
#: A run whose last STALL_ITERATIONS steps raised the objective by less than STALL_RTOL
#: of it is kicked too: after a kick the search climbs fast again (on a 60-robot team,
#: from 1.90 to 3.73 in 750 evaluations where it had crept from 3.39 to 3.40 in 240).
#: On six seeded 60-robot teams the margins summed to 28.48 against 27.33 (+4.2 %, every
#: team higher; 10 steps and 3e-4 gave 28.07, 15 and 1e-3 28.03, 20 and 1e-4 27.62, 5
#: and 1e-3 27.77, 10 and 1e-2 26.38, a reset without the kick 28.27), on six others
#: 27.93 against 26.84 (+4.1 %, every team higher), on six 120-robot teams 19.25
#: against 19.14 (three higher, three lower).
STALL_ITERATIONS = 10
STALL_RTOL = 1e-3


class BudgetExhausted(Exception):
    """Raised inside the objective when the evaluation count (or the time cap) is spent."""


class Objective:
    """V(D) and its gradient in x = (u, φ); keeps the best true value it has seen."""

    #: Whether :func:`_stages` may switch its evaluations to the chosen-vector path.
    chosen_vectors = True
    #: Whether :func:`bfgs` may grow its first trials from the last step and kick (on
    #: blocks of ADAPTIVE_MIN_FOLLOWERS or more).
    adaptive_steps = True

    def __init__(
        self, a: np.ndarray, bound: float, region: Region, *, max_evals: int, deadline: float
    ):
        self.a = a
        self.k = a.shape[0]
        self.bound = bound
        self.region = region
        self.max_evals = max_evals
        self.deadline = deadline
        self.evals = 0
        self.timed_out = False
        self.tau = 0.0  # soft-min temperature of the margin (absolute)
        self.rel = 0.0  # soft-min temperature of the scale factor (relative)
        self.scale = 1.0  # the spectrum's scale (median |λ|) at the start of the stage
        self.selected = False  # derivatives from chosen eigenvectors (see _hessenberg)
        self.best_value = -math.inf  # over every evaluation
        self.best_d = None
        self.run_value = -math.inf  # since the last reset_run()
        self.run_d = None

    def reset_run(self) -> None:
        self.run_value, self.run_d = -math.inf, None

    def refresh(self, x: np.ndarray) -> bool:
        """Update the objective at the start of a stage from x; whether it changed
        (never here)."""
        return False

    def changed(self, x: np.ndarray) -> bool:
        """Called by :func:`bfgs` after each step it accepts: whether the objective was
        updated at x (never here), so that the search re-evaluates it there."""
        return False

    def d_of(self, x: np.ndarray) -> np.ndarray:
        k = self.k
        return self.bound * np.sin(x[:k]) * np.exp(1j * x[k:])

    def x_of(self, d: np.ndarray) -> np.ndarray:
        r = np.clip(np.abs(d) / self.bound, 0.0, 1.0)
        # keep a tiny distance from u = π/2 so the radial derivative is not exactly zero
        return np.concatenate([np.arcsin(r) * (1 - 1e-6), np.angle(d)])

    def true_value(self, d: np.ndarray, lam: np.ndarray, values=None) -> float:
        """The margin kept after scaling d into the region; −inf off the sector.

        ``values``: the margin term's values (:meth:`_margins`), Re λ when None."""
        m = float(lam.real.min() if values is None else values.min())
        if m <= 0 or not self.region.active:
            return m
        s = self.region.scale_factor(lam)
        return -math.inf if s is None else m * s

    def __call__(self, x: np.ndarray, *, lazy: bool = False):
        self._admit()
        return self._record(self.evaluate(x, lazy=lazy))

    def take(self, result):
        """Count one evaluation computed ahead by :meth:`evaluate`; keep its best value.

        Raises BudgetExhausted when the count or the time cap is spent, so a result
        computed ahead of need (a speculative line-search trial) is never counted.
        """
        self._admit()
        return self._record(result)

    def _admit(self) -> None:
        if self.evals >= self.max_evals:
            raise BudgetExhausted
        if time.perf_counter() > self.deadline:
            self.timed_out = True
            raise BudgetExhausted

    def _record(self, result):
        self.evals += 1
        neg_v, neg_g, value, d = result
        if value > self.run_value:
            self.run_value, self.run_d = value, d
            if value > self.best_value:
                self.best_value, self.best_d = value, d
        return neg_v, neg_g

    def evaluate(self, x: np.ndarray, *, lazy: bool = False):
        """(−V, −∇V, true value, d) at x: no side effects, safe on any thread.

        With ``lazy`` on the chosen-vector path (``selected``), −∇V is returned as a
        function of no arguments that computes it (the eigenvectors, about a fifth of an
        evaluation at 93 followers) and returns None where the inverse iteration fails
        or the derivatives are not finite: a line-search trial whose value fails the
        sufficient decrease (most of them: six in seven at 93 followers) never needs it.
        :func:`resolve` gives what the eager evaluation gives, bit for bit.
        """
        k = self.k
        e = np.exp(1j * x[k:])
        rho = self.bound * np.sin(x[:k])
        d = rho * e
        spectrum = None
        ctx = None
        try:
            if self.selected:
                spectrum = _hessenberg.Spectrum(d[:, None] * self.a)
                lam, grads = spectrum.eigenvalues, None
            else:
                lam, grads, ctx = self._decompose(d)  # G[i, j] = ∂λ_j/∂d_i
        except np.linalg.LinAlgError:
            return math.inf, np.zeros(2 * k), -math.inf, d
        if not np.all(np.isfinite(lam)):
            return math.inf, np.zeros(2 * k), -math.inf, d
        values, margin_grad = (
            (None, None) if spectrum is not None else self._margins(lam, d, grads, ctx)
        )
        value = self.true_value(d, lam, values)
        # eigenvectors numerically dependent (eigenvalues about to coalesce): the value
        # stands, the derivatives do not; a line search steps back from here
        if spectrum is None and grads is None:
            return math.inf, np.zeros(2 * k), value, d
        v, terms = self._terms(lam, values)
        if spectrum is not None and lazy:
            return -v, lambda: self._selected_neg_gradient(x, e, d, spectrum, terms), value, d
        if spectrum is not None:
            neg_g = self._selected_neg_gradient(x, e, d, spectrum, terms)
            return (math.inf, np.zeros(2 * k), value, d) if neg_g is None else (-v, neg_g, value, d)
        if margin_grad is not None and lazy:
            # the margin term's own gradient (the robust objective's second derivatives)
            # is computed only for a trial that passes the sufficient decrease
            return -v, lambda: self._neg_gradient(x, e, d, grads, terms, margin_grad), value, d
        return -v, self._neg_gradient(x, e, d, grads, terms, margin_grad), value, d

    def _decompose(self, d: np.ndarray):
        """(λ, G, context) of diag(d)·A: G None where X is near singular."""
        lam, grads = eig_and_gradients(self.a, d)
        return lam, grads, None

    def _margins(self, lam, d, grads, ctx):
        """The values whose (soft) minimum is the margin term, and the function giving
        ∇ of Σ_k c_k·value_k as a complex coefficient vector over d; (None, None) for
        the nominal margin Re λ, whose gradient is G·c."""
        return None, None

    def _selected_neg_gradient(self, x, e, d, spectrum, terms):
        """−∇V from the chosen eigenvalues' own vectors; None where they fail."""
        grads, support = self._selected_gradients(spectrum, terms)
        if grads is None:
            return None
        terms = [(factor, c[support], margin) for factor, c, margin in terms]
        neg_g = self._neg_gradient(x, e, d, grads, terms)
        return neg_g if np.all(np.isfinite(neg_g)) else None

    def _neg_gradient(self, x, e, d, grads, terms, margin_grad=None):
        """−∇V over x = (u, φ) from G and the gradient's terms (e = e^{jφ}, d = d(x));
        a margin term's gradient is ``margin_grad(c)`` where given, else G·c."""
        k = self.k

        def term(c, margin):
            return margin_grad(c) if margin and margin_grad is not None else grads @ c

        # ∇V = Σ factor·G·c over the terms, in the order of their formula
        (f0, c0, m0), *rest = terms
        g = term(c0, m0) if f0 is None else f0 * term(c0, m0)
        for factor, c, margin in rest:
            g = g + factor * term(c, margin)
        gu = self.bound * np.cos(x[:k]) * (g * e).real
        gp = -(g * d).imag
        return -np.concatenate([gu, gp])

    def _terms(self, lam, values=None):
        """V and its gradient's terms [(factor, c, margin)]: ∇V = Σ factor·G·c, with c
        the weights of the eigenvalues' derivatives (factor None: 1); ``margin`` marks
        the margin term, over ``values`` (:meth:`_margins`; Re λ when None)."""
        re = lam.real if values is None else values
        m_soft, w = _softmin(re, self.tau)
        sector = self.region.damping is not None
        if self.region.active and (re.min() > 0 or sector):
            vals, conj = self._scale_terms(lam)
            s_soft, ws = _softmin(np.concatenate([[1.0], vals]), self.rel)
            cs = (ws[1:] * conj).reshape(-1, self.k).sum(axis=0)
            if not sector or (m_soft > 0 and s_soft >= 0):
                return m_soft * s_soft, [(s_soft, w, True), (m_soft, cs, False)]
            if m_soft <= SECTOR_PULL * self.scale * s_soft:
                return m_soft, [(None, w, True)]  # unstable and no further outside it
            # outside the damping sector: m·s would reward a smaller margin, and
            # stable points off the sector would sit below the unstable ones next
            # to them; min(m, c·s) is continuous and pulls into the sector first
            pull = SECTOR_PULL * self.scale
            return pull * s_soft, [(pull, cs, False)]
        return m_soft, [(None, w, True)]

    def _selected_gradients(self, spectrum, terms):
        """G for the eigenvalues the terms weight (at least SELECT_RTOL of the largest
        weight in a term), from their own eigenvectors, and that support; (None, None)
        when the inverse iteration fails (a nearly orthogonal pair of vectors shows as
        non-finite derivatives instead)."""
        support = np.zeros(self.k, dtype=bool)
        for _, c, _ in terms:
            mag = np.abs(c)
            support |= mag > SELECT_RTOL * mag.max()
        vectors = spectrum.vectors(support)
        if vectors is None:
            return None, None
        return _hessenberg.gradients(self.a, *vectors), support

    # each region term is a smooth function of one eigenvalue: values and their
    # conjugate gradients c = ∂φ/∂a − j ∂φ/∂b, stacked over the terms
    def _scale_terms(self, lam):
        reg = self.region
        a, b = lam.real, lam.imag
        r2 = a * a + b * b
        r = np.sqrt(r2)
        vals, conj = [], []
        if reg.delay is not None:
            tau = reg.delay * (1 + reg.slack)
            th = np.angle(lam)
            sg = np.sign(th)
            num = HALF_PI - np.abs(th)
            vals.append(num / (tau * r))
            r3 = tau * r2 * r
            conj.append((sg * b - num * a) / r3 - 1j * (-sg * a - num * b) / r3)
        if reg.sample_period is not None:
            h = reg.sample_period * (1 + reg.slack)
            vals.append(2 * a / (h * r2))
            r4 = h * r2 * r2
            conj.append(2 * (b * b - a * a) / r4 + 1j * 4 * a * b / r4)
        if reg.max_modulus is not None:
            rho = reg.max_modulus
            vals.append(rho / r)
            conj.append((-rho * a + 1j * rho * b) / (r2 * r))
        if reg.damping is not None:
            c = reg.damping * (1 - DAMPING_TIGHTEN)
            e = math.sqrt(1 + c * c)
            u = c * a - np.abs(b)
            r3 = r2 * r
            q = u / (e * r)
            qa = c / (e * r) - u * a / (e * r3)
            qb = -np.sign(b) / (e * r) - u * b / (e * r3)
            # q: the sine of the angle by which λ lies inside the sector's edge, less
            # min(0, Re λ)/|λ|, the part of it instability alone accounts for: a wide
            # sector then leaves unstable points to the margin term, as without it
            neg = a < 0
            q = q - np.where(neg, a / r, 0.0)
            qa = qa - np.where(neg, b * b / r3, 0.0)
            qb = qb + np.where(neg, a * b / r3, 0.0)
            vals.append(1 + DAMPING_WEIGHT * q)
            conj.append(DAMPING_WEIGHT * (qa - 1j * qb))
        return np.concatenate(vals), np.concatenate(conj)


def _softmin(values: np.ndarray, tau: float) -> tuple[float, np.ndarray]:
    """τ-soft-min m − τ log Σ exp(−(v − m)/τ) and its weights; the min itself at τ = 0."""
    m = float(values.min())
    if tau <= 0:
        w = np.zeros(values.size)
        w[int(np.argmin(values))] = 1.0
        return m, w
    z = np.exp(-(values - m) / tau)
    s = z.sum()
    return m - tau * math.log(s), z / s


def resolve(fn: float, gn) -> tuple[float, np.ndarray]:
    """(−V, −∇V) of a lazy evaluation (see :meth:`Objective.evaluate`): the gradient
    computed now, and −V = inf where it fails, as the eager evaluation returns."""
    if not callable(gn):
        return fn, gn
    neg_g = gn()
    return (math.inf, np.zeros(0)) if neg_g is None else (fn, neg_g)


def bfgs(f: Objective, x: np.ndarray, max_evals: int, pool=None, ahead: int = 0) -> np.ndarray:
    """BFGS with the Lewis-Overton weak-Wolfe bisection line search, ``max_evals`` calls.

    Stops at the count, when the line search cannot find a step (a nonsmooth point), or
    when a step no longer moves x. Returns the best point it moved to.

    On blocks of at least ADAPTIVE_MIN_FOLLOWERS followers the line search first tries
    STEP_GROWTH times the step it last accepted (at most 1) instead of 1, and where it
    finds no step at all, or where STALL_ITERATIONS steps have raised the value by less
    than STALL_RTOL of it, the run goes on from a point KICK away with the inverse
    Hessian reset, drawn from a generator of fixed seed, at most MAX_KICKS times: the
    budget is spent, not left over, and the result still is the best point seen.

    With a thread ``pool``, each line-search trial is computed together with the next
    ``ahead`` trials the bisection would try if the sufficient decrease failed again
    (almost every rejection on these objectives is one: 1996 of 2006 over a 43-follower
    design, 5.2 trials per line search, measured with every first trial at 1). Only the
    trials the sequential search uses are counted and taken, so the result is the same
    bit for bit; the others cost CPU only.
    A trial's gradient is computed only when its value passes the sufficient decrease
    (lazily, on the chosen-vector path), which changes no bit either.
    """
    stop_at = f.evals + max_evals
    fx, gx = f(x)
    n = x.size
    hinv = np.eye(n)
    adaptive = f.adaptive_steps and f.k >= ADAPTIVE_MIN_FOLLOWERS
    last_t = None  # the step last accepted since the inverse Hessian was reset
    kicks = 0
    rng = np.random.default_rng(KICK_SEED)
    best_x, best_f = x, fx
    recent = collections.deque(maxlen=STALL_ITERATIONS + 1)  # values of the last steps
    kick = False
    while f.evals < stop_at and math.isfinite(fx):
        if kick:
            kick = False
            kicks += 1
            x = x + KICK * rng.standard_normal(n)
            fx, gx = f(x)
            if fx <= best_f:
                best_x, best_f = x, fx
            hinv, last_t = np.eye(n), None
            recent.clear()
            continue
        p = -hinv @ gx
        slope = float(gx @ p)
        if not slope < 0:
            hinv = np.eye(n)
            p = -gx
            slope = float(gx @ p)
            if not slope < 0:
                break
        t = 1.0 if last_t is None else min(1.0, STEP_GROWTH * last_t)
        t, lo, xn, fn, gn = _line_search(f, x, fx, p, slope, t, stop_at, pool, ahead)
        if t is None:
            if lo > 0:  # a point with sufficient decrease exists: take it and restart
                xn = x + lo * p
                fn, gn = f(xn) if f.evals < stop_at else (fx, gx)
                if fn < fx:
                    x, fx, gx = xn, fn, gn
                    if fx <= best_f:
                        best_x, best_f = x, fx
                hinv, last_t = np.eye(n), None
                continue
            if not (adaptive and kicks < MAX_KICKS):
                break
            kick = True
            continue
        if adaptive:
            last_t = t
        s = xn - x
        y = gn - gx
        x, fx, gx = xn, fn, gn
        if fx <= best_f:
            best_x, best_f = x, fx
        if f.changed(x):
            # another objective from here on: its value at x, and a fresh model
            fx, gx = f(x)
            best_x, best_f = x, fx
            hinv, last_t = np.eye(n), None
            recent.clear()
            continue
        recent.append(fx)
        stalled = len(recent) == recent.maxlen and recent[0] - fx < STALL_RTOL * abs(fx)
        if adaptive and stalled and kicks < MAX_KICKS:
            kick = True
            continue
        sy = float(s @ y)
        if sy > 1e-16 * float(s @ s) ** 0.5 * float(y @ y) ** 0.5:
            rho = 1.0 / sy
            hy = hinv @ y
            hinv += (rho * rho * float(y @ hy) + rho) * np.outer(s, s) - rho * (
                np.outer(hy, s) + np.outer(s, hy)
            )
        if float(np.abs(s).max()) < 1e-12:
            break
    return best_x


def _line_search(f: Objective, x, fx: float, p, slope: float, t: float, stop_at: int, pool, ahead):
    """The weak-Wolfe bisection of :func:`bfgs` along ``p`` from the first trial ``t``.

    At most 30 trials, none once ``f`` has spent ``stop_at`` evaluations; with a thread
    ``pool``, each trial is computed together with the next ``ahead`` ones the bisection
    would try after a failed sufficient decrease (only those it uses are counted).

    Parameters
    ----------
    f : Objective
    x : ndarray
        The current point, of value ``fx``.
    fx : float
    p : ndarray
        The descent direction, whose slope ``slope`` (< 0) is the gradient's along it.
    slope : float
    t : float
        The first trial step.
    stop_at : int
        The evaluation count at which the search stops.
    pool : ThreadPoolExecutor or None
    ahead : int

    Returns
    -------
    t : float or None
        The step that meets both Wolfe conditions; None where none was found.
    lo : float
        The largest step with sufficient decrease seen (0: none).
    xn, fn, gn
        The point at ``t``, its value and gradient (None where no step was found).
    """
    lo, hi = 0.0, math.inf
    ahead_of = {}
    found = (None, None, None, None)
    for _ in range(30):
        if f.evals >= stop_at:
            break
        xn = x + t * p
        if pool is None:
            fn, gn = f(xn, lazy=True)
        else:
            job = ahead_of.pop(t, None) or pool.submit(f.evaluate, xn, lazy=True)
            nxt = t
            for _ in range(ahead):
                nxt = 0.5 * (lo + nxt)  # the trial after a failed decrease
                if nxt not in ahead_of:
                    ahead_of[nxt] = pool.submit(f.evaluate, x + nxt * p, lazy=True)
            fn, gn = f.take(job.result())
        if fn <= fx + 1e-4 * t * slope:
            fn, gn = resolve(fn, gn)
        if not fn <= fx + 1e-4 * t * slope:
            hi = t
        elif float(gn @ p) < 0.9 * slope:
            lo = t
        else:
            found = (t, xn, fn, gn)
            break
        t = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo
    for job in ahead_of.values():
        job.cancel()
    t, xn, fn, gn = found
    return t, lo, xn, fn, gn


#: Soft-min temperatures of the screening and the polishing stages, relative to the
#: spectrum's scale (median |λ|); 0 is the exact nonsmooth objective.
SCREEN_TEMPERATURES = (0.1, 0.02)
POLISH_TEMPERATURES = (0.004, 0.001, 0.0)


def optimise(
    a,
    bound,
    region,
    starts,
    *,
    evals,
    survivors=1,
    deadline,
    workers=1,
    screen_share=0.4,
    polish_shares=None,
    objective=None,
):
    """Screen every start, polish the best ``survivors``; returns (d, value, f).

    ``objective``: the class (or factory with its signature) of the objective, default
    :class:`Objective`; :class:`RobustObjective` for the robust margin.

    ``evals`` is split by count: ``screen_share`` for the screening (equally among the
    starts and its two temperatures), the rest for the polish, the best screened start
    first; a polish that stops early (a nonsmooth point) leaves its share to the next
    survivor. The polish temperatures share it equally, or by ``polish_shares`` with
    what a stage leaves passed on to the next (see :func:`_stages`). A second survivor
    therefore only gets what the first leaves: on seeded random teams with cycles (n =
    60, three graphs) polishing only the best screened start gave a larger margin on
    every graph (+3 % to +6 %) than splitting the polish evenly between the best two.

    The screenings are independent, each with its own objective and count, so they run
    on ``workers`` threads (LAPACK releases the GIL) and give bit for bit what one thread
    gives: the best value is the first one reached in start order. When the screenings
    could together exceed ``evals`` (tiny budgets) they run one after the other on one
    objective under the shared count instead.
    """
    screen = max(4, int(screen_share * evals / max(len(starts), 1) / len(SCREEN_TEMPERATURES)))
    pool = None
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=workers)
    make = Objective if objective is None else objective
    f = make(a, bound, region, max_evals=evals, deadline=deadline)
    f.ends_d = []  # each start's best point, for a caller that ranks them otherwise
    ends = []
    try:
        if len(starts) > 1 and len(starts) * screen * 2 <= evals:
            # each start screened by its own objective, on threads or one after the
            # other: the same result either way, also for objectives that update
            # themselves as they go (the robust one's saturation scalings)

            def run(d0):
                g = make(a, bound, region, max_evals=evals, deadline=deadline)
                try:
                    x = _stages(g, a, g.x_of(d0), SCREEN_TEMPERATURES, screen)
                except BudgetExhausted:  # the time cap
                    x = None
                return g, x

            screened = map(run, starts) if pool is None else pool.map(run, starts)
            for i, (g, x) in enumerate(screened):
                f.evals += g.evals
                f.timed_out |= g.timed_out
                if g.best_value > f.best_value:
                    f.best_value, f.best_d = g.best_value, g.best_d
                ends.append((g.best_value, i, x))
                f.ends_d.append(g.best_d)
            if f.timed_out:
                return f.best_d, f.best_value, f
        else:
            for i, d0 in enumerate(starts):
                f.reset_run()
                x = _stages(f, a, f.x_of(d0), SCREEN_TEMPERATURES, screen, pool, workers - 1)
                ends.append((f.run_value, i, x))
                f.ends_d.append(f.run_d)
        # stable sort on the value, ties by start order: deterministic
        ends.sort(key=lambda e: (-e[0], e[1]))
        for _, _, x in ends[:survivors]:
            if polish_shares is None:
                polish = max(4, int((evals - f.evals) / len(POLISH_TEMPERATURES)))
            else:
                polish = evals - f.evals
            _stages(f, a, x, POLISH_TEMPERATURES, polish, pool, workers - 1, polish_shares)
    except BudgetExhausted:
        pass
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return f.best_d, f.best_value, f


#: Most threads for the screening of the starts (each start runs on one thread).
MAX_WORKERS = 4
#: Followers below which the design stays on one thread: at 19 followers the threads
#: cost more than they save (1.59 s against 1.39 s for a 30-robot team), at 43 they
#: save a fifth (5.5 s against 7.1 s) and at 93 a third (25.3 s against 36.2 s).
PARALLEL_MIN_FOLLOWERS = 32


def default_workers() -> int:
    """Threads for independent starts: the CPUs this process may use, at most 4."""
    import os

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cpus))


def _stages(f: Objective, a, x, temperatures, evals_each, pool=None, ahead=0, shares=None):
    """BFGS at each temperature in turn: ``evals_each`` evaluations per stage, or, with
    ``shares``, stage j gets shares[j] / sum(shares[j:]) of what is left of
    ``evals_each``, so a stage that stops early leaves its evaluations to the next."""
    total = f.evals + evals_each
    for j, rel in enumerate(temperatures):
        if shares is None:
            cap = evals_each
        else:
            cap = max(4, int((total - f.evals) * shares[j] / sum(shares[j:])))
        f.refresh(x)
        d = f.d_of(x)
        scale = float(np.median(np.abs(np.linalg.eigvals(d[:, None] * a)))) or 1.0
        f.tau = rel * scale
        f.rel = rel
        f.scale = scale
        f.selected = (
            f.chosen_vectors
            and f.k >= SELECTED_MIN_FOLLOWERS
            and rel <= SELECTED_MAX_TEMPERATURE
            and _hessenberg.available()
        )
        x = bfgs(f, x, cap, pool, ahead)
    return x


class SectorObjective(Objective):
    """The sector abscissa of D_f L_ff and its gradient in x = (u, φ).

    For the sector |Im λ| <= c·Re λ, with half-angle θ = atan c and ψ = π/2 − θ,
    Re(e^{±jψ}λ) = |λ|·sin(θ ∓ arg λ) is the signed distance from λ to the sector's two
    edges (positive inside). Their minimum over the spectrum, the sector abscissa, is
    positive exactly when every eigenvalue lies inside the sector: the margin of the two
    rotated loops e^{±jψ}·D_f L_ff, in the margin's own units, so the same soft-min and
    BFGS raise it: only the value and the gradient's term differ from :class:`Objective`,
    whose evaluation, counts and best point it keeps (on numpy's eig throughout).
    """

    chosen_vectors = False
    # the plain line search: on six seeded 120-robot teams at c = 1, 0.6, 0.3 the entry
    # with the adaptive one met 6, 4 and 1 sectors (margins summing to 7.98, 3.02,
    # 0.199), with the plain one 6, 6 and 2 (9.09, 3.49, 0.127)
    adaptive_steps = False

    def __init__(self, a, bound, damping, *, max_evals: int, deadline: float):
        super().__init__(a, bound, Region(), max_evals=max_evals, deadline=deadline)
        psi = HALF_PI - math.atan(damping)
        self.turn = np.exp(1j * np.array([psi, -psi]))

    def distances(self, lam: np.ndarray) -> np.ndarray:
        """Signed distances of every eigenvalue to the two edges, stacked (2k,)."""
        return (self.turn[:, None] * lam[None, :]).real.ravel()

    def true_value(self, d, lam, values=None) -> float:
        return float(self.distances(lam).min())

    def _terms(self, lam, values=None):
        """The soft-min of the distances and its gradient's term: Re(e^{jψ}λ_j) has
        derivative Re(e^{jψ}·∂λ_j), so the weights on ∂λ_j are e^{±jψ}."""
        k = self.k
        v, w = _softmin(self.distances(lam), self.tau)
        return v, [(None, w[:k] * self.turn[0] + w[k:] * self.turn[1], False)]


#: Soft-min temperatures (relative to the median |λ|) of :func:`sector_entry`, each
#: taking an equal share of its evaluations: from the design without the sector, and
#: (hotter, so the first stage moves further) from the pivoted Ballantine construction.
#: On six seeded 120-robot teams (blocks of 93-98 followers, 825 evaluations a run) the
#: first reached the sector c = 1 on all six and c = 0.6 on three, the second on all
#: six and on four, the two together c = 0.6 on five. Swapped, the first schedule from
#: the construction reached c = 1 on six (two of them at margins of 1e-14 and 1e-4) and
#: c = 0.6 on three, and the hot one from the design c = 1 on two and c = 0.6 on none.
ENTRY_TEMPERATURES = (0.1, 0.02, 0.004, 0.0)
ENTRY_HOT_TEMPERATURES = (0.5, 0.1, 0.02, 0.004, 0.0)


def sector_entry(a, bound, d, damping, *, evals, deadline, temperatures=ENTRY_TEMPERATURES):
    """BFGS on the sector abscissa from ``d``: a point inside |Im λ| <= c·Re λ, if any.

    A way into a damping sector where the Gauss-Newton steps of ``_slp.sector_restore``
    and the real-spectrum construction fail (blocks above 64 followers). It raises the
    least signed distance of the spectrum to the sector's edges
    (:class:`SectorObjective`) at each of ``temperatures`` in turn, ``evals``
    eigen-decompositions in all. Returns ``(d, distance, f)``: the best point, scaled to
    the bound (the sector does not change with scale), its sector abscissa (> 0 inside)
    and the objective with its counts; ``d`` is None when no evaluation succeeded.
    """
    f = SectorObjective(a, bound, damping, max_evals=evals, deadline=deadline)
    try:
        _stages(f, a, f.x_of(d), temperatures, max(4, evals // len(temperatures)))
    except BudgetExhausted:
        pass
    top = 0.0 if f.best_d is None else float(np.abs(f.best_d).max())
    if not top > 0:
        return None, -math.inf, f
    return f.best_d * (bound / top), f.best_value * (bound / top), f


def sector_entries(a, bound, jobs, damping, *, evals, deadline, workers=1):
    """:func:`sector_entry` from each ``(start, temperatures)`` of ``jobs``, ``evals``
    each, on up to ``workers`` threads (each run has its own count, so the results are
    those of one thread, bit for bit). Returns their results in the order of ``jobs``."""

    def run(job):
        start, temperatures = job
        return sector_entry(
            a, bound, start, damping, evals=evals, deadline=deadline, temperatures=temperatures
        )

    if workers > 1 and len(jobs) > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            return list(pool.map(run, jobs))
    return [run(job) for job in jobs]


#: Saturation scalings a RobustObjective keeps, and the search for a new one at the
#: start of each stage: its starts (leftmost modes) and steps, and the
#: eigen-decompositions it is counted as (one, then one per start and step).
MAX_SCALINGS = 3
REFRESH_MODES = 4
REFRESH_ITERATIONS = 6
REFRESH_DRAWS = 8
#: Accepted BFGS steps between two searches for a worse scaling within a stage.
REFRESH_EVERY = 10
REFRESH_COST = 1 + REFRESH_MODES * REFRESH_ITERATIONS + 2 * REFRESH_DRAWS


def _short_worst_scaling(m: np.ndarray, s_min: float, seed: int, known) -> np.ndarray | None:
    """The worst saturation scaling a short search (REFRESH_COST eigen-decompositions)
    finds for the loop ``m``, when it is worth adding to the objective: None where the
    search finds only the uniform s_min or one of ``known``. Raises LinAlgError where an
    eigenproblem fails."""
    from ._robust import worst_scaling

    _, s = worst_scaling(
        m,
        s_min,
        modes=REFRESH_MODES,
        iterations=REFRESH_ITERATIONS,
        draws=REFRESH_DRAWS,
        rng=np.random.default_rng([KICK_SEED, seed]),
    )
    if s is None or np.all(s == s_min) or any(np.array_equal(s, t) for t in known):
        return None
    return s


def initial_scalings(
    a, points: dict, values: dict, s_min: float, deadline: float = math.inf
) -> tuple[list, bool]:
    """The worst saturation scalings of the stable constructive candidates, for every
    screening to start from (the newest MAX_SCALINGS distinct ones, in candidate order).

    Each screening then sees the saturation the starts are known to suffer from its first
    step, whatever thread it runs on and in whatever order: the same for any number of
    workers. One short worst-scaling search per stable candidate (REFRESH_COST
    eigen-decompositions each), outside the search's count. Returns (scalings, capped):
    past ``deadline`` (the design's time cap) no further candidate is searched.
    """
    if s_min >= 1:
        return [], False
    found: list = []
    for j, (name, d) in enumerate(points.items()):
        if not values.get(name, -math.inf) > 0:
            continue
        if time.perf_counter() > deadline:
            return found[-MAX_SCALINGS:], True
        try:
            s = _short_worst_scaling(d[:, None] * a, s_min, j, found)
        except np.linalg.LinAlgError:
            continue
        if s is not None:
            found.append(s)
    return found[-MAX_SCALINGS:], False


class RobustObjective(Objective):
    """The worst first-order margin under relative gain errors, and under saturation.

    With relative errors d_i -> d_i(1 + δ_i), |δ_i| <= ε, mode k moves to first order by
    Σ_i z_ik δ_i with z_ik = d_i·∂λ_k/∂d_i = d_i G_ik, so its worst first-order real part
    is r_k = Re λ_k − ε Σ_i |z_ik| = Re λ_k − ε c_k |λ_k| (c_k the structured condition
    number). The margin term of :class:`Objective` is the soft-min of r_k instead of
    Re λ_k. Its gradient needs the derivative of G, the eigenvalues' Hessian: for mode
    k and u_i = d_i·conj(z_ik)/|z_ik|,

        Σ_i u_i ∂²λ_k/∂d_i∂d_j = Q_jk (Pᵀ(α∘ρ))_j + P_kj (Q(β∘ρ))_j,

    with X the right eigenvectors, P = X⁻¹, Q = A X, α_m = Σ_i u_i P_ki Q_im,
    β_m = Σ_i P_mi u_i Q_ik and ρ_m = 1/(λ_k − λ_m) (0 at m = k): O(k²) per weighted mode,
    so an evaluation costs one eigen-decomposition with its inverse and a few products.

    ``scalings`` (real vectors s_j in [s_min, 1]^k, the worst saturation scalings found
    so far) add the margins of diag(s_j)·D·A divided by s_min to the soft-min: a
    uniform scaling s_min keeps exactly s_min times the margin, so the quotient is at
    most the nominal margin and the objective weighs saturation in the margin's own
    units. Each costs one more eigen-decomposition, counted.
    """

    chosen_vectors = False

    def __init__(
        self,
        a,
        bound,
        region,
        *,
        max_evals,
        deadline,
        relative_error: float,
        min_scaling: float = 1.0,
        scalings=(),
    ):
        super().__init__(a, bound, region, max_evals=max_evals, deadline=deadline)
        self.eps = float(relative_error)
        self.s_min = float(min_scaling)
        self.scalings = [np.asarray(s, dtype=float) for s in scalings]
        self.steps = 0  # steps accepted by bfgs, for the refreshes within a stage

    def _record(self, result):
        out = super()._record(result)
        self.evals += len(self.scalings)  # one eigen-decomposition per scaling
        return out

    def refresh(self, x: np.ndarray) -> bool:
        """Add the worst saturation scaling found at x to ``scalings`` (the newest
        MAX_SCALINGS kept); where they change, the best points seen so far are valued
        again under the new objective (one more evaluation each, counted)."""
        if self.s_min >= 1:
            return False
        if self.evals + REFRESH_COST + 2 * (1 + MAX_SCALINGS) >= self.max_evals:
            return False
        m = self.d_of(x)[:, None] * self.a
        try:
            s = _short_worst_scaling(m, self.s_min, self.steps, self.scalings)
        except np.linalg.LinAlgError:
            return False
        self.evals += REFRESH_COST
        if s is None:
            return False
        self.scalings = [*self.scalings, s][-MAX_SCALINGS:]
        self.best_value = self._revalue(self.best_d)
        self.run_value = self._revalue(self.run_d)
        return True

    def _revalue(self, d) -> float:
        """The true value of ``d`` under the current objective (counted)."""
        if d is None:
            return -math.inf
        self.evals += 1 + len(self.scalings)
        try:
            lam, grads, ctx = self._decompose(d)
        except np.linalg.LinAlgError:
            return -math.inf
        if not np.all(np.isfinite(lam)):
            return -math.inf
        values, _ = self._margins(lam, d, grads, ctx)
        return self.true_value(d, lam, values)

    def changed(self, x: np.ndarray) -> bool:
        self.steps += 1
        return self.steps % REFRESH_EVERY == 0 and self.refresh(x)

    def _admit(self) -> None:
        if self.evals + len(self.scalings) >= self.max_evals:
            raise BudgetExhausted
        super()._admit()

    def _decompose(self, d):
        lam, right = np.linalg.eig(d[:, None] * self.a)
        with np.errstate(all="ignore"):
            p = np.linalg.inv(right)
            q = self.a @ right
            grads = p.T * q
        if not (np.all(np.isfinite(grads)) and np.all(np.isfinite(p))):
            return lam, None, None
        return lam, grads, (p, q)

    def true_value(self, d, lam, values=None) -> float:
        if values is None:  # derivatives not finite: first order says nothing
            return -math.inf
        return super().true_value(d, lam, values)

    def _margins(self, lam, d, grads, ctx):
        if grads is None:
            return None, None
        k = self.k
        p, q = ctx
        eps = self.eps
        z = d[:, None] * grads  # z[i, k] = ∂λ_k/∂δ_i
        mag = np.abs(z)
        values = [lam.real - eps * mag.sum(axis=0)]
        with np.errstate(all="ignore"):
            phase = np.where(mag > 0, np.conj(z) / mag, 0.0)
        scaled = []
        for s in self.scalings:
            try:
                lam_s, g_s = eig_and_gradients(self.a, s * d)
            except np.linalg.LinAlgError:
                return None, None
            if g_s is None:
                return None, None
            # above zero in the margin's units; below it as it is, so that an unstable
            # scaled loop never ranks below a nominally unstable one
            unit = np.where(lam_s.real > 0, 1 / self.s_min, 1.0)
            values.append(lam_s.real * unit)
            scaled.append((s[:, None] * g_s) * unit[None, :])
        values = np.concatenate(values)

        def gradient(c):
            c0 = c[:k]
            out = (grads * (1 - eps * phase)) @ c0
            sup = np.flatnonzero(np.abs(c0) > SELECT_RTOL * np.abs(c0).max())
            if sup.size:
                u = phase[:, sup] * d[:, None]  # (i, s)
                cw = c0[sup]
                diff = lam[sup, None] - lam[None, :]
                rho = np.where(diff != 0, 1 / np.where(diff != 0, diff, 1), 0)
                rho[np.arange(sup.size), sup] = 0
                alpha = (u.T * p[sup, :]) @ q  # (s, m)
                beta = p @ (u * q[:, sup])  # (m, s)
                h1 = q[:, sup] * (p.T @ (alpha * rho).T)  # (j, s)
                h2 = p[sup, :].T * (q @ (beta * rho.T))  # (j, s)
                out = out - eps * ((h1 + h2) @ cw)
            for j, g_s in enumerate(scaled):
                out = out + g_s @ c[(j + 1) * k : (j + 2) * k]
            return out

        return values, gradient
