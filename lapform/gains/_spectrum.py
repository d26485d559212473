"""The follower block L_ff, the spectrum of D_f L_ff and its eigenvalue derivatives."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .._validation import (
    _given,
    as_bool,
    as_complex_vector,
    as_leaders,
    check_row_sums,
    followers_of,
    row_nonzero,
)
from ..exceptions import InputError, NumericalError

__all__ = ["follower_block", "formation_margin", "gain_spectrum"]

#: Range of the largest |entry| of a Laplacian the gain functions accept: with gains up
#: to the largest bound (1e12) the spectrum's fourth powers, which the deployment limits
#: and their derivatives use, stay finite and above the underflow; beyond, a stable loop
#: would report a zero sample period (|λ|² overflows to inf).
ENTRY_RANGE = (1e-50, 1e50)


def follower_block(
    laplacian, leaders=None, *, sparse: bool = False, name: str = "L"
) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """``(L_ff, followers, leaders)`` from a ComplexLaplacian or a plain ``(n, n)`` matrix.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like or scipy.sparse array
        The complex Laplacian L.
    leaders : pair of int, optional
        Default: the Laplacian's own leaders, or ``(0, 1)`` for a plain matrix.
    sparse : bool
        Return L_ff as a ``scipy.sparse`` CSR array (never densified) instead of a dense
        array.
    name : str
        What the messages call the matrix: "the Laplacian" for ``"L"``, else ``name``
        (``"H"`` for a velocity Laplacian).

    Raises
    ------
    InputError
        A matrix that is not square and numeric, has non-finite entries or a largest
        entry outside ENTRY_RANGE, has a nonzero leader row (the leaders receive
        nothing, so their rows of L are zero), or a row that does not sum to zero
        (L·1 ≠ 0).

    Returns
    -------
    l_ff : ndarray of complex, shape (k, k), or csr_array
        The follower block.
    followers : ndarray of int, shape (k,)
    leaders : tuple of int
    """
    sparse = as_bool(sparse, "sparse")
    if not isinstance(name, str):
        raise InputError(f"name must be the matrix's name (a str), got {_given(name)}")
    if hasattr(laplacian, "blocks") and hasattr(laplacian, "leaders"):
        if leaders is not None and tuple(as_leaders(leaders, laplacian.n)) != laplacian.leaders:
            raise InputError(
                f"leaders={tuple(leaders)} but the Laplacian was designed for leaders "
                f"{laplacian.leaders}"
            )
        ff, _ = laplacian.blocks(sparse=sparse)
        if sparse:
            ff = sp.csr_array(ff, dtype=complex)
        else:
            ff = (ff.toarray() if sp.issparse(ff) else np.asarray(ff)).astype(complex)
        return _in_range(ff), laplacian.followers, laplacian.leaders
    noun = "the Laplacian" if name == "L" else name
    if sp.issparse(laplacian) and sparse:
        mat = sp.csr_array(laplacian)
        values = mat.data
    else:
        mat = laplacian.toarray() if sp.issparse(laplacian) else np.asarray(laplacian)
        values = mat
    try:
        values = values.astype(complex)
    except (TypeError, ValueError):
        raise InputError(f"{noun} must be a numeric (complex) matrix") from None
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1] or mat.shape[0] < 3:
        raise InputError(f"{noun} must be a square (n, n) matrix with n >= 3, got {mat.shape}")
    if not np.all(np.isfinite(values)):
        raise InputError(f"{noun} has non-finite entries")
    leaders = as_leaders((0, 1) if leaders is None else leaders, mat.shape[0])
    for r in leaders:
        # a leader that listens to the team makes the loop not block triangular, so the
        # follower block alone would not decide its stability (FormationSystem and
        # laplacian_from_matrix refuse such a matrix too)
        if row_nonzero(mat if sp.issparse(mat) else values, r):
            raise InputError(
                f"row {r} of {noun} is nonzero, but {r} is a leader and leaders "
                f"receive nothing; zero the row or choose other leaders"
            )
    check_row_sums(mat if sp.issparse(mat) else values, name)
    f = followers_of(mat.shape[0], leaders)
    if sparse:
        mat = sp.csr_array(mat, dtype=complex)
        return _in_range(sp.csr_array(mat[f][:, f]), noun), f, leaders
    return _in_range(values[np.ix_(f, f)], noun), f, leaders


def _in_range(ff, noun: str = "the Laplacian"):
    """``ff``, once its largest |entry| is checked against ENTRY_RANGE (InputError)."""
    values = ff.data if sp.issparse(ff) else ff
    largest = float(np.abs(values).max()) if values.size else 0.0
    if largest > 0 and not ENTRY_RANGE[0] <= largest <= ENTRY_RANGE[1]:
        raise InputError(
            f"{noun}'s largest follower entry is {largest:.3g} in magnitude, "
            f"outside [{ENTRY_RANGE[0]:g}, {ENTRY_RANGE[1]:g}], where the powers of its "
            f"spectrum stay finite; rescale its weights (the gains D scale inversely)"
        )
    return ff


#: Followers up to which a loop's spectrum is one dense eigen-decomposition of the whole
#: loop (the numbers ``numpy.linalg.eigvals`` gives a user who checks them, to the bit);
#: above, it is computed block by block (:func:`block_eigvals`), never densifying it.
DENSE_SPECTRUM_MAX = 2000


def loop_eigvals(a, d=None) -> np.ndarray:
    """Every eigenvalue of diag(d)·a (``a`` dense or sparse; d = None: of a), unsorted:
    ``numpy.linalg.eigvals(d[:, None] * a)`` of the dense matrix up to
    DENSE_SPECTRUM_MAX rows, block by block above."""
    if a.shape[0] <= DENSE_SPECTRUM_MAX:
        dense = a.toarray() if sp.issparse(a) else np.asarray(a)
        return np.linalg.eigvals(dense if d is None else d[:, None] * dense)
    if d is not None:
        a = sp.csr_array(sp.csr_array(a).multiply(d[:, None]))
    return block_eigvals(a)


def block_eigvals(mat) -> np.ndarray:
    """Every eigenvalue of a square matrix (dense or sparse), block by block.

    In the order of the strongly connected components of its sparsity graph the matrix
    is block triangular, so its spectrum is the union of its diagonal blocks' spectra:
    a one-index block gives its diagonal entry, a larger one a dense eigen-decomposition
    of that block alone. The same eigenvalues as ``numpy.linalg.eigvals`` of the whole
    (up to rounding), in O(Σ block³) time, unsorted.
    """
    from ..graph import strong_blocks

    if sp.issparse(mat):
        m = sp.csr_array(mat)
        diag = m.diagonal()
    else:
        m = np.asarray(mat)
        diag = np.diagonal(m)
    singles, _, blocks = strong_blocks(m)
    parts = [np.asarray(diag[singles], dtype=complex)]
    for idx in blocks:
        sub = m[idx][:, idx].toarray() if sp.issparse(m) else m[np.ix_(idx, idx)]
        parts.append(np.linalg.eigvals(sub))
    return np.concatenate(parts)


def follower_gains(gains, n: int, f: np.ndarray) -> np.ndarray:
    """The followers' gains from a GainDesign, n gains, or k follower gains."""
    d = getattr(gains, "d", None)
    if d is not None and np.shape(d) != (n,):
        # a design holds one gain per agent: any other length is another team's
        raise InputError(
            f"gains: the GainDesign has {np.shape(d)[0]} gains, one per agent of its own "
            f"team, but this Laplacian has {n} agents; design the gains for this team"
        )
    if d is None:
        d = as_complex_vector(gains, "gains", noun="gains")
    if d.shape[0] == n:
        return d[f]
    if d.shape[0] == f.size:
        return d
    raise InputError(
        f"gains: expected {n} values (one per agent) or {f.size} (followers), got {d.shape[0]}"
    )


def gain_spectrum(laplacian, gains, *, leaders=None) -> np.ndarray:
    """Eigenvalues of D_f L_ff, sorted by real part.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like
    gains : GainDesign or array_like of complex
        n gains (one per agent) or k follower gains.
    leaders : pair of int, optional
    """
    ff, f, _ = follower_block(laplacian, leaders)
    d = follower_gains(gains, f.size + 2, f)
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

    Notes
    -----
    Up to ``DENSE_SPECTRUM_MAX`` followers, the least real part of every eigenvalue of
    the dense loop. Above, the loop stays sparse and is taken block by block over its
    strongly connected components (single followers give d_i·ℓ_ii, blocks up to 2000
    followers dense eigenvalues, larger ones a bounded ARPACK search); where that search
    does not converge a :class:`~lapform.exceptions.NumericalError` says so, at once,
    instead of a dense eigen-decomposition of hours.
    """
    ff, f, _ = follower_block(laplacian, leaders, sparse=True)
    d = follower_gains(gains, f.size + 2, f)
    if f.size <= DENSE_SPECTRUM_MAX:
        return float(loop_eigvals(ff, d).real.min())
    low = min_real_eig(sp.csr_array(ff.multiply(d[:, None])))
    if low is None:
        raise NumericalError(
            f"formation_margin: the sparse eigenvalue search on the largest strongly "
            f"connected block of D_f L_ff ({f.size} followers) did not converge, so the "
            f"margin is unknown; a dense eigen-decomposition of a block this size would "
            f"take O(k³) time and gigabytes"
        )
    return float(low)


#: Largest strongly connected block of a sparse loop whose eigenvalues are computed
#: densely; larger blocks get a bounded ARPACK search.
EIG_DENSE_BLOCK = 2000


def min_real_eig(mat, dense_block: int = EIG_DENSE_BLOCK) -> float | None:
    """min Re λ of a square matrix, block by block over its strongly connected parts.

    Permuted to block-triangular form by the strongly connected components of its
    sparsity graph, a matrix has the union of its diagonal blocks' eigenvalues: single
    vertices give their diagonal entry, blocks up to ``dense_block`` dense eigenvalues,
    larger ones ARPACK (``None`` when it does not converge).
    """
    from scipy.sparse.linalg import ArpackNoConvergence, eigs

    from ..graph import strong_blocks

    m = sp.csr_array(mat)
    if m.shape[0] == 0:
        return np.inf
    singles, _, blocks = strong_blocks(m)
    diag = m.diagonal()
    best = float(diag[singles].real.min()) if singles.size else np.inf
    for idx in blocks:
        block = m[idx][:, idx]
        if idx.size <= dense_block:
            low = float(np.linalg.eigvals(block.toarray()).real.min())
        elif _z_matrix(block):
            low = _z_matrix_low(block)
            if low is None:
                return None
        else:
            try:
                low = float(
                    eigs(block, k=1, which="SR", maxiter=300, tol=1e-8, return_eigenvectors=False)[
                        0
                    ].real
                )
            except ArpackNoConvergence:
                return None
        best = min(best, low)
    return best


def _z_matrix(block) -> bool:
    """Real with no positive entry off the diagonal (a velocity Laplacian's block)."""
    if np.iscomplexobj(block.data) and np.any(block.data.imag != 0):
        return False
    off = sp.triu(block, 1).data, sp.tril(block, -1).data
    return not any(np.any(part.real > 0) for part in off)


def _z_matrix_low(block) -> float | None:
    """min Re λ of a large Z-matrix block by one shift-invert step of ARPACK.

    A Z-matrix is s·I − B with B ≥ 0, so (Perron-Frobenius) its eigenvalue of least real
    part is the real τ = s − ρ(B), and every eigenvalue lies within ρ(B) of s. Every
    eigenvalue is then at least τ − σ from any σ ≤ τ, such as the Gershgorin bound
    σ = min_i (a_ii − Σ_j |a_ij|): τ is the eigenvalue nearest σ, which shift-invert
    finds first, from one sparse LU. ``None`` when ARPACK does not converge.
    """
    from scipy.sparse.linalg import ArpackNoConvergence, eigs

    a = sp.csr_array(block.real)
    diag = a.diagonal()
    radius = np.asarray(abs(a).sum(axis=1)).ravel() - np.abs(diag)
    scale = max(float(np.abs(diag).max()), 1.0)
    sigma = float((diag - radius).min()) - 1e-6 * scale
    try:
        val = eigs(
            sp.csc_array(a),
            k=1,
            sigma=sigma,
            which="LM",
            maxiter=300,
            tol=1e-10,
            return_eigenvectors=False,
        )
    except (ArpackNoConvergence, RuntimeError):
        return None
    return float(val[0].real)


def margin(a: np.ndarray, df: np.ndarray) -> float:
    """min Re λ(diag(df)·a), or −inf when the eigenvalue solver fails."""
    try:
        lam = np.linalg.eigvals(df[:, None] * a)
    except np.linalg.LinAlgError:
        return -np.inf
    if not np.all(np.isfinite(lam)):
        return -np.inf
    return float(lam.real.min())


def eig_gradients(a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of diag(d)·A and G[i, j] = ∂λ_j/∂d_i (holomorphic derivative).

    From the right eigenvectors X and the left ones Y = X⁻ᴴ (so yⱼᴴxⱼ = 1):
    ∂λ_j/∂d_i = (X⁻¹)_{ji} (A X)_{ij}. Raises ``numpy.linalg.LinAlgError`` when X is
    singular (a defective matrix) or so close to it that the derivatives overflow.
    """
    lam, grads = eig_and_gradients(a, d)
    if grads is None:
        raise np.linalg.LinAlgError("the eigenvector matrix is numerically singular")
    return lam, grads


def eig_and_gradients(a: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`eig_gradients`, with G None where X is so close to singular that the
    derivatives overflow (the eigenvalues still stand); raises ``LinAlgError`` when the
    eigensolver fails or X is singular."""
    lam, right = np.linalg.eig(d[:, None] * a)
    with np.errstate(all="ignore"):
        grads = np.linalg.inv(right).T * (a @ right)
    return lam, grads if np.all(np.isfinite(grads)) else None
