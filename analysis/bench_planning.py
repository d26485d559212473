"""Benchmark lapform's A* planner against the tools a user would reach for.

Run from the repository root::

    python analysis/bench_planning.py            # 250x250, 500x500, 1000x1000 maps
    python analysis/bench_planning.py --quick    # 100x100 and 250x250 only
    python analysis/bench_planning.py --seed 7   # other random maps

Maps: N x N cells at 1 m/cell with seeded random rectangular blocks (sides 2% to 8% of
N, about 25% of the area), the start near one corner and the goal near the opposite one
(both cleared so the formation fits), formation radius R = 3 m. A map whose start and
goal are not connected at that radius is redrawn with the next seed.

Contenders, all on the same search graph (8-connected cells of clearance >= R, no corner
cutting, moves of length 1 or sqrt(2) m) and, where they take one, the octile heuristic:

  lapform   ``lapform.planning.plan_path(grid_map, start, goal, radius=R)`` after a
            warm-up call on a tiny map (numba's compile or on-disk cache load is reported
            on its own line). "build" is ``GridMap(occ)`` plus its clearance map (the
            distance transform, computed once per map and cached), "call" the planning
            (A*, path extraction, clearance along the path). A second line with
            ``preferred_radius=2R`` shows the narrow-cell penalty's effect (no contender
            runs that variant).
  networkx  ``networkx.astar_path`` on a ``DiGraph`` of the passable cells (flat int nodes,
            the same weighted edges, built with one vectorised edge list) with the octile
            heuristic as a Python function. "build" is the graph construction (clearance
            map, vectorised edge arrays, ``add_weighted_edges_from``), "call" the search.
            When the estimate for a size (from the previous size, per edge for the build
            and per cell lapform expanded for the search) exceeds 60 s, it is not run and
            the estimate is shown with "~".
  skimage   ``skimage.graph.route_through_array(costs, start, goal, geometric=True)``
            (Dijkstra-style minimum-cost path on cell costs: 1 on passable cells, inf
            elsewhere), when scikit-image is installed. Its cost model differs: a move
            costs its length times the mean of the two cells' costs, and diagonal moves
            may cut corners. Its path is re-scored under lapform's metric ("cost" column)
            and checked against lapform's search graph ("valid").

Times are wall-clock (time.perf_counter), best of 3 for anything under a second, one run
otherwise. Ratios are contender time / lapform time. "same cost" compares path costs
with lapform's to 1e-9.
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

REPEAT_BELOW = 1.0  # seconds: repeat (best of 3) only what runs faster than this
TOL = 1e-9
NX_LIMIT = 60.0  # seconds: do not run networkx when the estimate is above this
RADIUS = 3.0
SQRT2 = math.sqrt(2.0)


def timed(fn, *, repeats: int = 3):
    """``(best wall time, result of the last run)``; one run only when the first is slow."""
    return _common.timed(fn, repeats=repeats, repeat_below=REPEAT_BELOW)


def fmt_t(t: float | None, approx: bool = False) -> str:
    return _common.fmt_t(t, approx, digits_above_10=1)


def fmt_r(r: float | None, approx: bool = False) -> str:
    return _common.fmt_r(r, approx, digits=1)


table = _common.table


# ----------------------------------------------------------------------------- maps


def block_map(n: int, seed: int) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    """Random blocks covering about 25% of an n x n grid; clear corners for start and goal."""
    rng = np.random.default_rng([seed, n])
    occ = np.zeros((n, n), dtype=bool)
    lo, hi = max(2, n // 50), max(3, n // 12)
    target = 0.25 * n * n
    while occ.sum() < target:
        h, w = rng.integers(lo, hi + 1, size=2)
        r, c = rng.integers(0, n - h + 1), rng.integers(0, n - w + 1)
        occ[r : r + h, c : c + w] = True
    k = int(RADIUS) + 2
    box = 2 * k + 1
    occ[:box, :box] = False
    occ[-box:, -box:] = False
    return occ, (k, k), (n - 1 - k, n - 1 - k)


def connected_map(n: int, seed: int):
    """The first map from seed, seed + 1, ... whose start and goal are connected at RADIUS."""
    from scipy import ndimage

    from lapform.planning import GridMap

    for s in range(seed, seed + 50):
        occ, start, goal = block_map(n, s)
        ok = GridMap(occ).clearance() >= RADIUS
        labels, _ = ndimage.label(ok)
        if labels[start] and labels[start] == labels[goal]:
            return occ, start, goal, s
    raise RuntimeError(f"no connected {n}x{n} map in 50 seeds")


# ------------------------------------------------------------------------ contenders


def passable_and_edges(occ: np.ndarray):
    """The search graph as arrays: flat (u, v, weight) for every allowed move."""
    from lapform.planning import GridMap

    gm = GridMap(occ)
    ok = ~occ & (gm.clearance() >= RADIUS)
    rows, cols = occ.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    us, vs, ws = [], [], []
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
            us.append(idx[rs, cs][allowed])
            vs.append(idx[rt, ct][allowed])
            ws.append(np.full(int(allowed.sum()), SQRT2 if dr and dc else 1.0))
    return ok, np.concatenate(us), np.concatenate(vs), np.concatenate(ws)


def nx_build(occ: np.ndarray):
    import networkx as nx

    _, u, v, w = passable_and_edges(occ)
    g = nx.DiGraph()
    g.add_weighted_edges_from(zip(u.tolist(), v.tolist(), w.tolist(), strict=True))
    return g


def nx_run(g, start: int, goal: int, cols: int):
    import networkx as nx

    def octile(a: int, b: int) -> float:
        ar, ac = divmod(a, cols)
        br, bc = divmod(b, cols)
        dr, dc = abs(ar - br), abs(ac - bc)
        lo = min(dr, dc)
        return (max(dr, dc) - lo) + SQRT2 * lo

    nodes = nx.astar_path(g, start, goal, heuristic=octile, weight="weight")
    return nodes, nx.path_weight(g, nodes, "weight")


def map_with_clearance(occ: np.ndarray):
    """A new GridMap with its clearance computed (the planner's one-off preprocessing)."""
    from lapform.planning import GridMap

    gm = GridMap(occ)
    gm.clearance()
    return gm


def our_cost(cells: np.ndarray, ok: np.ndarray) -> tuple[float, bool]:
    """Cost of a cell sequence under lapform's metric, and whether every move is allowed."""
    steps = np.diff(cells, axis=0)
    diag = (steps[:, 0] != 0) & (steps[:, 1] != 0)
    cost = float(np.where(diag, SQRT2, 1.0).sum())
    valid = bool(np.all(np.abs(steps) <= 1) and ok[cells[:, 0], cells[:, 1]].all())
    a, b = cells[:-1][diag], cells[1:][diag]
    valid = valid and bool(ok[a[:, 0], b[:, 1]].all() and ok[b[:, 0], a[:, 1]].all())
    return cost, valid


# ---------------------------------------------------------------------------- driver


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="100x100 and 250x250 only")
    ap.add_argument("--seed", type=int, default=2024)
    args = ap.parse_args(argv)
    sizes = [100, 250] if args.quick else [250, 500, 1000]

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
        f"{os.cpu_count()} cpus; seed {args.seed}; radius {RADIUS:g} m at 1 m/cell"
    )
    t0 = time.perf_counter()
    from lapform.planning import GridMap, plan_path

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan_path(GridMap(np.zeros((8, 8), bool)), 1 + 1j, 6 + 6j, radius=1.0)
    t_warm = time.perf_counter() - t0
    print(
        f"lapform import {t_import:.3f} s; first plan_path (numba compile or cache load) "
        f"{t_warm:.3f} s\n"
    )

    rows = []
    verdict = []
    prev = None  # (edges, expanded, build time, call time) of the last networkx run
    for n in sizes:
        occ, s, g, seed_used = connected_map(n, args.seed)
        start, goal = complex(s[1], s[0]), complex(g[1], g[0])
        label = f"{n}x{n}" + ("" if seed_used == args.seed else f" (seed {seed_used})")
        t_map, gm = timed(partial(map_with_clearance, occ))
        t_lap, path = timed(partial(plan_path, gm, start, goal, radius=RADIUS))
        t_pref, ppath = timed(
            partial(plan_path, gm, start, goal, radius=RADIUS, preferred_radius=2 * RADIUS)
        )
        rows.append(
            [
                label,
                "lapform plan_path",
                fmt_t(t_map),
                fmt_t(t_lap),
                "1.0",
                f"{path.cost:.6f}",
                str(path.expanded),
                "yes",
                "yes",
            ]
        )
        rows.append(
            [
                "",
                "lapform (preferred 2R)",
                "",
                fmt_t(t_pref),
                fmt_r(t_pref / t_lap),
                f"{ppath.cost:.6f}",
                str(ppath.expanded),
                "n/a",
                "yes",
            ]
        )

        ok, u, _, _ = passable_and_edges(occ)
        m_edges = int(u.size)
        est = None
        if prev is not None:
            e0, x0, b0, c0 = prev
            est = (b0 * m_edges / e0, c0 * path.expanded / x0)
        if est is not None and sum(est) > NX_LIMIT:
            rows.append(
                [
                    "",
                    "networkx astar_path",
                    fmt_t(est[0], True),
                    fmt_t(est[1], True),
                    fmt_r(est[1] / t_lap, True),
                    "-",
                    "-",
                    "-",
                    "-",
                ]
            )
            nx_ratio = (est[1] / t_lap, True, None)
        else:
            t_build, graph = timed(partial(nx_build, occ), repeats=1)
            t_call, (_, nx_cost) = timed(
                partial(nx_run, graph, s[0] * n + s[1], g[0] * n + g[1], n)
            )
            same = abs(nx_cost - path.cost) <= TOL
            rows.append(
                [
                    "",
                    "networkx astar_path",
                    fmt_t(t_build),
                    fmt_t(t_call),
                    fmt_r(t_call / t_lap),
                    f"{nx_cost:.6f}",
                    "-",
                    "yes" if same else "NO",
                    "yes",
                ]
            )
            prev = (m_edges, path.expanded, t_build, t_call)
            nx_ratio = (t_call / t_lap, False, same)
            del graph

        if route_through_array is not None:
            costs = np.where(ok, 1.0, np.inf)
            t_sk, (sk_path, _) = timed(partial(route_through_array, costs, s, g, geometric=True))
            sk_cost, valid = our_cost(np.array(sk_path), ok)
            rows.append(
                [
                    "",
                    "skimage route_through_array",
                    "-",
                    fmt_t(t_sk),
                    fmt_r(t_sk / t_lap),
                    f"{sk_cost:.6f}",
                    "-",
                    "yes" if abs(sk_cost - path.cost) <= TOL else "no",
                    "yes" if valid else "NO (cuts corners)",
                ]
            )
        verdict.append((n, nx_ratio))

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
    n, (ratio, approx, same) = verdict[-1]
    target_ok = ratio >= 10 and (same is None or same)
    same_txt = (
        "not run, estimated" if same is None else ("same path cost" if same else "DIFFERENT cost")
    )
    print(
        f"\ntarget: at {n}x{n} lapform at least 10x faster than networkx with the same path "
        f"cost -> {'met' if target_ok else 'NOT met'} ({fmt_r(ratio, approx)}x, {same_txt}; "
        f"the ratio compares the searches, networkx's graph build comes on top)"
    )
    return 0 if target_ok else 1


if __name__ == "__main__":
    sys.exit(main())
