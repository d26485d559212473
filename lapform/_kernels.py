"""Compiled graph kernels (numba): CSR construction, dominator trees, subtree sizes.

These loops cannot be vectorised with numpy (a depth-first search and the
Lengauer-Tarjan semidominator pass are inherently sequential), so they are compiled
once with numba and cached on disk (see :mod:`lapform._numba`).
"""

from __future__ import annotations

import numpy as np

from ._numba import cached_jit

__all__: list[str] = []

IDX = np.int32

_jit = cached_jit("the graph kernels")


@_jit
def csr_core(n, keys, values, with_ids):  # pragma: no cover - compiled
    """Counting sort of edges by ``keys``: ``(indptr, neighbours, edge_ids)`` in O(n + m).

    ``edge_ids`` (the edge behind every CSR slot) is filled only when ``with_ids``.
    """
    m = keys.shape[0]
    indptr = np.zeros(n + 1, np.int64)
    for e in range(m):
        indptr[keys[e] + 1] += 1
    for v in range(n):
        indptr[v + 1] += indptr[v]
    pos = indptr[:-1].copy()
    neighbours = np.empty(m, IDX)
    edge_ids = np.empty(m if with_ids else 0, np.int64)
    for e in range(m):
        k = keys[e]
        p = pos[k]
        neighbours[p] = values[e]
        if with_ids:
            edge_ids[p] = e
        pos[k] = p + 1
    return indptr, neighbours, edge_ids


def csr(n, keys, values):
    """``(indptr, neighbours)`` of the edges sorted by ``keys``."""
    indptr, neighbours, _ = csr_core(n, keys, values, False)
    return indptr, neighbours


def csr_ids(n, keys, values):
    """``(indptr, neighbours, edge_ids)`` of the edges sorted by ``keys``."""
    return csr_core(n, keys, values, True)


@_jit
def dominators(n, out_ptr, out_idx, in_ptr, in_idx, root):  # pragma: no cover - compiled
    """Immediate dominators from ``root`` (Lengauer-Tarjan semidominators + SNCA).

    Returns ``(idom, preorder, order)``: ``idom[v]`` is v's immediate dominator (-1 for
    the root and for nodes the root does not reach), ``preorder[v]`` its depth-first
    number (-1 when unreached) and ``order`` the reached nodes in depth-first order.
    """
    preorder = np.full(n, -1, IDX)
    vertex = np.empty(n, IDX)
    parent = np.full(n, -1, IDX)
    stack_node = np.empty(n, IDX)
    stack_edge = np.empty(n, np.int64)

    preorder[root] = 0
    vertex[0] = root
    count = 1
    sp = 0
    stack_node[0] = root
    stack_edge[0] = out_ptr[root]
    while sp >= 0:
        v = stack_node[sp]
        e = stack_edge[sp]
        if e < out_ptr[v + 1]:
            stack_edge[sp] = e + 1
            w = out_idx[e]
            if preorder[w] < 0:
                preorder[w] = count
                vertex[count] = w
                parent[w] = v
                count += 1
                sp += 1
                stack_node[sp] = w
                stack_edge[sp] = out_ptr[w]
        else:
            sp -= 1

    semi = preorder.copy()
    label = np.arange(n).astype(IDX)
    ancestor = np.full(n, -1, IDX)
    path = np.empty(n, IDX)
    for i in range(count - 1, 0, -1):
        w = vertex[i]
        for k in range(in_ptr[w], in_ptr[w + 1]):
            v = in_idx[k]
            if preorder[v] < 0:
                continue
            if ancestor[v] == -1:
                u = v
            else:
                top = 0
                x = v
                while ancestor[ancestor[x]] != -1:
                    path[top] = x
                    top += 1
                    x = ancestor[x]
                while top > 0:
                    top -= 1
                    x = path[top]
                    a = ancestor[x]
                    if semi[label[a]] < semi[label[x]]:
                        label[x] = label[a]
                    ancestor[x] = ancestor[a]
                u = label[v]
            if semi[u] < semi[w]:
                semi[w] = semi[u]
        ancestor[w] = parent[w]

    idom = np.full(n, -1, IDX)
    for i in range(1, count):
        w = vertex[i]
        x = parent[w]
        while preorder[x] > semi[w]:
            x = idom[x]
        idom[w] = x
    return idom, preorder, vertex[:count].copy()


@_jit
def subtree_sizes(n, idom, order):  # pragma: no cover - compiled
    """Size of every dominator subtree (reverse depth-first accumulation)."""
    size = np.zeros(n, IDX)
    for k in range(order.shape[0] - 1, -1, -1):
        w = order[k]
        size[w] += 1
        if idom[w] >= 0:
            size[idom[w]] += size[w]
    return size
