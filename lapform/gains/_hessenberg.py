"""Every eigenvalue of a dense complex matrix, then eigenvectors of the chosen ones only.

``numpy.linalg.eig`` (LAPACK ``zgeev``) computes every eigenvector: the Schur vectors
of the QR iteration, then a back-substitution per eigenvalue. The optimiser of
``_bfgs`` needs only the derivatives of the eigenvalues its objective weights, about 20
of 93 at its polishing temperatures. :class:`Spectrum` computes the eigenvalues as
``zgeev`` does without vectors (balancing ``zgebal``, Hessenberg reduction ``zgehrd``,
QR iteration ``zhseqr``), and then left and right eigenvectors of the chosen eigenvalues
only, by inverse iteration on the Hessenberg form (``zhsein``), carried back to the
matrix by ``zunmhr`` and ``zgebak``. On designed 93-follower blocks with 22 chosen
eigenvalues this takes 14 ms where ``eig`` and the inverse of its eigenvector matrix
take 20 ms, and 9.8 ms against 17.7 ms with two chosen.

Each derivative then comes from its own pair of vectors,
∂λ_j/∂d_i = ȳ_ji (A x_j)_i / (y_jᴴ x_j), accurate to about ε·κ(λ_j). The rows of X⁻¹
that :func:`._spectrum.eig_gradients` uses carry an error of about ε·κ(X) instead, the
condition number of the whole eigenvector matrix, which one nearly defective pair of
eigenvalues makes large. On a seeded 43-follower block at D = 10·I (κ(X) ~ 1e12), the
derivatives of the four lowest eigenvalues (κ(λ_j) = 5-14) are off by 2e-5 to 1e-4 that
way, and by 1e-14 to 1e-13 this way (against eigenvectors in 200-bit ball arithmetic).

The LAPACK routines are scipy's, reached through the C entry points that
``scipy.linalg.cython_lapack`` exports and called with ctypes, which releases the GIL
while LAPACK runs (so evaluations on several threads run in parallel).
"""

from __future__ import annotations

import ctypes

import numpy as np

__all__: list[str] = []

_P = ctypes.c_void_p
#: name: argument count of the LAPACK routines used
_ROUTINES = {"zgebal": 8, "zgehrd": 9, "zhseqr": 13, "zhsein": 19, "zunmhr": 14, "zgebak": 10}
_lapack: dict | None = None


def _load() -> dict:
    """The routines as ctypes functions; empty when this scipy does not export them with
    32-bit integers (then :func:`available` is False and callers use numpy's eig)."""
    global _lapack
    if _lapack is None:
        _lapack = {}
        try:
            from scipy.linalg import cython_lapack

            get_name = ctypes.pythonapi.PyCapsule_GetName
            get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
            get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
            get_ptr.restype, get_ptr.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
            found = {}
            for name, nargs in _ROUTINES.items():
                capsule = cython_lapack.__pyx_capi__[name]
                signature = get_name(capsule)
                # every argument a pointer; integers must be C ints (an ILP64 build
                # would need 64-bit ones)
                if signature.count(b"*") != nargs or b"int *" not in signature:
                    return _lapack
                found[name] = ctypes.CFUNCTYPE(None, *([_P] * nargs))(get_ptr(capsule, signature))
            _lapack = found
        except (ImportError, AttributeError, KeyError, ValueError):  # pragma: no cover
            pass
    return _lapack


def available() -> bool:
    """Whether the LAPACK routines could be reached (always, with scipy's own wheels)."""
    return bool(_load())


def _int(value: int):
    return ctypes.byref(ctypes.c_int(value))


def _ptr(array: np.ndarray):
    return array.ctypes.data_as(_P)


class Spectrum:
    """The eigenvalues of a square complex matrix m, with eigenvectors on demand.

    Raises ``numpy.linalg.LinAlgError`` when the QR iteration does not converge.
    """

    def __init__(self, m: np.ndarray):
        lap = _load()
        n = m.shape[0]
        self.n = n
        a = np.array(m, dtype=complex, order="F")
        lo, hi, info = ctypes.c_int(0), ctypes.c_int(0), ctypes.c_int(0)
        self._scale = np.empty(n)
        lap["zgebal"](
            b"B", _int(n), _ptr(a), _int(n), ctypes.byref(lo), ctypes.byref(hi),
            _ptr(self._scale), ctypes.byref(info),
        )  # fmt: skip
        self._lo, self._hi = lo.value, hi.value
        self._tau = np.empty(max(n - 1, 1), dtype=complex)
        self._lwork = 64 * max(n, 1)
        work = np.empty(self._lwork, dtype=complex)
        lap["zgehrd"](
            _int(n), _int(self._lo), _int(self._hi), _ptr(a), _int(n), _ptr(self._tau),
            _ptr(work), _int(self._lwork), ctypes.byref(info),
        )  # fmt: skip
        self._reflectors = a  # the Hessenberg form above, its reflectors below
        self._h = np.asfortranarray(np.triu(a, -1))
        h = self._h.copy(order="F")
        w = np.empty(n, dtype=complex)
        z = np.empty(1, dtype=complex)
        lap["zhseqr"](
            b"E", b"N", _int(n), _int(self._lo), _int(self._hi), _ptr(h), _int(n), _ptr(w),
            _ptr(z), _int(1), _ptr(work), _int(self._lwork), ctypes.byref(info),
        )  # fmt: skip
        if info.value != 0:
            raise np.linalg.LinAlgError(f"the QR iteration did not converge (zhseqr {info.value})")
        #: ndarray of complex, shape (n,): the eigenvalues (in zhseqr's order)
        self.eigenvalues = w

    def vectors(self, select: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Right and left eigenvectors (columns, in eigenvalue order) of the eigenvalues
        where ``select`` is True; None when the inverse iteration fails for any."""
        lap = _load()
        n = self.n
        sel = np.ascontiguousarray(select, dtype=np.intc)
        count = int(sel.sum())
        right = np.empty((n, count), dtype=complex, order="F")
        left = np.empty((n, count), dtype=complex, order="F")
        w = self.eigenvalues.copy()  # zhsein may perturb close eigenvalues
        got, info = ctypes.c_int(0), ctypes.c_int(0)
        fail_left = np.empty(max(count, 1), dtype=np.intc)
        fail_right = np.empty(max(count, 1), dtype=np.intc)
        lap["zhsein"](
            b"B", b"Q", b"N", _ptr(sel), _int(n), _ptr(self._h), _int(n), _ptr(w), _ptr(left),
            _int(n), _ptr(right), _int(n), _int(count), ctypes.byref(got),
            _ptr(np.empty(n * n, dtype=complex)), _ptr(np.empty(n)), _ptr(fail_left),
            _ptr(fail_right), ctypes.byref(info),
        )  # fmt: skip
        if info.value != 0 or got.value != count:
            return None
        work = np.empty(self._lwork, dtype=complex)
        for vec, side in ((right, b"R"), (left, b"L")):
            # the Hessenberg form's vectors, times Q (both sides: A = Q H Qᴴ), then
            # the balancing undone
            lap["zunmhr"](
                b"L", b"N", _int(n), _int(count), _int(self._lo), _int(self._hi),
                _ptr(self._reflectors), _int(n), _ptr(self._tau), _ptr(vec), _int(n),
                _ptr(work), _int(self._lwork), ctypes.byref(info),
            )  # fmt: skip
            lap["zgebak"](
                b"B", side, _int(n), _int(self._lo), _int(self._hi), _ptr(self._scale),
                _int(count), _ptr(vec), _int(n), ctypes.byref(info),
            )  # fmt: skip
        return right, left


def gradients(a: np.ndarray, right: np.ndarray, left: np.ndarray) -> np.ndarray:
    """G[i, j] = ∂λ_j/∂d_i of diag(d)·a from eigenvector pairs: ȳ_ji (a x_j)_i / (y_jᴴ x_j)."""
    with np.errstate(all="ignore"):
        return left.conj() * (a @ right) / np.einsum("ij,ij->j", left.conj(), right)
