"""CasADi/IPOPT on a soft-min of the real parts of the eigenvalues of D_f L_ff.

IPOPT (L-BFGS Hessian) sees the soft-min and its gradient through CasADi callbacks; the
disk constraints |d_i|² <= bound² are explicit. Every run stops on an iteration count;
the wall-time cap is only a safety net.

The gradient comes from each weighted eigenvalue's own left and right eigenvectors
(LAPACK computes both), not from the inverse of the whole eigenvector matrix: on a large
team with long sensing chains D_f L_ff is so far from normal that its eigenvectors span
hundreds of orders of magnitude, and that inverse overflows (∞ · 0 = NaN in the
gradient, which CasADi reported as "NaN detected for output grad_f_x") or is singular in
floating point although every eigenvalue is simple.
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg

from ._problem import Candidate
from ._slp import slp_polish
from ._spectrum import margin as _margin

__all__: list[str] = []


#: Eigenvalues whose soft-min weight is below this fraction of the largest are left out of
#: the gradient (together they change it by less than a rounding error).
WEIGHT_FLOOR = float(np.finfo(float).eps)


#: The units IPOPT was measured in: bound · median |L_ii| = 10 (bound 10 on weights with
#: |L_ii| = 1, as least-norm weights are). The soft-min objective is multiplied by the
#: power of two that brings bound · median |L_ii| nearest to this: over four seeded
#: 30-robot teams 1e-3·L had designed 15 % lower than L without it.
TUNED_SCALE = 10.0


def objective_unit(a: np.ndarray, bound: float) -> float:
    """The power of two that brings bound · median |a_ii| nearest to TUNED_SCALE."""
    diag = np.abs(np.diagonal(a))
    s = float(np.median(diag)) if diag.size else 0.0
    if not (s > 0 and math.isfinite(s)):
        s = float(np.abs(a).max())
    if not (s > 0 and math.isfinite(s)):
        return 1.0
    return 2.0 ** round(math.log2(TUNED_SCALE / (bound * s)))


class _SoftMin:
    """Soft-min of the real parts of λ(diag(d) A) with its gradient in x = (Re d, Im d) /
    bound, IPOPT's variables: in them the disk |d_i| <= bound is |x_i| <= 1 whatever the
    bound (with d itself, bound 1e4 had designed 20 % lower and 0.01 7 % lower than 10
    over four 30-robot teams; now both lie within 3.5 % of it), and the objective is in
    the units of :func:`objective_unit`.

    Keeps the best true margin seen among feasible points (|d_i| <= bound), and counts
    the evaluations whose gradient is not a finite number (``unrepresentable``).
    """

    def __init__(self, a: np.ndarray, bound: float):
        self.a = a
        self.k = a.shape[0]
        self.bound = bound
        self.tau = 1.0
        self.unit = objective_unit(a, bound)  # the objective's values are in these units
        self.best_x = None
        self.best_margin = -np.inf
        self.evals = 0
        self.unrepresentable = 0
        self._cache = (None, None)

    def __call__(self, x: np.ndarray):
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        k = self.k
        d = self.bound * (x[:k] + 1j * x[k:])  # the variables are d / bound
        m = d[:, None] * self.a
        self.evals += 1
        try:
            if not np.all(np.isfinite(m)):
                raise np.linalg.LinAlgError("non-finite trial point")
            lam, left, right = scipy.linalg.eig(m, left=True, right=True, check_finite=False)
        except np.linalg.LinAlgError:
            out = (1e6, np.zeros(2 * k))
            self._cache = (x.copy(), out)
            return out
        re = lam.real
        margin = float(re.min())
        if margin > self.best_margin and np.all(np.abs(d) <= self.bound * (1 + 1e-9)):
            self.best_margin = margin
            self.best_x = x.copy()
        z = -(re - margin) / self.tau
        w = np.exp(z)
        w /= w.sum()
        value = margin - self.tau * np.log(np.sum(np.exp(z)))
        on = np.flatnonzero(w >= WEIGHT_FLOOR * w.max())
        gw = _derivatives(self.a, left[:, on], right[:, on]) @ w[on]
        if not np.all(np.isfinite(gw)):
            # the vectors of a weighted eigenvalue do not overlap in floating point: its
            # derivative is not representable, and IPOPT is told so by a NaN
            self.unrepresentable += 1
            gw = np.full(k, np.nan)
        grad = self.bound * np.concatenate([gw.real, -gw.imag])
        out = (-self.unit * value, -self.unit * grad)
        self._cache = (x.copy(), out)
        return out


def _derivatives(a: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """G[i, j] = ∂λ_j/∂d_i = conj(y_ij)·(A x_j)_i / (y_jᴴ x_j) for eigenvectors x_j, y_j.

    Each column is scaled in logarithms by its largest |y_ij x_ij|, so that a small overlap
    yᴴx (an ill-conditioned eigenvalue, whose vectors live on different agents) neither
    underflows nor overflows the quotient. A column whose vectors have no overlap at all
    in floating point is NaN.
    """
    r = a @ right
    with np.errstate(divide="ignore", over="ignore", under="ignore", invalid="ignore"):
        log_y, log_x, log_r = (np.log(np.abs(v)) for v in (left, right, r))
        top = np.max(log_y + log_x, axis=0)
        phase_y = np.exp(-1j * np.angle(left))
        overlap = np.sum(np.exp(log_y + log_x - top) * phase_y * np.exp(1j * np.angle(right)), 0)
        return np.exp(log_y + log_r - top) * phase_y * np.exp(1j * np.angle(r)) / overlap


def _casadi_objective(soft: _SoftMin):
    import casadi as ca

    n = 2 * soft.k

    class _Jac(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1, n)

        def eval(self, arg):
            return [ca.DM(soft(np.array(arg[0]).ravel())[1]).T]

    class _Obj(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1, 1)

        def eval(self, arg):
            return [soft(np.array(arg[0]).ravel())[0]]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jac = _Jac(name, opts)
            return self._jac

    return _Obj("softmin_margin")


def _ipopt_run(solver_cache, soft, a, bound, x0, rel, max_iter, deadline):
    """One IPOPT solve of the soft-min problem at temperature ``rel`` × spectrum scale."""
    import casadi as ca

    k = a.shape[0]
    remaining = deadline - time.perf_counter()
    d0 = bound * (x0[:k] + 1j * x0[k:])
    lam = np.linalg.eigvals(d0[:, None] * a)
    soft.tau = rel * max(float(np.median(np.abs(lam))), 1e-12)
    soft._cache = (None, None)
    x = ca.MX.sym("x", 2 * k)
    solver = ca.nlpsol(
        "gains",
        "ipopt",
        {"x": x, "f": solver_cache["objective"](x), "g": x[:k] ** 2 + x[k:] ** 2},
        {
            "ipopt.print_level": 0,
            "print_time": False,
            # an unrepresentable gradient (a NaN, see _SoftMin) ends the run with status
            # Invalid_Number_Detected, and design() counts it in its notes; CasADi would
            # also print "NaN detected for output grad_f_x" on stderr
            "show_eval_warnings": False,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-7,
            # a safety cap only: runs stop on max_iter
            "ipopt.max_wall_time": max(remaining, 0.01),
        },
    )
    res = solver(x0=x0, lbg=-np.inf, ubg=1.0)
    stats = solver.stats()
    xn = np.array(res["x"]).ravel()
    over = np.abs(xn[:k] + 1j * xn[k:]).max()
    if over > 1:  # IPOPT's constraint tolerance: pull back onto the bound
        xn = xn / over
    return xn, int(stats.get("iter_count", 0)), str(stats.get("return_status", "?"))


def design(a, bound, starts, *, deadline, screen_iter=30, polish_iter=200) -> Candidate:
    """IPOPT on the soft-min margin: screen every start, then polish the best two.

    The temperature falls from 0.1 to 0.001 of the spectrum's scale, so that eigenvalues
    about to cross are all pushed before the objective sharpens to the min; a
    sequential-LP polish on the active eigenvalues finishes the best point. Returns a
    ``Candidate``: the best feasible point seen, polished (None when no evaluation gave
    one), the IPOPT iterations and LP steps, the evaluations of the soft-min, the IPOPT
    return statuses counted (``"IPOPT Solve_Succeeded x3, ..."``), what to report about
    the evaluations, and whether the time cap fired.
    """
    k = a.shape[0]
    soft = _SoftMin(a, bound)
    cache = {"objective": _casadi_objective(soft)}
    iters = 0
    statuses = []
    ends = []
    for d0 in starts:
        if time.perf_counter() > deadline:
            break
        x0 = np.concatenate([d0.real, d0.imag]) / bound
        xn, it, st = _ipopt_run(cache, soft, a, bound, x0, 0.1, screen_iter, deadline)
        iters += it
        statuses.append(st)
        ends.append((_margin(a, bound * (xn[:k] + 1j * xn[k:])), xn))
    ends.sort(key=lambda e: -e[0])
    for _, x in ends[:2]:
        for rel in (0.02, 0.004, 0.001):
            if time.perf_counter() > deadline:
                break
            x, it, st = _ipopt_run(cache, soft, a, bound, x, rel, polish_iter, deadline)
            iters += it
            statuses.append(st)
    timed_out = time.perf_counter() > deadline
    notes = []
    if soft.unrepresentable:
        notes.append(
            f"IPOPT: {soft.unrepresentable} of {soft.evals} soft-min gradients were not "
            f"representable in floating point (left and right eigenvectors too close to "
            f"orthogonal) and ended their runs (Invalid_Number_Detected)"
        )
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    status = "IPOPT " + ", ".join(f"{s} x{c}" for s, c in counts.items())
    if soft.best_x is None:
        return Candidate(
            None,
            iterations=iters,
            evaluations=soft.evals,
            status=status,
            notes=tuple(notes),
            timed_out=timed_out,
        )
    d = bound * (soft.best_x[:k] + 1j * soft.best_x[k:])
    d, _, steps = slp_polish(a, bound, d, deadline=deadline)
    timed_out = timed_out or time.perf_counter() > deadline
    return Candidate(
        d,
        iterations=iters + steps,
        evaluations=soft.evals,
        status=status,
        notes=tuple(notes),
        timed_out=timed_out,
    )
