"""Complex weight design (:ref:`concepts-weights`).

Each follower i chooses its own weights w_ij on its in-neighbours by the constrained
least-norm problem

    minimise Σ_j |w_ij|²   subject to   Σ_j w_ij (ξ_j − ξ_i) = 0,   Σ_j w_ij = 1,

so that the complex Laplacian L (L[i, j] = −w_ij, L[i, i] = Σ_j w_ij) has L·1 = 0,
L·ξ = 0 and, checked afterwards, rank n − 2: ker L = S_ξ.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._validation import (
    _given,
    as_bool,
    as_choice,
    as_float,
    as_leaders,
    check_row_sums,
    followers_of,
    sparse_for,
)
from .exceptions import (
    DegenerateDesignError,
    GraphConditionError,
    InfeasibleError,
    InputError,
    LapformWarning,
    NotTwoRootedError,
    NumericalError,
)
from .formation import Formation, as_formation
from .graph import EdgeList, as_edge_list, check_two_rooted
from .solver import INACCURATE, OPTIMAL, SolverStats

__all__ = [
    "DENSE_MAX",
    "ComplexLaplacian",
    "LaplacianCheck",
    "design_weights",
    "laplacian_from_matrix",
    "laplacian_from_weights",
    "velocity_laplacian",
]

#: Largest team whose rank is checked by a dense SVD of L (a sparse LU of L_ff above).
DENSE_MAX = 400

#: Relative tolerance below which a singular value counts as zero in rank checks.
RANK_TOL = 1e-10

#: Relative tolerance on the residuals ``L·1`` and ``L·ξ``.
RESIDUAL_TOL = 1e-9


@dataclass(frozen=True)
class LaplacianCheck:
    """What :meth:`ComplexLaplacian.verify` established.

    Attributes
    ----------
    ok : bool
        All three conditions hold: ``L·1 = 0``, ``L·ξ = 0`` and ``rank L = n − 2``.
    n : int
        Number of agents.
    rank : int
        Rank found (numerical, or exact when ``exact``).
    max_row_sum : float
        ``max |L·1|``.
    max_shape_residual : float
        ``max |L·ξ|``.
    tolerance : float
        Absolute tolerance the residuals were held to (0 when exact).
    rank_method : str
        ``"svd"`` (dense, singular values of L), ``"lu"`` (sparse LU of L_ff with a
        condition estimate) or ``"exact"`` (rational determinant of L_ff).
    sigma_ratio : float or None
        Numerical rank margin: σ_{n−2}/σ_max for ``"svd"``, 1/cond₁(L_ff) for ``"lu"``.
    exact : bool
        Whether the verdict was proven in exact rational arithmetic.
    problems : tuple of str
        What failed, in words (empty when ok).
    details : dict
        Exact-mode extras: the exact shape, the largest deviation of the floating-point
        weights from the exact ones, and what was proven.
    """

    ok: bool
    n: int
    rank: int
    max_row_sum: float
    max_shape_residual: float
    tolerance: float
    rank_method: str
    sigma_ratio: float | None
    exact: bool = False
    problems: tuple[str, ...] = ()
    details: dict = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.ok

    @property
    def required_rank(self) -> int:
        """``n − 2``."""
        return self.n - 2

    def summary(self) -> str:
        """A short human-readable verdict."""
        how = "(proven exactly)" if self.exact else f"(numerically, {self.rank_method})"
        head = "verified" if self.ok else "FAILED"
        lines = [
            f"Laplacian {head} {how}: rank {self.rank} (need {self.required_rank}), "
            f"max|L·1| = {self.max_row_sum:.2e}, max|L·ξ| = {self.max_shape_residual:.2e}"
        ]
        if self.sigma_ratio is not None and not self.exact:
            lines.append(f"  rank margin {self.sigma_ratio:.2e}")
        if self.details.get("note"):
            lines.append(f"  {self.details['note']}")
        lines.extend(f"  - {p}" for p in self.problems)
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {
            "ok": self.ok,
            "n": self.n,
            "rank": self.rank,
            "required_rank": self.required_rank,
            "max_row_sum": self.max_row_sum,
            "max_shape_residual": self.max_shape_residual,
            "tolerance": self.tolerance,
            "rank_method": self.rank_method,
            "sigma_ratio": self.sigma_ratio,
            "exact": self.exact,
            "problems": list(self.problems),
            "details": self.details,
        }


@dataclass(frozen=True, eq=False)
class ComplexLaplacian:
    """A complex Laplacian on a sensing graph, with the shape it is designed for.

    Build one with :func:`design_weights`, :func:`laplacian_from_matrix` or
    :func:`laplacian_from_weights`.

    Attributes
    ----------
    edge_list : EdgeList
        The edges that carry a weight (their targets are followers).
    values : ndarray of complex
        ``values[k]`` is the weight on edge ``k``: ``w_ij`` with ``(j, i) = edge k``.
    leaders : tuple of int
        The two leaders (their rows of L are zero).
    formation : Formation or None
        The shape ξ with ``L·ξ = 0`` (derived from the kernel for a given matrix).
    method : str
        ``"least-norm"``, ``"socp"``, ``"matrix"`` or ``"weights"``.
    stats : SolverStats or None
        Solver report for optimisation-based designs.
    """

    edge_list: EdgeList = field(repr=False)
    values: np.ndarray = field(repr=False)
    leaders: tuple[int, int]
    formation: Formation | None = field(repr=False)
    method: str
    stats: SolverStats | None = field(default=None, repr=False)
    formation_from_kernel: bool = field(default=False, repr=False)

    def __repr__(self) -> str:
        return (
            f"ComplexLaplacian(n={self.n}, edges={self.edge_list.m}, "
            f"leaders={self.leaders}, method={self.method!r})"
        )

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.edge_list.n

    @property
    def followers(self) -> np.ndarray:
        """Follower indices in increasing order."""
        return followers_of(self.n, self.leaders)

    @cached_property
    def _csr(self) -> sp.csr_array:
        g = self.edge_list
        diag = np.zeros(self.n, dtype=complex)
        np.add.at(diag, g.targets, self.values)
        rows = np.concatenate([g.targets, np.arange(self.n)])
        cols = np.concatenate([g.sources, np.arange(self.n)])
        data = np.concatenate([-self.values, diag])
        return sp.csr_array((data, (rows, cols)), shape=(self.n, self.n))

    @property
    def matrix(self) -> sp.csr_array:
        """L itself, as a ``scipy.sparse`` CSR array (:meth:`dense` gives an array)."""
        return self._csr

    def dense(self) -> np.ndarray:
        """L as a dense complex array (whatever the size)."""
        return self._csr.toarray()

    def sparse(self) -> sp.csr_array:
        """L as a ``scipy.sparse`` CSR array (whatever the size)."""
        return self._csr.copy()

    def blocks(self, *, sparse: bool | None = None):
        """``(L_ff, L_fl)``: the follower rows split into follower and leader columns.

        Parameters
        ----------
        sparse : bool, optional
            CSR arrays instead of dense ones. Default: by size, sparse above
            :data:`~lapform.system.DENSE_SYSTEM_MAX` agents.
        """
        sparse = sparse_for(sparse, self.n)
        f = self.followers
        lead = list(self.leaders)
        rows = self._csr[f]
        ff, fl = rows[:, f], rows[:, lead]
        if sparse:
            return sp.csr_array(ff), sp.csr_array(fl)
        return ff.toarray(), fl.toarray()

    @property
    def weights(self) -> dict[tuple[int, int], complex]:
        """``{(j, i): w_ij}`` for every weighted edge."""
        g = self.edge_list
        return {
            (int(j), int(i)): complex(w)
            for j, i, w in zip(g.sources, g.targets, self.values, strict=True)
        }

    def verify(self, *, exact: bool = False, rank_tol: float = RANK_TOL) -> LaplacianCheck:
        """Check ``L·1 = 0``, ``L·ξ = 0`` and ``rank L = n − 2``.

        Parameters
        ----------
        exact : bool
            Prove the three conditions in exact rational arithmetic: ξ and the data are
            read as the decimals they print as, least-norm weights are rebuilt exactly,
            and L_ff is shown nonsingular by an exact determinant.
        rank_tol : float
            Relative singular-value threshold for the numerical rank.

        Returns
        -------
        LaplacianCheck

        Notes
        -----
        Numerically, the rank comes from the singular values of L (O(n³), dense, for
        ``n <= DENSE_MAX``) or from a sparse LU of L_ff with a 1-norm condition
        estimate. With L·1 = L·ξ = 0 and zero leader rows, rank L = n − 2 exactly when
        L_ff is nonsingular.
        """
        if self.formation is None:
            raise InputError("this Laplacian has no formation to verify L·ξ = 0 against")
        if exact:
            return _verify_exact(self)
        return _verify_numeric(self, rank_tol)

    def summary(self) -> str:
        """A table of the weights (first 40 edges) for humans."""
        lines = [
            f"complex Laplacian ({self.method}): {self.n} agents, {self.edge_list.m} weighted "
            f"edges, leaders {self.leaders[0]} and {self.leaders[1]}"
        ]
        g = self.edge_list
        order = np.lexsort((g.sources, g.targets))
        for k in order[:40]:
            w = complex(self.values[k])
            lines.append(
                f"  w[{int(g.targets[k])},{int(g.sources[k])}] = {w.real:+.6f} {w.imag:+.6f}j"
            )
        if g.m > 40:
            lines.append(f"  ... {g.m - 40} more")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form: edges, weights as ``[re, im]``, leaders, shape."""
        g = self.edge_list
        return {
            "n": self.n,
            "leaders": list(self.leaders),
            "method": self.method,
            "edges": [list(e) for e in g.pairs()],
            "weights": [[float(w.real), float(w.imag)] for w in self.values],
            "formation": None if self.formation is None else self.formation.to_pairs(),
            "formation_from_kernel": self.formation_from_kernel,
            "stats": None if self.stats is None else self.stats.to_dict(),
        }


def _follower_edges(g: EdgeList, leaders: tuple[int, int], *, warn: bool) -> EdgeList:
    into_leader = np.isin(g.targets, leaders)
    if np.any(into_leader):
        if warn:
            k = int(np.flatnonzero(into_leader)[0])
            warnings.warn(
                f"{int(into_leader.sum())} edge(s) point into a leader, e.g. "
                f"({int(g.sources[k])}, {int(g.targets[k])}); leaders move on their own, so "
                f"these edges carry no weight and are ignored",
                LapformWarning,
                stacklevel=3,
            )
        keep = ~into_leader
        return EdgeList(g.n, g.sources[keep], g.targets[keep])
    return g


def _require_two_rooted(g: EdgeList, leaders: tuple[int, int]) -> None:
    indeg = g.in_degree()
    f = followers_of(g.n, leaders)
    thin = f[indeg[f] < 2]
    if thin.size:
        v = int(thin[0])
        nb = g.in_neighbours(v)
        have = "no in-neighbours" if not nb else f"only {len(nb)} in-neighbour ({nb[0]})"
        raise NotTwoRootedError(
            f"follower {v} has {have}; a follower needs at least 2 in-neighbours to hold "
            f"its place in the shape (add an edge into {v})"
        )
    result = check_two_rooted(g, leaders)
    if not result:
        raise NotTwoRootedError(
            f"the position graph is not two-rooted: {result.witness.explain(leaders)}",
            result=result,
        )


def _least_norm(xi: np.ndarray, g: EdgeList) -> np.ndarray:
    """Closed-form least-norm weights for every edge at once.

    With offsets a = ξ_j − ξ_i on i's in-edges, the 2×2 Gram system of the two
    constraints gives w_j = (Σ|a|² − conj(a_j)·Σa) / (k·Σ|a|² − |Σa|²).
    """
    a = xi[g.sources] - xi[g.targets]
    n = g.n
    k = np.bincount(g.targets, minlength=n).astype(float)
    s2 = np.bincount(g.targets, weights=np.abs(a) ** 2, minlength=n)
    s = np.bincount(g.targets, weights=a.real, minlength=n) + 1j * np.bincount(
        g.targets, weights=a.imag, minlength=n
    )
    det = k * s2 - np.abs(s) ** 2
    rel = np.divide(det, k * s2, out=np.ones(n), where=k * s2 > 0)
    t = g.targets
    bad = np.flatnonzero((rel < 1e-13) & (k > 0))
    if bad.size:
        v = int(bad[0])
        raise DegenerateDesignError(
            f"follower {v}: its in-neighbours {g.in_neighbours(v)} sit at (numerically) the "
            f"same offset from it in the shape, so Σ w (ξ_j − ξ_i) = 0 with Σ w = 1 has no "
            f"well-conditioned solution; add an in-neighbour elsewhere in the shape"
        )
    return (s2[t] - np.conj(a) * s[t]) / det[t]


def _socp(xi, g, followers, *, bound, sparsity):
    import cvxpy as cp

    m = g.m
    pos = np.full(g.n, -1)
    pos[followers] = np.arange(followers.size)
    rows = pos[g.targets]
    a = xi[g.sources] - xi[g.targets]
    cols = np.arange(m)
    shape_op = sp.csr_array((a, (rows, cols)), shape=(followers.size, m))
    sum_op = sp.csr_array((np.ones(m), (rows, cols)), shape=(followers.size, m))
    w = cp.Variable(m, complex=True)
    # a real stacking keeps cvxpy's canonicalisation vectorised (complex sum_squares is not)
    objective = cp.sum_squares(cp.hstack([cp.real(w), cp.imag(w)]))
    if sparsity:
        objective = objective + sparsity * cp.sum(cp.abs(w))
    cons = [shape_op @ w == 0, sum_op @ w == 1]
    if bound is not None:
        cons.append(cp.abs(w) <= bound)
    prob = cp.Problem(cp.Minimize(objective), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as err:
        raise NumericalError(f"the weight SOCP failed in Clarabel: {err}") from None
    elapsed = time.perf_counter() - t0
    status = prob.status
    iters = getattr(prob.solver_stats, "num_iters", None)
    stats = SolverStats("CLARABEL", status, elapsed, iters)
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        raise InfeasibleError(_diagnose_bound(xi, g, followers, bound))
    if status not in (OPTIMAL, INACCURATE) or w.value is None:
        raise NumericalError(f"the weight SOCP ended with status {status!r}; no design returned")
    if status == INACCURATE:
        warnings.warn(
            "Clarabel reports the weight SOCP solved inaccurately", LapformWarning, stacklevel=3
        )
    values = np.asarray(w.value, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(values))))
    res_shape = float(np.max(np.abs(shape_op @ values))) / (scale * max(np.abs(a).max(), 1e-300))
    res_sum = float(np.max(np.abs(sum_op @ values - 1)))
    over = 0.0 if bound is None else float(np.max(np.abs(values)) - bound)
    if res_shape > 1e-6 or res_sum > 1e-6 or over > 1e-6 * max(bound or 1.0, 1.0):
        raise NumericalError(
            f"the SOCP solution violates its constraints (relative shape residual {res_shape:.1e},"
            f" sum residual {res_sum:.1e}, bound excess {max(over, 0):.1e}); not returned"
        )
    return values, stats


def _diagnose_bound(xi, g, followers, bound) -> str:
    """Name the followers whose own row cannot meet the bound (small SOCP per row)."""
    import cvxpy as cp

    worst = []
    for v in followers.tolist():
        sel = np.flatnonzero(g.targets == v)
        a = xi[g.sources[sel]] - xi[v]
        w = cp.Variable(sel.size, complex=True)
        t = cp.Variable()
        prob = cp.Problem(cp.Minimize(t), [a @ w == 0, cp.sum(w) == 1, cp.abs(w) <= t])
        prob.solve(solver=cp.CLARABEL)
        if prob.value is not None and prob.value > bound:
            worst.append((v, float(prob.value)))
    if not worst:
        return f"the weight SOCP with bound {bound} was reported infeasible"
    v, need = worst[0]
    return (
        f"no weights with |w_ij| <= {bound}: follower {v} needs at least {need:.4g} "
        f"({len(worst)} follower(s) affected); raise the bound to {need:.4g} or more, or "
        f"give {v} in-neighbours spread more evenly around it in the shape"
    )


def design_weights(
    graph,
    formation,
    *,
    leaders=(0, 1),
    method: str = "least-norm",
    bound: float | None = None,
    sparsity: float = 0.0,
    zero_edges=None,
    check: bool = True,
) -> ComplexLaplacian:
    """Design complex weights so that ker L is the set of formations similar to ξ.

    Parameters
    ----------
    graph : graph-like
        The position (sensing) graph in any form :func:`~lapform.graph.as_edge_list`
        accepts. Edges into the leaders are ignored (with a warning).
    formation : Formation or array_like
        The shape ξ, one point per agent.
    leaders : pair of int
        The two co-leaders.
    method : {"least-norm", "socp"}
        ``"least-norm"``: the closed form of the least-norm problem for every follower
        at once. ``"socp"``: the same problem in cvxpy (Clarabel) with the options below.
    bound : float, optional
        ``"socp"`` only: |w_ij| <= bound on every weight.
    sparsity : float
        ``"socp"`` only: weight of an l1 penalty Σ|w_ij| that drives weights to zero.
    zero_edges : sequence of (j, i), optional
        Edges whose weight is forced to zero (removed before the design; the rest must
        still be two-rooted).
    check : bool
        Verify the result (rank n − 2, residuals) and raise if it fails.

    Returns
    -------
    ComplexLaplacian

    Raises
    ------
    NotTwoRootedError
        A follower with fewer than two in-neighbours, or a graph that is not two-rooted
        from ``leaders`` (the witness is named).
    DegenerateDesignError
        The designed L has rank below n − 2 (the agents spanning the null direction are
        named, with what to change).
    InfeasibleError
        ``"socp"`` with a bound no weights can meet (the follower is named).

    Notes
    -----
    The least-norm solution is vectorised over all edges with segment sums
    (``numpy.bincount``): O(n + m). Weights are invariant under ξ → c1 + c2·ξ.

    Examples
    --------
    >>> from lapform import design_weights
    >>> edges = [(0, 2), (1, 2), (0, 3), (2, 3), (1, 3)]
    >>> lap = design_weights(edges, [0, 1, 0.5 + 1j, 1j])
    >>> bool(lap.verify())
    True
    >>> abs(lap.weights[(0, 2)] + lap.weights[(1, 2)] - 1) < 1e-12
    True
    """
    formation = as_formation(formation)
    g = as_edge_list(graph, n=formation.n)
    if g.n != formation.n:
        raise InputError(f"the graph has {g.n} agents but the formation has {formation.n} points")
    leaders = as_leaders(leaders, g.n)
    method = as_choice(method, "method", ("least-norm", "socp"))
    check = as_bool(check, "check")
    sparsity = as_float(sparsity, "sparsity", minimum=0.0)
    if method == "least-norm" and (bound is not None or sparsity):
        raise InputError("bound= and sparsity= need method='socp'")
    if bound is not None:
        bound = as_float(bound, "bound", positive=True)
    dup = g.duplicate_edge()
    if dup is not None:
        raise InputError(f"edge {dup} is listed twice; list each sensing edge once")
    g = _follower_edges(g, leaders, warn=True)
    if zero_edges is not None:
        g = _drop_edges(g, zero_edges)
    _require_two_rooted(g, leaders)

    xi = formation.points
    if method == "least-norm":
        t0 = time.perf_counter()
        values = _least_norm(xi, g)
        stats = SolverStats("closed-form", OPTIMAL, time.perf_counter() - t0, None, 1)
    else:
        values, stats = _socp(xi, g, followers_of(g.n, leaders), bound=bound, sparsity=sparsity)
    lap = ComplexLaplacian(g, values, leaders, formation, method, stats)
    if check:
        _raise_if_degenerate(lap)
    return lap


def _drop_edges(g: EdgeList, zero_edges) -> EdgeList:
    z = as_edge_list(zero_edges, n=g.n)
    key = g.sources * np.int64(g.n) + g.targets
    zkey = z.sources * np.int64(g.n) + z.targets
    missing = ~np.isin(zkey, key)
    if np.any(missing):
        k = int(np.flatnonzero(missing)[0])
        raise InputError(
            f"zero_edges names ({int(z.sources[k])}, {int(z.targets[k])}), which is not a "
            f"weighted edge of the graph"
        )
    keep = ~np.isin(key, zkey)
    return EdgeList(g.n, g.sources[keep], g.targets[keep])


def _raise_if_degenerate(lap: ComplexLaplacian) -> None:
    chk = lap.verify()
    if chk.ok:
        return
    if chk.rank < lap.n - 2:
        if lap.n - 2 <= 2000:
            ff, _ = lap.blocks()
            _, _, vh = scipy.linalg.svd(ff)
            null = np.abs(vh[-1])
            agents = lap.followers[np.argsort(-null)[: min(4, null.size)]]
            where = f"; the null direction lives mostly on followers {sorted(agents.tolist())}"
        else:
            where = ""
            ratio = chk.sigma_ratio
            if ratio is not None and ratio > 0:
                # numerically singular by its condition estimate, not by a zero pivot
                xi = lap.formation.points
                a, b = lap.leaders
                extent = 2 * float(np.max(np.abs(xi - xi.mean())))
                raise DegenerateDesignError(
                    f"ill-conditioned shape/graph pair: L_ff's condition number is about "
                    f"{1 / ratio:.2g} (above 1/rank_tol), so rank L is numerically below "
                    f"n − 2 = {lap.n - 2} and the settled shape would follow the rounding of "
                    f"the weights. Leaders close together for the shape's size do this "
                    f"(here {abs(xi[b] - xi[a]):.3g} apart in a shape {extent:.3g} across): "
                    f"choose two leaders farther apart"
                )
        raise DegenerateDesignError(
            f"degenerate shape/graph pair: rank L = {chk.rank} < n − 2 = {lap.n - 2}, so the "
            f"team could settle in shapes other than ξ{where}. Add an in-edge to one of these "
            f"followers from elsewhere in the shape, or perturb ξ slightly"
        )
    raise NumericalError("the designed Laplacian fails verification:\n" + chk.summary())


def _sparse_lu(ff) -> spla.SuperLU:
    """A sparse LU of L_ff (permuted alike, which changes neither rank nor condition).

    When every strongly connected component of the follower graph is one follower (an
    acyclic graph), L_ff in the components' topological order is triangular and is its
    own LU: it is factorised in that order without pivoting, with no fill-in. Otherwise
    SuperLU with its default column ordering (COLAMD) and partial pivoting.
    """
    from .graph import strong_blocks

    _, order, blocks = strong_blocks(ff)
    if not blocks:
        tri = sp.csc_array(ff[order][:, order])
        for part in (sp.triu(tri, 1), sp.tril(tri, -1)):
            if part.nnz == 0:
                return spla.splu(tri, permc_spec="NATURAL", diag_pivot_thresh=0.0)
    return spla.splu(sp.csc_array(ff))


def _condition_estimate(mat, lu: spla.SuperLU) -> float:
    """cond₁(mat) ≈ ‖mat‖₁·‖mat⁻¹‖₁ by ``onenormest``, the inverse applied through
    ``lu`` (an LU of mat, or of mat permuted alike)."""
    inv = spla.LinearOperator(
        mat.shape, matvec=lu.solve, rmatvec=lambda x: lu.solve(x, "H"), dtype=complex
    )
    return float(spla.onenormest(sp.csc_array(mat)) * spla.onenormest(inv))


def _verify_numeric(lap: ComplexLaplacian, rank_tol: float) -> LaplacianCheck:
    n = lap.n
    xi = lap.formation.points
    mat = lap._csr
    w_scale = float(np.max(np.abs(lap.values))) if lap.values.size else 1.0
    span = float(np.max(np.abs(xi - xi.mean())))
    row_sum = float(np.max(np.abs(mat @ np.ones(n)))) if n else 0.0
    shape_res = float(np.max(np.abs(mat @ xi)))
    tol = RESIDUAL_TOL * max(w_scale, 1.0) * max(span, 1.0) * max(1.0, np.sqrt(n) / 10)
    problems = []
    if row_sum > RESIDUAL_TOL * max(w_scale, 1.0):
        problems.append(f"L·1 = 0 fails: max|L·1| = {row_sum:.3e}")
    if shape_res > tol:
        k = int(np.argmax(np.abs(mat @ xi)))
        problems.append(f"L·ξ = 0 fails at row {k}: |(L·ξ)_{k}| = {shape_res:.3e}")
    details = {}
    if n <= DENSE_MAX:
        sv = scipy.linalg.svdvals(mat.toarray())
        smax = float(sv[0]) if sv.size else 0.0
        rank = int(np.sum(sv > rank_tol * smax)) if smax > 0 else 0
        ratio = float(sv[n - 3] / smax) if n >= 3 and smax > 0 else None
        method = "svd"
    else:
        ff, _ = lap.blocks(sparse=True)
        method = "lu"
        try:
            cond = _condition_estimate(ff, _sparse_lu(ff))
            ratio = 1.0 / cond if np.isfinite(cond) and cond > 0 else 0.0
        except RuntimeError:
            ratio = 0.0
        rank = n - 2 if ratio > rank_tol else n - 3
        if rank < n - 2:
            # ill-conditioned is not singular: prove L_ff nonsingular block by block
            proof = _blockwise_nonsingular(sp.csc_array(ff), rank_tol)
            if proof is not None:
                rank, method = n - 2, "lu + " + proof
                cond = 1.0 / ratio if ratio > 0 else math.inf
                details = {
                    "condition_estimate": cond,
                    "note": (
                        f"L_ff is nonsingular ({proof}) but ill-conditioned (cond₁ ≈ "
                        f"{cond:.2g}): a relative error ε in the weights can move the "
                        f"followers' settled positions by up to about cond·ε of the "
                        f"formation's size"
                    ),
                }
    if rank != n - 2:
        problems.append(
            f"rank L = {rank}, need n − 2 = {n - 2} (kernel larger than the similar formations)"
            if rank < n - 2
            else f"rank L = {rank} > n − 2: ξ is not in the kernel"
        )
    return LaplacianCheck(
        ok=not problems,
        n=n,
        rank=rank,
        max_row_sum=row_sum,
        max_shape_residual=shape_res,
        tolerance=tol,
        rank_method=method,
        sigma_ratio=ratio,
        problems=tuple(problems),
        details=details,
    )


#: Largest strongly connected block of L_ff judged by its dense singular values; larger
#: ones by a sparse LU's condition estimate.
SVD_BLOCK_MAX = 2000

#: Largest strongly connected block of L_ff whose determinant is proven nonzero exactly
#: (rational arithmetic on the real embedding); larger blocks are judged by their
#: singular values.
EXACT_BLOCK = 40


def _blockwise_nonsingular(ff: sp.csc_array, rank_tol: float) -> str | None:
    """A proof that L_ff is nonsingular from its block-triangular structure, or None.

    The strongly connected components of the follower graph order L_ff block
    triangularly, so det L_ff is the product of the blocks' determinants. A 1 × 1 block
    is its diagonal entry (the sum of the follower's weights), exactly nonzero when the
    float is; blocks up to ``EXACT_BLOCK`` get an exact rational determinant; larger
    ones must have σ_min/σ_max above ``rank_tol`` (dense singular values up to
    ``SVD_BLOCK_MAX`` followers, a sparse LU's 1-norm condition estimate above). Cost:
    O(nnz) for the components plus the blocks' own work, so a DAG of 10⁴ followers takes
    milliseconds.
    """
    from .graph import strong_blocks

    k = ff.shape[0]
    singles, _, blocks = strong_blocks(ff)
    ncomp = singles.size + len(blocks)
    if np.any(ff.diagonal()[singles] == 0):
        return None
    exact = numeric = 0
    for idx in blocks:
        block = None if idx.size > SVD_BLOCK_MAX else ff[np.ix_(idx, idx)].toarray()
        if idx.size <= EXACT_BLOCK:
            from . import _exact

            # the floats' exact binary values: a proof about the matrix as computed
            emb = _exact.embed(
                [
                    [(_exact.exact_float(z.real), _exact.exact_float(z.imag)) for z in row]
                    for row in block
                ]
            )
            if emb.det() == 0:
                return None
            exact += 1
        elif idx.size <= SVD_BLOCK_MAX:
            sv = scipy.linalg.svdvals(block)
            if not (sv[-1] > rank_tol * sv[0]):
                return None
            numeric += 1
        else:
            # a dense SVD here would cost O(k³) (minutes at 10⁴): the block's own sparse
            # LU and 1-norm condition estimate instead
            sub = sp.csc_array(ff[idx][:, idx])
            try:
                cond = _condition_estimate(sub, spla.splu(sub))
            except RuntimeError:
                return None
            if not (np.isfinite(cond) and cond > 0 and 1.0 / cond > rank_tol):
                return None
            numeric += 1
    parts = [f"{singles.size} one-follower blocks with nonzero diagonals"]
    if exact:
        parts.append(f"{exact} blocks with an exact nonzero determinant")
    if numeric:
        parts.append(f"{numeric} blocks numerically nonsingular")
    return f"block-triangular over {ncomp} strongly connected blocks of {k} followers: " + (
        ", ".join(parts)
    )


def exact_data(lap: ComplexLaplacian):
    """Exact weights and shape of a Laplacian: ``(w, xi, proven)``.

    Least-norm designs are rebuilt exactly from the rational shape; other Laplacians
    have their weights read as the decimals they print as. Without a given shape, ξ is
    solved exactly from the kernel. ``xi`` is ``None`` when L_ff is exactly singular.
    """
    from . import _exact

    g = lap.edge_list
    proven = []
    if lap.method == "least-norm":
        xi = [_exact.gaussian(z) for z in lap.formation.points]
        w = _exact.least_norm_weights(xi, g.sources, g.targets)
        proven.append("weights rebuilt exactly from the rational shape by the least-norm formula")
        return w, xi, proven
    w = [_exact.gaussian(complex(z)) for z in lap.values]
    proven.append("weights read exactly as the decimals they print as")
    if lap.formation_from_kernel:
        xi = _exact.solve_shape(lap.n, lap.leaders, lap.followers, g.sources, g.targets, w)
        if xi is not None:
            proven.append("ξ solved exactly from L_ff ξ_f = −L_fl ξ_l with ξ_r1 = 0, ξ_r2 = 1")
        return w, xi, proven
    return w, [_exact.gaussian(z) for z in lap.formation.points], proven


def _verify_exact(lap: ComplexLaplacian) -> LaplacianCheck:
    from . import _exact

    g = lap.edge_list
    n = lap.n
    f = lap.followers
    w, xi, proven = exact_data(lap)
    if xi is None:
        return _exact_failure(lap, "L_ff is exactly singular: rank L < n − 2")
    dev = max(
        (abs(_exact.to_complex(q) - complex(v)) for q, v in zip(w, lap.values, strict=True)),
        default=0.0,
    )
    ones = [(_exact.rational(1.0), _exact.ZERO)] * n
    rows_one = _exact.row_residuals(n, g.sources, g.targets, w, ones)
    rows_xi = _exact.row_residuals(n, g.sources, g.targets, w, xi)
    problems = []
    bad1 = [i for i, (re, im) in enumerate(rows_one) if re != 0 or im != 0]
    badx = [i for i, (re, im) in enumerate(rows_xi) if re != 0 or im != 0]
    if bad1:
        problems.append(f"L·1 = 0 fails exactly at row {bad1[0]}")
    else:
        proven.append("L·1 = 0 exactly (diagonal is the exact sum of the row's weights)")
    if badx:
        i = badx[0]
        problems.append(
            f"L·ξ = 0 fails exactly at row {i}: (L·ξ)_{i} = {_exact.to_str(rows_xi[i])}; the "
            f"weights are floating-point approximations, give rational weights or use the "
            f"least-norm design"
        )
    else:
        proven.append("L·ξ = 0 exactly")
    block = _exact.follower_block(n, f, g.sources, g.targets, w)
    det = block.det()
    if det == 0:
        problems.append("L_ff is exactly singular: rank L < n − 2")
        rank = int(block.rank()) // 2 if hasattr(block, "rank") else n - 3
    else:
        rank = n - 2
        proven.append(
            "rank L = n − 2: det of the real embedding of L_ff is nonzero (= |det L_ff|²) and "
            "ξ_r1 ≠ ξ_r2"
        )
    details = {
        "formation": [_exact.to_str(q) for q in xi],
        "max_weight_deviation": dev,
        "proven": proven,
        "det_embedding": str(det),
    }
    return LaplacianCheck(
        ok=not problems,
        n=n,
        rank=rank,
        max_row_sum=0.0 if not bad1 else float("nan"),
        max_shape_residual=0.0
        if not badx
        else max(abs(_exact.to_complex(rows_xi[i])) for i in badx),
        tolerance=0.0,
        rank_method="exact",
        sigma_ratio=None,
        exact=True,
        problems=tuple(problems),
        details=details,
    )


def _exact_failure(lap: ComplexLaplacian, why: str) -> LaplacianCheck:
    return LaplacianCheck(
        ok=False,
        n=lap.n,
        rank=lap.n - 3,
        max_row_sum=float("nan"),
        max_shape_residual=float("nan"),
        tolerance=0.0,
        rank_method="exact",
        sigma_ratio=None,
        exact=True,
        problems=(why,),
    )


def _kernel_shape(lap: ComplexLaplacian) -> Formation:
    """ξ with ξ_r1 = 0, ξ_r2 = 1 solving L_ff ξ_f = −L_fl ξ_l."""
    ff, fl = lap.blocks(sparse=lap.n > DENSE_MAX)
    rhs = -(fl @ np.array([0.0, 1.0]))
    try:
        if sp.issparse(ff):
            xf = spla.spsolve(sp.csc_array(ff), rhs)
        else:
            xf = scipy.linalg.solve(ff, rhs)
    except (scipy.linalg.LinAlgError, RuntimeError):
        raise DegenerateDesignError(
            "L_ff is singular, so ker L is larger than the similar formations of any shape; "
            "the matrix is not a valid formation Laplacian"
        ) from None
    xi = np.zeros(lap.n, dtype=complex)
    xi[lap.leaders[1]] = 1.0
    xi[lap.followers] = xf
    if not np.all(np.isfinite(xi)):
        raise NumericalError("solving L_ff ξ_f = −L_fl ξ_l gave non-finite values")
    return Formation(xi)


def laplacian_from_matrix(matrix, formation=None, *, leaders=(0, 1)) -> ComplexLaplacian:
    """Wrap a given complex Laplacian (e.g. the paper's L1, L2) for verification.

    Parameters
    ----------
    matrix : (n, n) array_like or scipy.sparse matrix
        ``L[i, j] = −w_ij`` off the diagonal, ``L[i, i] = Σ_j w_ij``; leader rows zero.
    formation : Formation or array_like, optional
        The shape L is meant for. By default it is solved from the kernel with
        ``ξ_r1 = 0`` and ``ξ_r2 = 1``.
    leaders : pair of int

    Raises
    ------
    InputError
        Non-square or non-finite matrix, a nonzero leader row, or a diagonal that is not
        the row's weight sum (L·1 ≠ 0).
    DegenerateDesignError
        When no shape is given and L_ff is singular.
    """
    if sp.issparse(matrix):
        mat = sp.csr_array(matrix, dtype=complex)
    else:
        try:
            mat = np.asarray(matrix, dtype=complex)
        except (TypeError, ValueError):
            raise InputError("the Laplacian must be a numeric (complex) matrix") from None
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1]:
        raise InputError(f"the Laplacian must be square, got shape {mat.shape}")
    n = mat.shape[0]
    if n < 3:
        raise InputError(f"a formation Laplacian needs at least 3 agents, got {n}")
    dense_vals = mat.data if sp.issparse(mat) else mat
    if not np.all(np.isfinite(dense_vals)):
        raise InputError("the Laplacian has non-finite entries")
    leaders = as_leaders(leaders, n)
    coo = sp.coo_array(mat)
    off = (coo.row != coo.col) & (coo.data != 0)
    rows, cols, vals = coo.row[off], coo.col[off], coo.data[off]
    diag = np.zeros(n, dtype=complex)
    ondiag = coo.row == coo.col
    np.add.at(diag, coo.row[ondiag], coo.data[ondiag])
    for r in leaders:
        if np.any(rows == r) or diag[r] != 0:
            raise InputError(
                f"row {r} of the Laplacian is nonzero, but {r} is a leader and leaders receive "
                f"nothing; zero the row or choose other leaders"
            )
    check_row_sums(mat, "L")
    weights = -vals
    g = EdgeList(n, cols.astype(np.int64), rows.astype(np.int64))
    lap = ComplexLaplacian(g, weights.astype(complex), leaders, None, "matrix")
    if formation is None:
        shape = _kernel_shape(lap)
        return ComplexLaplacian(g, lap.values, leaders, shape, "matrix", formation_from_kernel=True)
    shape = as_formation(formation)
    if shape.n != n:
        raise InputError(f"the formation has {shape.n} points but the Laplacian is {n}×{n}")
    return ComplexLaplacian(g, lap.values, leaders, shape, "matrix")


def laplacian_from_weights(weights, formation=None, *, n=None, leaders=(0, 1)) -> ComplexLaplacian:
    """A Laplacian from explicit weights ``{(j, i): w_ij}`` or triples ``(j, i, w_ij)``.

    ``n`` defaults to the formation's size (or the largest index + 1). Without a
    formation, ξ is solved from the kernel as in :func:`laplacian_from_matrix`.
    """
    try:
        if isinstance(weights, dict):
            items = [(j, i, w) for (j, i), w in weights.items()]
        else:
            items = list(weights)
        src = np.array([int(t[0]) for t in items], dtype=np.int64)
        dst = np.array([int(t[1]) for t in items], dtype=np.int64)
        vals = np.array([complex(t[2]) for t in items], dtype=complex)
    except (TypeError, ValueError, IndexError):
        raise InputError(
            f"weights must be (j, i, w_ij) triples or a {{(j, i): w_ij}} mapping, got "
            f"{_given(weights)}"
        ) from None
    if n is None and formation is not None:
        n = as_formation(formation).n
    g = as_edge_list(np.column_stack([src, dst]), n=n)
    dup = g.duplicate_edge()
    if dup is not None:
        raise InputError(f"edge {dup} has two weights; give each edge one weight")
    mat = sp.csr_array((-vals, (dst, src)), shape=(g.n, g.n))
    sums = np.zeros(g.n, dtype=complex)
    np.add.at(sums, dst, vals)
    mat = mat + sp.diags_array(sums)
    return laplacian_from_matrix(mat, formation, leaders=leaders)


def velocity_laplacian(
    graph, *, n: int | None = None, leaders=(0, 1), weights=None, sparse: bool | None = None
):
    """The real Laplacian H of the velocity graph (:ref:`concepts-velocity`).

    Parameters
    ----------
    graph : graph-like
        The velocity graph; edges into leaders are ignored.
    n : int, optional
    leaders : pair of int
    weights : array_like or dict, optional
        Positive h_ij, aligned with the edges or as ``{(j, i): h_ij}``; default 1.
    sparse : bool, optional
        Return a ``scipy.sparse`` CSR array instead of a dense one. Default: by size,
        sparse above :data:`~lapform.system.DENSE_SYSTEM_MAX` agents.

    Returns
    -------
    ndarray or scipy.sparse.csr_array

    Raises
    ------
    GraphConditionError
        A follower no leader reaches in the velocity graph (its velocity estimate could
        never learn the leaders' velocity, and H_ff is singular).
    InputError
        Non-positive or non-finite weights.
    """
    g = as_edge_list(graph, n=n)
    sparse = sparse_for(sparse, g.n)
    leaders = as_leaders(leaders, g.n)
    if weights is None:
        h = np.ones(g.m)
    elif isinstance(weights, dict):
        try:
            h = np.array(
                [
                    as_float(weights[(j, i)], f"velocity weight on edge {(j, i)}", finite=False)
                    for j, i in g.pairs()
                ]
            )
        except KeyError as err:
            raise InputError(f"velocity weights: no weight for edge {err.args[0]}") from None
    else:
        try:
            h = np.asarray(weights, dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                f"velocity weights must be positive real numbers, one per edge or as "
                f"{{(j, i): h_ij}}, got {_given(weights)}"
            ) from None
        if h.shape != (g.m,):
            raise InputError(
                f"velocity weights: expected {g.m} values (one per edge), got {h.shape}"
            )
    if not np.all(np.isfinite(h)) or np.any(h <= 0):
        k = int(np.flatnonzero(~(np.isfinite(h) & (h > 0)))[0])
        raise InputError(
            f"velocity weight on edge {g.pairs()[k]} is {h[k]}; velocity weights must be positive"
        )
    keep = ~np.isin(g.targets, leaders)
    src, dst, h = g.sources[keep], g.targets[keep], h[keep]
    reach = _reached_from(EdgeList(g.n, src, dst), leaders)
    lost = np.flatnonzero(~reach)
    if lost.size:
        raise GraphConditionError(
            f"follower {int(lost[0])} is not reached from either leader in the velocity graph, "
            f"so it can never learn the leaders' velocity; add a velocity edge into it"
        )
    mat = sp.csr_array((-h, (dst, src)), shape=(g.n, g.n))
    diag = np.bincount(dst, weights=h, minlength=g.n)
    mat = sp.csr_array(mat + sp.diags_array(diag))
    return mat if sparse else mat.toarray()


def _reached_from(g: EdgeList, leaders) -> np.ndarray:
    from scipy.sparse import csgraph

    adj = g.adjacency()
    reach = np.zeros(g.n, dtype=bool)
    for r in leaders:
        order = csgraph.breadth_first_order(adj, r, directed=True, return_predecessors=False)
        reach[order] = True
    return reach
