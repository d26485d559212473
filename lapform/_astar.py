"""Compiled A* on an occupancy grid (numba): a binary heap with lazy deletion.

The search loop pops one cell at a time and relaxes its neighbours; that is inherently
sequential, so it is compiled once with numba and cached on disk. Cells are flat indices
``row * width + col``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__: list[str] = []

IDX = np.int32
SQRT2 = np.sqrt(2.0)

HEURISTICS = {"octile": 0, "manhattan": 1, "euclidean": 2}  # as planning._HEURISTICS

# Moves: the 4 axial ones first, then the 4 diagonals (used when connectivity == 8).
MOVE_DR = np.array([0, 0, 1, -1, 1, 1, -1, -1], dtype=IDX)
MOVE_DC = np.array([1, -1, 0, 0, 1, -1, 1, -1], dtype=IDX)
MOVE_LEN = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])


@njit(cache=True)
def heuristic(r, c, gr, gc, code, res):  # pragma: no cover - compiled
    """Lower bound on the cost from cell (r, c) to (gr, gc) in metres."""
    dr = abs(r - gr)
    dc = abs(c - gc)
    if code == 0:
        lo = min(dr, dc)
        return res * ((max(dr, dc) - lo) + SQRT2 * lo)
    if code == 1:
        return res * (dr + dc)
    return res * np.sqrt(dr * dr + dc * dc)


@njit(cache=True)
def _before(fa, ga, fb, gb):  # pragma: no cover - compiled
    # Ties on f go to the larger g (the cell closer to the goal): far fewer expansions
    # on open ground, where many cells share one f value.
    return fa < fb or (fa == fb and ga > gb)


@njit(cache=True)
def astar(
    passable, mult, height, width, start, goal, connectivity, hcode, res
):  # pragma: no cover - compiled
    """A* from flat cell ``start`` to ``goal``.

    ``passable`` (uint8, flat) marks the cells the search may enter; ``mult`` (float64,
    flat) multiplies the length of every move into a cell. A diagonal move needs both
    axial cells beside it passable (no corner cutting). Returns ``(found, cost, path,
    closed, expanded)``: ``path`` holds the flat cells from start to goal (empty when not
    found), ``closed`` (uint8, flat) the expanded cells.

    The open list is a binary heap of ``(f, g, cell)`` entries kept in three parallel
    arrays (keys next to each other, no position index to maintain). An improved cell is
    pushed again rather than moved; the outdated entry is skipped when popped (its g is
    larger than the cell's best). This measured about 30% faster than an indexed heap
    with decrease-key on 1000 x 1000 block maps, and a 4-ary heap was no faster.
    """
    n = height * width
    g = np.full(n, np.inf)
    parent = np.full(n, -1, IDX)
    closed = np.zeros(n, np.uint8)
    cap = 1 << 12
    heap_f = np.empty(cap)
    heap_g = np.empty(cap)
    heap_v = np.empty(cap, IDX)
    gr = goal // width
    gc = goal % width
    nmoves = 8 if connectivity == 8 else 4

    g[start] = 0.0
    heap_f[0] = heuristic(start // width, start % width, gr, gc, hcode, res)
    heap_g[0] = 0.0
    heap_v[0] = start
    size = 1
    expanded = 0
    found = False
    while size > 0:
        u = heap_v[0]
        gu = heap_g[0]
        size -= 1
        if size > 0:  # the last entry goes to the root and sifts down
            f0 = heap_f[size]
            g0 = heap_g[size]
            v0 = heap_v[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size and _before(heap_f[c + 1], heap_g[c + 1], heap_f[c], heap_g[c]):
                    c += 1
                if not _before(heap_f[c], heap_g[c], f0, g0):
                    break
                heap_f[i] = heap_f[c]
                heap_g[i] = heap_g[c]
                heap_v[i] = heap_v[c]
                i = c
            heap_f[i] = f0
            heap_g[i] = g0
            heap_v[i] = v0
        if closed[u] != 0 or gu > g[u]:
            continue  # an outdated entry
        closed[u] = 1
        expanded += 1
        if u == goal:
            found = True
            break
        ur = u // width
        uc = u - ur * width
        for k in range(nmoves):
            vr = ur + MOVE_DR[k]
            vc = uc + MOVE_DC[k]
            if vr < 0 or vr >= height or vc < 0 or vc >= width:
                continue
            v = vr * width + vc
            if passable[v] == 0 or closed[v] != 0:
                continue
            if k >= 4 and (passable[ur * width + vc] == 0 or passable[vr * width + uc] == 0):
                continue
            ng = gu + MOVE_LEN[k] * res * mult[v]
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                nf = ng + heuristic(vr, vc, gr, gc, hcode, res)
                if size == cap:
                    cap *= 2
                    grown_f = np.empty(cap)
                    grown_f[:size] = heap_f[:size]
                    heap_f = grown_f
                    grown_g = np.empty(cap)
                    grown_g[:size] = heap_g[:size]
                    heap_g = grown_g
                    grown_v = np.empty(cap, IDX)
                    grown_v[:size] = heap_v[:size]
                    heap_v = grown_v
                i = size
                size += 1
                while i > 0:
                    p = (i - 1) >> 1
                    if not _before(nf, ng, heap_f[p], heap_g[p]):
                        break
                    heap_f[i] = heap_f[p]
                    heap_g[i] = heap_g[p]
                    heap_v[i] = heap_v[p]
                    i = p
                heap_f[i] = nf
                heap_g[i] = ng
                heap_v[i] = v

    if not found:
        return False, np.inf, np.empty(0, IDX), closed, expanded
    count = 1
    v = goal
    while v != start:
        v = parent[v]
        count += 1
    path = np.empty(count, IDX)
    v = goal
    for k in range(count - 1, -1, -1):
        path[k] = v
        v = parent[v]
    return True, g[goal], path, closed, expanded
