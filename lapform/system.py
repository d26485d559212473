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

from ._validation import as_complex_vector, as_leaders, followers_of
from .exceptions import InputError

__all__ = ["FormationSystem", "design", "realify"]


def realify(mat: np.ndarray) -> np.ndarray:
    """The real form ``[[Re M, −Im M], [Im M, Re M]]`` of a complex matrix.

    It acts on ``[x; y]`` exactly as M acts on ``z = x + jy``.
    """
    mat = np.asarray(mat)
    return np.block([[mat.real, -mat.imag], [mat.imag, mat.real]])


def _dense(mat) -> np.ndarray:
    return mat.toarray() if sp.issparse(mat) else np.asarray(mat)


@dataclass(frozen=True, eq=False)
class FormationSystem:
    """A team's closed loop: complex Laplacian L, gains D and velocity Laplacian H.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like
        The position Laplacian L (leader rows zero).
    gains : GainDesign or array_like of complex, shape (n,)
        The gains d; leaders' entries are 1.
    velocity_laplacian : (n, n) array_like or graph-like
        The real Laplacian H of the velocity graph, or the velocity graph itself (unit
        weights).
    leaders : pair of int, optional
        Default: the Laplacian's leaders, or (0, 1).

    Attributes
    ----------
    L : ndarray of complex
    d : ndarray of complex
    H : ndarray of float
    leaders : tuple of int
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
    formation: object = field(default=None, repr=False)
    laplacian: object = field(default=None, repr=False)
    gain_design: object = field(default=None, repr=False)

    def __init__(self, laplacian, gains, velocity_laplacian, leaders=None):
        from .gains import GainDesign
        from .weights import ComplexLaplacian
        from .weights import velocity_laplacian as build_h

        lap_obj = laplacian if isinstance(laplacian, ComplexLaplacian) else None
        if lap_obj is not None:
            mat = lap_obj.dense()
            if leaders is not None and as_leaders(leaders, lap_obj.n) != lap_obj.leaders:
                raise InputError(
                    f"leaders={tuple(leaders)} but the Laplacian was designed for leaders "
                    f"{lap_obj.leaders}"
                )
            lead = lap_obj.leaders
        else:
            mat = _dense(laplacian)
            try:
                mat = np.asarray(mat, dtype=complex)
            except (TypeError, ValueError):
                raise InputError("the Laplacian must be a numeric (complex) matrix") from None
            if mat.ndim != 2 or mat.shape[0] != mat.shape[1] or mat.shape[0] < 3:
                raise InputError(f"the Laplacian must be square (n, n), n >= 3; got {mat.shape}")
            if not np.all(np.isfinite(mat)):
                raise InputError("the Laplacian has non-finite entries")
            lead = as_leaders((0, 1) if leaders is None else leaders, mat.shape[0])
        n = mat.shape[0]
        for r in lead:
            if np.any(mat[r] != 0):
                raise InputError(f"row {r} of L is nonzero, but {r} is a leader; zero it")

        design = gains if isinstance(gains, GainDesign) else None
        d = as_complex_vector(design.d if design is not None else gains, "gains", length=n)
        bad = [r for r in lead if d[r] != 1]
        if bad:
            raise InputError(f"the gain of leader {bad[0]} is {d[bad[0]]}; leaders' gains are 1")

        if isinstance(velocity_laplacian, np.ndarray) and velocity_laplacian.shape == (n, n):
            h = velocity_laplacian
        elif sp.issparse(velocity_laplacian) and velocity_laplacian.shape == (n, n):
            h = velocity_laplacian.toarray()
        else:
            h = _dense(build_h(velocity_laplacian, n=n, leaders=lead))
        h = np.asarray(h)
        if np.iscomplexobj(h):
            if np.any(h.imag != 0):
                raise InputError("the velocity Laplacian H must be real")
            h = h.real
        h = h.astype(float)
        if not np.all(np.isfinite(h)):
            raise InputError("the velocity Laplacian has non-finite entries")
        for r in lead:
            if np.any(h[r] != 0):
                raise InputError(f"row {r} of H is nonzero, but {r} is a leader; zero it")
        if np.max(np.abs(h.sum(axis=1))) > 1e-9 * max(1.0, np.abs(h).max()):
            i = int(np.argmax(np.abs(h.sum(axis=1))))
            raise InputError(f"row {i} of H does not sum to zero; H must be a Laplacian")

        for name, value in (
            ("L", mat),
            ("d", d),
            ("H", h),
            ("leaders", lead),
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

    def closed_loop_matrix(self) -> np.ndarray:
        """The whole team's matrix [[−D L, I], [0, −H]] of eq. 11 (complex, 2n × 2n)."""
        n = self.n
        top = np.hstack([-self.d[:, None] * self.L, np.eye(n)])
        bottom = np.hstack([np.zeros((n, n)), -self.H])
        return np.vstack([top, bottom])

    def blocks(self) -> dict[str, np.ndarray]:
        """The follower blocks ``L_ff, L_fl, H_ff, H_fl`` and ``D_f``."""
        f, lead = self.followers, list(self.leaders)
        return {
            "L_ff": self.L[np.ix_(f, f)],
            "L_fl": self.L[np.ix_(f, lead)],
            "H_ff": self.H[np.ix_(f, f)],
            "H_fl": self.H[np.ix_(f, lead)],
            "D_f": self.d[f],
        }

    def follower_matrices(self):
        """Complex ``(A, B)`` of the follower loop: ẋ = A x + B u.

        State ``x = [p_f; γ_f]``, input ``u = [p_l; γ_l]`` (the leaders' positions and
        velocities): ``A = [[−D_f L_ff, I], [0, −H_ff]]``,
        ``B = [[−D_f L_fl, 0], [0, −H_fl]]``.
        """
        b = self.blocks()
        k = self.followers.size
        dl = b["D_f"][:, None]
        a = np.block([[-dl * b["L_ff"], np.eye(k)], [np.zeros((k, k)), -b["H_ff"]]])
        bm = np.block([[-dl * b["L_fl"], np.zeros((k, 2))], [np.zeros((k, 2)), -b["H_fl"]]])
        return a, bm

    def formation_margin(self) -> float:
        """min Re λ(D_f L_ff)."""
        b = self.blocks()
        return float(np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"]).real.min())

    def velocity_margin(self) -> float:
        """min Re λ(H_ff)."""
        return float(np.linalg.eigvals(self.blocks()["H_ff"]).real.min())

    def margins(self, max_dense: int = 500) -> tuple[float, float] | None:
        """``(formation margin, velocity margin)``, cached.

        Dense eigenvalues up to ``max_dense`` followers; above, a bounded ARPACK search
        for the eigenvalue of smallest real part, ``None`` when it does not converge.
        """
        cache = self.__dict__.setdefault("_margins", {})
        if max_dense in cache:
            return cache[max_dense]
        b = self.blocks()
        m = b["D_f"][:, None] * b["L_ff"]
        if self.followers.size <= max_dense:
            out = (
                float(np.linalg.eigvals(m).real.min()),
                float(np.linalg.eigvals(b["H_ff"]).real.min()),
            )
        else:
            from scipy.sparse.linalg import ArpackNoConvergence, eigs

            try:
                out = tuple(
                    float(
                        eigs(
                            sp.csr_array(x),
                            k=1,
                            which="SR",
                            maxiter=300,
                            tol=1e-8,
                            return_eigenvectors=False,
                        )[0].real
                    )
                    for x in (m, b["H_ff"])
                )
            except ArpackNoConvergence:
                out = None
        cache[max_dense] = out
        return out

    def steady_state_map(self) -> np.ndarray:
        """``−L_ff⁻¹ L_fl``: where followers settle for given leader positions (eq. 12-13)."""
        b = self.blocks()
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
        a, b = self.follower_matrices()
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
        """JSON-safe form."""

        def pairs(mat):
            return [[[float(z.real), float(z.imag)] for z in row] for row in np.atleast_2d(mat)]

        return {
            "n": self.n,
            "leaders": list(self.leaders),
            "L": pairs(self.L),
            "d": [[float(z.real), float(z.imag)] for z in self.d],
            "H": self.H.tolist(),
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
