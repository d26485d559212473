"""Stabilising diagonal gains D (method.md, "Control law").

The follower loop ṗ_f = −D_f (L_ff p_f + L_fl p_l) is stable exactly when every eigenvalue
of D_f L_ff has positive real part; the formation margin is min Re λ(D_f L_ff). The
margin is positively homogeneous in D (scaling D by c > 0 scales it by c), so every
design is made under a bound |d_i| <= bound and the best ones touch it.

Methods:

- ``"ballantine"``: Ballantine's constructive induction (Proc. AMS 25, 1970). Followers
  are ordered by symmetric pivoting so that the leading principal minors of L_ff are
  nonzero; each new gain is the unit phase that makes the ratio of consecutive minors
  positive, shrunk until the leading block is stable. Always available; the start for
  the others.
- ``"sdp"``: convex, cvxpy + Clarabel. The Hermitian-part relaxation
  max γ s.t. Herm(D L_ff) ⪰ γI (a certified lower bound on the margin, often
  infeasible), then a Lyapunov iteration: fix P from a Lyapunov equation, maximise γ
  over D s.t. Herm(P D L_ff) ⪰ γP, repeat; it keeps the best verified D, so it never
  ends worse than its start.
- ``"nlp"``: CasADi/IPOPT on a soft-min of the real parts of the eigenvalues (gradients
  from left/right eigenvectors), with a continuation on the soft-min temperature so
  crossing eigenvalues are all pushed, multi-started from the Ballantine and SDP points.
- ``"auto"``: all of the above that fit the time budget; the best verified result.

Every returned margin is recomputed from the eigenvalues of D_f L_ff, never taken from
a solver.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from ._validation import as_leaders, followers_of
from .exceptions import DegenerateDesignError, InfeasibleError, InputError
from .solver import SolverStats

__all__ = [
    "METHODS",
    "GainDesign",
    "design_gains",
    "follower_block",
    "formation_margin",
    "gain_spectrum",
]

#: Gain design methods, in the order ``"auto"`` tries them.
METHODS = ("ballantine", "sdp", "nlp", "auto")

#: Largest follower count for which ``"auto"`` includes the SDP (its cost grows ~k⁶).
SDP_AUTO_MAX = 24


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
        The method whose design this is (for ``"auto"``, the winner).
    bound : float
        The bound |d_i| <= bound the design respects.
    leaders : tuple of int
    eigenvalues : ndarray of complex
        The spectrum of D_f L_ff.
    stats : SolverStats
        Time, iterations (solver calls or IPOPT iterations) and status.
    lower_bound : float or None
        A certified lower bound on the margin from an LMI certificate (SDP methods),
        checked against the eigenvalues.
    candidates : dict
        ``{method: margin}`` for every method ``"auto"`` ran.
    order : tuple of int or None
        Ballantine's follower order (agent indices).
    notes : tuple of str
        What the user should know (e.g. an infeasible relaxation).
    """

    d: np.ndarray = field(repr=False)
    margin: float
    method: str
    bound: float
    leaders: tuple[int, int]
    eigenvalues: np.ndarray = field(repr=False)
    stats: SolverStats = field(repr=False)
    lower_bound: float | None = None
    candidates: dict = field(default_factory=dict, repr=False)
    order: tuple[int, ...] | None = field(default=None, repr=False)
    notes: tuple[str, ...] = field(default=(), repr=False)

    def __bool__(self) -> bool:
        return self.margin > 0

    @property
    def stable(self) -> bool:
        """Whether the margin is positive."""
        return self.margin > 0

    def summary(self) -> str:
        """A short human-readable account."""
        lines = [
            f"gains ({self.method}, |d| <= {self.bound:g}): formation margin "
            f"min Re λ(D_f L_ff) = {self.margin:.6g} "
            f"({'stable' if self.stable else 'NOT stable'}), {self.stats.solve_time:.2f} s"
        ]
        for i, z in enumerate(self.d):
            tag = " (leader)" if i in self.leaders else ""
            lines.append(f"  d[{i}] = {z.real:+.4f} {z.imag:+.4f}j{tag}")
        if self.lower_bound is not None:
            lines.append(f"  certified lower bound (LMI): {self.lower_bound:.6g}")
        if len(self.candidates) > 1:
            lines.append(
                "  candidates: " + ", ".join(f"{k} {v:.4g}" for k, v in self.candidates.items())
            )
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {
            "d": [[float(z.real), float(z.imag)] for z in self.d],
            "margin": self.margin,
            "method": self.method,
            "bound": self.bound,
            "leaders": list(self.leaders),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "stats": self.stats.to_dict(),
            "lower_bound": self.lower_bound,
            "candidates": dict(self.candidates),
            "order": None if self.order is None else list(self.order),
            "notes": list(self.notes),
        }


def follower_block(laplacian, leaders=None) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """``(L_ff, followers, leaders)`` from a ComplexLaplacian or a plain ``(n, n)`` matrix.

    ``leaders=None`` takes a ComplexLaplacian's own leaders, else ``(0, 1)``.
    """
    if hasattr(laplacian, "blocks") and hasattr(laplacian, "leaders"):
        if leaders is not None and tuple(as_leaders(leaders, laplacian.n)) != laplacian.leaders:
            raise InputError(
                f"leaders={tuple(leaders)} but the Laplacian was designed for leaders "
                f"{laplacian.leaders}"
            )
        ff, _ = laplacian.blocks()
        ff = ff.toarray() if sp.issparse(ff) else np.asarray(ff)
        return ff.astype(complex), laplacian.followers, laplacian.leaders
    mat = laplacian.toarray() if sp.issparse(laplacian) else np.asarray(laplacian)
    try:
        mat = mat.astype(complex)
    except (TypeError, ValueError):
        raise InputError("the Laplacian must be a numeric (complex) matrix") from None
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1] or mat.shape[0] < 3:
        raise InputError(
            f"the Laplacian must be a square (n, n) matrix with n >= 3, got {mat.shape}"
        )
    if not np.all(np.isfinite(mat)):
        raise InputError("the Laplacian has non-finite entries")
    leaders = as_leaders((0, 1) if leaders is None else leaders, mat.shape[0])
    f = followers_of(mat.shape[0], leaders)
    return mat[np.ix_(f, f)], f, leaders


def _as_gains(gains, n: int, f: np.ndarray) -> np.ndarray:
    if isinstance(gains, GainDesign):
        d = gains.d
    else:
        from ._validation import as_complex_vector

        d = as_complex_vector(np.asarray(gains) if not isinstance(gains, list) else gains, "gains")
    if d.shape[0] == n:
        return d[f]
    if d.shape[0] == f.size:
        return d
    raise InputError(
        f"gains: expected {n} values (one per agent) or {f.size} (followers), got {d.shape[0]}"
    )


def gain_spectrum(laplacian, gains, *, leaders=None) -> np.ndarray:
    """Eigenvalues of D_f L_ff, sorted by real part."""
    ff, f, _ = follower_block(laplacian, leaders)
    d = _as_gains(gains, f.size + 2, f)
    lam = np.linalg.eigvals(d[:, None] * ff)
    return lam[np.argsort(lam.real)]


def formation_margin(laplacian, gains, *, leaders=None) -> float:
    """The formation margin min Re λ(D_f L_ff); the follower loop is stable iff > 0.

    Examples
    --------
    >>> import lapform
    >>> L2 = lapform.load_scenario("paper-six").position_laplacian
    >>> round(lapform.formation_margin(L2, [1, 1, -4j, -2, -2j, 1]), 3)
    1.057
    >>> lapform.formation_margin(L2, [1] * 6) < 0
    True
    """
    return float(gain_spectrum(laplacian, gains, leaders=leaders)[0].real)


def _margin(a: np.ndarray, df: np.ndarray) -> float:
    lam = np.linalg.eigvals(df[:, None] * a)
    if not np.all(np.isfinite(lam)):
        return -np.inf
    return float(lam.real.min())


# --------------------------------------------------------------------------- Ballantine


def _pivot_order(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _ballantine(a: np.ndarray, bound: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Follower gains by Ballantine's induction; returns (d_f, order, eigen-solves)."""
    k = a.shape[0]
    order, pivots = _pivot_order(a)
    b = a[np.ix_(order, order)]
    d = np.empty(k, dtype=complex)
    d[0] = np.conj(pivots[0]) / abs(pivots[0])
    mu = abs(pivots[0])
    solves = 0
    for m in range(1, k):
        phase = np.conj(pivots[m]) / abs(pivots[m])
        t = mu / abs(pivots[m])  # the new eigenvalue ≈ t·|pivot|: balance it with the rest
        block = b[: m + 1, : m + 1]
        for _ in range(80):
            d[m] = t * phase
            new = _margin(block, d[: m + 1])
            solves += 1
            if new > 0:
                break
            t *= 0.5
        else:
            raise InfeasibleError(
                f"Ballantine's construction could not stabilise the leading {m + 1}×{m + 1} "
                f"block (follower order {order[: m + 1].tolist()}) even with a gain of {t:.1e}; "
                f"L_ff is numerically ill-conditioned"
            )
        mu = new
    out = np.empty(k, dtype=complex)
    out[order] = d
    return out * (bound / np.abs(out).max()), order, solves


# --------------------------------------------------------------------------- SDP


def _lmi_max_gamma(basis: np.ndarray, q: np.ndarray, bound: float, solver: str):
    """max γ s.t. Herm(Σ d_l B_l) ⪰ γ·Q, |d_l| <= bound, via the real embedding.

    ``basis`` has shape (k, k, k): X(d) = Σ_l d_l basis[l]. Returns (d, γ, status, time).
    """
    import cvxpy as cp

    k = basis.shape[0]
    br = basis.real.reshape(k, -1).T
    bi = basis.imag.reshape(k, -1).T
    a = cp.Variable(k)
    b = cp.Variable(k)
    gamma = cp.Variable()
    xre = cp.reshape(br @ a - bi @ b, (k, k), order="C")
    xim = cp.reshape(bi @ a + br @ b, (k, k), order="C")
    hre = (xre + xre.T) / 2
    him = (xim - xim.T) / 2
    emb = cp.bmat([[hre, -him], [him, hre]])
    qemb = np.block([[q.real, -q.imag], [q.imag, q.real]])
    cons = [
        (emb + emb.T) / 2 - gamma * qemb >> 0,
        cp.SOC(bound * np.ones(k), cp.vstack([a, b]), axis=0),
    ]
    prob = cp.Problem(cp.Maximize(gamma), cons)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # an inaccurate solve is reported through its status and re-verified anyway
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
    except cp.error.SolverError:
        return None, None, "solver_error", time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    if a.value is None or prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None, None, prob.status, elapsed
    return a.value + 1j * b.value, float(gamma.value), prob.status, elapsed


def _hermitian_certificate(x: np.ndarray, q: np.ndarray) -> float:
    """The largest γ with Herm(X) ⪰ γQ, computed exactly from a generalised eigenproblem."""
    h = (x + x.conj().T) / 2
    return float(scipy.linalg.eigh(h, (q + q.conj().T) / 2, eigvals_only=True)[0])


def _sdp(a, bound, start, *, iterations, deadline, solver):
    """Hermitian-part SDP, then Lyapunov iterations from the best stabilising point."""
    k = a.shape[0]
    basis = np.zeros((k, k, k), dtype=complex)
    basis[np.arange(k), np.arange(k), :] = a  # X(d) = D A: row l of A scaled by d_l
    notes = []
    calls = 0
    status = "optimal"
    d_h, g_h, st_h, _ = _lmi_max_gamma(basis, np.eye(k, dtype=complex), bound, solver)
    calls += 1
    best_d, best_m, best_lb = start, _margin(a, start), None
    if d_h is None:
        notes.append(f"Hermitian-part SDP failed ({st_h}); Lyapunov iteration from the start point")
        status = st_h
    else:
        if st_h != "optimal":
            notes.append(
                f"Hermitian-part SDP ended {st_h}; its point is re-verified from eigenvalues"
            )
        cert = _hermitian_certificate(d_h[:, None] * a, np.eye(k))
        if cert <= 0:
            notes.append(
                f"Hermitian-part relaxation infeasible: no D with |d| <= {bound:g} makes "
                f"Herm(D L_ff) positive definite (best γ = {g_h:.3g})"
            )
        else:
            m_h = _margin(a, d_h)
            if m_h + 1e-9 * max(1.0, abs(m_h)) < cert:
                raise InfeasibleError(
                    f"the SDP certificate γ = {cert:.6g} exceeds the recomputed margin {m_h:.6g}; "
                    f"numerical trouble in the solver, result discarded"
                )
            if m_h > best_m:
                best_d, best_m, best_lb = d_h, m_h, cert
    if best_m <= 0:
        return best_d, best_m, best_lb, calls, status, notes
    for _ in range(iterations):
        if time.perf_counter() > deadline:
            notes.append("Lyapunov iteration stopped at the time budget")
            break
        m_mat = best_d[:, None] * a - 0.999 * best_m * np.eye(k)
        p = scipy.linalg.solve_continuous_lyapunov(m_mat.conj().T, np.eye(k))
        p = (p + p.conj().T) / 2
        pb = np.einsum("ij,ljk->lik", p, basis)  # P·D·A = Σ d_l P·B_l
        d_new, _, st, _ = _lmi_max_gamma(pb, p, bound, solver)
        calls += 1
        if d_new is None:
            notes.append(f"Lyapunov step ended with status {st}")
            break
        lb = _hermitian_certificate(p @ (d_new[:, None] * a), p)
        m_new = _margin(a, d_new)
        if m_new <= best_m * (1 + 1e-6):
            break
        best_d, best_m = d_new, m_new
        best_lb = lb if lb > 0 and lb <= m_new * (1 + 1e-9) else best_lb
    return best_d, best_m, best_lb, calls, status, notes


# --------------------------------------------------------------------------- NLP


class _SoftMin:
    """Soft-min of the real parts of λ(diag(d) A) with its gradient in (Re d, Im d).

    Keeps the best true margin seen among feasible points (|d_i| <= bound).
    """

    def __init__(self, a: np.ndarray, bound: float):
        self.a = a
        self.k = a.shape[0]
        self.bound = bound
        self.tau = 1.0
        self.best_x = None
        self.best_margin = -np.inf
        self.evals = 0
        self._cache = (None, None)

    def __call__(self, x: np.ndarray):
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        k = self.k
        d = x[:k] + 1j * x[k:]
        m = d[:, None] * self.a
        self.evals += 1
        try:
            lam, right = np.linalg.eig(m)
            left_h = np.linalg.inv(right)  # rows are left eigenvectors with yᴴx = 1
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
        # dλ_j/dd_i = conj(y_ij)·(A x_j)_i with yᴴx = 1
        g = left_h.T * (self.a @ right)
        gw = g @ w
        grad = np.concatenate([gw.real, -gw.imag])
        out = (-value, -grad)
        self._cache = (x.copy(), out)
        return out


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
    d0 = x0[:k] + 1j * x0[k:]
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
            "print_time": 0,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-7,
            "ipopt.max_wall_time": max(remaining, 0.01),
        },
    )
    res = solver(x0=x0, lbg=-np.inf, ubg=bound**2)
    stats = solver.stats()
    xn = np.array(res["x"]).ravel()
    over = np.abs(xn[:k] + 1j * xn[k:]).max() / bound
    if over > 1:  # IPOPT's constraint tolerance: pull back onto the bound
        xn = xn / over
    return xn, int(stats.get("iter_count", 0)), str(stats.get("return_status", "?"))


def _nlp(a, bound, starts, *, deadline, rng, extra_starts, screen_iter=30, polish_iter=200):
    """IPOPT on the soft-min margin: screen many starts, then polish the best two.

    ``starts`` are tried first (Ballantine, SDP); then random unit-phase points at half
    the bound, ``extra_starts`` of them or, with ``None``, as many as fit in a third of
    the time left (at most 24). The temperature falls from 0.1 to 0.001 of the
    spectrum's scale, so that eigenvalues about to cross are all pushed before the
    objective sharpens to the min; a sequential-LP polish on the active eigenvalues
    finishes the best point.
    """
    k = a.shape[0]
    soft = _SoftMin(a, bound)
    cache = {"objective": _casadi_objective(soft)}
    iters = 0
    statuses = []
    ends = []
    t_start = time.perf_counter()
    screen_until = t_start + (deadline - t_start) / 3
    limit = len(starts) + (24 if extra_starts is None else extra_starts)
    count = 0
    while count < limit and time.perf_counter() < deadline:
        if count < len(starts):
            d0 = starts[count]
        else:
            if extra_starts is None and time.perf_counter() > screen_until:
                break
            d0 = 0.5 * bound * np.exp(2j * np.pi * rng.random(k))
        count += 1
        x0 = np.concatenate([d0.real, d0.imag])
        xn, it, st = _ipopt_run(cache, soft, a, bound, x0, 0.1, screen_iter, deadline)
        iters += it
        statuses.append(st)
        ends.append((_margin(a, xn[:k] + 1j * xn[k:]), xn))
    ends.sort(key=lambda e: -e[0])
    for _, x in ends[:2]:
        for rel in (0.02, 0.004, 0.001):
            if time.perf_counter() > deadline:
                break
            x, it, st = _ipopt_run(cache, soft, a, bound, x, rel, polish_iter, deadline)
            iters += it
            statuses.append(st)
    if soft.best_x is None:
        return None, -np.inf, iters, statuses
    d = soft.best_x[:k] + 1j * soft.best_x[k:]
    d, margin, steps = _slp_polish(a, bound, d, deadline=deadline)
    return d, margin, iters + steps, statuses


def _eig_gradients(a: np.ndarray, d: np.ndarray):
    """Eigenvalues of diag(d)·A and G[i, j] = ∂λ_j/∂d_i (left/right eigenvectors)."""
    lam, right = np.linalg.eig(d[:, None] * a)
    left_h = np.linalg.inv(right)
    return lam, left_h.T * (a @ right)


def _slp_polish(a, bound, d, *, deadline, max_iter=400):
    """Trust-region sequential LP on the epigraph of the active eigenvalues.

    Each step maximises t subject to the linearised Re λ_j >= t for every eigenvalue
    within reach of the minimum (so eigenvalues that cross are handled together), a box
    trust region and an outer octagon of each disk |d_i| <= bound; steps that do not
    raise the true margin shrink the region. A nonsmooth local method: it ends at a
    point where no direction raises every active eigenvalue at once.
    """
    from scipy.optimize import linprog

    k = a.shape[0]
    theta = np.arange(8) * np.pi / 4
    cos, sin = np.cos(theta), np.sin(theta)
    margin = _margin(a, d)
    radius = 0.05 * bound
    steps = 0
    for _ in range(max_iter):
        if time.perf_counter() > deadline or radius < 1e-7 * bound:
            break
        try:
            lam, g = _eig_gradients(a, d)
        except np.linalg.LinAlgError:
            break
        re = lam.real
        spread = max(float(np.abs(g).max()) * radius * 2.0, 1e-12)
        act = np.flatnonzero(re <= margin + spread)
        # maximise t  <=>  minimise −t over z = (Δa, Δb, t)
        grad_re = np.hstack([g[:, act].real.T, -g[:, act].imag.T])
        a_act = np.hstack([-grad_re, np.ones((act.size, 1))])
        b_act = re[act]
        rows = np.zeros((8 * k, 2 * k + 1))
        idx = np.arange(k)
        for q in range(8):
            rows[q * k + idx, idx] = cos[q]
            rows[q * k + idx, k + idx] = sin[q]
        b_disk = bound - (np.outer(cos, d.real) + np.outer(sin, d.imag)).ravel()
        c = np.zeros(2 * k + 1)
        c[-1] = -1.0
        res = linprog(
            c,
            A_ub=np.vstack([a_act, rows]),
            b_ub=np.concatenate([b_act, b_disk]),
            bounds=[(-radius, radius)] * (2 * k) + [(None, None)],
            method="highs",
        )
        steps += 1
        if res.status != 0:
            radius *= 0.5
            continue
        step = res.x[: 2 * k]
        trial = d + step[:k] + 1j * step[k:]
        mag = np.abs(trial)
        trial = np.where(mag > bound, trial * (bound / np.maximum(mag, 1e-300)), trial)
        new = _margin(a, trial)
        if new > margin:
            d, margin = trial, new
            radius = min(radius * 1.5, bound)
        else:
            radius *= 0.5
    return d, margin, steps


# --------------------------------------------------------------------------- public API


def design_gains(
    laplacian,
    *,
    leaders=None,
    method: str = "auto",
    bound: float = 10.0,
    seed: int | None = None,
    time_budget: float = 8.0,
    starts: int | None = 6,
    sdp_iterations: int = 5,
    solver: str = "CLARABEL",
) -> GainDesign:
    """Choose diagonal gains D that stabilise the follower loop with the largest margin.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like
        The complex Laplacian L (leader rows zero).
    leaders : pair of int, optional
        Default: the Laplacian's own leaders, or (0, 1) for a plain matrix.
    method : {"auto", "ballantine", "sdp", "nlp"}
        See the module notes.
    bound : float
        |d_i| <= bound for every follower.
    seed : int, optional
        Seed of the random starting points of ``"nlp"``/``"auto"``; same seed, same result.
    time_budget : float
        Seconds ``"nlp"``, ``"sdp"`` and ``"auto"`` may spend (Ballantine always runs).
    starts : int or None
        Random starting points of ``"nlp"`` in addition to the Ballantine (and SDP)
        points. ``None``: as many as fit in a third of the time budget (at most 24),
        which makes the result depend on the machine's speed.
    sdp_iterations : int
        Lyapunov iterations of ``"sdp"``.
    solver : str
        cvxpy solver for the SDP steps (Clarabel by default).

    Returns
    -------
    GainDesign

    Raises
    ------
    DegenerateDesignError
        No follower order gives nonzero leading principal minors.
    InfeasibleError
        No stabilising D was found (nothing is returned that pretends to be one).
    InputError
        Unknown method, non-positive bound, non-finite or malformed Laplacian.

    Notes
    -----
    Ballantine: O(k³) pivoting plus one eigenvalue problem per follower and shrink step.
    Each NLP evaluation is one O(k³) eigen-decomposition with left and right vectors.
    The SDP is an interior-point LMI of size 2k; its cost grows quickly with k, which is
    why ``"auto"`` includes it only for k <= SDP_AUTO_MAX followers.

    Examples
    --------
    >>> import lapform
    >>> L2 = lapform.load_scenario("paper-six").position_laplacian
    >>> g = lapform.design_gains(L2, method="ballantine", bound=4)
    >>> bool(g.margin > 0 and max(abs(g.d)) <= 4 + 1e-9)
    True
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if not (np.isfinite(bound) and bound > 0):
        raise InputError(f"bound must be a positive number, got {bound}")
    if time_budget <= 0:
        raise InputError(f"time_budget must be positive, got {time_budget}")
    a, f, leaders = follower_block(laplacian, leaders)
    n = f.size + 2
    k = f.size
    t0 = time.perf_counter()
    deadline = t0 + time_budget
    rng = np.random.default_rng(seed)

    d_b, order, solves = _ballantine(a, bound)
    m_b = _margin(a, d_b)
    candidates = {"ballantine": m_b}
    results = {"ballantine": (d_b, m_b, None)}
    notes: list[str] = []
    iterations = solves
    status = "optimal"

    if method in ("sdp", "auto") and (method == "sdp" or k <= SDP_AUTO_MAX):
        d_s, m_s, lb, calls, st, sdp_notes = _sdp(
            a, bound, d_b, iterations=sdp_iterations, deadline=deadline, solver=solver
        )
        notes += sdp_notes
        iterations += calls
        if method == "sdp":
            status = st
        candidates["sdp"] = m_s
        results["sdp"] = (d_s, m_s, lb)

    if method in ("nlp", "auto"):
        pts = [d_b] + ([results["sdp"][0]] if "sdp" in results else [])
        d_n, m_n, iters, statuses = _nlp(
            a, bound, pts, deadline=deadline, rng=rng, extra_starts=starts
        )
        iterations += iters
        if d_n is not None:
            candidates["nlp"] = m_n
            results["nlp"] = (d_n, m_n, None)
        if not statuses:
            spent = time.perf_counter() - t0
            notes.append(
                f"IPOPT did not run: the earlier steps used the whole time budget "
                f"({spent:.1f} s of {time_budget:g} s); raise time_budget"
            )
        if method == "nlp":
            counts = {st: statuses.count(st) for st in dict.fromkeys(statuses)}
            status = (
                "IPOPT " + ", ".join(f"{k} x{v}" for k, v in counts.items())
                if statuses
                else ("time_budget")
            )

    pick = method if method != "auto" else max(results, key=lambda key: results[key][1])
    if pick not in results:
        pick = "ballantine"
        notes.append(f"{method} returned no point; Ballantine's design is kept")
    d_f, margin, lower = results[pick]
    over = float(np.abs(d_f).max()) / bound
    if over > 1 + 1e-9:
        d_f = d_f / over
    margin = _margin(a, d_f)
    if not margin > 0:
        raise InfeasibleError(
            f"no stabilising gains found with |d| <= {bound:g} (best margin {margin:.3g} from "
            f"{pick}); the Laplacian may not be diagonally stabilisable, check rank L = n − 2"
        )
    d = np.ones(n, dtype=complex)
    d[f] = d_f
    lam = np.linalg.eigvals(d_f[:, None] * a)
    lam = lam[np.argsort(lam.real)]
    stats = SolverStats(
        solver={"ballantine": "ballantine", "sdp": solver, "nlp": "IPOPT"}[pick],
        status=status,
        solve_time=time.perf_counter() - t0,
        iterations=iterations,
        problems=len(candidates),
    )
    return GainDesign(
        d=d,
        margin=float(lam[0].real),
        method=pick,
        bound=float(bound),
        leaders=leaders,
        eigenvalues=lam,
        stats=stats,
        lower_bound=lower,
        candidates=candidates,
        order=tuple(int(v) for v in f[order]),
        notes=tuple(notes),
    )
