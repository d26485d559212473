"""Benchmark lapform's path planner against the tools a user would reach for.

Run from the repository root::

    python analysis/bench_planning.py            # three 1000 x 1000 maps
    python analysis/bench_planning.py --quick    # the same families at 250 x 250
    python analysis/bench_planning.py --seed 7   # other random maps

Maps: N x N cells at 1 m/cell, seeded, in three families, the start near one corner and
the goal near the opposite one, formation radius R = 3 m:

  open       empty ground crossed by 1 to 3 walls (1% of N thick) from alternating sides,
             each leaving a gap of 10% to 25% of N: large open regions where many routes
             tie, and a heuristic that ignores the walls.
  cluttered  random rectangular blocks (sides 2% to 8% of N) covering about 25% of the
             area.
  maze       a perfect maze (randomised depth-first search) on a grid of 20-cell rooms
             with 4-cell walls: corridors 16 cells wide, 10 where the formation fits.

A map whose start and goal are not connected at radius R is redrawn with the next seed.

Contenders, all on the same search graph (8-connected cells of clearance >= R, no corner
cutting, moves of length 1 or sqrt(2) m) where they take one:

  lapform   ``lapform.planning.plan_path(grid_map, start, goal, radius=R)`` after a
            warm-up call on a tiny map (the first call loads numba and the compiled
            kernels, from numba's on-disk cache when present: the cache hits and misses
            are reported). "build" is ``GridMap(occ)`` plus its clearance map (the
            distance transform, computed once per map and cached), "call" the planning
            (search, path extraction, clearance along the path). Rows: the default
            ``method="auto"`` (jump point search here), ``method="astar"`` (A* with exact
            ties), and ``preferred_radius=2R`` (narrow cells cost 2x, where only A*
            applies).
  networkx  ``networkx.astar_path`` on a ``DiGraph`` of the passable cells (flat int nodes,
            the same weighted edges, built with one vectorised edge list) with the octile
            heuristic as a Python function. "build" is the graph construction (clearance
            map, edge arrays, ``add_edges_from``); it is not part of the ratio. The graph
            carries the preferred-radius weights too, for the A* row with the preference.
  skimage   ``skimage.graph.route_through_array(costs, start, goal, fully_connected=True,
            geometric=True)`` (a minimum-cost path on cell costs: 1 on passable cells,
            inf elsewhere), when scikit-image is installed. Its diagonal moves may squeeze
            between two blocked cells (corner cutting), so its route can be shorter than
            the optimum on lapform's graph; "cost" is its route's length and "valid" says
            whether every move is one lapform allows.

Measured and left out: bidirectional A* with the same exact ties (1.8x to 2.6x slower
than one-way A* on these maps: both frontiers grow before they meet), and igraph as a
baseline (its Dijkstra took 7.4 s after a 37 s graph build on the open map, and its A*
with the octile heuristic as a Python callback crashed, igraph 1.0.0), which adds nothing
networkx and scikit-image do not show.

Times are wall-clock (time.perf_counter), best of 5 for lapform, best of 3 for anything
else under a second, one run otherwise. "ratio" is contender time / the lapform time of
the same costs ("auto" for the uniform rows, the preferred-radius row for networkx with
the preference). "same cost" compares path costs with lapform's to 1e-9.

Targets, on every family: lapform ``plan_path`` at least 10x faster than networkx
``astar_path`` with the same path cost, and at least 2x faster than scikit-image.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from functools import partial

import _common
import numpy as np

REPEAT_BELOW = 1.0  # seconds: repeat only what runs faster than this
TOL = 1e-9
RADIUS = 3.0
PREFERRED = 2 * RADIUS
SQRT2 = math.sqrt(2.0)
TARGET_NX = 10.0
TARGET_SKIMAGE = 2.0


def timed(fn, *, repeats: int = 3):
    """``(best wall time, result of the last run)``; one run only when the first is slow."""
    return _common.timed(fn, repeats=repeats, repeat_below=REPEAT_BELOW)


def fmt_t(t: float | None, approx: bool = False) -> str:
    return _common.fmt_t(t, approx, digits_above_10=1)


def fmt_r(r: float | None, approx: bool = False) -> str:
    return _common.fmt_r(r, approx, digits=1)


table = _common.table


# ----------------------------------------------------------------------------- maps


def _clear_ends(occ: np.ndarray):
    """Free boxes in two opposite corners; the start and goal at their centres."""
    n = occ.shape[0]
    k = int(RADIUS) + 2
    box = 2 * k + 1
    occ[:box, :box] = False
    occ[-box:, -box:] = False
    return occ, (k, k), (n - 1 - k, n - 1 - k)


def open_map(n: int, seed: int):
    """Empty ground with 1 to 3 walls from alternating sides, each with a gap at one end."""
    rng = np.random.default_rng([seed, n, 0])
    occ = np.zeros((n, n), dtype=bool)
    walls = int(rng.integers(1, 4))
    thick = max(2, n // 100)
    for i in range(walls):
        x = (i + 1) * n // (walls + 1) + int(rng.integers(-(n // 20), n // 20 + 1))
        gap = int(n * rng.uniform(0.10, 0.25))
        rows = slice(0, n - gap) if i % 2 == 0 else slice(gap, n)
        occ[rows, x : x + thick] = True
    return _clear_ends(occ)


def cluttered_map(n: int, seed: int):
    """Random blocks covering about 25% of an n x n grid."""
    rng = np.random.default_rng([seed, n])
    occ = np.zeros((n, n), dtype=bool)
    lo, hi = max(2, n // 50), max(3, n // 12)
    target = 0.25 * n * n
    while occ.sum() < target:
        h, w = rng.integers(lo, hi + 1, size=2)
        r, c = rng.integers(0, n - h + 1), rng.integers(0, n - w + 1)
        occ[r : r + h, c : c + w] = True
    return _clear_ends(occ)


def maze_map(n: int, seed: int, pitch: int = 20, wall: int = 4):
    """A perfect maze of ``pitch``-cell rooms with ``wall``-cell walls (depth-first)."""
    rng = np.random.default_rng([seed, n, 2])
    m = n // pitch
    occ = np.ones((n, n), dtype=bool)

    def carve(i0, j0, i1, j1):  # the rooms (i0, j0) and (i1, j1) and the wall between
        occ[
            min(i0, i1) * pitch + wall : (max(i0, i1) + 1) * pitch,
            min(j0, j1) * pitch + wall : (max(j0, j1) + 1) * pitch,
        ] = False

    seen = np.zeros((m, m), dtype=bool)
    seen[0, 0] = True
    carve(0, 0, 0, 0)
    stack = [(0, 0)]
    while stack:
        i, j = stack[-1]
        nxt = [
            (i + di, j + dj)
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= i + di < m and 0 <= j + dj < m and not seen[i + di, j + dj]
        ]
        if not nxt:
            stack.pop()
            continue
        a, b = nxt[int(rng.integers(len(nxt)))]
        seen[a, b] = True
        carve(i, j, a, b)
        stack.append((a, b))
    first = wall + (pitch - wall) // 2  # the centre of a room
    last = (m - 1) * pitch + first
    return occ, (first, first), (last, last)


FAMILIES = {"open": open_map, "cluttered": cluttered_map, "maze": maze_map}


def connected_map(family: str, n: int, seed: int):
    """The first map from seed, seed + 1, ... whose start and goal are connected at RADIUS."""
    from scipy import ndimage

    from lapform.planning import GridMap

    for s in range(seed, seed + 50):
        occ, start, goal = FAMILIES[family](n, s)
        ok = GridMap(occ).clearance() >= RADIUS
        labels, _ = ndimage.label(ok)
        if labels[start] and labels[start] == labels[goal]:
            return occ, start, goal, s
    raise RuntimeError(f"no connected {n}x{n} {family} map in 50 seeds")


# ------------------------------------------------------------------------ contenders


def passable_and_edges(occ: np.ndarray):
    """The search graph as arrays: flat (u, v), move length, and the preferred-radius weight."""
    from lapform.planning import GridMap

    clear = GridMap(occ).clearance()
    ok = ~occ & (clear >= RADIUS)
    mult = np.where(clear < PREFERRED, 2.0, 1.0)
    rows, cols = occ.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    us, vs, lens, pref = [], [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            # source cells whose target (r + dr, c + dc) is on the grid
            rs = slice(max(0, -dr), rows - max(0, dr))
            cs = slice(max(0, -dc), cols - max(0, dc))
            rt = slice(max(0, dr), rows - max(0, -dr))
            ct = slice(max(0, dc), cols - max(0, -dc))
            allowed = ok[rs, cs] & ok[rt, ct]
            if dr and dc:  # no corner cutting: both axial cells beside the step
                allowed &= ok[rt, cs] & ok[rs, ct]
            length = SQRT2 if dr and dc else 1.0
            us.append(idx[rs, cs][allowed])
            vs.append(idx[rt, ct][allowed])
            lens.append(np.full(int(allowed.sum()), length))
            pref.append(length * mult[rt, ct][allowed])  # a move pays for the cell entered
    return ok, np.concatenate(us), np.concatenate(vs), np.concatenate(lens), np.concatenate(pref)


def nx_build(occ: np.ndarray):
    import networkx as nx

    _, u, v, w, p = passable_and_edges(occ)
    g = nx.DiGraph()
    g.add_edges_from(
        (a, b, {"weight": x, "preferred": y})
        for a, b, x, y in zip(u.tolist(), v.tolist(), w.tolist(), p.tolist(), strict=True)
    )
    return g


def nx_run(g, start: int, goal: int, cols: int, weight: str = "weight"):
    import networkx as nx

    def octile(a: int, b: int) -> float:
        ar, ac = divmod(a, cols)
        br, bc = divmod(b, cols)
        dr, dc = abs(ar - br), abs(ac - bc)
        lo = min(dr, dc)
        return (max(dr, dc) - lo) + SQRT2 * lo

    nodes = nx.astar_path(g, start, goal, heuristic=octile, weight=weight)
    return nodes, nx.path_weight(g, nodes, weight)


def map_with_clearance(occ: np.ndarray):
    """A new GridMap with its clearance computed (the planner's one-off preprocessing)."""
    from lapform.planning import GridMap

    gm = GridMap(occ)
    gm.clearance()
    return gm


def our_cost(cells: np.ndarray, ok: np.ndarray) -> tuple[float, bool]:
    """Length of a cell sequence, and whether every move is one lapform allows."""
    steps = np.diff(cells, axis=0)
    diag = (steps[:, 0] != 0) & (steps[:, 1] != 0)
    cost = float(np.where(diag, SQRT2, 1.0).sum())
    valid = bool(np.all(np.abs(steps) <= 1) and ok[cells[:, 0], cells[:, 1]].all())
    a, b = cells[:-1][diag], cells[1:][diag]
    valid = valid and bool(ok[a[:, 0], b[:, 1]].all() and ok[b[:, 0], a[:, 1]].all())
    return cost, valid


def warm_up():
    """Import lapform and plan on a tiny map with every kernel; time both and count compiles."""
    t0 = time.perf_counter()
    from lapform.planning import GridMap, plan_path

    t_import = time.perf_counter() - t0
    tiny = GridMap(np.zeros((8, 8), bool))
    t0 = time.perf_counter()
    plan_path(tiny, 1 + 1j, 6 + 6j, radius=1.0)
    plan_path(tiny, 1 + 1j, 6 + 6j, radius=1.0, method="astar")
    t_first = time.perf_counter() - t0
    from lapform import _astar

    kernels = (_astar.grid_classes, _astar.jps, _astar.astar)
    hits = sum(len(k.stats.cache_hits) for k in kernels)
    misses = sum(len(k.stats.cache_misses) for k in kernels)
    return t_import, t_first, hits, misses


# ---------------------------------------------------------------------------- driver


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="250x250 maps instead of 1000x1000")
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    n = 250 if args.quick else 1000

    import networkx as nx
    import numba
    import scipy

    try:
        import skimage
        from skimage.graph import route_through_array
    except ImportError:
        skimage = route_through_array = None

    print(
        f"python {platform.python_version()}, numpy {np.__version__}, scipy "
        f"{scipy.__version__}, numba {numba.__version__}, networkx {nx.__version__}, "
        f"scikit-image {skimage.__version__ if skimage else 'not installed'}; "
        f"{os.cpu_count()} cpus; seed {args.seed}; {n}x{n} cells, radius {RADIUS:g} m at "
        f"1 m/cell"
    )
    t_import, t_first, hits, misses = warm_up()
    print(
        f"lapform import {t_import:.3f} s; first plan_path calls (numba and the kernels) "
        f"{t_first:.3f} s: {hits} kernels loaded from numba's cache, {misses} compiled\n"
    )
    from lapform.planning import plan_path

    rows = []
    verdict = []
    for family in FAMILIES:
        occ, s, g, seed_used = connected_map(family, n, args.seed)
        start, goal = complex(s[1], s[0]), complex(g[1], g[0])
        label = family + ("" if seed_used == args.seed else f" (seed {seed_used})")
        t_map, gm = timed(partial(map_with_clearance, occ))
        lap = {}
        for name, kw in (
            ("auto", {}),
            ("astar", {"method": "astar"}),
            ("preferred", {"preferred_radius": PREFERRED}),
        ):
            lap[name] = timed(partial(plan_path, gm, start, goal, radius=RADIUS, **kw), repeats=5)
        t_auto, path = lap["auto"]
        for name, title in (
            ("auto", f"lapform plan_path ({path.method})"),
            ("astar", "lapform method='astar'"),
            ("preferred", f"lapform preferred {PREFERRED:g} m (astar)"),
        ):
            t, p = lap[name]
            rows.append(
                [
                    label if name == "auto" else "",
                    title,
                    fmt_t(t_map) if name == "auto" else "",
                    fmt_t(t),
                    "1.0" if name == "auto" else fmt_r(t / t_auto),
                    f"{p.cost:.6f}",
                    str(p.expanded),
                    "yes" if abs(p.cost - path.cost) <= TOL else "n/a",
                    "yes",
                ]
            )

        ok = passable_and_edges(occ)[0]
        t_build, graph = timed(partial(nx_build, occ), repeats=1)
        s_flat, g_flat = s[0] * n + s[1], g[0] * n + g[1]
        t_nx, (_, nx_cost) = timed(partial(nx_run, graph, s_flat, g_flat, n))
        t_nxp, (_, nxp_cost) = timed(partial(nx_run, graph, s_flat, g_flat, n, "preferred"))
        del graph
        same = abs(nx_cost - path.cost) <= TOL
        t_pref, ppath = lap["preferred"]
        same_pref = abs(nxp_cost - ppath.cost) <= TOL
        rows.append(
            [
                "",
                "networkx astar_path",
                fmt_t(t_build),
                fmt_t(t_nx),
                fmt_r(t_nx / t_auto),
                f"{nx_cost:.6f}",
                "-",
                "yes" if same else "NO",
                "yes",
            ]
        )
        rows.append(
            [
                "",
                f"networkx preferred {PREFERRED:g} m",
                "(same)",
                fmt_t(t_nxp),
                fmt_r(t_nxp / t_pref),
                f"{nxp_cost:.6f}",
                "-",
                "yes" if same_pref else "NO",
                "yes",
            ]
        )
        sk_ratio = None
        if route_through_array is not None:
            costs = np.where(ok, 1.0, np.inf)
            t_sk, (sk_path, _) = timed(
                partial(route_through_array, costs, s, g, fully_connected=True, geometric=True)
            )
            sk_cost, valid = our_cost(np.array(sk_path), ok)
            sk_ratio = t_sk / t_auto
            rows.append(
                [
                    "",
                    "skimage route_through_array",
                    "-",
                    fmt_t(t_sk),
                    fmt_r(sk_ratio),
                    f"{sk_cost:.6f}",
                    "-",
                    "yes" if abs(sk_cost - path.cost) <= TOL else "no",
                    "yes" if valid else "NO (cuts corners)",
                ]
            )
        verdict.append((family, t_nx / t_auto, same and same_pref, sk_ratio))

    print(
        table(
            [
                "map",
                "contender",
                "build s",
                "call s",
                "ratio",
                "cost (m)",
                "expanded",
                "same cost",
                "valid",
            ],
            rows,
            left=(0, 1),
        )
    )
    print()
    met = True
    for family, nx_ratio, same, sk_ratio in verdict:
        ok_nx = nx_ratio >= TARGET_NX and same
        ok_sk = sk_ratio is None or sk_ratio >= TARGET_SKIMAGE
        met = met and ok_nx and ok_sk
        sk_txt = "not installed" if sk_ratio is None else f"{fmt_r(sk_ratio)}x"
        print(
            f"target {family}: >= {TARGET_NX:g}x networkx with the same cost -> "
            f"{fmt_r(nx_ratio)}x, {'same cost' if same else 'DIFFERENT cost'}; >= "
            f"{TARGET_SKIMAGE:g}x scikit-image -> {sk_txt}: "
            f"{'met' if ok_nx and ok_sk else 'NOT met'}"
        )
    print(
        "(ratios compare the searches; networkx's graph build comes on top, and "
        "scikit-image's route may cut corners)"
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
