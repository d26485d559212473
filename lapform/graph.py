"""Sensing graphs and the two-rooted condition (:ref:`concepts-two-rooted`).

An edge ``(j, i)`` means agent ``i`` receives information from agent ``j``. A node ``v``
is 2-reachable from the root pair ``U = {r1, r2}`` when, after deleting any one node
other than ``v``, some path from ``U`` to ``v`` remains; the graph is two-rooted when
every follower is 2-reachable. Joining a super-source ``s`` to both roots turns this into
a dominator question: ``v`` is 2-reachable exactly when its immediate dominator from
``s`` is ``s`` itself, and otherwise its immediate dominator is the single node whose
loss cuts it off.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from ._validation import _given, as_int, as_leaders
from .exceptions import InputError, InvalidGraphError, NotTwoRootedError

__all__ = [
    "EdgeList",
    "TwoRootedResult",
    "Witness",
    "as_edge_list",
    "check_two_rooted",
    "find_roots",
    "random_swarm",
    "random_two_rooted",
]


@dataclass(frozen=True, eq=False)
class EdgeList:
    """A directed graph on nodes ``0..n-1`` stored as two integer arrays.

    Edge ``k`` is ``(sources[k], targets[k])``: ``targets[k]`` receives from
    ``sources[k]``.
    """

    n: int
    sources: np.ndarray = field(repr=False)
    targets: np.ndarray = field(repr=False)

    @property
    def m(self) -> int:
        """Number of edges."""
        return int(self.sources.shape[0])

    def in_degree(self) -> np.ndarray:
        """Number of in-neighbours of every node."""
        return np.bincount(self.targets, minlength=self.n)

    def out_degree(self) -> np.ndarray:
        """Number of out-neighbours of every node."""
        return np.bincount(self.sources, minlength=self.n)

    def in_neighbours(self, i: int) -> list[int]:
        """The agents ``i`` receives from, in increasing order."""
        return sorted(int(j) for j in self.sources[self.targets == i])

    def pairs(self) -> list[tuple[int, int]]:
        """The edges as a list of ``(source, target)`` tuples."""
        return list(zip(self.sources.tolist(), self.targets.tolist(), strict=True))

    def to_networkx(self):
        """The graph as a :class:`networkx.DiGraph` with nodes ``0..n-1``."""
        import networkx as nx

        g = nx.DiGraph()
        g.add_nodes_from(range(self.n))
        g.add_edges_from(self.pairs())
        return g

    def adjacency(self) -> sp.csr_array:
        """Sparse 0/1 adjacency with ``A[j, i] = 1`` for every edge ``(j, i)``."""
        data = np.ones(self.m, dtype=np.int8)
        a = sp.csr_array((data, (self.sources, self.targets)), shape=(self.n, self.n))
        a.data[:] = 1
        return a

    def duplicate_edge(self) -> tuple[int, int] | None:
        """The first edge listed twice, or ``None``."""
        if self.m < 2:
            return None
        key = self.sources * np.int64(self.n) + self.targets
        order = np.argsort(key, kind="stable")
        dup = np.flatnonzero(key[order][1:] == key[order][:-1])
        if dup.size == 0:
            return None
        k = int(order[dup[0] + 1])
        return int(self.sources[k]), int(self.targets[k])

    def to_dict(self) -> dict:
        """JSON-safe form: ``{"n": n, "edges": [[j, i], ...]}``."""
        return {"n": self.n, "edges": [list(e) for e in self.pairs()]}


def _integer_array(arr: np.ndarray) -> np.ndarray:
    if np.issubdtype(arr.dtype, np.integer):
        return arr.astype(np.int64, copy=False)
    if np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)):
        rounded = np.rint(arr)
        if np.array_equal(rounded, arr):
            return rounded.astype(np.int64)
    raise InvalidGraphError(
        f"edges must be integer agent indices, got dtype {arr.dtype}; give pairs "
        f"(source, target) of ints"
    )


def _from_matrix(mat) -> tuple[int, np.ndarray, np.ndarray]:
    """Edges of a Laplacian-like matrix: ``M[i, j] != 0`` (i != j) is edge (j, i)."""
    if sp.issparse(mat):
        coo = sp.coo_array(mat)
        keep = (coo.row != coo.col) & (coo.data != 0)
        n = coo.shape[0]
        return n, coo.col[keep].astype(np.int64), coo.row[keep].astype(np.int64)
    arr = np.asarray(mat)
    if not np.all(np.isfinite(arr)):
        raise InvalidGraphError("the matrix has non-finite entries")
    off = arr != 0
    np.fill_diagonal(off, False)
    rows, cols = np.nonzero(off)
    return arr.shape[0], cols.astype(np.int64), rows.astype(np.int64)


def as_edge_list(graph, *, n: int | None = None) -> EdgeList:
    """Read a graph given in any of the forms lapform accepts.

    Parameters
    ----------
    graph : EdgeList, networkx.DiGraph, sequence of (source, target), ndarray or matrix
        - an ``(m, 2)`` integer array or a sequence of pairs ``(j, i)``: i receives from j;
        - a :class:`networkx.DiGraph` whose nodes are the integers ``0..n-1``;
        - a square ``(n, n)`` matrix with ``n >= 3`` (dense or ``scipy.sparse``), read as a
          Laplacian: a nonzero off-diagonal ``M[i, j]`` is the edge ``(j, i)``;
        - any object with an ``edge_list`` attribute (e.g. a ``ComplexLaplacian``).
    n : int, optional
        Number of nodes, for graphs with isolated nodes; by default one more than the
        largest index seen.

    Returns
    -------
    EdgeList

    Raises
    ------
    InvalidGraphError
        Negative or out-of-range indices, self-loops, non-integer entries, an undirected
        networkx graph, or nodes that are not ``0..n-1``.
    InputError
        An ``n`` that is not a non-negative integer.
    """
    if n is not None:
        n = as_int(n, "n", minimum=0)
    if isinstance(graph, EdgeList):
        if n is not None and n != graph.n:
            if n < graph.n:
                raise InvalidGraphError(f"n={n} but the graph has {graph.n} nodes")
            return EdgeList(n, graph.sources, graph.targets)
        return graph
    if hasattr(graph, "edge_list") and isinstance(graph.edge_list, EdgeList):
        return as_edge_list(graph.edge_list, n=n)

    detected_n = None
    try:
        import networkx as nx
    except ImportError:  # pragma: no cover - networkx is a dependency
        nx = None
    if nx is not None and isinstance(graph, nx.Graph):
        if not graph.is_directed():
            raise InvalidGraphError(
                "the graph is undirected; lapform needs directed sensing edges (j, i) "
                "meaning i receives from j. Use graph.to_directed() for two-way sensing."
            )
        nodes = list(graph.nodes)
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in nodes):
            raise InvalidGraphError(
                "networkx graph nodes must be the integers 0..n-1; relabel with "
                "networkx.convert_node_labels_to_integers"
            )
        detected_n = (max(nodes) + 1) if nodes else 0
        if len(nodes) != detected_n:
            missing = sorted(set(range(detected_n)) - {int(v) for v in nodes})
            if any(int(v) < 0 for v in nodes):
                raise InvalidGraphError("networkx graph has a negative node index")
            raise InvalidGraphError(
                f"networkx graph nodes must be 0..{detected_n - 1}; node {missing[0]} is "
                f"missing (add it as an isolated node or relabel)"
            )
        edges = np.array(list(graph.edges), dtype=np.int64).reshape(-1, 2)
        src, dst = edges[:, 0], edges[:, 1]
    elif sp.issparse(graph):
        if graph.shape[0] != graph.shape[1]:
            raise InvalidGraphError(f"a matrix graph must be square, got shape {graph.shape}")
        detected_n, src, dst = _from_matrix(graph)
    else:
        if isinstance(graph, np.ndarray):
            arr = graph
        elif isinstance(graph, (Sequence, Iterable)) and not isinstance(graph, (str, bytes)):
            items = list(graph)
            if len(items) == 0:
                arr = np.zeros((0, 2), dtype=np.int64)
            else:
                try:
                    arr = np.array(items)
                except ValueError:
                    raise InvalidGraphError(
                        "edges must be pairs (source, target); some entries have another length"
                    ) from None
        else:
            raise InvalidGraphError(
                f"cannot read a graph from {type(graph).__name__}; give (source, target) "
                f"pairs, an (m, 2) int array, a networkx.DiGraph or a Laplacian matrix"
            )
        if arr.ndim == 2 and arr.shape[0] == arr.shape[1] and arr.shape[0] >= 3:
            detected_n, src, dst = _from_matrix(arr)
        elif arr.ndim == 2 and arr.shape[1] == 2:
            arr = _integer_array(arr)
            src = np.ascontiguousarray(arr[:, 0])
            dst = np.ascontiguousarray(arr[:, 1])
        elif arr.size == 0:
            src = dst = np.zeros(0, dtype=np.int64)
        else:
            raise InvalidGraphError(
                f"edges must have shape (m, 2) as (source, target) pairs, got shape {arr.shape}"
            )

    if src.size:
        lo = min(int(src.min()), int(dst.min()))
        if lo < 0:
            k = int(np.flatnonzero((src < 0) | (dst < 0))[0])
            raise InvalidGraphError(
                f"edge {k} ({int(src[k])}, {int(dst[k])}) has a negative agent index"
            )
        hi = max(int(src.max()), int(dst.max()))
    else:
        hi = -1
    size = detected_n if detected_n is not None else hi + 1
    if n is not None:
        if hi >= n:
            k = int(np.flatnonzero((src >= n) | (dst >= n))[0])
            raise InvalidGraphError(
                f"edge ({int(src[k])}, {int(dst[k])}) names agent {max(int(src[k]), int(dst[k]))}"
                f", but there are only {n} agents (0..{n - 1})"
            )
        if detected_n is not None and n < detected_n:
            raise InvalidGraphError(f"n={n} but the graph has {detected_n} nodes")
        size = n
    loops = np.flatnonzero(src == dst)
    if loops.size:
        v = int(src[loops[0]])
        raise InvalidGraphError(
            f"edge ({v}, {v}) is a self-loop; an agent does not sense itself, remove it"
        )
    return EdgeList(int(size), src.astype(np.int64, copy=False), dst.astype(np.int64, copy=False))


@dataclass(frozen=True)
class Witness:
    """Why a follower is not 2-reachable.

    Attributes
    ----------
    node : int
        A follower that is not 2-reachable from the roots.
    cut : int or None
        The single node whose removal disconnects ``node`` from both roots (its immediate
        dominator from the super-source), or ``None`` when ``node`` cannot be reached from
        the roots at all.
    """

    node: int
    cut: int | None

    def explain(self, roots: tuple[int, int]) -> str:
        """One sentence a user can act on."""
        if self.cut is None:
            return (
                f"agent {self.node} cannot be reached from the leaders {roots[0]} and "
                f"{roots[1]} at all; give it in-neighbours connected to the leaders"
            )
        if self.cut in roots:
            other = roots[1] if self.cut == roots[0] else roots[0]
            return (
                f"agent {self.node} is cut off when leader {self.cut} is lost: every path "
                f"to it starts at {self.cut}; add a path from leader {other} that avoids {self.cut}"
            )
        return (
            f"agent {self.node} is cut off when agent {self.cut} is lost: every path from "
            f"the leaders to it passes through {self.cut}; add an edge into {self.node} (or "
            f"an upstream agent) from a node not behind {self.cut}"
        )

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {"node": self.node, "cut": self.cut}


@dataclass(frozen=True, eq=False)
class TwoRootedResult:
    """The outcome of :func:`check_two_rooted`.

    ``bool(result)`` is ``result.ok``.

    Attributes
    ----------
    ok : bool
        Whether every follower is 2-reachable from ``roots``.
    roots : tuple of int
        The two roots (leaders) checked.
    n : int
        Number of nodes.
    witness : Witness or None
        When not ok, the lowest-numbered follower that fails, with its cut node.
    """

    ok: bool
    roots: tuple[int, int]
    n: int
    witness: Witness | None
    _idom: np.ndarray = field(repr=False)
    _graph: EdgeList = field(repr=False)

    def __bool__(self) -> bool:
        return self.ok

    @cached_property
    def failing(self) -> tuple[int, ...]:
        """Every follower that is not 2-reachable, in increasing order."""
        return tuple(int(v) for v in _failing(self._idom, self.n, self.roots))

    def cut_of(self, v: int) -> int | None:
        """The node whose loss cuts follower ``v`` off, ``None`` if there is none.

        For a 2-reachable follower there is no such node; for an unreachable one there is
        none either (check ``v in result.failing`` to tell them apart).
        """
        d = int(self._idom[v])
        return None if d in (-1, self.n) else d

    def paths(self, v: int) -> tuple[list[int], list[int]]:
        """Two internally vertex-disjoint paths from the roots to follower ``v``.

        The first starts at ``roots[0]``, the second at ``roots[1]``; they share only
        ``v``. This is Menger's certificate that ``v`` is 2-reachable, and can be checked
        edge by edge against the graph.

        Raises
        ------
        NotTwoRootedError
            When ``v`` is not 2-reachable (there are no such paths).
        ValueError
            When ``v`` is a root or not a node.

        Notes
        -----
        Two augmenting-path searches on the node-split graph: O(n + m).
        """
        v = int(v)
        if not 0 <= v < self.n:
            raise InvalidGraphError(f"agent {v} does not exist (agents are 0..{self.n - 1})")
        if v in self.roots:
            raise InvalidGraphError(f"agent {v} is a root; paths are certified for followers")
        if int(self._idom[v]) != self.n:
            w = Witness(v, self.cut_of(v))
            raise NotTwoRootedError(w.explain(self.roots), result=self)
        return _disjoint_paths(self._graph, self.roots, v)

    def summary(self) -> str:
        """A short human-readable verdict."""
        r1, r2 = self.roots
        if self.ok:
            return (
                f"two-rooted: yes, from leaders {r1} and {r2} "
                f"({self.n - 2} followers, each with two disjoint paths from the leaders)"
            )
        more = len(self.failing) - 1
        extra = f" ({more} more follower{'s' if more != 1 else ''} fail too)" if more else ""
        return (
            f"two-rooted: NO from leaders {r1} and {r2}: {self.witness.explain(self.roots)}{extra}"
        )

    def to_dict(self) -> dict:
        """JSON-safe form (the failing followers and their cut nodes included)."""
        return {
            "ok": self.ok,
            "roots": list(self.roots),
            "n": self.n,
            "witness": None if self.witness is None else self.witness.to_dict(),
            "failing": [{"node": v, "cut": self.cut_of(v)} for v in self.failing],
        }


def _failing(idom: np.ndarray, n: int, roots: tuple[int, int]) -> np.ndarray:
    bad = idom[:n] != n
    bad[list(roots)] = False
    return np.flatnonzero(bad)


def _super_source_edges(g: EdgeList, roots: tuple[int, int]):
    from ._kernels import IDX

    s = g.n
    src = np.concatenate([g.sources.astype(IDX), np.array([s, s], dtype=IDX)])
    dst = np.concatenate([g.targets.astype(IDX), np.array(roots, dtype=IDX)])
    return src, dst


def _idom_from_roots(g: EdgeList, roots: tuple[int, int]) -> np.ndarray:
    from . import _kernels

    src, dst = _super_source_edges(g, roots)
    out_ptr, out_idx = _kernels.csr(g.n + 1, src, dst)
    in_ptr, in_idx = _kernels.csr(g.n + 1, dst, src)
    idom, _, _ = _kernels.dominators(g.n + 1, out_ptr, out_idx, in_ptr, in_idx, g.n)
    return idom


def _result(g: EdgeList, roots: tuple[int, int], idom: np.ndarray) -> TwoRootedResult:
    bad = _failing(idom, g.n, roots)
    witness = None
    if bad.size:
        v = int(bad[0])
        d = int(idom[v])
        witness = Witness(v, None if d == -1 else d)
    return TwoRootedResult(bad.size == 0, roots, g.n, witness, idom, g)


def check_two_rooted(graph, roots=None, *, n: int | None = None) -> TwoRootedResult:
    """Check that every follower is 2-reachable from the two roots.

    Parameters
    ----------
    graph : graph-like
        Any form :func:`as_edge_list` accepts. Edge ``(j, i)``: i receives from j.
    roots : pair of int, optional
        The two leaders. ``None`` searches for a valid pair with :func:`find_roots`
        (preferring nodes with no in-edges); when none exists the result is not ok and
        reports the best pair tried.
    n : int, optional
        Number of nodes, for isolated nodes.

    Returns
    -------
    TwoRootedResult
        ``ok``, ``roots``, a ``witness`` (follower and cut node) when not ok, and
        ``paths(v)`` giving two internally disjoint root paths for any follower.

    Notes
    -----
    A super-source is joined to both roots and the dominator tree is computed with the
    Lengauer-Tarjan semidominator pass and the SNCA rule, compiled with numba:
    O(m log n) time, O(n + m) memory. A follower is 2-reachable exactly when its
    immediate dominator is the super-source.

    Examples
    --------
    >>> from lapform import check_two_rooted
    >>> r = check_two_rooted([(0, 2), (1, 2), (0, 3), (2, 3)], roots=(0, 1))
    >>> bool(r)
    True
    >>> r.paths(3)
    ([0, 3], [1, 2, 3])
    >>> r = check_two_rooted([(0, 2), (1, 2), (2, 3), (2, 4), (3, 4)], roots=(0, 1))
    >>> r.witness
    Witness(node=3, cut=2)
    """
    g = as_edge_list(graph, n=n)
    if g.n < 2:
        raise InvalidGraphError(f"a two-rooted graph needs at least two nodes, got {g.n}")
    if roots is None:
        try:
            roots = find_roots(g)
        except NotTwoRootedError as err:
            if err.result is None:
                raise
            return err.result
        return _result(g, roots, _idom_from_roots(g, roots))
    roots = as_leaders(roots, g.n)
    return _result(g, roots, _idom_from_roots(g, roots))


def find_roots(graph, *, n: int | None = None, max_checks: int = 2000) -> tuple[int, int]:
    """Find two roots from which the graph is two-rooted.

    Parameters
    ----------
    graph : graph-like
        Any form :func:`as_edge_list` accepts.
    n : int, optional
        Number of nodes.
    max_checks : int
        Most candidate pairs to test with the dominator check.

    Returns
    -------
    tuple of int
        A valid root pair, preferring nodes with no in-edges.

    Raises
    ------
    NotTwoRootedError
        When no valid pair exists (with the reason, e.g. three nodes with no in-edges),
        or none was found within ``max_checks`` pairs (the error says how many of how
        many were tried, and carries the result for the best pair in ``.result``).

    Notes
    -----
    Every source component of the condensation must hold a root, which fixes or
    restricts the candidates. For each first root the dominator tree from it alone is
    computed, and second roots are tried in order of how much of that tree they cover.
    """
    from . import _kernels

    g = as_edge_list(graph, n=n)
    if g.n < 2:
        raise InvalidGraphError(f"a two-rooted graph needs at least two nodes, got {g.n}")
    indeg = g.in_degree()
    outdeg = g.out_degree()
    adj = g.adjacency()
    ncomp, labels = csgraph.connected_components(adj, directed=True, connection="strong")
    cross = labels[g.sources] != labels[g.targets]
    has_in = np.zeros(ncomp, dtype=bool)
    has_in[labels[g.targets[cross]]] = True
    source_comps = np.flatnonzero(~has_in)
    if source_comps.size > 2:
        members = [int(np.flatnonzero(labels == c)[0]) for c in source_comps[:3]]
        raise NotTwoRootedError(
            f"no root pair exists: {source_comps.size} groups of agents receive from no one "
            f"outside their group (e.g. agents {members[0]}, {members[1]} and {members[2]}), "
            f"but only two leaders can start the information flow; add edges into all but "
            f"two of these groups"
        )

    def rank(nodes: np.ndarray) -> np.ndarray:
        # in-degree 0 first, then the widest broadcasters
        return nodes[np.lexsort((-outdeg[nodes], indeg[nodes]))]

    if source_comps.size == 2:
        first = rank(np.flatnonzero(labels == source_comps[0]))
        second_pool = np.flatnonzero(labels == source_comps[1])
    else:
        first = rank(np.flatnonzero(labels == source_comps[0]))
        second_pool = np.arange(g.n)

    total = int(first.size * second_pool.size - (source_comps.size == 1) * first.size)
    src32, dst32 = g.sources.astype(_kernels.IDX), g.targets.astype(_kernels.IDX)
    out_ptr, out_idx = _kernels.csr(g.n, src32, dst32)
    in_ptr, in_idx = _kernels.csr(g.n, dst32, src32)
    checks = 0
    best: TwoRootedResult | None = None
    for r1 in first.tolist():
        idom1, _, order1 = _kernels.dominators(g.n, out_ptr, out_idx, in_ptr, in_idx, r1)
        size = _kernels.subtree_sizes(g.n, idom1, order1)
        pool = second_pool[second_pool != r1]
        # nodes r1 cannot reach at all must be covered by r2; then big dominator subtrees
        reach = np.zeros(g.n, dtype=bool)
        reach[order1] = True
        key_cover = np.where(reach[pool], size[pool], g.n + 1)
        pool = pool[np.lexsort((-outdeg[pool], indeg[pool], -key_cover))]
        for r2 in pool.tolist():
            roots = (int(r1), int(r2))
            res = _result(g, roots, _idom_from_roots(g, roots))
            checks += 1
            if res.ok:
                return roots
            if best is None or len(res.failing) < len(best.failing):
                best = res
            if checks >= max_checks:
                raise NotTwoRootedError(
                    f"no valid root pair among the {checks} of {total} candidate pairs tried "
                    f"(max_checks={max_checks}); the best, leaders {best.roots}, fails: "
                    f"{best.witness.explain(best.roots)}. Pass roots= explicitly or raise "
                    f"max_checks",
                    result=best,
                )
    if best is None:
        raise NotTwoRootedError("no root pair exists: the graph has fewer than two nodes")
    raise NotTwoRootedError(
        f"no root pair exists: all {checks} candidate pairs fail; the best, leaders "
        f"{best.roots}, fails: {best.witness.explain(best.roots)}",
        result=best,
    )


def _disjoint_paths(g: EdgeList, roots: tuple[int, int], target: int):
    """Two augmenting paths in the node-split graph (unit node capacities)."""
    from . import _kernels

    src, dst = _super_source_edges(g, roots)
    out_ptr, out_idx, out_eid = _kernels.csr_ids(g.n + 1, src, dst)
    in_ptr, in_idx, in_eid = _kernels.csr_ids(g.n + 1, dst, src)
    s = g.n
    flow = np.zeros(src.shape[0], dtype=bool)  # flow on original (and super-source) edges
    through = np.zeros(g.n + 1, dtype=bool)  # flow through a node's internal edge

    for _ in range(2):
        # state 2*v is v's in-copy, 2*v + 1 its out-copy
        pred = {2 * s + 1: None}
        queue = deque([2 * s + 1])
        goal = 2 * target
        while queue and goal not in pred:
            state = queue.popleft()
            v, out_side = divmod(state, 2)
            if out_side:
                for k in range(out_ptr[v], out_ptr[v + 1]):
                    e = out_eid[k]
                    nxt = 2 * int(out_idx[k])
                    if not flow[e] and nxt not in pred:
                        pred[nxt] = (state, e, True)
                        queue.append(nxt)
                if through[v] and v != s and 2 * v not in pred:
                    pred[2 * v] = (state, -1, False)
                    queue.append(2 * v)
            else:
                if not through[v] and v != target and 2 * v + 1 not in pred:
                    pred[2 * v + 1] = (state, -1, True)
                    queue.append(2 * v + 1)
                for k in range(in_ptr[v], in_ptr[v + 1]):
                    e = in_eid[k]
                    nxt = 2 * int(in_idx[k]) + 1
                    if flow[e] and nxt not in pred:
                        pred[nxt] = (state, e, False)
                        queue.append(nxt)
        if goal not in pred:  # pragma: no cover - excluded by the dominator check
            raise NotTwoRootedError(f"agent {target} has no two disjoint paths from {roots}")
        state = goal
        while pred[state] is not None:
            prev, e, forward = pred[state]
            if e >= 0:
                flow[e] = forward
            else:
                through[state // 2] = forward
            state = prev

    paths = []
    for r in roots:
        path = [r]
        v = r
        while v != target:
            ks = range(out_ptr[v], out_ptr[v + 1])
            v = next(int(out_idx[k]) for k in ks if flow[out_eid[k]])
            path.append(v)
        paths.append(path)
    return paths[0], paths[1]


def random_two_rooted(n: int, *, extra: int = 0, seed=None) -> np.ndarray:
    """A random graph that is two-rooted from the roots 0 and 1, as an (m, 2) edge array.

    Every node i >= 2 receives from two distinct random nodes among 0..i-1, which makes
    the graph two-rooted by induction; ``extra`` further random edges into followers
    (from any node, so many point backwards) close cycles among the followers. Edges are
    unique and sorted; self-loops are never produced.

    Parameters
    ----------
    n : int
        Number of nodes, at least 3.
    extra : int
        Number of extra random edges drawn (duplicates of existing edges are dropped).
    seed : int, numpy.random.Generator or None
        A non-negative integer, or a Generator (which the draw advances); None draws
        from fresh operating-system entropy.

    Examples
    --------
    >>> from lapform import random_two_rooted, check_two_rooted
    >>> edges = random_two_rooted(50, extra=50, seed=1)
    >>> bool(check_two_rooted(edges, (0, 1)))
    True

    Notes
    -----
    Vectorised: O(n + extra) work plus a sort to remove duplicates.
    """
    n = as_int(n, "n")
    if n < 3:
        raise InvalidGraphError(f"a two-rooted graph with followers needs n >= 3, got {n}")
    extra = as_int(extra, "extra", minimum=0)
    rng = _rng(seed)
    i = np.arange(2, n, dtype=np.int64)
    a = np.floor(rng.random(i.size) * i).astype(np.int64)
    b = np.floor(rng.random(i.size) * (i - 1)).astype(np.int64)
    b = b + (b >= a)
    src = [a, b]
    dst = [i, i]
    if extra:
        j = rng.integers(0, n, size=extra)
        t = rng.integers(2, n, size=extra)
        keep = j != t
        src.append(j[keep])
        dst.append(t[keep])
    src, dst = np.concatenate(src), np.concatenate(dst)
    key = np.unique(src * np.int64(n) + dst)
    return np.column_stack([key // n, key % n])


def random_swarm(n: int, *, neighbours: int = 6, seed=None) -> tuple[np.ndarray, np.ndarray]:
    """A swarm-like team: random positions, each robot hearing its nearest neighbours.

    The n robots are uniform in a square of side √n (one per unit area); robots 0 and 1,
    the leaders, are the ones nearest the middles of its left and right sides, and the
    rest are numbered by their distance to the nearer leader. Every follower hears its
    ``neighbours`` nearest robots, and also the two nearest robots with smaller numbers,
    which makes the graph two-rooted by induction (each follower has two in-neighbours
    closer to the leaders). Nearest-neighbour edges run both ways between most pairs,
    so the followers form one strongly connected block of almost the whole team.

    Parameters
    ----------
    n : int
        Number of robots, at least 3.
    neighbours : int
        Nearest robots each follower hears (at least 1, less than n).
    seed : int, numpy.random.Generator or None
        As for :func:`random_two_rooted`.

    Returns
    -------
    edges : (m, 2) ndarray of int
        Unique, sorted (source, target) pairs; no edge into a leader.
    positions : (n,) ndarray of complex
        Where the robots are, to use as the formation ξ.

    Examples
    --------
    >>> from lapform import check_two_rooted, random_swarm
    >>> edges, xi = random_swarm(500, seed=1)
    >>> bool(check_two_rooted(edges, (0, 1)))
    True

    Notes
    -----
    Vectorised over a k-d tree: O(n log n). The two nearer-numbered in-neighbours come
    from each robot's 16 nearest; the few robots without two among them are asked again
    with four times as many, together.
    """
    from scipy.spatial import cKDTree

    n = as_int(n, "n")
    if n < 3:
        raise InvalidGraphError(f"a two-rooted team with followers needs n >= 3, got {n}")
    neighbours = as_int(neighbours, "neighbours", minimum=1)
    if neighbours >= n:
        raise InputError(f"neighbours must be below n = {n}, got {neighbours}")
    rng = _rng(seed)
    side = float(np.sqrt(n))
    z = rng.uniform(0, side, n) + 1j * rng.uniform(0, side, n)
    a = int(np.argmin(np.abs(z - complex(0, side / 2))))
    b = int(np.argmin(np.abs(z - complex(side, side / 2))))
    if a == b:  # only possible for tiny n: the second nearest to the right side
        b = int(np.argsort(np.abs(z - complex(side, side / 2)))[1])
    dist = np.minimum(np.abs(z - z[a]), np.abs(z - z[b]))
    dist[a], dist[b] = -2.0, -1.0
    z = z[np.argsort(dist, kind="stable")]
    pts = np.column_stack([z.real, z.imag])
    tree = cKDTree(pts)
    _, near = tree.query(pts[2:], neighbours + 1)
    near = near[:, 1:]
    follow = np.arange(2, n)
    two = np.empty((n - 2, 2), dtype=np.int64)
    todo = np.arange(n - 2)
    k = min(16, n)
    while todo.size:
        _, cand = tree.query(pts[follow[todo]], k)
        earlier = cand < follow[todo, None]
        ok = earlier.sum(axis=1) >= 2
        first = np.argsort(~earlier[ok], axis=1, kind="stable")[:, :2]
        two[todo[ok]] = np.take_along_axis(cand[ok], first, axis=1)
        todo = todo[~ok]
        k = min(4 * k, n)
    src = np.concatenate([near.ravel(), two.ravel()])
    dst = np.concatenate([np.repeat(follow, neighbours), np.repeat(follow, 2)])
    key = np.unique(src * np.int64(n) + dst)
    return np.column_stack([key // n, key % n]), z


def _rng(seed) -> np.random.Generator:
    """A Generator from a non-negative integer, a Generator or None (checked)."""
    if not (seed is None or isinstance(seed, np.random.Generator)):
        try:
            seed = as_int(seed, "seed", minimum=0)
        except InputError:
            raise InputError(
                f"seed must be a non-negative integer, a numpy.random.Generator or None, "
                f"got {_given(seed)}"
            ) from None
    return np.random.default_rng(seed)


def strong_blocks(mat) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The strongly connected components of a square matrix's sparsity graph.

    Edge i → j for every nonzero ``mat[i, j]``; in the components' order the matrix is
    block triangular, so its spectrum and determinant are its diagonal blocks'.

    Returns
    -------
    singles : ndarray of int
        The indices that are a component of their own (1 × 1 blocks).
    order : ndarray of int
        Every index, grouped by component in scipy's label order.
    blocks : list of ndarray of int
        The components of two or more indices.
    """
    ncomp, labels = csgraph.connected_components(
        sp.csr_array(mat != 0), directed=True, connection="strong"
    )
    sizes = np.bincount(labels, minlength=ncomp)
    order = np.argsort(labels, kind="stable")
    ends = np.cumsum(sizes)
    big = np.flatnonzero(sizes > 1)
    blocks = [order[ends[c] - sizes[c] : ends[c]] for c in big]
    singles = order[np.repeat(sizes == 1, sizes)]
    return singles, order, blocks
