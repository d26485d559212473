"""Exact rational arithmetic for certificates (python-flint).

Gaussian rationals are pairs ``(re, im)`` of :class:`flint.fmpq`. A float is read as the
shortest decimal that round-trips to it (``0.1`` is 1/10), which is what a user typed in
a scenario file.
"""

from __future__ import annotations

import re as _re
from fractions import Fraction

import flint
import numpy as np

__all__: list[str] = []

ZERO = flint.fmpq(0)

#: Most digits a numerator or denominator may have in a certificate (besides ξ, whose
#: cap grows with the team, see ``certify.MAX_DIGITS_PER_FOLLOWER``). The longest in the
#: certificates lapform issues for the built-in scenarios (13) and random teams up to
#: n = 60 (40: the least-norm weights of full-precision float shapes); the cap is over
#: ten times that.
MAX_DIGITS = 500

#: Most bits of a binary exponent :func:`to_fmpq` turns into an exact rational.
MAX_EXPONENT_BITS = 1 << 20

_RATIONAL = _re.compile(r"([+-]?)([0-9]+)(?:/([0-9]+))?")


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
    """``x`` rounded to the nearest multiple of 2**-exponent, exactly (any integer exponent)."""
    mantissa = round(float(x) * 2.0**exponent)
    if exponent >= 0:
        return flint.fmpq(mantissa, 2**exponent)
    return flint.fmpq(mantissa * 2 ** (-exponent))


def parse(text: str, max_digits: int = MAX_DIGITS) -> flint.fmpq:
    """An exact rational from ``'p/q'`` or an integer string, read strictly.

    The grammar is an optional sign, ASCII digits and an optional ``/`` with digits:
    what ``str`` of an ``fmpq`` prints. Decimal points, exponents (``'1e999999'``, whose
    expansion costs seconds to minutes), spaces, underscores and non-ASCII digits are
    refused, and so is a numerator or denominator longer than ``max_digits``, before any
    integer is built from the text.

    Parameters
    ----------
    text : str
        The rational, e.g. ``'-3/4'`` or ``'12'``.
    max_digits : int
        Most digits the numerator and the denominator may each have.

    Raises
    ------
    ValueError
        ``text`` is not a string of that grammar, has a longer part or a zero denominator.

    Notes
    -----
    O(len(text)) to check, quasi-linear in it to build the integers.
    """
    if not isinstance(text, str):
        raise ValueError(f"{describe(text)} is not a rational p/q string")
    if len(text) > 2 * max_digits + 2:
        raise ValueError(
            f"{describe(text)} is too long for a rational: at most {max_digits} digits in "
            f"the numerator and the denominator"
        )
    match = _RATIONAL.fullmatch(text)
    if match is None:
        raise ValueError(
            f"{describe(text)} is not a rational p/q (digits with an optional sign and "
            f"/denominator; no decimal point or exponent)"
        )
    sign, num, den = match.groups()
    for part, name in ((num, "numerator"), (den, "denominator")):
        if part is not None and len(part) > max_digits:
            raise ValueError(
                f"{describe(text)} has a {name} of {len(part)} digits: at most {max_digits}"
            )
    q = flint.fmpz(1 if den is None else den)  # fmpz reads long digit strings fast
    if q == 0:
        raise ValueError(f"{describe(text)} has a zero denominator")
    p = flint.fmpz(num)
    return flint.fmpq(-p if sign == "-" else p, q)


def describe(value, limit: int = 24) -> str:
    """A short, safe description of an untrusted value for an error message."""
    if isinstance(value, str):
        if len(value) <= limit:
            return repr(value)
        return f"{value[:limit]!r}… ({len(value)} characters)"
    if value is None:
        return "null"
    if isinstance(value, bool | float) or (isinstance(value, int) and value.bit_length() < 64):
        return f"{value!r} ({type(value).__name__})"
    if isinstance(value, int):
        return f"an integer of {value.bit_length()} bits"
    names = {dict: "an object", list: "an array", tuple: "an array"}
    return names.get(type(value), f"a value of type {type(value).__name__}")


def singular(a: np.ndarray) -> bool:
    """Whether the complex matrix whose entries are exactly the floats of ``a`` is
    singular: det [[Re a, −Im a], [Im a, Re a]] = |det a|² = 0, in integers after
    scaling every entry by one power of two (exact, multimodular in FLINT)."""
    a = np.asarray(a, dtype=complex)
    big = np.block([[a.real, -a.imag], [a.imag, a.real]])
    nonzero = big != 0
    if not nonzero.any():
        return True
    _, exps = np.frexp(big[nonzero])
    ints = np.ldexp(big, 53 - int(exps.min()))  # every entry an exact integer now
    rows = [[int(v) for v in row] for row in ints.tolist()]
    return flint.fmpz_mat(rows).det() == 0


def exact_float(x: float) -> flint.fmpq:
    """The exact binary value of a float (no decimal rounding)."""
    f = Fraction(float(x))
    return flint.fmpq(f.numerator, f.denominator)


def to_fmpq(x: flint.arb) -> flint.fmpq:
    """The exact value of an exact ball (a point, e.g. ``ball.lower()``) as a rational."""
    if not (x.is_finite() and x.is_exact()):
        raise ValueError(f"{x} is not an exact finite number")
    man, exp = x.man_exp()
    if abs(int(exp)) > MAX_EXPONENT_BITS:
        # 2**exp would take memory and time in proportion to |exp|
        raise ValueError(f"the binary exponent {exp} of {x} is beyond ±{MAX_EXPONENT_BITS}")
    if exp >= 0:
        return flint.fmpq(man * flint.fmpz(2) ** int(exp))
    return flint.fmpq(man, flint.fmpz(2) ** int(-exp))


def eigen_enclosures(entries, prec: int) -> tuple[list, bool]:
    """Rigorous enclosures of the eigenvalues of a Gaussian-rational matrix.

    First ``acb_mat.eig`` is asked for isolated enclosures (van der Hoeven–Mourrain) of
    the exact matrix read into balls at ``prec`` bits (each ball holds its rational
    entry): success proves every eigenvalue simple, hence the matrix diagonalisable.
    When they cannot be isolated (a multiple eigenvalue or a Jordan block, which an
    unweighted velocity Laplacian often has), the roots of the exact characteristic
    polynomial are isolated instead (``fmpq_poly.complex_roots``: exact factorisation,
    then certified root isolation), of the matrix itself when it is real and of its real
    embedding otherwise, whose roots are the eigenvalues and their conjugates.

    Parameters
    ----------
    entries : list of list of (fmpq, fmpq)
        The k×k matrix.
    prec : int
        Working precision in bits.

    Returns
    -------
    balls : list of flint.acb
        Finite complex balls whose union holds every eigenvalue (for a complex matrix
        on the second route, every eigenvalue and its conjugate).
    isolated : bool
        ``True`` for ``acb_mat.eig``'s enclosures (k simple eigenvalues), ``False``
        for the characteristic-polynomial roots (one ball per distinct root).

    Raises
    ------
    ValueError
        When no finite enclosure is found.

    Notes
    -----
    ``acb_mat.eig`` costs O(k³) ball operations at ``prec`` bits; the fallback an exact
    characteristic polynomial (O(k³) rational operations, degree k or 2k) and its root
    isolation.

    References
    ----------
    .. [1] J. van der Hoeven and B. Mourrain, "Efficient certification of numeric
       solutions to eigenproblems", MACIS 2017.
    """
    balls, isolated, _ = eigen_enclosures_counted(entries, prec)
    return balls, isolated


def eigen_enclosures_counted(entries, prec: int) -> tuple[list, bool, int]:
    """:func:`eigen_enclosures` and the largest multiplicity among the eigenvalues.

    Returns
    -------
    balls : list of flint.acb
    isolated : bool
        As in :func:`eigen_enclosures`.
    multiplicity : int
        1 when ``isolated``; otherwise the largest multiplicity of a root of the
        characteristic polynomial (of the real embedding for a complex matrix, whose
        real eigenvalues count twice there). It bounds the size of every Jordan block.

    Raises
    ------
    ValueError
        When no finite enclosure is found.
    """
    with flint.ctx.workprec(prec):
        mat = flint.acb_mat(
            [[flint.acb(flint.arb(re), flint.arb(im)) for re, im in row] for row in entries]
        )
        try:
            balls, isolated, most = list(mat.eig(algorithm="vdhoeven_mourrain")), True, 1
        except ValueError:
            roots = _charpoly_roots(entries)
            balls, isolated = [ball for ball, _ in roots], False
            most = max((mult for _, mult in roots), default=1)
    if not balls or not all(b.is_finite() for b in balls):
        raise ValueError(f"the eigenvalue enclosures are not finite at {prec} bits")
    return balls, isolated, int(most)


def _charpoly_roots(entries) -> list:
    """Isolated roots of the exact characteristic polynomial (at the caller's precision),
    as ``(ball, multiplicity)`` pairs."""
    k = len(entries)
    if all(im == 0 for row in entries for _, im in row):
        exact = flint.fmpq_mat(k, k, [re for row in entries for re, _ in row])
    else:
        exact = embed(entries)
    poly = exact.charpoly()
    roots = poly.complex_roots()
    if sum(mult for _, mult in roots) != poly.degree():
        raise ValueError("the characteristic polynomial's roots were not all isolated")
    return [(ball, int(mult)) for ball, mult in roots]


def delay_lower_bound(
    entries, prec: int, enclosures: tuple[list, bool] | None = None
) -> tuple[flint.fmpq, bool]:
    """A rigorous lower bound on min over eigenvalues λ of (π/2 − |arg λ|)/|λ|.

    The functional is evaluated in ``arb`` interval arithmetic on every enclosure of
    :func:`eigen_enclosures`; the smallest lower endpoint is returned exactly. It is
    negative or zero when an enclosure reaches |arg λ| ≥ π/2.

    Parameters
    ----------
    entries : list of list of (fmpq, fmpq)
        The k×k matrix.
    prec : int
        Working precision in bits.
    enclosures : (balls, isolated), optional
        What :func:`eigen_enclosures` gave for ``entries`` at ``prec``, when already
        computed (they are then not computed again).

    Returns
    -------
    bound : fmpq
    isolated : bool
        As in :func:`eigen_enclosures`.

    Raises
    ------
    ValueError
        No finite enclosures, or an enclosure that contains 0.
    """
    balls, isolated = eigen_enclosures(entries, prec) if enclosures is None else enclosures
    with flint.ctx.workprec(prec):
        half_pi = flint.arb.pi() / 2
        lows = []
        for lam in balls:
            tau = (half_pi - abs(lam.arg())) / abs(lam)
            if not tau.is_finite():
                raise ValueError(f"the enclosure {lam} contains 0")
            lows.append(to_fmpq(tau.lower()))
    if not lows:
        raise ValueError("the matrix is empty: no follower")
    return min(lows), isolated


#: The deployment figures :func:`spectrum_figures` bounds, as
#: :func:`lapform.gains.spectrum_limits` names them, and the margin min Re λ.
FIGURES = ("margin", "delay_margin", "max_sample_period", "damping", "max_modulus")


def spectrum_figures(balls, prec: int) -> dict:
    """Rigorous intervals of the deployment figures of a spectrum given by enclosures.

    The figures are those of :func:`lapform.gains.spectrum_limits` and the margin:
    ``margin`` min Re λ, ``delay_margin`` min (π/2 − |arg λ|)/|λ|,
    ``max_sample_period`` min 2 Re λ/|λ|², ``damping`` max |Im λ|/Re λ and
    ``max_modulus`` max |λ|, with spectrum_limits' convention for an unstable spectrum
    (0, 0 and inf for the second to fourth). Each functional is evaluated in ``arb``
    on every ball, which holds the value at every eigenvalue the ball holds; every
    figure is conjugation-invariant, so the balls of a complex matrix's real embedding
    (the eigenvalues and their conjugates) give the same intervals.

    Parameters
    ----------
    balls : list of flint.acb
        Enclosures of every eigenvalue (:func:`eigen_enclosures`).
    prec : int
        Working precision in bits.

    Returns
    -------
    dict
        ``stable``: ``True`` when every ball lies in Re λ > 0, ``False`` when one lies
        in Re λ <= 0, ``None`` when a ball meets the imaginary axis (undecided); and,
        for each name of ``FIGURES``, ``(lo, hi)``: floats with the figure in
        [lo, hi] (to float rounding; ``(0, inf)`` for the limits when undecided).
    """
    inf = float("inf")

    def low(x) -> float:
        return float(x.lower())

    def high(x) -> float:
        return float(x.upper())

    with flint.ctx.workprec(prec):
        re = [b.real for b in balls]
        mod = [abs(b) for b in balls]
        if all(r > 0 for r in re):
            stable = True
        elif any(r <= 0 for r in re):
            stable = False
        else:
            stable = None
        out: dict = {
            "stable": stable,
            "margin": (min(map(low, re)), min(map(high, re))),
            "max_modulus": (max(map(low, mod)), max(map(high, mod))),
        }
        if stable:
            half_pi = flint.arb.pi() / 2
            delay = [(half_pi - abs(b.arg())) / m for b, m in zip(balls, mod, strict=True)]
            period = [2 * b.real / (b.real * b.real + b.imag * b.imag) for b in balls]
            damping = [abs(b.imag) / b.real for b in balls]
            out["delay_margin"] = (min(map(low, delay)), min(map(high, delay)))
            out["max_sample_period"] = (min(map(low, period)), min(map(high, period)))
            out["damping"] = (max(map(low, damping)), max(map(high, damping)))
        elif stable is False:
            out["delay_margin"] = out["max_sample_period"] = (0.0, 0.0)
            out["damping"] = (inf, inf)
        else:
            out["delay_margin"] = out["max_sample_period"] = (0.0, inf)
            out["damping"] = (0.0, inf)
    return out
