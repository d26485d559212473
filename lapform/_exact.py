"""Exact rational arithmetic for certificates (python-flint).

Gaussian rationals are pairs ``(re, im)`` of :class:`flint.fmpq`. A float is read as the
shortest decimal that round-trips to it (``0.1`` is 1/10), which is what a user typed in
a scenario file.
"""

from __future__ import annotations

from fractions import Fraction

import flint
import numpy as np

__all__: list[str] = []

ZERO = flint.fmpq(0)


def rational(x: float) -> flint.fmpq:
    """The shortest decimal that round-trips to ``x``, as an exact rational."""
    f = Fraction(repr(float(x)))
    return flint.fmpq(f.numerator, f.denominator)


def gaussian(z: complex) -> tuple[flint.fmpq, flint.fmpq]:
    """A complex float as an exact Gaussian rational."""
    return rational(z.real), rational(z.imag)


def to_str(q: tuple[flint.fmpq, flint.fmpq]) -> str:
    """``'p/q + r/s j'`` for reports."""
    re, im = q
    if im == 0:
        return str(re)
    sign = "-" if im < 0 else "+"
    return f"{re} {sign} {abs(im)}j"


def to_complex(q: tuple[flint.fmpq, flint.fmpq]) -> complex:
    re, im = q
    return complex(float(Fraction(int(re.p), int(re.q))), float(Fraction(int(im.p), int(im.q))))


def least_norm_weights(xi, sources: np.ndarray, targets: np.ndarray) -> list:
    """Exact least-norm weights, edge by edge, from exact shape points ``xi``.

    For follower i with offsets ``a_j = ξ_j − ξ_i``:
    ``w_j = (Σ|a|² − conj(a_j)·Σa) / (k·Σ|a|² − |Σa|²)``.
    """
    m = sources.shape[0]
    out = [None] * m
    order = np.argsort(targets, kind="stable")
    tg = targets[order]
    starts = np.flatnonzero(np.r_[True, tg[1:] != tg[:-1]])
    ends = np.r_[starts[1:], m]
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        idx = order[s:e].tolist()
        i = int(targets[idx[0]])
        xr, xim = xi[i]
        offs = [(xi[int(sources[k])][0] - xr, xi[int(sources[k])][1] - xim) for k in idx]
        s2 = sum((ar * ar + ai * ai for ar, ai in offs), ZERO)
        sr = sum((ar for ar, _ in offs), ZERO)
        si = sum((ai for _, ai in offs), ZERO)
        det = len(idx) * s2 - (sr * sr + si * si)
        for k, (ar, ai) in zip(idx, offs, strict=True):
            out[k] = ((s2 - (ar * sr + ai * si)) / det, -(ar * si - ai * sr) / det)
    return out


def row_residuals(n: int, sources, targets, w, vec) -> list:
    """Exact ``(L·v)_i = Σ_j w_ij (v_i − v_j)`` for every node i (zero for leader rows)."""
    res = [(ZERO, ZERO)] * n
    for k in range(len(w)):
        i = int(targets[k])
        j = int(sources[k])
        wr, wi = w[k]
        dr = vec[i][0] - vec[j][0]
        di = vec[i][1] - vec[j][1]
        rr, ri = res[i]
        res[i] = (rr + wr * dr - wi * di, ri + wr * di + wi * dr)
    return res


def follower_block(n: int, followers, sources, targets, w) -> flint.fmpq_mat:
    """Real embedding ``[[A, −B], [B, A]]`` of ``L_ff = A + jB`` as an exact matrix."""
    nf = len(followers)
    pos = {int(v): k for k, v in enumerate(followers)}
    size = 2 * nf
    entries = [[ZERO] * size for _ in range(size)]

    def add(r: int, c: int, re, im):
        entries[r][c] += re
        entries[r][nf + c] -= im
        entries[nf + r][c] += im
        entries[nf + r][nf + c] += re

    for k in range(len(w)):
        r = pos[int(targets[k])]
        wr, wi = w[k]
        add(r, r, wr, wi)
        j = int(sources[k])
        if j in pos:
            add(r, pos[j], -wr, -wi)
    return flint.fmpq_mat(size, size, [x for row in entries for x in row])


def solve_shape(n: int, leaders, followers, sources, targets, w) -> list | None:
    """Exact ξ with ξ_r1 = 0, ξ_r2 = 1 and L·ξ = 0, or ``None`` when L_ff is singular."""
    m = follower_block(n, followers, sources, targets, w)
    nf = len(followers)
    pos = {int(v): k for k, v in enumerate(followers)}
    rhs = [ZERO] * (2 * nf)
    # L_ff ξ_f = −L_fl ξ_l with ξ_l = (0, 1): only the leader-2 column contributes
    for k in range(len(w)):
        if int(sources[k]) == leaders[1]:
            r = pos[int(targets[k])]
            wr, wi = w[k]
            rhs[r] += wr
            rhs[nf + r] += wi
    if m.det() == 0:
        return None
    sol = m.solve(flint.fmpq_mat(2 * nf, 1, rhs))
    xi = [(ZERO, ZERO)] * n
    xi[leaders[1]] = (flint.fmpq(1), ZERO)
    for v, k in pos.items():
        xi[v] = (sol[k, 0], sol[nf + k, 0])
    return xi


def embed(entries) -> flint.fmpq_mat:
    """Real embedding ``[[A, −B], [B, A]]`` of a k×k Gaussian-rational matrix A + jB."""
    k = len(entries)
    size = 2 * k
    flat = [ZERO] * (size * size)
    for r, row in enumerate(entries):
        for c, (re, im) in enumerate(row):
            flat[r * size + c] = re
            flat[r * size + k + c] = -im
            flat[(k + r) * size + c] = im
            flat[(k + r) * size + k + c] = re
    return flint.fmpq_mat(size, size, flat)


def unembed(mat: flint.fmpq_mat) -> list:
    """The k×k Gaussian-rational matrix whose real embedding is ``mat``."""
    k = mat.nrows() // 2
    return [[(mat[r, c], mat[k + r, c]) for c in range(k)] for r in range(k)]


def positive_definite(mat: flint.fmpq_mat) -> tuple[bool, int | None]:
    """Exact test that a symmetric rational matrix is positive definite.

    Sylvester's criterion: every leading principal minor is positive. The matrix is
    scaled to integers and factored fraction-free (Bareiss, ``fmpz_mat.fflu``); without
    row exchanges the diagonal of U holds exactly those minors. A row exchange means a
    leading minor vanished. Returns ``(ok, index)`` with the first failing minor's index.
    """
    if mat != mat.transpose():
        return False, None
    n = mat.nrows()
    num, _ = mat.numer_denom()  # mat = num / den with den > 0: same definiteness
    perm, _, _, upper = num.fflu()
    for i in range(n):
        if perm[i, i] != 1:
            return False, i
        if upper[i, i] <= 0:
            return False, i
    return True, None


def dyadic(x: float, exponent: int) -> flint.fmpq:
    """``x`` rounded to the nearest multiple of 2**-exponent, exactly."""
    return flint.fmpq(round(x * 2.0**exponent), 2**exponent)


def parse(text: str) -> flint.fmpq:
    """An exact rational from ``'p/q'`` or an integer string."""
    f = Fraction(text)
    return flint.fmpq(f.numerator, f.denominator)


def exact_float(x: float) -> flint.fmpq:
    """The exact binary value of a float (no decimal rounding)."""
    f = Fraction(float(x))
    return flint.fmpq(f.numerator, f.denominator)
