"""The closed-loop formation system (:ref:`concepts-control-law`).

Leaders move with their own velocities; followers run

    ṗ_f = γ_f − D_f (L_ff p_f + L_fl p_l),    γ̇_f = −(H_ff γ_f + H_fl γ_l),

so the whole team obeys d/dt [p; γ] = [[−D L, I], [0, −H]] [p; γ] (eq. 11). The follower
part is a linear system driven by the leaders' positions and velocities (the input X of
eq. 19-20); :meth:`FormationSystem.to_statespace` hands it to python-control in real
coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from ._validation import (
    DENSE_SYSTEM_MAX,
    _given,
    as_complex_vector,
    as_leaders,
    check_row_sums,
    followers_of,
    row_nonzero,
)
from .exceptions import InputError

__all__ = ["DENSE_SYSTEM_MAX", "FormationSystem", "design", "realify"]


def realify(mat: np.ndarray) -> np.ndarray:
    """The real form ``[[Re M, −Im M], [Im M, Re M]]`` of a complex matrix.

    It acts on ``[x; y]`` exactly as M acts on ``z = x + jy``.
    """
    mat = np.asarray(mat)
    if mat.ndim != 2 or not np.issubdtype(mat.dtype, np.number):
        raise InputError(f"realify needs a numeric 2-D matrix, got {_given(mat)}")
    return np.block([[mat.real, -mat.imag], [mat.imag, mat.real]])


def _dense(mat) -> np.ndarray:
    return mat.toarray() if sp.issparse(mat) else np.asarray(mat)


def _finite(mat) -> bool:
    return bool(np.all(np.isfinite(mat.data if sp.issparse(mat) else mat)))


@dataclass(frozen=True, eq=False)
class FormationSystem:
    """A team's closed loop: complex Laplacian L, gains D and velocity Laplacian H.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like or scipy.sparse matrix
        The position Laplacian L (leader rows zero).
    gains : GainDesign or array_like of complex, shape (n,)
        The gains d; leaders' entries are 1.
    velocity_laplacian : (n, n) array_like, scipy.sparse matrix or graph-like
        The real Laplacian H of the velocity graph, or the velocity graph itself (unit
        weights).
    leaders : pair of int, optional
        Default: the Laplacian's leaders, or (0, 1).
    sparse : bool, optional
        Hold L and H as ``scipy.sparse`` CSR arrays (and return sparse blocks) instead of
        dense arrays; simulation and margins then work block by block without ever
        forming an n × n dense array. Default: by size, sparse above
        :data:`DENSE_SYSTEM_MAX` agents (``sparse=False`` there is refused).

    Attributes
    ----------
    L : ndarray of complex or scipy.sparse.csr_array
    d : ndarray of complex
    H : ndarray of float or scipy.sparse.csr_array
    leaders : tuple of int
    sparse : bool
    formation : Formation or None
        The shape (from the Laplacian object), when known.
    laplacian : ComplexLaplacian or None
        The Laplacian object, when one was given (exact certificates need it).
    gain_design : GainDesign or None
        The gain design, when one was given.
    """

    L: np.ndarray = field(repr=False)
    d: np.ndarray = field(repr=False)
    H: np.ndarray = field(repr=False)
    leaders: tuple[int, int]
    sparse: bool = False
    formation: object = field(default=None, repr=False)
    laplacian: object = field(default=None, repr=False)
    gain_design: object = field(default=None, repr=False)

    def __init__(self, laplacian, gains, velocity_laplacian, leaders=None, *, sparse=None):
        from ._validation import _format_bytes, sparse_for
        from .gains import GainDesign
        from .weights import ComplexLaplacian
        from .weights import velocity_laplacian as build_h

        lap_obj = laplacian if isinstance(laplacian, ComplexLaplacian) else None
        if lap_obj is not None:
            n = lap_obj.n
            if leaders is not None and as_leaders(leaders, n) != lap_obj.leaders:
                raise InputError(
                    f"leaders={tuple(leaders)} but the Laplacian was designed for leaders "
                    f"{lap_obj.leaders}"
                )
            lead = lap_obj.leaders
        else:
            shape = getattr(laplacian, "shape", None)
            if not sp.issparse(laplacian):
                laplacian = np.asarray(laplacian)
                shape = laplacian.shape
            if len(shape) != 2 or shape[0] != shape[1] or shape[0] < 3:
                raise InputError(f"the Laplacian must be square (n, n), n >= 3; got {shape}")
            n = shape[0]
            lead = as_leaders((0, 1) if leaders is None else leaders, n)
        sparse = sparse_for(sparse, n)
        if not sparse and n > DENSE_SYSTEM_MAX:
            raise InputError(
                f"a dense system of {n} agents holds L and H in "
                f"{_format_bytes(24.0 * n * n)}; pass sparse=True"
            )
        if lap_obj is not None:
            mat = lap_obj.sparse() if sparse else lap_obj.dense()
        else:
            try:
                if sp.issparse(laplacian):
                    mat = sp.csr_array(laplacian, dtype=complex)
                else:
                    mat = np.asarray(laplacian, dtype=complex)
            except (TypeError, ValueError):
                raise InputError("the Laplacian must be a numeric (complex) matrix") from None
            mat = sp.csr_array(mat) if sparse else _dense(mat)
            if not _finite(mat):
                raise InputError("the Laplacian has non-finite entries")
        for r in lead:
            if row_nonzero(mat, r):
                raise InputError(f"row {r} of L is nonzero, but {r} is a leader; zero it")
        if lap_obj is None:
            check_row_sums(mat, "L")

        design = gains if isinstance(gains, GainDesign) else None
        d = as_complex_vector(
            design.d if design is not None else gains, "gains", length=n, noun="gains"
        )
        bad = [r for r in lead if d[r] != 1]
        if bad:
            raise InputError(f"the gain of leader {bad[0]} is {d[bad[0]]}; leaders' gains are 1")

        given = velocity_laplacian
        if (isinstance(given, np.ndarray) or sp.issparse(given)) and given.shape == (n, n):
            h = given
        else:
            h = build_h(given, n=n, leaders=lead, sparse=sparse)
        h = h if sp.issparse(h) else np.asarray(h)
        values = h.data if sp.issparse(h) else h
        if np.iscomplexobj(values):
            if np.any(values.imag != 0):
                raise InputError("the velocity Laplacian H must be real")
            h = h.real
        h = sp.csr_array(h, dtype=float) if sparse else _dense(h).astype(float)
        if not _finite(h):
            raise InputError("the velocity Laplacian has non-finite entries")
        for r in lead:
            if row_nonzero(h, r):
                raise InputError(f"row {r} of H is nonzero, but {r} is a leader; zero it")
        check_row_sums(h, "H")

        for name, value in (
            ("L", mat),
            ("d", d),
            ("H", h),
            ("leaders", lead),
            ("sparse", sparse),
            ("formation", None if lap_obj is None else lap_obj.formation),
            ("laplacian", lap_obj),
            ("gain_design", design),
        ):
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.L.shape[0]

    @property
    def followers(self) -> np.ndarray:
        """Follower indices."""
        return followers_of(self.n, self.leaders)

    def shape(self, *, exact: bool = False):
        """The formation ξ the loop converges to, up to similarity.

        The known shape when the system has one; otherwise (a system built from a bare
        matrix) ξ solved from ker L = span{1, ξ}: ξ_r1 = 0, ξ_r2 = 1 and
        L_ff ξ_f = −L_fl ξ_l. With ``exact=True`` the solve is done in rational arithmetic
        (python-flint) on the matrix entries read exactly, and rounded once.

        Returns
        -------
        Formation

        Raises
        ------
        DegenerateDesignError
            L_ff is singular: ker L is larger than the similar formations of one shape.
        """
        from .formation import Formation
        from .weights import exact_data, laplacian_from_matrix

        if self.formation is not None and not exact:
            return self.formation
        cache = self.__dict__.setdefault("_shapes", {})
        if exact not in cache:
            lap = laplacian_from_matrix(self.L, leaders=self.leaders)
            if exact:
                from . import _exact
                from .exceptions import DegenerateDesignError

                _, xi, _ = exact_data(lap)
                if xi is None:
                    raise DegenerateDesignError(
                        "L_ff is exactly singular, so ker L is larger than the similar "
                        "formations of one shape"
                    )
                cache[exact] = Formation(np.array([_exact.to_complex(q) for q in xi]))
            else:
                cache[exact] = lap.formation
        return cache[exact]

    def closed_loop_matrix(self):
        """The whole team's matrix [[−D L, I], [0, −H]] of eq. 11 (complex, 2n × 2n).

        Dense, or CSR for a sparse system.
        """
        n = self.n
        if self.sparse:
            dl = sp.diags_array(self.d) @ self.L
            return sp.csr_array(sp.bmat([[-dl, sp.eye_array(n)], [None, -self.H]]))
        top = np.hstack([-self.d[:, None] * self.L, np.eye(n)])
        bottom = np.hstack([np.zeros((n, n)), -self.H])
        return np.vstack([top, bottom])

    def blocks(self, *, sparse: bool | None = None) -> dict:
        """The follower blocks ``L_ff, L_fl, H_ff, H_fl`` and ``D_f``.

        Parameters
        ----------
        sparse : bool, optional
            CSR (True) or dense (False) blocks; default: the system's own type.
        """
        f, lead = self.followers, list(self.leaders)
        sparse = self.sparse if sparse is None else sparse
        if self.sparse:
            rows_l, rows_h = self.L[f], self.H[f]
            out = {
                "L_ff": rows_l[:, f],
                "L_fl": rows_l[:, lead],
                "H_ff": rows_h[:, f],
                "H_fl": rows_h[:, lead],
            }
            out = {k: sp.csr_array(v) if sparse else v.toarray() for k, v in out.items()}
        else:
            out = {
                "L_ff": self.L[np.ix_(f, f)],
                "L_fl": self.L[np.ix_(f, lead)],
                "H_ff": self.H[np.ix_(f, f)],
                "H_fl": self.H[np.ix_(f, lead)],
            }
            if sparse:
                out = {k: sp.csr_array(v) for k, v in out.items()}
        out["D_f"] = self.d[f]
        return out

    def follower_matrices(self):
        """Complex ``(A, B)`` of the follower loop: ẋ = A x + B u.

        State ``x = [p_f; γ_f]``, input ``u = [p_l; γ_l]`` (the leaders' positions and
        velocities): ``A = [[−D_f L_ff, I], [0, −H_ff]]``,
        ``B = [[−D_f L_fl, 0], [0, −H_fl]]``. Dense, or CSR for a sparse system.
        """
        b = self.blocks()
        k = self.followers.size
        if self.sparse:
            dl = sp.diags_array(b["D_f"])
            a = sp.bmat([[-dl @ b["L_ff"], sp.eye_array(k)], [None, -b["H_ff"]]])
            z = sp.csr_array((k, 2))
            bm = sp.bmat([[-dl @ b["L_fl"], z], [z, -b["H_fl"]]])
            return sp.csr_array(a, dtype=complex), sp.csr_array(bm, dtype=complex)
        dl = b["D_f"][:, None]
        a = np.block([[-dl * b["L_ff"], np.eye(k)], [np.zeros((k, k)), -b["H_ff"]]])
        bm = np.block([[-dl * b["L_fl"], np.zeros((k, 2))], [np.zeros((k, 2)), -b["H_fl"]]])
        return a, bm

    def _gain_block(self):
        """D_f L_ff in the system's own matrix type."""
        b = self.blocks()
        if self.sparse:
            return sp.csr_array(sp.diags_array(b["D_f"]) @ b["L_ff"]), b["H_ff"]
        return b["D_f"][:, None] * b["L_ff"], b["H_ff"]

    def formation_margin(self) -> float:
        """min Re λ(D_f L_ff).

        Raises
        ------
        NumericalError
            A sparse system's eigenvalue search did not converge.
        """
        return self._margin_of(0)

    def velocity_margin(self) -> float:
        """min Re λ(H_ff) (see :meth:`formation_margin`)."""
        return self._margin_of(1)

    def _margin_of(self, which: int) -> float:
        if not self.sparse:
            return float(np.linalg.eigvals(self._gain_block()[which]).real.min())
        out = self.margins()
        if out is None:
            from .exceptions import NumericalError

            raise NumericalError(
                "the eigenvalue search of a large strongly connected block did not converge"
            )
        return out[which]

    def margins(self, max_dense: int = 500) -> tuple[float, float] | None:
        """``(formation margin, velocity margin)``, cached.

        Dense eigenvalues for a dense system of up to ``max_dense`` followers. Otherwise
        block by block over the strongly connected components of the follower graph
        (the loop is block triangular in their order): dense eigenvalues per block up to
        2000 followers, a bounded ARPACK search above (a velocity block's least
        eigenvalue by one shift-invert step), ``None`` when that does not converge.
        """
        cache = self.__dict__.setdefault("_margins", {})
        if max_dense in cache:
            return cache[max_dense]
        m, hff = self._gain_block()
        if not self.sparse and self.followers.size <= max_dense:
            out = (
                float(np.linalg.eigvals(m).real.min()),
                float(np.linalg.eigvals(hff).real.min()),
            )
        else:
            from .gains._spectrum import min_real_eig

            found = [min_real_eig(x) for x in (m, hff)]
            out = None if None in found else (float(found[0]), float(found[1]))
        cache[max_dense] = out
        return out

    def steady_state_map(self) -> np.ndarray:
        """``−L_ff⁻¹ L_fl``: where followers settle for given leader positions (eq. 12-13).

        A dense (k, 2) array (a sparse LU for a sparse system).
        """
        b = self.blocks()
        if self.sparse:
            import scipy.sparse.linalg as spla

            lu = spla.splu(sp.csc_array(b["L_ff"]))
            return -lu.solve(b["L_fl"].toarray())
        return -scipy.linalg.solve(b["L_ff"], b["L_fl"])

    def to_statespace(self, output: str = "positions"):
        """The follower loop as a :class:`control.StateSpace` in real coordinates.

        Parameters
        ----------
        output : {"positions", "error"}
            ``"positions"``: y = p_f. ``"error"``: y = p_f − p_f*, the distance from the
            similar formation the leaders define (p_f* = −L_ff⁻¹ L_fl p_l).

        Notes
        -----
        A complex state z = x + jy is mapped to [x; y]: states
        ``[Re p_f, Re γ_f, Im p_f, Im γ_f]``, inputs ``[Re p_l, Re γ_l, Im p_l, Im γ_l]``,
        outputs ``[Re y, Im y]``.
        """
        import control

        if output not in ("positions", "error"):
            raise InputError(f"output must be 'positions' or 'error', got {output!r}")
        a, b = (_dense(x) for x in self.follower_matrices())
        k = self.followers.size
        c = np.hstack([np.eye(k), np.zeros((k, k))])
        dmat = np.zeros((k, 4), dtype=complex)
        if output == "error":
            dmat[:, :2] = -self.steady_state_map()
        f = self.followers.tolist()
        lead = list(self.leaders)
        names_x = [f"Re p{i}" for i in f] + [f"Re v{i}" for i in f]
        names_x += [f"Im p{i}" for i in f] + [f"Im v{i}" for i in f]
        names_u = [f"Re p{i}" for i in lead] + [f"Re v{i}" for i in lead]
        names_u += [f"Im p{i}" for i in lead] + [f"Im v{i}" for i in lead]
        stem = "e" if output == "error" else "p"
        names_y = [f"Re {stem}{i}" for i in f] + [f"Im {stem}{i}" for i in f]
        return control.ss(
            realify(a),
            realify(b),
            realify(c),
            realify(dmat),
            inputs=names_u,
            outputs=names_y,
            states=names_x,
            name="formation",
        )

    def to_dict(self) -> dict:
        """JSON-safe form.

        Dense matrices as nested lists (complex entries as ``[re, im]``); a sparse
        system writes L and H as ``{"shape", "row", "col", "value"}`` triplets.
        """

        def pairs(mat):
            return [[[float(z.real), float(z.imag)] for z in row] for row in np.atleast_2d(mat)]

        def triplets(mat, complex_values):
            coo = sp.coo_array(mat)
            vals = coo.data
            return {
                "shape": list(coo.shape),
                "row": coo.row.tolist(),
                "col": coo.col.tolist(),
                "value": [[float(z.real), float(z.imag)] for z in vals]
                if complex_values
                else vals.astype(float).tolist(),
            }

        return {
            "n": self.n,
            "leaders": list(self.leaders),
            "sparse": self.sparse,
            "L": triplets(self.L, True) if self.sparse else pairs(self.L),
            "d": [[float(z.real), float(z.imag)] for z in self.d],
            "H": triplets(self.H, False) if self.sparse else self.H.tolist(),
        }


def design(scenario) -> FormationSystem:
    """Build the closed loop of a scenario, designing what the scenario does not give.

    Weights: the scenario's explicit Laplacian (or the least-norm design it equals, see
    :func:`~lapform.build_system`), else :func:`~lapform.design_weights` with its
    ``[weights]`` options. Gains: its explicit ``d``, else :func:`~lapform.design_gains`
    with its ``[gains]`` options. H: its explicit velocity Laplacian, else unit weights on
    the velocity graph. The system of ``build_system(scenario)``, which also returns the
    pieces.
    """
    from ._build import build_system

    return build_system(scenario).system
