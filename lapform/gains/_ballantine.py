"""Ballantine's constructive induction for a stabilising diagonal D.

If every leading principal minor of A = L_ff is nonzero, there is a diagonal D with
every eigenvalue of DA in the open right half-plane [1]_: add followers one at a time;
the new gain, small and with the phase that makes det(B_m)/det(B_{m−1}) positive, adds
one eigenvalue near d_m·det(B_m)/det(B_{m−1}) while the others barely move.

Two variants: the plain construction in the natural follower order (unit gains halved
until the leading block is stable), and the pivoted one (follower order by symmetric
pivoting on the largest Schur complement, gains balanced with the current margin).

References
----------
.. [1] C. S. Ballantine, "Stabilization by a diagonal matrix", Proc. AMS 25, 1970.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import DegenerateDesignError, InfeasibleError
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


def pivoted(a: np.ndarray, bound: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Follower gains by Ballantine's induction; returns (d_f, order, eigen-solves)."""
    k = a.shape[0]
    order, pivots = pivot_order(a)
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


def plain(a: np.ndarray, bound: float) -> tuple[np.ndarray, int]:
    """The textbook construction: natural order, d_m = e·phase, e = 1 halved until stable.

    Returns ``(d_f, eigen-solves)``; raises DegenerateDesignError on a zero leading minor.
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
    d = np.zeros(k, dtype=complex)
    solves = 0
    for s in range(k):
        e = 1.0
        phase = np.conj(pivots[s]) / abs(pivots[s])
        for _ in range(200):
            d[s] = e * phase
            solves += 1
            if _margin(a[: s + 1, : s + 1], d[: s + 1]) > 0:
                break
            e *= 0.5
        else:
            raise InfeasibleError(
                f"the plain Ballantine construction could not stabilise the leading "
                f"{s + 1}x{s + 1} block of L_ff; L_ff is numerically ill-conditioned"
            )
    return d * (bound / np.abs(d).max()), solves
