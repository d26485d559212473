"""Compiled searches on an occupancy grid (numba): A* and jump point search.

The search loop pops one cell at a time and relaxes its neighbours; that is inherently
sequential, so it is compiled once with numba and cached on disk. The grid is padded with
one ring of blocked cells, so no move needs a bounds check; cells are flat indices
``row * width + col`` of the padded grid (``width = cols + 2``).

Costs are kept exact: a cell's cost from the start is stored as its numbers of moves per
kind (axial and diagonal, into free or into narrow cells), and every cost or priority is
one fixed formula of those counts (:func:`_cost`). Two routes of equal length therefore
get bit-identical priorities, and the tie-break towards the goal (larger cost so far)
really fires; float sums of ``1`` and ``sqrt(2)`` in different orders differ in the last
bits, and then A* expanded open ground in bulk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba import cached_jit

__all__: list[str] = []

IDX = np.int32
SQRT2 = np.sqrt(2.0)

#: Heuristic codes, as ``planning._HEURISTICS``.
HEURISTICS = {"octile": 0, "manhattan": 1, "euclidean": 2}

#: Cell classes in the padded grid: moves into NARROW cells cost ``m`` times their length.
BLOCKED, FREE, NARROW = 0, 1, 2
#: Bits of the per-cell search state.
OPEN, CLOSED, SCANNED = 1, 2, 4

# Moves: the 4 axial ones first, then the 4 diagonals (used when connectivity == 8).
MOVE_DR = np.array([0, 0, 1, -1, 1, 1, -1, -1], dtype=np.int64)
MOVE_DC = np.array([1, -1, 0, 0, 1, -1, 1, -1], dtype=np.int64)

#: Compiled with an on-disk cache (a user cache for a read-only install; uncached, with a
#: warning, when nothing is writable).
_jit = cached_jit("the path planner's compiled search")


# --------------------------------------------------------------------------- helpers


@njit(inline="always")
def _cost(a1, b1, a2, b2, m):  # pragma: no cover - compiled
    """Cost in cells of a1 axial and b1 diagonal moves into free cells, a2 and b2 into narrow."""
    return (a1 + SQRT2 * b1) + m * (a2 + SQRT2 * b2)


@njit(inline="always")
def _heuristic(u, gr, gc, width, hcode):  # pragma: no cover - compiled
    """Lower bound from flat cell u to (gr, gc) as (axial moves, diagonal moves, extra)."""
    r = u // width
    dr = abs(r - gr)
    dc = abs(u - r * width - gc)
    if hcode == 0:
        lo = min(dr, dc)
        return max(dr, dc) - lo, lo, 0.0
    if hcode == 1:
        return dr + dc, 0, 0.0
    return 0, 0, np.sqrt(float(dr * dr + dc * dc))


@njit(inline="always")
def _before(fa, ga, fb, gb):  # pragma: no cover - compiled
    # Ties on f go to the larger g (the cell closer to the goal): on open ground many
    # cells share one f value, and this follows one of them instead of all.
    return fa < fb or (fa == fb and ga > gb)


@njit(inline="always")
def _push(heap_f, heap_g, heap_v, size, f, g, v):  # pragma: no cover - compiled
    if size == heap_f.size:
        grown_f = np.empty(2 * size)
        grown_f[:size] = heap_f
        heap_f = grown_f
        grown_g = np.empty(2 * size)
        grown_g[:size] = heap_g
        heap_g = grown_g
        grown_v = np.empty(2 * size, IDX)
        grown_v[:size] = heap_v
        heap_v = grown_v
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if not _before(f, g, heap_f[p], heap_g[p]):
            break
        heap_f[i] = heap_f[p]
        heap_g[i] = heap_g[p]
        heap_v[i] = heap_v[p]
        i = p
    heap_f[i] = f
    heap_g[i] = g
    heap_v[i] = v
    return heap_f, heap_g, heap_v, size + 1


@njit(inline="always")
def _pop(heap_f, heap_g, heap_v, size):  # pragma: no cover - compiled
    """Remove the root; the last entry goes to the root and sifts down."""
    size -= 1
    if size > 0:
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
    return size


@njit(inline="always")
def _sign(x):  # pragma: no cover - compiled
    return (x > 0) - (x < 0)


@njit(inline="always")
def _trace(parent, start, goal, width):  # pragma: no cover - compiled
    """The cells from start to goal; consecutive parents may be a straight run apart."""
    count = 1
    v = goal
    while v != start:
        p = parent[v]
        vr = v // width
        pr = p // width
        count += max(abs(vr - pr), abs(v - vr * width - (p - pr * width)))
        v = p
    path = np.empty(count, IDX)
    k = count - 1
    v = goal
    path[k] = v
    while v != start:
        p = parent[v]
        vr = v // width
        pr = p // width
        step = _sign(pr - vr) * width + _sign(p - pr * width - (v - vr * width))
        while v != p:
            v += step
            k -= 1
            path[k] = v
    return path


# --------------------------------------------------------------------------- kernels


@_jit
def grid_classes(clear, rows, cols, radius, preferred):  # pragma: no cover - compiled
    """The padded grid of cell classes and the number of NARROW cells.

    ``clear`` (float64, flat ``rows * cols``) is the clearance map; a cell is enterable
    when its clearance is positive (not an obstacle) and at least ``radius``, NARROW when
    it is also below ``preferred``.
    """
    width = cols + 2
    out = np.zeros((rows + 2) * width, np.uint8)
    narrow = 0
    for r in range(rows):
        base = (r + 1) * width + 1
        for c in range(cols):
            x = clear[r * cols + c]
            if x > 0 and x >= radius:
                if x < preferred:
                    out[base + c] = NARROW
                    narrow += 1
                else:
                    out[base + c] = FREE
    return out, narrow


@_jit
def astar(cls, height, width, start, goal, connectivity, hcode, m):  # pragma: no cover
    """A* from flat cell ``start`` to ``goal`` on the padded class grid ``cls``.

    A move costs its length (1 or sqrt(2) cells), times ``m`` into a NARROW cell. A
    diagonal move needs both axial cells beside it enterable (no corner cutting).
    Returns ``(found, counts, path, state, expanded)``: ``counts`` the goal's move counts
    (see :func:`_cost`), ``path`` the flat cells from start to goal (empty when not
    found), ``state`` the per-cell bits (CLOSED: expanded).

    The open list is a binary heap of ``(f, g, cell)`` entries kept in three parallel
    arrays (keys next to each other, no position index to maintain). An improved cell is
    pushed again rather than moved; the outdated entry is skipped when popped (its g is
    larger than the cell's). This measured about 30% faster than an indexed heap with
    decrease-key on 1000 x 1000 block maps, and a 4-ary heap was no faster.
    """
    n = height * width
    counts = np.empty((n, 4), IDX)  # read only where state has OPEN set
    parent = np.empty(n, IDX)
    state = np.zeros(n, np.uint8)
    heap_f = np.empty(1 << 12)
    heap_g = np.empty(1 << 12)
    heap_v = np.empty(1 << 12, IDX)
    gr = goal // width
    gc = goal - gr * width
    nmoves = 8 if connectivity == 8 else 4

    counts[start, :] = 0
    parent[start] = start
    state[start] = OPEN
    p, q, e = _heuristic(start, gr, gc, width, hcode)
    heap_f[0] = _cost(p, q, 0, 0, m) + e
    heap_g[0] = 0.0
    heap_v[0] = start
    size = 1
    expanded = 0
    while size > 0:
        u = heap_v[0]
        gu = heap_g[0]
        size = _pop(heap_f, heap_g, heap_v, size)
        if state[u] & CLOSED:
            continue
        a1 = counts[u, 0]
        b1 = counts[u, 1]
        a2 = counts[u, 2]
        b2 = counts[u, 3]
        if gu > _cost(a1, b1, a2, b2, m):
            continue  # an outdated entry
        state[u] |= CLOSED
        expanded += 1
        if u == goal:
            return True, counts[goal].copy(), _trace(parent, start, goal, width), state, expanded
        for k in range(nmoves):
            dr = MOVE_DR[k]
            dc = MOVE_DC[k]
            v = u + dr * width + dc
            kind = cls[v]
            if kind == BLOCKED or state[v] & CLOSED:
                continue
            x1 = a1
            y1 = b1
            x2 = a2
            y2 = b2
            if k >= 4:
                if cls[u + dc] == BLOCKED or cls[u + dr * width] == BLOCKED:
                    continue
                if kind == FREE:
                    y1 += 1
                else:
                    y2 += 1
            elif kind == FREE:
                x1 += 1
            else:
                x2 += 1
            ng = _cost(x1, y1, x2, y2, m)
            if state[v] & OPEN and ng >= _cost(
                counts[v, 0], counts[v, 1], counts[v, 2], counts[v, 3], m
            ):
                continue
            counts[v, 0] = x1
            counts[v, 1] = y1
            counts[v, 2] = x2
            counts[v, 3] = y2
            parent[v] = u
            state[v] |= OPEN
            p, q, e = _heuristic(v, gr, gc, width, hcode)
            nf = _cost(x1 + p, y1 + q, x2, y2, m) + e
            heap_f, heap_g, heap_v, size = _push(heap_f, heap_g, heap_v, size, nf, ng, v)
    return False, np.zeros(4, IDX), np.empty(0, IDX), state, expanded


@njit(inline="always")
def _jump_straight(cls, state, x, step, side, goal):  # pragma: no cover - compiled
    """Walk from x by ``step`` (axial) to the next jump point: ``(cell or -1, moves)``.

    A cell is a jump point when it is the goal or has a forced neighbour: a cell beside
    it (``side`` across the direction of travel) that is enterable while the cell behind
    that one is blocked. Without corner cutting, such a neighbour cannot be reached from
    the previous cell by one diagonal move, so an optimal route may turn here.
    """
    moves = 0
    while True:
        x += step
        if cls[x] == BLOCKED:
            return -1, moves
        state[x] |= SCANNED
        moves += 1
        if x == goal:
            return x, moves
        if (cls[x + side] != BLOCKED and cls[x + side - step] == BLOCKED) or (
            cls[x - side] != BLOCKED and cls[x - side - step] == BLOCKED
        ):
            return x, moves


@_jit
def jps(cls, height, width, start, goal, hcode):  # pragma: no cover - compiled
    """Jump point search from ``start`` to ``goal``: A* over jump points, uniform costs.

    Same grid, moves and result as :func:`astar` for a grid without NARROW cells (the
    symmetry argument needs every move of one kind to cost the same). Successors follow
    Harabor and Grastien's pruning rules for grids without corner cutting: from a cell
    reached by an axial move, go straight on, and turn only towards a forced neighbour;
    reached diagonally, go on diagonally or along either axial component; diagonal jumps
    stop where an axial scan from them finds a jump point. ``counts`` holds the goal's
    axial and diagonal moves; ``state`` marks the jump points expanded (CLOSED) and every
    cell the jumps walked over (SCANNED).
    """
    n = height * width
    counts = np.empty((n, 2), IDX)  # read only where state has OPEN set
    parent = np.empty(n, IDX)
    state = np.zeros(n, np.uint8)
    heap_f = np.empty(1 << 10)
    heap_g = np.empty(1 << 10)
    heap_v = np.empty(1 << 10, IDX)
    turn_r = np.empty(8, np.int64)
    turn_c = np.empty(8, np.int64)
    gr = goal // width
    gc = goal - gr * width

    counts[start, 0] = 0
    counts[start, 1] = 0
    parent[start] = start
    state[start] = OPEN
    p, q, e = _heuristic(start, gr, gc, width, hcode)
    heap_f[0] = _cost(p, q, 0, 0, 1.0) + e
    heap_g[0] = 0.0
    heap_v[0] = start
    size = 1
    expanded = 0
    while size > 0:
        u = heap_v[0]
        gu = heap_g[0]
        size = _pop(heap_f, heap_g, heap_v, size)
        if state[u] & CLOSED:
            continue
        a = counts[u, 0]
        b = counts[u, 1]
        if gu > _cost(a, b, 0, 0, 1.0):
            continue  # an outdated entry
        state[u] |= CLOSED
        expanded += 1
        if u == goal:
            found = np.zeros(4, IDX)
            found[0] = a
            found[1] = b
            return True, found, _trace(parent, start, goal, width), state, expanded

        # the directions to try from u
        nd = 0
        if u == start:
            for k in range(8):
                turn_r[nd] = MOVE_DR[k]
                turn_c[nd] = MOVE_DC[k]
                nd += 1
        else:
            ur = u // width
            pu = parent[u]
            pr = pu // width
            dr = _sign(ur - pr)
            dc = _sign(u - ur * width - (pu - pr * width))
            if dr != 0 and dc != 0:
                turn_r[0], turn_c[0] = dr, 0
                turn_r[1], turn_c[1] = 0, dc
                turn_r[2], turn_c[2] = dr, dc
                nd = 3
            elif dr == 0:
                turn_r[0], turn_c[0] = 0, dc
                nd = 1
                for s in (-1, 1):
                    if cls[u + s * width] != BLOCKED and cls[u + s * width - dc] == BLOCKED:
                        turn_r[nd], turn_c[nd] = s, 0
                        turn_r[nd + 1], turn_c[nd + 1] = s, dc
                        nd += 2
            else:
                turn_r[0], turn_c[0] = dr, 0
                nd = 1
                for s in (-1, 1):
                    if cls[u + s] != BLOCKED and cls[u + s - dr * width] == BLOCKED:
                        turn_r[nd], turn_c[nd] = 0, s
                        turn_r[nd + 1], turn_c[nd + 1] = dr, s
                        nd += 2

        for k in range(nd):
            dr = turn_r[k]
            dc = turn_c[k]
            na = a
            nb = b
            if dr == 0 or dc == 0:
                y, moves = _jump_straight(
                    cls, state, u, dr * width + dc, 1 if dc == 0 else width, goal
                )
                na += moves
            else:
                y = -1
                x = u
                while True:
                    # a diagonal move needs both axial cells beside it
                    if (
                        cls[x + dc] == BLOCKED
                        or cls[x + dr * width] == BLOCKED
                        or cls[x + dr * width + dc] == BLOCKED
                    ):
                        break
                    x += dr * width + dc
                    state[x] |= SCANNED
                    nb += 1
                    if x == goal:
                        y = x
                        break
                    if _jump_straight(cls, state, x, dc, width, goal)[0] >= 0:
                        y = x
                        break
                    if _jump_straight(cls, state, x, dr * width, 1, goal)[0] >= 0:
                        y = x
                        break
            if y < 0 or state[y] & CLOSED:
                continue
            ng = _cost(na, nb, 0, 0, 1.0)
            if state[y] & OPEN and ng >= _cost(counts[y, 0], counts[y, 1], 0, 0, 1.0):
                continue
            counts[y, 0] = na
            counts[y, 1] = nb
            parent[y] = u
            state[y] |= OPEN
            p, q, e = _heuristic(y, gr, gc, width, hcode)
            nf = _cost(na + p, nb + q, 0, 0, 1.0) + e
            heap_f, heap_g, heap_v, size = _push(heap_f, heap_g, heap_v, size, nf, ng, y)
    return False, np.zeros(4, IDX), np.empty(0, IDX), state, expanded
