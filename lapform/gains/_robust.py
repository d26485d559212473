"""The margin a gain design keeps under the errors real robots add (:ref:`concepts-robust`).

A robot never applies exactly d_i: calibration errors, rounding and per-robot saturation
perturb each gain. With relative errors d_i -> d_i(1 + δ_i) and A = D_f L_ff the loop is
(I + Δ)A, Δ = diag(δ). This module measures how much of the margin min Re λ(A) survives:

- **first order**: ∂λ_k/∂δ_i = λ_k ȳ_ki x_ki / (y_kᴴ x_k), so the worst first-order
  margin at |δ_i| <= ε is α₁(ε) = min_k [Re λ_k − ε c_k |λ_k|] with the structured
  condition number c_k = Σ_i |y_ki||x_ki| / |y_kᴴ x_k| (1 <= c_k <= κ_k);
- **the same error on every robot** (δ_i = δ) maps λ to (1 + δ)λ, so the robust margin
  is at most min_k [Re λ_k − ε|λ_k|] (exactly attained);
- **attained worst case**: the fixed-point iteration δ_i <- −ε·conj(g_i)/|g_i| with
  g_i = ∂λ/∂δ_i at the perturbed loop, from the leftmost modes, plus random draws on the
  boundary |δ_i| = ε; every value it reaches is the margin of an admissible error, so
  it bounds the true worst case from above;
- **rigorous lower bound**: relative Bauer–Fike with diagonal scalings and the
  eigenvector residual, and a Lyapunov matrix P with the perturbation bounded through
  Young's inequality: the stabilising solution of the bounded-real Riccati equation
  (:func:`riccati_data`, the complex stability radius after a diagonal similarity) on
  blocks of up to ``RICCATI_MAX_FOLLOWERS``, the nominal Lyapunov solution
  (:func:`lyapunov_bound`) above; the larger;
- **saturation**: a robot that saturates scales its command by s_i in [s_min, 1]; the
  worst constant scaling is searched over the box (a sign iteration from the leftmost
  modes, random vertices and interior points), and where a diagonal Lyapunov matrix
  exists (an SDP, small blocks) a bound is certified for every scaling in the box.

The loop is block triangular in the strongly connected components of the follower graph,
and so is (I + Δ)A: every number is the least over the blocks, and single followers are
exact in closed form.

References
----------
.. [1] J. V. Burke, A. S. Lewis, M. L. Overton, "Optimal stability and eigenvalue
   multiplicity", Found. Comput. Math. 1, 2001.
.. [2] S. C. Eisenstat, I. C. F. Ipsen, "Three absolute perturbation bounds for matrix
   eigenvalues imply relative bounds", SIAM J. Matrix Anal. Appl. 20(1), 1998.
.. [3] F. L. Bauer, C. T. Fike, "Norms and exclusion theorems", Numer. Math. 2, 1960.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validation import as_float, as_int
from ..exceptions import InputError

__all__ = ["RobustMargin", "robust_margin"]

#: Default relative gain error and smallest saturation scaling of the robust design.
DEFAULT_RELATIVE_ERROR = 1e-2
DEFAULT_MIN_SCALING = 0.1
#: Leftmost modes (by first-order robust value) the worst-case iteration starts from.
DEFAULT_MODES = 3
#: Steps of the worst-case iteration per start.
DEFAULT_ITERATIONS = 8
#: Random draws of each kind (errors on the boundary |δ_i| = ε; scalings in the box).
DEFAULT_DRAWS = 20
#: Most entries of one stacked batch of draws (draws x k x k): about 160 MB of complex.
BATCH_ENTRIES = 10_000_000
#: Largest block whose saturation bound is certified by the diagonal-Lyapunov SDP.
SDP_MAX_FOLLOWERS = 30
#: Largest block the module analyses dense.
DENSE_MAX_FOLLOWERS = 3000

_EPS = np.finfo(float).eps
#: Smallest relative gain error and smallest saturation scaling accepted.
SMALLEST_SHARE = 1e-12


def _in_range(value, name: str, inside, interval: str, meaning: str, neutral: str) -> float:
    """``value`` as a float when ``inside(value)``; InputError naming the interval."""
    try:
        v = as_float(value, name)
    except InputError:
        v = None
    if v is None or not inside(v):
        got = repr(value) if v is None else f"{v:g}"
        raise InputError(f"{name} must be in {interval} ({meaning}; {neutral}), got {got}")
    return v


def check_relative_error(value, name: str = "relative_error") -> float:
    """ε in [0, 1) as a float; InputError naming the range otherwise."""
    v = _in_range(
        value,
        name,
        lambda v: 0 <= v < 1,
        "[0, 1)",
        "a relative gain error",
        "0 designs for the nominal loop",
    )
    if 0 < v < SMALLEST_SHARE:
        raise InputError(
            f"{name} = {v:g} is below {SMALLEST_SHARE:g}, beneath what a gain can be set "
            "to; give 0 for the nominal loop"
        )
    return v


def check_min_scaling(value, name: str = "min_scaling") -> float:
    """s_min in (0, 1] as a float; InputError naming the range otherwise."""
    v = _in_range(
        value,
        name,
        lambda v: 0 < v <= 1,
        "(0, 1]",
        "the smallest per-robot saturation scaling",
        "1 ignores saturation",
    )
    if v < SMALLEST_SHARE:
        raise InputError(f"{name} = {v:g} is below {SMALLEST_SHARE:g}; no robot runs that slow")
    return v


@dataclass(frozen=True, eq=False)
class RobustMargin:
    """How much of a design's margin survives per-robot gain errors and saturation.

    Attributes
    ----------
    margin : float
        The nominal margin min Re λ(D_f L_ff).
    relative_error : float
        ε: complex relative errors |δ_i| <= ε on every follower gain.
    min_scaling : float
        s_min: real per-robot scalings s_i in [s_min, 1] (saturation).
    first_order : float
        α₁(ε) = min_k [Re λ_k − ε c_k |λ_k|], the first-order worst case.
    uniform : float
        min_k [Re λ_k − ε|λ_k|]: the margin under the worst error common to every robot,
        an upper bound on the worst case.
    worst : float
        The least margin of the admissible errors evaluated (iteration, uniform error,
        random draws): an upper bound on the true worst case, attained by ``worst_error``.
    worst_error : ndarray of complex, shape (n,)
        The δ that attains ``worst`` (0 on the leaders).
    lower_bound : float
        A rigorous lower bound on the margin of every admissible error (−inf when the
        bounds prove nothing); ``lower_method`` names the bound.
    lower_method : str
    scaled_worst : float
        The least margin over the scalings evaluated (``min_scaling`` < 1), attained by
        ``worst_scaling``; the margin itself when ``min_scaling`` is 1.
    worst_scaling : ndarray of float, shape (n,)
        1 on the leaders.
    scaled_lower_bound : float or None
        A margin certified for every constant scaling in the box by a diagonal Lyapunov
        matrix, where one was found (blocks up to 30 followers); None otherwise.
    eigenvalues : ndarray of complex
        The spectrum of D_f L_ff, sorted by real part.
    structured_condition, condition : ndarray of float
        c_k and κ_k of each eigenvalue, in the order of ``eigenvalues`` (inf where the
        eigenvectors are numerically dependent).
    rounding_floor : float
        max_k κ_k·u·‖D_f L_ff‖ over the blocks: margins below it are rounding, not margin.
    notes : tuple of str
    """

    margin: float
    relative_error: float
    min_scaling: float
    first_order: float
    uniform: float
    worst: float
    worst_error: np.ndarray = field(repr=False)
    lower_bound: float
    lower_method: str
    scaled_worst: float
    worst_scaling: np.ndarray = field(repr=False)
    scaled_lower_bound: float | None
    eigenvalues: np.ndarray = field(repr=False)
    structured_condition: np.ndarray = field(repr=False)
    condition: np.ndarray = field(repr=False)
    rounding_floor: float = 0.0
    notes: tuple[str, ...] = field(default=(), repr=False)

    @property
    def kept(self) -> float:
        """``worst / margin``: the share of the nominal margin kept at ε."""
        return self.worst / self.margin if self.margin > 0 else -math.inf

    @property
    def scaled_kept(self) -> float:
        """``scaled_worst / (min_scaling·margin)``: the share a uniform saturation keeps
        (1 when the worst scaling is the uniform one)."""
        ref = self.min_scaling * self.margin
        return self.scaled_worst / ref if ref > 0 else -math.inf

    @property
    def fragile(self) -> bool:
        """Whether the design is fragile: unstable at some admissible error or scaling
        found, or a margin below the rounding floor."""
        return (
            not self.worst > 0 or not self.scaled_worst > 0 or not self.margin > self.rounding_floor
        )

    @property
    def ok(self) -> bool:
        """Not fragile."""
        return not self.fragile

    def __bool__(self) -> bool:
        return self.ok

    @property
    def max_structured_condition(self) -> float:
        return float(np.max(self.structured_condition)) if self.structured_condition.size else 1.0

    def summary(self) -> str:
        """A short human-readable account."""
        eps, s = self.relative_error, self.min_scaling
        lines = [
            f"robust margin: nominal {self.margin:.6g}; at relative gain error {eps:g}: "
            f"worst found {self.worst:.6g} ({100 * self.kept:.1f} % kept), first order "
            f"{self.first_order:.6g}, uniform error {self.uniform:.6g}, rigorous lower bound "
            + (
                f"{self.lower_bound:.6g} ({self.lower_method})"
                if math.isfinite(self.lower_bound)
                else "none"
            )
        ]
        if s < 1:
            cert = (
                f", certified >= {self.scaled_lower_bound:.6g} (diagonal Lyapunov)"
                if self.scaled_lower_bound is not None
                else ""
            )
            lines.append(
                f"  saturation scalings in [{s:g}, 1]: worst margin found "
                f"{self.scaled_worst:.6g} (a uniform {s:g} keeps {s * self.margin:.6g}){cert}"
            )
        lines.append(
            f"  largest structured condition number c_k {self.max_structured_condition:.3g}, "
            f"eigenvalue condition κ_k {float(np.max(self.condition)):.3g}"
        )
        if self.fragile:
            lines.append("  FRAGILE: " + self.why_fragile)
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    @property
    def why_fragile(self) -> str:
        """Why the design is fragile, in words ("" when it is not)."""
        if not self.fragile:
            return ""
        return self.fragile_reasons() + "; design with relative_error and min_scaling set"

    def fragile_reasons(self) -> str:
        """What makes the design fragile, without advice ("" when it is not)."""
        why = []
        if not self.margin > self.rounding_floor:
            why.append(
                f"the margin {self.margin:.3g} is below the rounding floor "
                f"{self.rounding_floor:.3g} (κ·u·‖D L_ff‖): it is not a margin"
            )
        if not self.worst > 0:
            why.append(
                f"a relative gain error of {self.relative_error:g} makes the loop unstable "
                f"(margin {self.worst:.3g})"
            )
        if not self.scaled_worst > 0:
            why.append(
                f"per-robot saturation scalings in [{self.min_scaling:g}, 1] make the loop "
                f"unstable (margin {self.scaled_worst:.3g})"
            )
        return "; ".join(why)

    def to_dict(self) -> dict:
        """JSON-safe form."""

        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "margin": num(self.margin),
            "relative_error": self.relative_error,
            "min_scaling": self.min_scaling,
            "first_order": num(self.first_order),
            "uniform": num(self.uniform),
            "worst": num(self.worst),
            "kept": num(self.kept),
            "worst_error": [[float(z.real), float(z.imag)] for z in self.worst_error],
            "lower_bound": num(self.lower_bound),
            "lower_method": self.lower_method,
            "scaled_worst": num(self.scaled_worst),
            "worst_scaling": [float(v) for v in self.worst_scaling],
            "scaled_lower_bound": num(self.scaled_lower_bound),
            "structured_condition": [num(v) for v in self.structured_condition],
            "condition": [num(v) for v in self.condition],
            "rounding_floor": num(self.rounding_floor),
            "fragile": self.fragile,
            "notes": list(self.notes),
        }


# ---------------------------------------------------------------------------- kernels


def eigentriples(m: np.ndarray):
    """``(λ, X, P)`` of a dense matrix: right vectors X and P = X⁻¹ (its rows are the
    left vectors, scaled so that p_k x_k = 1); P is None where X is singular."""
    lam, x = np.linalg.eig(m)
    try:
        with np.errstate(all="ignore"):
            p = np.linalg.inv(x)
    except np.linalg.LinAlgError:
        return lam, x, None
    if not np.all(np.isfinite(p)):
        return lam, x, None
    return lam, x, p


def error_sensitivities(m: np.ndarray, lam, x, p) -> np.ndarray:
    """Z[i, k] = ∂λ_k/∂δ_i for the loop (I + Δ)M at Δ = 0: λ_k·p_ki·x_ik."""
    return p.T * x * lam[None, :]


def structured_conditions(lam, x, p) -> tuple[np.ndarray, np.ndarray]:
    """(c_k, κ_k): Σ_i |p_ki x_ik| and ‖p_k‖‖x_k‖ (p_k x_k = 1); inf without P."""
    if p is None:
        inf = np.full(lam.size, math.inf)
        return inf, inf
    c = np.abs(p.T * x).sum(axis=0)
    kappa = np.linalg.norm(p, axis=1) * np.linalg.norm(x, axis=0)
    return c, kappa


def _batched_min_real(stack: np.ndarray) -> np.ndarray:
    """min Re λ of each matrix of a (b, k, k) stack (−inf where eig fails)."""
    try:
        lam = np.linalg.eigvals(stack)
    except np.linalg.LinAlgError:
        return np.full(stack.shape[0], -math.inf)
    out = lam.real.min(axis=1)
    out[~np.all(np.isfinite(lam), axis=1)] = -math.inf
    return out


def _chunks(total: int, k: int):
    size = max(1, BATCH_ENTRIES // max(k * k, 1))
    for start in range(0, total, size):
        yield start, min(total, start + size)


def _follow(m: np.ndarray, target, g, step, iterations: int):
    """The iteration both worst-case searches run: ``(least margin, its factors)``.

    Each tracked mode s has the derivatives g[s] of its eigenvalue with respect to
    per-robot factors f_i of the loop diag(f)·M; ``step(g)`` gives the next factors
    (one row per mode), and the loops of all modes are decomposed as one stack. Each
    mode is followed to the eigenvalue nearest its last value, whose derivatives are
    λ·p_i·x_i/f_i (p the left vector with p x = 1). Stops when the factors repeat, the
    count is spent, or the derivatives stop being finite.
    """
    best, best_f = math.inf, None
    factors = None
    for _ in range(iterations):
        nxt = step(g)
        if factors is not None and np.array_equal(nxt, factors):
            break
        factors = nxt
        try:
            lam_s, x_s = np.linalg.eig(factors[:, :, None] * m[None, :, :])
            p_s = np.linalg.inv(x_s)
        except np.linalg.LinAlgError:
            break
        lows = lam_s.real.min(axis=1)
        i = int(np.argmin(lows))
        if lows[i] < best:
            best, best_f = float(lows[i]), factors[i].copy()
        idx = np.argmin(np.abs(lam_s - target[:, None]), axis=1)
        rows = np.arange(idx.size)
        target = lam_s[rows, idx]
        with np.errstate(all="ignore"):
            g = target[:, None] * p_s[rows, idx, :] * x_s[rows, :, idx] / factors
        if not np.all(np.isfinite(g)):
            break
    return best, best_f


def worst_error(m: np.ndarray, eps: float, *, modes: int, iterations: int, draws: int, rng):
    """The least margin found over errors |δ_i| <= ε of (I + Δ)M, and its δ.

    The uniform error, then the fixed-point iteration from the ``modes`` leftmost
    modes (by first-order value), all starts stepped together as one stack of
    eigen-decompositions, then ``draws`` random errors on the boundary.
    """
    k = m.shape[0]
    rng = np.random.default_rng(0) if rng is None else rng
    lam, x, p = eigentriples(m)
    j0 = int(np.argmin(lam.real - eps * np.abs(lam)))
    best_delta = np.full(k, -eps * np.conj(lam[j0]) / abs(lam[j0]) if lam[j0] != 0 else 0j)
    best = float(((1 + best_delta[0]) * lam).real.min())
    if eps == 0:
        return float(lam.real.min()), np.zeros(k, dtype=complex)
    if p is not None and modes > 0:
        z = error_sensitivities(m, lam, x, p)
        first = lam.real - eps * np.abs(z).sum(axis=0)
        start = np.argsort(first)[: min(modes, k)]
        g = z[:, start].T  # (s, k): the derivatives of each tracked mode

        def step(g):
            mag = np.abs(g)
            with np.errstate(all="ignore"):
                return 1 + np.where(mag > 0, -eps * np.conj(g) / mag, 0.0)

        low, factor = _follow(m, lam[start], g, step, iterations)
        if low < best:
            best, best_delta = low, factor - 1
    for lo, hi in _chunks(draws, k):
        theta = rng.uniform(0, 2 * np.pi, size=(hi - lo, k))
        deltas = eps * np.exp(1j * theta)
        lows = _batched_min_real((1 + deltas)[:, :, None] * m[None, :, :])
        i = int(np.argmin(lows))
        if lows[i] < best:
            best, best_delta = float(lows[i]), deltas[i]
    return best, best_delta


def worst_scaling(m: np.ndarray, s_min: float, *, modes: int, iterations: int, draws: int, rng):
    """The least margin found over constant scalings s_i in [s_min, 1] of S·M, and its s.

    The uniform scaling s_min (which keeps the spectrum's shape), then a sign iteration
    from the ``modes`` leftmost modes (each step puts s_i at the end of [s_min, 1] that
    lowers Re λ to first order), random vertices and random interior points.
    """
    k = m.shape[0]
    rng = np.random.default_rng(0) if rng is None else rng
    lam, x, p = eigentriples(m)
    best = float(s_min * lam.real.min())
    best_s = np.full(k, s_min)
    if s_min == 1:
        return float(lam.real.min()), np.ones(k)
    if p is not None and modes > 0:
        start = np.argsort(lam.real)[: min(modes, k)]
        g = lam[start, None] * p[start, :] * x[:, start].T  # (s, k): ∂λ/∂s_i at s = 1

        def step(g):
            return np.where(g.real > 0, s_min, 1.0)

        low, factor = _follow(m, lam[start], g, step, iterations)
        if low < best:
            best, best_s = low, factor
    for lo, hi in _chunks(draws, k):
        b = hi - lo
        vertices = np.where(rng.random((b, k)) < 0.5, s_min, 1.0)
        interior = rng.uniform(s_min, 1.0, size=(b, k))
        for scal in (vertices, interior):
            lows = _batched_min_real(scal[:, :, None] * m[None, :, :])
            i = int(np.argmin(lows))
            if lows[i] < best:
                best, best_s = float(lows[i]), scal[i].copy()
    return best, best_s


def bauer_fike_bound(m: np.ndarray, eps: float, lam, x) -> float:
    """min_k [Re λ_k − ρ|λ_k|], ρ = ε·κ₂(W) + (1 + ε)‖W⁻¹‖‖R̃Λ⁻¹‖: every eigenvalue of
    (I + Δ)M, |δ_i| <= ε, lies in a disk about some λ_k of radius ρ|λ_k|.

    W = S⁻¹XC is the eigenvector matrix X with its rows and columns equilibrated by
    diagonal S and C (the bound holds for any: S commutes with Δ, C with Λ), and
    R̃ = S⁻¹(MX − XΛ)C the residual of the computed eigen-decomposition, enlarged by a
    bound on its own rounding, so the bound holds for the matrix as given, not only for
    its computed eigenvectors. −inf when W is numerically singular.
    """
    k = m.shape[0]
    if np.any(lam == 0):
        return -math.inf
    row = np.ones(k)
    col = np.ones(k)
    ax = np.abs(x)
    for _ in range(6):  # a few passes of row and column equilibration
        scaled = ax / row[:, None] * col[None, :]
        col = col / np.maximum(np.linalg.norm(scaled, axis=0), 1e-300)
        scaled = ax / row[:, None] * col[None, :]
        row = row * np.maximum(np.linalg.norm(scaled, axis=1), 1e-300)
    w = x / row[:, None] * col[None, :]
    sv = np.linalg.svd(w, compute_uv=False)
    sigma_min = sv[-1] - 4 * k * _EPS * sv[0]
    if not sigma_min > 0:
        return -math.inf
    kappa = sv[0] * (1 + 4 * k * _EPS) / sigma_min
    resid = m @ x - x * lam[None, :]
    rounding = 2 * k * _EPS * (np.abs(m) @ ax + ax * np.abs(lam)[None, :])
    r_t = (np.abs(resid) + rounding) / row[:, None] * col[None, :] / np.abs(lam)[None, :]
    rho = eps * kappa + (1 + eps) * float(np.linalg.norm(r_t)) / sigma_min
    rho *= 1 + 1e-10
    return float(np.min(lam.real - rho * np.abs(lam)))


#: Factors of the Young parameter t0 = ε‖M‖/‖P‖ tried by :func:`lyapunov_bound`.
YOUNG_FACTORS = tuple(2.0**e for e in range(-4, 5))
#: Shifts γ₀ of the Lyapunov equations tried, as fractions of the nominal margin (on the
#: paper's six-robot team at ε = 1 %: 0.25 proves 0.213, 0.5 0.379, 0.75 0.510 and 0.9
#: 0.439 over these Young parameters, where the worst error found leaves 0.981).
LYAPUNOV_SHIFTS = (0.5, 0.75, 0.9)
#: Relative slack η/(ε²‖M‖²) of the Riccati equation (strictness of its inequality).
RICCATI_SLACK = 1e-9
#: Levels γ₀ tried by the Riccati bound, as fractions of the least margin found under
#: the errors (the bound cannot exceed it), from the top: the first one met is kept.
RICCATI_LEVELS = (0.99, 0.95, 0.9, 0.8, 0.6, 0.4, 0.2, 0.0)
#: Leftmost modes whose vectors give the Riccati bound's diagonal scalings.
RICCATI_MODES = 3
#: Largest block the Riccati bound is tried on (a 2k x 2k complex Schur per step).
RICCATI_MAX_FOLLOWERS = 600


def _young_gamma(m: np.ndarray, p: np.ndarray, eps: float, ts, mhm=None):
    """The largest γ, over the Young parameters ``ts``, with
    C − 2γP ≻ 0, C = MᴴP + PM − tP² − (ε²/t)MᴴM: ``(γ, t)``, γ −inf when P is not
    numerically positive definite. The Hermitian eigensolver's error and that of forming
    the matrix are subtracted, so a positive γ holds for the matrix as given."""
    import scipy.linalg

    k = m.shape[0]
    p = 0.5 * (p + p.conj().T)
    try:
        chol = np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        return -math.inf, None
    if not np.all(np.isfinite(chol)):
        return -math.inf, None
    mhm = m.conj().T @ m if mhm is None else mhm
    base = m.conj().T @ p + p @ m
    inv_chol = scipy.linalg.solve_triangular(chol, np.eye(k), lower=True)
    pp = p @ p
    best = (-math.inf, None)
    for t in ts:
        c = base - t * pp - (eps * eps / t * mhm if t > 0 else 0)
        # the largest γ with C − 2γP ≻ 0: half the least eigenvalue of L⁻¹CL⁻ᴴ
        g = inv_chol @ c @ inv_chol.conj().T
        g = 0.5 * (g + g.conj().T)
        low = float(np.linalg.eigvalsh(g)[0])
        # the Hermitian eigensolver's error, and that of forming g
        low -= 8 * k * _EPS * float(np.linalg.norm(g, 2))
        if 0.5 * low > best[0]:
            best = (0.5 * low, t)
    return best


def lyapunov_data(m: np.ndarray, eps: float):
    """The Lyapunov matrix P and Young parameter t of :func:`lyapunov_bound`, with the
    numeric bound they give: ``(bound, P, t)``, bound −inf when they prove nothing."""
    import scipy.linalg

    k = m.shape[0]
    lam = np.linalg.eigvals(m)
    margin = float(lam.real.min())
    best = (-math.inf, None, None)
    if not margin > 0:
        return best
    mhm = m.conj().T @ m
    norm_m = float(np.linalg.norm(m, 2))
    for frac in LYAPUNOV_SHIFTS:
        shifted = m - frac * margin * np.eye(k)
        try:
            p = scipy.linalg.solve_continuous_lyapunov(shifted.conj().T, np.eye(k))
        except (np.linalg.LinAlgError, ValueError):
            continue
        if not np.all(np.isfinite(p)):
            continue
        norm_p = float(np.linalg.norm(p, 2))
        ts = [eps * norm_m / norm_p * f for f in YOUNG_FACTORS] if eps > 0 else [0.0]
        gamma, t = _young_gamma(m, p, eps, ts, mhm)
        if gamma > best[0]:
            best = (gamma, 0.5 * (p + p.conj().T), t)
    return best


def _bounded_real_p(m: np.ndarray, eps: float, gamma0: float):
    """The stabilising solution P of the bounded-real Riccati equation at γ₀, or None.

    With Â = γ₀I − M (Hurwitz when γ₀ is below the margin), P solves
    ÂᴴP + PÂ + P² + ε²MᴴM + ηI = 0 (η a small fraction of ε²‖M‖²). It exists, and is
    positive definite, exactly when ε‖M(sI − Â)⁻¹‖∞ < 1, the complex stability radius
    condition (the bounded-real lemma); then C − 2γ₀P = ηI ≻ 0 in :func:`_young_gamma`
    at t = 1. Found from the stable invariant subspace of the Hamiltonian
    [[Â, I], [−Q, −Âᴴ]] (an ordered complex Schur form).
    """
    import scipy.linalg

    k = m.shape[0]
    a_hat = gamma0 * np.eye(k) - m
    q = eps * eps * (m.conj().T @ m)
    q += (RICCATI_SLACK * float(np.linalg.norm(q, 2)) + _EPS) * np.eye(k)
    ham = np.block([[a_hat, np.eye(k)], [-q, -a_hat.conj().T]])
    try:
        _, z, sdim = scipy.linalg.schur(ham, output="complex", sort="lhp")
    except (np.linalg.LinAlgError, ValueError):
        return None
    if sdim != k:
        return None  # eigenvalues on the imaginary axis: the level is not met
    u1, u2 = z[:k, :k], z[k:, :k]
    try:
        p = np.linalg.solve(u1.conj().T, u2.conj().T).conj().T
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(p)):
        return None
    return 0.5 * (p + p.conj().T)


def _balancing_scalings(x: np.ndarray, p: np.ndarray | None, lam: np.ndarray) -> list:
    """Diagonal similarity scalings S for the Riccati bound: from the leftmost mode and
    from the leftmost modes together, s_i = sqrt(|x_i|/|y_i|), which makes the scaled
    right and left vectors equal in modulus (their condition number becomes c_k); then
    the identity."""
    k = x.shape[0]
    out = []
    if p is None:
        return [np.ones(k)]
    order = np.argsort(lam.real, kind="stable")[:RICCATI_MODES]
    ax = np.abs(x[:, order])
    ay = np.abs(p[order, :]).T
    ax = ax / np.maximum(ax.max(axis=0), 1e-300)
    ay = ay / np.maximum(ay.max(axis=0), 1e-300)
    for cols in ([0], slice(None)):
        num = ax[:, cols].sum(axis=1)
        den = ay[:, cols].sum(axis=1)
        s = np.sqrt(np.maximum(num, 1e-150) / np.maximum(den, 1e-150))
        s = np.clip(s / np.exp(np.mean(np.log(s))), 1e-6, 1e6)
        # short dyadic numbers (12 significant bits), exact in a certificate
        mant, expo = np.frexp(s)
        out.append(np.ldexp(np.round(mant * 4096.0), expo - 12))
    out.append(np.ones(k))
    return out


def riccati_data(m: np.ndarray, eps: float, lam=None, x=None, p=None, *, upper=None):
    """A margin γ for every (I + Δ)M, |δ_i| <= ε, from the bounded-real Riccati equation.

    For a diagonal similarity S (which commutes with Δ, so (I + Δ)S⁻¹MS has the spectrum
    of (I + Δ)M), γ₀ runs down ``RICCATI_LEVELS`` (fractions of ``upper``, the least
    margin found, or of the margin) to the first level at which the Riccati equation of
    S⁻¹MS has a positive definite stabilising solution P; P is then checked exactly as
    the Lyapunov bound's matrix is (:func:`_young_gamma`, t = 1). Without S this is the
    complex stability radius of M under multiplicative perturbations, the best any single
    quadratic Lyapunov function proves through Young's inequality; the scalings from the
    leftmost modes (tried first) bring it towards the structured (diagonal) case.

    Returns
    -------
    (bound, P, s) : float, ndarray or None, ndarray or None
        The bound (−inf when nothing is proved), the Lyapunov matrix of S⁻¹MS and the
        diagonal of S.
    """
    if lam is None:
        lam, x, p = eigentriples(m)
    margin = float(lam.real.min())
    best = (-math.inf, None, None)
    if not margin > 0 or eps <= 0:
        return best
    hi = margin if upper is None else min(margin, upper)
    for s in _balancing_scalings(x, p, lam):
        ms = m / s[:, None] * s[None, :]
        mhm = ms.conj().T @ ms
        # feasibility is monotone in γ₀: the first level met, from the top, is the best
        for frac in RICCATI_LEVELS:
            g0 = frac * hi
            if g0 <= best[0]:
                break  # this scaling cannot prove more than one tried before
            pm = _bounded_real_p(ms, eps, g0)
            if pm is None:
                continue
            gamma = _young_gamma(ms, pm, eps, (1.0,), mhm)[0]
            if gamma > -math.inf:
                if gamma > best[0]:
                    best = (gamma, pm, s)
                break
    return best


def lyapunov_bound(m: np.ndarray, eps: float) -> float:
    """A margin γ that holds for every (I + Δ)M, |δ_i| <= ε, from a Lyapunov matrix.

    P solves (M − γ₀)ᴴP + P(M − γ₀) = I (γ₀ a fraction of the nominal margin, see
    LYAPUNOV_SHIFTS). For any t > 0,
    PΔM + MᴴΔᴴP ≽ −tP² − (ε²/t)MᴴM (Young's inequality; Δ diagonal, |δ_i| <= ε), so
    when C = MᴴP + PM − tP² − (ε²/t)MᴴM ≻ 2γP every perturbed loop satisfies
    ((I+Δ)M)ᴴP + P(I+Δ)M ≻ 2γP, and every eigenvalue has Re > γ. The best γ over the
    shifts and a few t is returned (−inf when none is positive).
    """
    return lyapunov_data(m, eps)[0]


def diagonal_lyapunov_bound(m: np.ndarray, s_min: float) -> float | None:
    """A margin certified for every S·M, S = diag(s), s_i in [s_min, 1].

    A diagonal P ≻ 0 with MᴴP + PM ≻ 0 (found by an SDP, cvxpy + Clarabel) gives the
    Lyapunov matrix PS⁻¹ of S·M for every positive diagonal S:
    (SM)ᴴPS⁻¹ + PS⁻¹SM = MᴴP + PM. Since PS⁻¹ ≼ P/s_min, every eigenvalue of S·M has
    Re λ >= s_min·γ_P with γ_P the least eigenvalue of P^{-1/2}(MᴴP + PM)P^{-1/2}/2.
    None when no such P is found (M need not be diagonally stable).
    """
    k = m.shape[0]
    try:
        import cvxpy as cp
    except ImportError:  # pragma: no cover - a dependency
        return None
    re, im = m.real, m.imag
    pv = cp.Variable(k)
    t = cp.Variable()
    pd = cp.diag(pv)
    # the real embedding of MᴴP + PM (Hermitian) as a symmetric 2k x 2k matrix
    a_re = re.T @ pd + pd @ re
    a_im = pd @ im - im.T @ pd
    big = cp.bmat([[a_re, -a_im], [a_im, a_re]])
    big = 0.5 * (big + big.T)
    cons = [big >> t * np.eye(2 * k), pv >= 1e-6, pv <= 1]
    prob = cp.Problem(cp.Maximize(t), cons)
    from ..solver import solve_quietly

    try:
        solve_quietly(prob, "CLARABEL")  # no inaccuracy warning: the point is re-verified below
    except (cp.error.SolverError, ValueError, ArithmeticError):
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or pv.value is None:
        return None
    p = np.maximum(np.asarray(pv.value, dtype=float), 0)
    if not np.all(p > 0):
        return None
    # recomputed from P, never the solver's t
    root = 1 / np.sqrt(p)
    h = m.conj().T * p[None, :] + p[:, None] * m
    g = root[:, None] * h * root[None, :]
    low = float(np.linalg.eigvalsh(0.5 * (g + g.conj().T))[0])
    low -= 8 * k * _EPS * float(np.linalg.norm(g, 2))
    if not low > 0:
        return None
    return s_min * 0.5 * low


#: Starts and steps of the worst-case searches that rank a design's candidates.
SCORE_MODES = 4
SCORE_ITERATIONS = 8
SCORE_DRAWS = 16


def robust_score(m: np.ndarray, eps: float, s_min: float) -> float:
    """The value robust designs are ranked by: the least of the worst margin found at
    relative error ε and the worst found over scalings in [s_min, 1] in the margin's
    units (divided by s_min where positive); −inf for an unstable loop. Short searches
    (no random draws): the same loop always gets the same score."""
    lam = np.linalg.eigvals(m)
    if not (np.all(np.isfinite(lam)) and lam.real.min() > 0):
        return -math.inf
    score = float(lam.real.min())
    try:
        if eps > 0:
            w, _ = worst_error(
                m, eps, modes=SCORE_MODES, iterations=SCORE_ITERATIONS, draws=0, rng=None
            )
            score = min(score, w)
        if s_min < 1:
            v, _ = worst_scaling(
                m,
                s_min,
                modes=SCORE_MODES,
                iterations=SCORE_ITERATIONS,
                draws=SCORE_DRAWS,
                rng=None,
            )
            score = min(score, v / s_min if v > 0 else v)
    except np.linalg.LinAlgError:
        return -math.inf
    return score


# --------------------------------------------------------------------------- analysis


@dataclass
class _BlockResult:
    lam: np.ndarray
    c: np.ndarray
    kappa: np.ndarray
    margin: float
    first_order: float
    uniform: float
    worst: float
    delta: np.ndarray
    lower: float
    lower_method: str
    scaled: float
    scaling: np.ndarray
    scaled_lower: float | None
    floor: float


def analyse_block(
    m: np.ndarray,
    eps: float,
    s_min: float,
    *,
    modes: int = DEFAULT_MODES,
    iterations: int = DEFAULT_ITERATIONS,
    draws: int = DEFAULT_DRAWS,
    rng=None,
    certify_scaling: bool = True,
) -> _BlockResult:
    """The robust numbers of one dense loop block M = D_b L_bb."""
    rng = np.random.default_rng(0) if rng is None else rng
    k = m.shape[0]
    lam, x, p = eigentriples(m)
    c, kappa = structured_conditions(lam, x, p)
    margin = float(lam.real.min())
    first = float(np.min(lam.real - eps * c * np.abs(lam)))
    uniform = float(np.min(lam.real - eps * np.abs(lam)))
    floor = float(np.max(kappa) * _EPS * np.linalg.norm(m, 2)) if k > 1 else 0.0
    if margin > 0:
        worst, delta = worst_error(m, eps, modes=modes, iterations=iterations, draws=draws, rng=rng)
        worst = min(worst, uniform)
        lowers = {"relative Bauer-Fike": bauer_fike_bound(m, eps, lam, x)}
        if k <= RICCATI_MAX_FOLLOWERS:
            lowers["Riccati"] = riccati_data(m, eps, lam, x, p, upper=worst)[0]
        else:
            lowers["Lyapunov"] = lyapunov_bound(m, eps)
        method = max(lowers, key=lowers.get)
        lower = float(min(lowers[method], worst))
        scaled, scaling = worst_scaling(
            m, s_min, modes=modes, iterations=iterations, draws=draws, rng=rng
        )
        scaled_lower = None
        if s_min < 1 and certify_scaling and k <= SDP_MAX_FOLLOWERS:
            scaled_lower = diagonal_lyapunov_bound(m, s_min)
            if scaled_lower is not None:
                scaled_lower = min(scaled_lower, scaled)
        elif s_min == 1:
            scaled_lower = None
    else:
        worst, delta = margin, np.zeros(k, dtype=complex)
        lower, method = -math.inf, "none (unstable)"
        scaled, scaling, scaled_lower = margin, np.ones(k), None
    return _BlockResult(
        lam,
        c,
        kappa,
        margin,
        first,
        uniform,
        worst,
        delta,
        lower,
        method,
        scaled,
        scaling,
        scaled_lower,
        floor,
    )


def _single_block(values: np.ndarray, eps: float, s_min: float) -> _BlockResult:
    """The single followers together, in closed form: each 1 x 1 block λ = d_i a_ii
    becomes (1 + δ)λ and s·λ exactly, worst at δ = −ε·conj(λ)/|λ| and s = s_min."""
    re, mag = values.real, np.abs(values)
    uni = re - eps * mag
    sc = np.where(re > 0, s_min * re, re)
    ones = np.ones(values.size)
    worst = float(uni.min())
    delta = np.zeros(values.size, dtype=complex)
    if eps > 0 and values[int(np.argmin(uni))] != 0:
        delta = -eps * np.conj(values) / np.maximum(mag, 1e-300)
    scaled = float(sc.min())
    return _BlockResult(
        values,
        ones,
        ones,
        float(re.min()),
        worst,
        worst,
        worst,
        delta,
        worst,
        "exact (single followers)",
        scaled,
        np.where(re > 0, s_min, 1.0),
        scaled if s_min < 1 and scaled > 0 else None,
        0.0,
    )


def robust_margin(
    laplacian,
    gains,
    *,
    relative_error: float = DEFAULT_RELATIVE_ERROR,
    min_scaling: float = DEFAULT_MIN_SCALING,
    leaders=None,
    modes: int = DEFAULT_MODES,
    iterations: int = DEFAULT_ITERATIONS,
    draws: int = DEFAULT_DRAWS,
    seed: int = 0,
    certify_scaling: bool = True,
) -> RobustMargin:
    """How much of the formation margin survives per-robot gain errors and saturation.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like or sparse matrix
        The complex Laplacian L.
    gains : GainDesign or array_like of complex
        n gains (one per agent) or one per follower.
    relative_error : float
        ε in [0, 1): complex relative errors d_i -> d_i(1 + δ_i), |δ_i| <= ε.
    min_scaling : float
        s_min in (0, 1]: per-robot saturation scalings s_i in [s_min, 1].
    leaders : pair of int, optional
    modes, iterations : int
        Starts (the leftmost modes) and steps of the worst-case iterations.
    draws : int
        Random errors (on |δ_i| = ε) and random scalings (vertices and interior points)
        tried on top of the iterations.
    seed : int
        Seed of the random draws.
    certify_scaling : bool
        Look for a diagonal Lyapunov matrix (an SDP) on blocks of up to 30 followers.

    Returns
    -------
    RobustMargin

    Notes
    -----
    Each strongly connected block of k followers costs one eigen-decomposition with
    inverse, ``iterations`` stacked decompositions of ``modes`` matrices per kind of
    error, ``draws`` batched eigenvalue problems per kind, an SVD (Bauer–Fike), a
    Lyapunov solve with a Hermitian eigenproblem, and for k <= 30 one SDP: O(k³) each.

    Examples
    --------
    >>> import lapform
    >>> s = lapform.load_scenario("paper-six")
    >>> r = lapform.robust_margin(s.position_laplacian, s.gains, relative_error=1e-2)
    >>> bool(r.lower_bound <= r.worst <= r.uniform <= r.margin)
    True
    """
    from ..graph import strong_blocks
    from ._spectrum import follower_block, follower_gains

    eps = check_relative_error(relative_error)
    s_min = check_min_scaling(min_scaling)
    modes = as_int(modes, "modes", minimum=0)
    iterations = as_int(iterations, "iterations", minimum=0)
    draws = as_int(draws, "draws", minimum=0)
    seed = as_int(seed, "seed", minimum=0)
    a, f, leaders = follower_block(laplacian, leaders, sparse=True)
    n = f.size + 2
    d = follower_gains(gains, n, f)
    if not np.all(np.isfinite(d)):
        raise InputError("gains: every gain must be finite")
    k = f.size
    singles, _, blocks = strong_blocks(a)
    largest = max((b.size for b in blocks), default=1)
    if largest > DENSE_MAX_FOLLOWERS:
        raise InputError(
            f"robust_margin analyses each strongly connected block dense, and this team has "
            f"a block of {largest} followers (at most {DENSE_MAX_FOLLOWERS})"
        )
    rng = np.random.default_rng(seed)
    parts = []  # (followers, block result)
    if singles.size:
        diag = np.asarray(a.diagonal(), dtype=complex)
        parts.append((singles, _single_block(d[singles] * diag[singles], eps, s_min)))
    for idx in blocks:
        m = d[idx, None] * a[idx][:, idx].toarray()
        r = analyse_block(
            m,
            eps,
            s_min,
            modes=modes,
            iterations=iterations,
            draws=draws,
            rng=rng,
            certify_scaling=certify_scaling,
        )
        parts.append((idx, r))
    delta = np.zeros(k, dtype=complex)
    scaling = np.ones(k)
    lower, lower_method = math.inf, "exact (single followers)"
    scaled_lower: float | None = math.inf if s_min < 1 else None
    for idx, r in parts:
        # each block's worst error and scaling are its own: together they attain the least
        delta[idx] = r.delta
        scaling[idx] = r.scaling
        if r.lower < lower:
            lower, lower_method = r.lower, r.lower_method
        if scaled_lower is not None:
            scaled_lower = None if r.scaled_lower is None else min(scaled_lower, r.scaled_lower)
    results = [r for _, r in parts]
    lam_all = [r.lam for r in results]
    c_all = [r.c for r in results]
    kappa_all = [r.kappa for r in results]
    margin = min(r.margin for r in results)
    first = min(r.first_order for r in results)
    uniform = min(r.uniform for r in results)
    worst = min(r.worst for r in results)
    scaled = min(r.scaled for r in results)
    floor = max(r.floor for r in results)
    lam = np.concatenate(lam_all)
    order = np.argsort(lam.real, kind="stable")
    notes = []
    if s_min < 1 and scaled_lower is None and largest > SDP_MAX_FOLLOWERS and certify_scaling:
        notes.append(
            f"the saturation bound is certified by an SDP on blocks of at most "
            f"{SDP_MAX_FOLLOWERS} followers; this team has a block of {largest}"
        )
    full_delta = np.zeros(n, dtype=complex)
    full_delta[f] = delta
    full_s = np.ones(n)
    full_s[f] = scaling
    return RobustMargin(
        margin=margin,
        relative_error=eps,
        min_scaling=s_min,
        first_order=first,
        uniform=uniform,
        worst=worst,
        worst_error=full_delta,
        lower_bound=lower if math.isfinite(lower) else -math.inf,
        lower_method=lower_method,
        scaled_worst=scaled,
        worst_scaling=full_s,
        scaled_lower_bound=scaled_lower,
        eigenvalues=lam[order],
        structured_condition=np.concatenate(c_all)[order],
        condition=np.concatenate(kappa_all)[order],
        rounding_floor=floor,
        notes=tuple(notes),
    )
