"""Formation shapes and their similar formations (:ref:`concepts-laplacian`).

A shape is a complex vector ξ with distinct entries; its similar formations are
S_ξ = {c1·1 + c2·ξ}. :meth:`Formation.fit` measures how far a configuration is from
S_ξ, which is the formation error used throughout lapform.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validation import LARGEST_LENGTH, as_complex_vector, as_leaders
from .exceptions import InputError, InvalidFormationError

__all__ = ["Formation", "SimilarityFit", "as_formation"]


@dataclass(frozen=True, eq=False)
class SimilarityFit:
    """The best similar formation ``c1 + c2·ξ`` for a configuration.

    For a stack of configurations (shape ``(..., n)``) every field is an array over the
    leading axes.

    Attributes
    ----------
    c1 : complex or ndarray
        Translation.
    c2 : complex or ndarray
        Rotation and scaling, ``c2 = scale·exp(j·rotation)``.
    residual : float or ndarray
        Euclidean distance ``‖p − c1·1 − c2·ξ‖`` of the configuration from S_ξ.
    """

    c1: complex | np.ndarray
    c2: complex | np.ndarray
    residual: float | np.ndarray

    @property
    def scale(self):
        """The scale factor κ = |c2|."""
        return np.abs(self.c2) if isinstance(self.c2, np.ndarray) else abs(self.c2)

    @property
    def rotation(self):
        """The rotation angle θ = arg c2 in radians."""
        return np.angle(self.c2) if isinstance(self.c2, np.ndarray) else float(np.angle(self.c2))

    def to_dict(self) -> dict:
        """JSON-safe form (scalar fits only)."""
        if isinstance(self.residual, np.ndarray):
            raise TypeError("to_dict is for a single configuration; index the fit first")
        return {
            "c1": [self.c1.real, self.c1.imag],
            "c2": [self.c2.real, self.c2.imag],
            "residual": self.residual,
            "scale": self.scale,
            "rotation": self.rotation,
        }


@dataclass(frozen=True, eq=False)
class Formation:
    """A formation shape ξ: one distinct planar point per agent.

    Parameters
    ----------
    points : array_like
        Complex numbers, ``[x, y]`` pairs (an ``(n, 2)`` array) or strings like ``"1-2j"``.

    Raises
    ------
    InvalidFormationError
        Fewer than two points, a non-finite coordinate, or two points that coincide (the
        two agents are named).

    Examples
    --------
    >>> from lapform import Formation
    >>> f = Formation([[0, 0], [1, 0], [0.5, 1]])
    >>> f.similar(2, 1j)
    array([2.+0.j , 2.+1.j , 1.+0.5j])
    >>> fit = f.fit(f.similar(1 + 1j, 2))
    >>> round(fit.residual, 12), fit.scale
    (0.0, 2.0)
    """

    points: np.ndarray = field(repr=False)

    def __post_init__(self):
        try:
            pts = as_complex_vector(self.points, "formation points")
        except InputError as err:
            raise InvalidFormationError(str(err)) from None
        if pts.shape[0] < 2:
            raise InvalidFormationError(
                f"a formation needs at least two points, got {pts.shape[0]}"
            )
        _check_distinct(pts)
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    def __repr__(self) -> str:
        return f"Formation(n={self.n}, points={np.array2string(self.points, precision=4)})"

    def __len__(self) -> int:
        return self.n

    @property
    def n(self) -> int:
        """Number of agents."""
        return int(self.points.shape[0])

    @property
    def centroid(self) -> complex:
        """Mean of the points."""
        return complex(self.points.mean())

    def similar(self, c1: complex = 0, c2: complex = 1) -> np.ndarray:
        """The similar formation ``c1·1 + c2·ξ`` as a complex array."""
        return complex(c1) + complex(c2) * self.points

    def place(self, leader_positions, leaders=(0, 1)) -> np.ndarray:
        """The similar formation whose leaders sit at ``leader_positions``.

        Solves ``[[1, ξ_r1], [1, ξ_r2]] [c1; c2] = [p_r1; p_r2]`` (:ref:`concepts-steady-state`):
        the configuration a stable formation converges to.
        """
        r1, r2 = as_leaders(leaders, self.n)
        p = as_complex_vector(leader_positions, "leader_positions", length=2)
        if p[0] == p[1]:
            raise InputError(
                "the two leaders are at the same point, so no similar formation is defined "
                "(it would collapse to a point); move one leader"
            )
        c2 = (p[1] - p[0]) / (self.points[r2] - self.points[r1])
        c1 = p[0] - c2 * self.points[r1]
        return self.similar(c1, c2)

    def fit(self, positions) -> SimilarityFit:
        """Least-squares similarity ``(c1, c2)`` and the distance from S_ξ.

        Parameters
        ----------
        positions : array_like, shape (n,) or (..., n)
            One configuration (complex, or ``(n, 2)`` pairs), or a stack of complex
            configurations over leading axes (a trajectory ``(T, n)``).

        Returns
        -------
        SimilarityFit

        Notes
        -----
        Closed form after centring: ``c2 = ⟨ξ − ξ̄, p⟩ / ‖ξ − ξ̄‖²``,
        ``c1 = p̄ − c2·ξ̄``; O(n) per configuration, vectorised over the stack.
        """
        p = np.asarray(positions)
        if p.ndim == 2 and p.shape[-1] == 2 and p.shape[0] == self.n and not np.iscomplexobj(p):
            p = as_complex_vector(p, "positions")
        p = np.asarray(p, dtype=complex)
        if p.shape[-1] != self.n:
            raise InputError(
                f"positions: expected {self.n} agents in the last axis, got shape {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise InputError("positions contain non-finite values")
        mean_xi = self.points.mean()
        xc = self.points - mean_xi
        mean_p = p.mean(axis=-1)
        c2 = (p @ np.conj(xc)) / np.vdot(xc, xc).real
        c1 = mean_p - c2 * mean_xi
        resid = np.linalg.norm(p - c1[..., None] - c2[..., None] * self.points, axis=-1)
        if p.ndim == 1:
            return SimilarityFit(complex(c1), complex(c2), float(resid))
        return SimilarityFit(c1, c2, resid)

    def to_pairs(self) -> list[list[float]]:
        """The points as ``[x, y]`` pairs (JSON-safe)."""
        return [[float(z.real), float(z.imag)] for z in self.points]

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {"n": self.n, "points": self.to_pairs()}


#: Smallest extent of a shape: below it squared distances underflow.
SMALLEST_EXTENT = 1e-100


def _check_distinct(pts: np.ndarray) -> None:
    """Reject coinciding points (relative tolerance 1e-12 of the shape's extent)."""
    extent = float(np.max(np.abs(pts - pts.mean())))
    if 0 < extent < SMALLEST_EXTENT or extent > LARGEST_LENGTH:
        raise InvalidFormationError(
            f"the shape spans {extent:.3g} (its largest distance from its centre): outside "
            f"{SMALLEST_EXTENT:g} to {LARGEST_LENGTH:g}, where weights and residuals "
            "underflow or overflow; a shape is scale-free, so rescale it (e.g. to metres)"
        )
    tol = 1e-12 * max(extent, np.finfo(float).tiny)
    n = pts.shape[0]
    if n <= 256:
        d = np.abs(pts[:, None] - pts[None, :])
        d[np.diag_indices(n)] = np.inf
        i, j = np.unravel_index(np.argmin(d), d.shape)
        close = d[i, j] <= tol
    else:
        from scipy.spatial import cKDTree

        pairs = cKDTree(np.column_stack([pts.real, pts.imag])).query_pairs(
            tol, output_type="ndarray"
        )
        close = pairs.shape[0] > 0
        if close:
            i, j = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))[0]]
    if close:
        i, j = sorted((int(i), int(j)))
        raise InvalidFormationError(
            f"formation points {i} and {j} coincide (both at {pts[i]:.6g}); every agent "
            f"needs its own place in the shape"
        )


def as_formation(formation) -> Formation:
    """A :class:`Formation` from a Formation or anything its constructor accepts."""
    return formation if isinstance(formation, Formation) else Formation(formation)
