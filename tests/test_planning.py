"""Grid maps, path planning (A*, jump point search), shortcutting and speed profiles.

Known answers, agreement with networkx on random maps, the tie-break, corner cutting, and
the compiled search's import and on-disk cache.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import InputError, LapformError
from lapform.exceptions import NoPathError
from lapform.planning import (
    GridMap,
    node_velocities,
    plan_path,
    shortcut,
    speed_profile,
)

SQRT2 = math.sqrt(2.0)

BLOCK = """
.........
.........
...###...
...###...
...###...
.........
.........
"""

# A wall across the map at x = 10 with a 5-cell gap (rows 2..6): the gap's middle cell is
# 3 cells from the wall ends, so the widest route has clearance 3.
GAP = "\n".join(
    "".join("#" if (c == 10 and not 2 <= r <= 6) else "." for c in range(21))
    for r in reversed(range(15))
)


# A wall at x = 12 (rows 0..9) with a one-cell slot at row 4; open above row 9.
SLOT = "\n".join(
    "".join("#" if c == 12 and r != 4 and r < 10 else "." for c in range(25))
    for r in reversed(range(13))
)


# --------------------------------------------------------------------------- references


def reference_graph(gm: GridMap, radius, connectivity, preferred_radius=None, weight=0.0):
    """The planner's search graph built cell by cell: edge u -> v costs len * weight(v)."""
    clear = gm.clearance()
    rows, cols = gm.shape
    ok = ~gm.occupied & (clear >= radius)
    mult = np.ones(gm.shape)
    if preferred_radius is not None and weight > 0:
        mult[clear < preferred_radius] = 1 + weight
    moves = [(0, 1), (0, -1), (1, 0), (-1, 0)]
    if connectivity == 8:
        moves += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    g = nx.DiGraph()
    for r in range(rows):
        for c in range(cols):
            if not ok[r, c]:
                continue
            g.add_node((r, c))
            for dr, dc in moves:
                vr, vc = r + dr, c + dc
                if not (0 <= vr < rows and 0 <= vc < cols) or not ok[vr, vc]:
                    continue
                if dr and dc and not (ok[r, vc] and ok[vr, c]):
                    continue
                base = gm.resolution * (SQRT2 if dr and dc else 1.0)
                g.add_edge((r, c), (vr, vc), weight=base * mult[vr, vc])
    return g


def ref_lengths(ref: nx.DiGraph, gm: GridMap) -> nx.DiGraph:
    """The reference graph with unweighted move lengths."""
    out = nx.DiGraph()
    for u, v in ref.edges:
        diag = u[0] != v[0] and u[1] != v[1]
        out.add_edge(u, v, weight=gm.resolution * (SQRT2 if diag else 1.0))
    return out


def reference_heuristic(name, res):
    def h(u, v):
        dr, dc = abs(u[0] - v[0]), abs(u[1] - v[1])
        if name == "octile":
            return res * (max(dr, dc) - min(dr, dc) + SQRT2 * min(dr, dc))
        if name == "manhattan":
            return res * (dr + dc)
        return res * math.hypot(dr, dc)

    return h


def dense_clearance(gm: GridMap, pts: np.ndarray, spacing: float) -> float:
    """Smallest cell clearance along a polyline sampled at ``spacing`` (independent check)."""
    out = [float(gm.clearance_at(pts[:1], method="nearest")[0])]
    for a, b in itertools.pairwise(pts):
        n = max(1, math.ceil(abs(b - a) / spacing))
        t = np.linspace(0.0, 1.0, n + 1)
        out.append(float(gm.clearance_at(a + t * (b - a), method="nearest").min()))
    return min(out)


@st.composite
def planning_cases(draw):
    rows = draw(st.integers(2, 30))
    cols = draw(st.integers(2, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    occ = rng.random((rows, cols)) < draw(st.sampled_from([0.0, 0.1, 0.25, 0.4]))
    for _ in range(int(rng.integers(0, 4))):  # a few blocks
        r, c = rng.integers(0, rows), rng.integers(0, cols)
        occ[r : r + int(rng.integers(1, 8)), c : c + int(rng.integers(1, 8))] = True
    if occ.all():
        occ[0, 0] = False
    res = draw(st.sampled_from([1.0, 0.5]))
    connectivity = draw(st.sampled_from([4, 8]))
    heuristic = draw(
        st.sampled_from(
            ["octile", "euclidean", "manhattan"] if connectivity == 4 else ["octile", "euclidean"]
        )
    )
    radius = res * draw(st.sampled_from([0.0, 1.0, 1.5, 2.0, 2.3]))
    pref = draw(st.sampled_from([None, 2.0, 3.0]))
    weight = draw(st.sampled_from([0.0, 0.5, 3.0]))
    gm = GridMap(occ, res, origin=complex(rng.normal(), rng.normal()))
    # mostly endpoints where the formation fits, sometimes any free cell
    fits = np.argwhere(~occ & (gm.clearance() >= radius))
    pool = fits if fits.size and rng.random() < 0.8 else np.argwhere(~occ)
    s, g = (tuple(int(v) for v in pool[int(i)]) for i in rng.integers(0, pool.shape[0], 2))
    return gm, s, g, radius, connectivity, heuristic, (None if pref is None else pref * res), weight


# --------------------------------------------------------------------------- GridMap


def test_ascii_orientation_and_roundtrip():
    gm = GridMap.from_ascii("#..\n...\n..#\n", resolution=0.5, origin=1 + 2j)
    assert gm.shape == (3, 3)
    assert gm.occupied[2, 0] and gm.occupied[0, 2]  # first line is the top (largest y)
    assert gm.occupied.sum() == 2
    assert GridMap.from_ascii(gm.to_ascii()).occupied.tolist() == gm.occupied.tolist()
    assert gm.to_world(np.array([2, 0])) == 1 + 3j
    d = json.loads(json.dumps(gm.to_dict()))
    assert d["rows"] == ["#..", "...", "..#"] and d["origin"] == [1.0, 2.0]


def test_ascii_from_file(tmp_path):
    f = tmp_path / "map.txt"
    f.write_text("....\n.##.\n....\n")
    gm = GridMap.from_ascii(f)
    assert gm.shape == (3, 4) and gm.occupied[1, 1:3].all()
    assert GridMap.from_ascii(str(f)).occupied.tolist() == gm.occupied.tolist()
    with pytest.raises(InputError, match="cannot read the map file"):
        GridMap.from_ascii(str(tmp_path / "missing.txt"))


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("...\n.x.\n...", "line 2, column 2"),
        ("\n...\n...\n....\n", "line 4, column 4"),
        ("...\n..\n", "line 2, column 3"),
        ("..#\n. .\n", "line 2, column 2"),
    ],
)
def test_ascii_errors_name_line_and_column(text, where):
    with pytest.raises(InputError, match=where):
        GridMap.from_ascii(text)


def test_ascii_error_names_the_file(tmp_path):
    f = tmp_path / "bad.txt"
    f.write_text("...\n.?.\n")
    with pytest.raises(InputError, match=r"bad\.txt: line 2, column 2.*'\?'"):
        GridMap.from_ascii(f)


def test_from_array_rejects_non_binary():
    with pytest.raises(InputError, match=r"row 1, col 0"):
        GridMap.from_array([[0, 1], [0.5, 0]])
    with pytest.raises(InputError, match="2-D"):
        GridMap.from_array([0, 1, 0])
    with pytest.raises(InputError, match="resolution"):
        GridMap.from_array([[0, 1]], resolution=0)


def test_from_shapes_rasterises_centres():
    gm = GridMap.from_shapes(
        10,
        6,
        rectangles=[(5, 2, 4, 0)],  # corners in either order
        polygons=[[(6.5, 2.5), (9.6, 2.5), (9.6, 5.4)]],
        resolution=1.0,
    )
    assert gm.shape == (6, 10)
    rect = [[r, c] for r in range(3) for c in (4, 5)]
    triangle = [[3, 8], [3, 9], [4, 9]]  # centres strictly inside
    assert np.argwhere(gm.occupied).tolist() == sorted(rect + triangle)
    fine = GridMap.from_shapes(2, 1, rectangles=[(0.5, 0, 1.2, 1)], resolution=0.25)
    assert fine.shape == (4, 8)
    assert fine.occupied[0].tolist() == [False, False, True, True, True, False, False, False]
    with pytest.raises(InputError, match=r"rectangles\[0\]"):
        GridMap.from_shapes(5, 5, rectangles=[(0, 1, 2)])
    with pytest.raises(InputError, match=r"polygons\[0\].*3"):
        GridMap.from_shapes(5, 5, polygons=[[(0, 0), (1, 1)]])


def test_clearance_known_values():
    gm = GridMap.from_ascii(BLOCK, resolution=0.5)
    clear = gm.clearance()
    assert clear.shape == gm.shape and not clear.flags.writeable
    assert clear[gm.occupied].max() == 0
    assert clear[0, 0] == 0.5  # every border cell is one cell from the outside
    assert clear[3, 1] == pytest.approx(0.5 * 2)  # two cells from the block and the edge
    assert clear[6, 4] == 0.5 and clear[5, 4] == 0.5
    open_map = GridMap.from_array(np.zeros((7, 7), bool))
    assert open_map.clearance()[3, 3] == 4.0  # to the outside ring
    assert gm.clearance() is clear  # cached
    centres = gm.to_world(np.argwhere(np.ones(gm.shape, bool)))
    assert np.allclose(gm.clearance_at(centres), clear.ravel())
    assert np.allclose(gm.clearance_at(centres, method="nearest"), clear.ravel())
    assert gm.clearance_at(np.array([-5 - 5j]))[0] == 0.0
    assert gm.inflated(0.9).sum() == gm.occupied.sum() + np.count_nonzero(
        (clear > 0) & (clear < 0.9)
    )


def test_to_cell_to_world_roundtrip():
    gm = GridMap.from_array(np.zeros((4, 6), bool), resolution=0.25, origin=-1 + 0.5j)
    cells = np.array([[0, 0], [3, 5], [2, 1]])
    pts = gm.to_world(cells)
    assert gm.to_cell(pts).tolist() == cells.tolist()
    assert gm.to_cell(pts + 0.1 - 0.1j).tolist() == cells.tolist()
    assert gm.contains(np.array([[4, 0], [0, -1], [3, 5]])).tolist() == [False, False, True]


# ------------------------------------------------------------------------- known paths


def test_straight_corridor_length():
    gm = GridMap.from_ascii("#" * 20 + "\n" + "." * 20 + "\n" + "#" * 20, resolution=0.5)
    p = plan_path(gm, 0.5 + 0.5j, 9 + 0.5j, radius=0.5)
    assert p.length == pytest.approx(8.5) and p.cost == pytest.approx(8.5)
    assert len(p) == 18 and np.all(p.cells[:, 0] == 1)
    assert p.method == "jps" and p.expanded == 2  # start and goal: one jump between them
    assert p.explored.sum() == 19  # the corridor up to the goal, and the cell behind the start
    assert p.min_clearance == 0.5 and np.all(p.clearance == 0.5)
    a = plan_path(gm, 0.5 + 0.5j, 9 + 0.5j, radius=0.5, method="astar")
    assert a.method == "astar" and a.cost == p.cost and a.cells.tolist() == p.cells.tolist()
    assert a.expanded == 18  # the heuristic is exact along the corridor
    assert a.explored.sum() == a.expanded
    with pytest.raises(NoPathError, match="does not fit at the start"):
        plan_path(gm, 0.5 + 0.5j, 9 + 0.5j, radius=0.6)
    here = plan_path(gm, 2 + 0.5j, 2.1 + 0.6j, radius=0.5)  # both in one cell
    assert len(here) == 1 and here.length == 0 and here.cost == 0


def test_detour_around_block():
    gm = GridMap.from_ascii(BLOCK)
    p = plan_path(gm, 0 + 3j, 8 + 3j, radius=1.0)
    assert p.cost == pytest.approx(4 + 4 * SQRT2)  # up two diagonals, across 4, down two
    assert p.length == pytest.approx(p.cost)
    assert p.waypoints[0] == 0 + 3j and p.waypoints[-1] == 8 + 3j
    p4 = plan_path(gm, 0 + 3j, 8 + 3j, radius=1.0, connectivity=4, heuristic="manhattan")
    assert p4.cost == pytest.approx(12.0)
    assert np.all(np.abs(np.diff(p4.cells, axis=0)).sum(axis=1) == 1)
    with pytest.raises(NoPathError, match=r"radius 1.5 m does not fit at the start \(0, 3\)"):
        plan_path(gm, 0 + 3j, 8 + 3j, radius=1.5)  # border cells have clearance 1


@pytest.mark.parametrize("heuristic", ["octile", "euclidean"])
def test_four_versus_eight_connectivity(heuristic):
    gm = GridMap.from_array(np.zeros((10, 10), bool), resolution=0.5)
    p8 = plan_path(gm, 0, 4.5 + 4.5j, radius=0, heuristic=heuristic)
    p4 = plan_path(gm, 0, 4.5 + 4.5j, radius=0, connectivity=4, heuristic=heuristic)
    assert p8.cost == pytest.approx(9 * SQRT2 * 0.5)
    assert p4.cost == pytest.approx(9.0)
    assert len(p8) == 10 and len(p4) == 19


@pytest.mark.parametrize("method", ["jps", "astar"])
def test_no_corner_cutting(method):
    gm = GridMap.from_ascii("#.\n.#")  # the two free cells touch only at a corner
    with pytest.raises(NoPathError) as err:
        plan_path(gm, 0, 1 + 1j, radius=0, method=method)
    assert err.value.max_radius is None
    assert "not connected through free space" in str(err.value)
    # A diagonal wall of single cells, open at its top end: cutting between two of its
    # cells would save the detour round the end.
    occ = np.zeros((9, 9), bool)
    occ[np.arange(7), np.arange(7)] = True
    gm = GridMap(occ)
    s, g = (0, 3), (3, 0)
    p = plan_path(gm, gm.to_world(np.array(s)), gm.to_world(np.array(g)), radius=0, method=method)
    ok = ~occ
    steps = np.diff(p.cells, axis=0)
    diag = np.flatnonzero((steps[:, 0] != 0) & (steps[:, 1] != 0))
    a, b = p.cells[diag], p.cells[diag + 1]
    assert ok[a[:, 0], b[:, 1]].all() and ok[b[:, 0], a[:, 1]].all()
    ref = nx.shortest_path_length(reference_graph(gm, 0, 8), s, g, weight="weight")
    assert p.cost == pytest.approx(ref, rel=0, abs=1e-12)
    cutting = 2 * SQRT2 + 1  # (0, 3) -> (1, 2) -> (2, 1) -> (3, 0) squeezes between corners
    assert p.cost > cutting + 1  # the route goes round the wall's top end instead


@pytest.mark.parametrize("goal", [200 + 80j, 67 + 200j, 200 + 200j, 7 + 150j])
def test_ties_follow_one_route_on_open_ground(goal):
    # Every cell of the parallelogram between start and goal lies on a shortest route and
    # has the same f; breaking the ties towards the goal expands the cells of one route
    # only. (With float sums of 1 and sqrt(2), equal f values differed in the last bits:
    # A* expanded 6601 and 5359 cells for the first two 201-cell routes.)
    gm = GridMap.from_array(np.zeros((201, 201), bool))
    p = plan_path(gm, 0, goal, radius=0, method="astar")
    dr, dc = goal.imag, goal.real
    octile = max(dr, dc) - min(dr, dc) + SQRT2 * min(dr, dc)
    assert p.cost == pytest.approx(octile, rel=0, abs=1e-12) and p.cost == p.length
    assert p.expanded == len(p)
    # penalised cells along the border leave open ground inside, where ties still break
    w = plan_path(gm, 1 + 1j, goal - 1 - 1j, radius=0, preferred_radius=1.5, method="astar")
    assert w.expanded == len(w) and w.cost == pytest.approx(w.length, rel=0, abs=1e-12)


def test_method_choice():
    gm = GridMap.from_ascii(SLOT)
    s, g = 6 + 4j, 18 + 4j
    assert plan_path(gm, s, g, radius=1.0).method == "jps"
    assert plan_path(gm, s, g, radius=1.0, connectivity=4).method == "astar"
    assert plan_path(gm, s, g, radius=1.0, method="astar").method == "astar"
    narrow = {"radius": 1.0, "preferred_radius": 2.0}  # the slot's cells are narrow
    assert plan_path(gm, s, g, **narrow).method == "astar"
    assert plan_path(gm, s, g, **narrow, preferred_weight=0).method == "jps"
    # nothing enterable is narrower than the preference: uniform costs after all
    assert plan_path(gm, s, g, radius=1.0, preferred_radius=1.0).method == "jps"
    with pytest.raises(InputError, match=r"uniform costs.*cells.*method='auto'"):
        plan_path(gm, s, g, **narrow, method="jps")
    with pytest.raises(InputError, match="connectivity=8"):
        plan_path(gm, s, g, radius=1.0, connectivity=4, method="jps")
    with pytest.raises(InputError, match="method must be one of"):
        plan_path(gm, s, g, radius=1.0, method="dijkstra")


def test_preferred_radius_takes_the_wide_route():
    gm = GridMap.from_ascii(SLOT)
    s, g = 6 + 4j, 18 + 4j
    direct = plan_path(gm, s, g, radius=1.0)
    assert direct.cost == pytest.approx(12.0) and np.all(direct.cells[:, 0] == 4)
    wide = plan_path(gm, s, g, radius=1.0, preferred_radius=2.0, preferred_weight=10.0)
    assert np.all(wide.clearance >= 2.0) and wide.cells[:, 0].max() >= 10
    assert wide.cost == pytest.approx(wide.length) and wide.length > 18
    cheap = plan_path(gm, s, g, radius=1.0, preferred_radius=2.0, preferred_weight=0.05)
    assert cheap.length == pytest.approx(12.0)
    assert cheap.cost == pytest.approx(9 + 3 * 1.05)  # three moves into narrow cells


# --------------------------------------------------------------------------- errors


def test_start_goal_errors():
    gm = GridMap.from_ascii(BLOCK)
    with pytest.raises(InputError, match=r"start \(4, 3\) lies in an occupied cell"):
        plan_path(gm, 4 + 3j, 0, radius=0)
    with pytest.raises(InputError, match=r"goal \(20, 3\) is outside the map"):
        plan_path(gm, 0, 20 + 3j, radius=0)
    with pytest.raises(InputError, match="manhattan"):
        plan_path(gm, 0, 8, radius=0, heuristic="manhattan")
    with pytest.raises(InputError, match="connectivity"):
        plan_path(gm, 0, 8, radius=0, connectivity=6)
    with pytest.raises(InputError, match="radius"):
        plan_path(gm, 0, 8, radius=-1)
    with pytest.raises(ValueError):  # InputError is a ValueError
        plan_path(gm, (4, 3), (0, 0), radius=0)


def test_no_path_reports_the_widest_route():
    gm = GridMap.from_ascii(GAP, resolution=0.5)
    s, g = 2.5 + 3.5j, 7.5 + 3.5j
    with pytest.raises(NoPathError) as err:
        plan_path(gm, s, g, radius=2.0)
    e = err.value
    assert isinstance(e, LapformError) and isinstance(e, RuntimeError)
    assert e.max_radius == pytest.approx(1.5) and e.radius == 2.0
    assert "no path for radius 2 m" in str(e)
    assert "the widest route has clearance 1.5 m" in str(e)
    assert "radius <= 1.5 m" in str(e)
    ok = plan_path(gm, s, g, radius=e.max_radius)
    assert ok.min_clearance >= e.max_radius
    with pytest.raises(NoPathError):
        plan_path(gm, s, g, radius=e.max_radius + gm.resolution)
    with pytest.raises(NoPathError, match="does not fit at the goal"):
        plan_path(gm, s, 7.5 + 0j, radius=1.0)


def test_no_path_disconnected():
    gm = GridMap.from_ascii("..#..\n..#..\n..#..")
    with pytest.raises(NoPathError, match="not connected") as err:
        plan_path(gm, 0, 4, radius=0)
    assert err.value.max_radius is None


# ----------------------------------------------------------------- networkx agreement


@settings(max_examples=50, deadline=None)
@given(planning_cases())
def test_optimal_like_networkx(case):
    gm, s, g, radius, connectivity, heuristic, pref, weight = case
    ref = reference_graph(gm, radius, connectivity, pref, weight)
    start, goal = gm.to_world(np.array(s)), gm.to_world(np.array(g))
    try:
        nodes = nx.astar_path(ref, s, g, heuristic=reference_heuristic(heuristic, gm.resolution))
        ref_cost = nx.path_weight(ref, nodes, "weight")
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        nodes = None
    kwargs = {"preferred_radius": pref, "preferred_weight": weight}
    if nodes is None:
        with pytest.raises(NoPathError) as err:
            plan_path(
                gm,
                start,
                goal,
                radius=radius,
                connectivity=connectivity,
                heuristic=heuristic,
                **kwargs,
            )
        r_max = err.value.max_radius
        if r_max is not None:
            assert r_max < radius
            ok = plan_path(gm, start, goal, radius=r_max, connectivity=connectivity, **kwargs)
            assert ok.min_clearance >= r_max
            above = gm.clearance()[gm.clearance() > r_max]
            if above.size:  # the next clearance level up already fails
                with pytest.raises(NoPathError):
                    plan_path(gm, start, goal, radius=above.min(), connectivity=connectivity)
        return
    found = {}
    for method in ("auto", "astar"):
        found[method] = plan_path(
            gm,
            start,
            goal,
            radius=radius,
            connectivity=connectivity,
            heuristic=heuristic,
            method=method,
            **kwargs,
        )
    for p in found.values():
        assert p.cost == pytest.approx(ref_cost, rel=0, abs=1e-9)
        ours = [tuple(c) for c in p.cells.tolist()]
        assert ours[0] == s and ours[-1] == g
        # every move is an edge of the reference graph: no corner cut, no cell skipped
        assert nx.path_weight(ref, ours, "weight") == pytest.approx(p.cost, rel=0, abs=1e-9)
        assert p.length == pytest.approx(nx.path_weight(ref_lengths(ref, gm), ours, "weight"))
    p = found["auto"]
    assert p.min_clearance >= radius
    assert dense_clearance(gm, p.waypoints, gm.resolution / 8) >= max(radius, 1e-12)
    short = shortcut(p, gm, radius=radius)
    assert short.waypoints[0] == p.waypoints[0] and short.waypoints[-1] == p.waypoints[-1]
    assert len(short) <= len(p) and short.length <= p.length + 1e-9
    assert short.min_clearance >= radius
    assert dense_clearance(gm, short.waypoints, gm.resolution / 8) >= max(radius, 1e-12)
    if pref is None or weight == 0:
        assert short.cost == pytest.approx(short.length)


@pytest.mark.parametrize("seed", range(8))
def test_cost_independent_of_direction_and_tie_choices(seed):
    # Reversing the route or transposing the map changes which of the equally short routes
    # the tie-break picks, never their cost. (Penalised moves pay for the cell they enter,
    # so a weighted route reversed may cost more or less: not compared.)
    rng = np.random.default_rng(seed)
    occ = rng.random((40, 50)) < 0.3
    for _ in range(6):
        r, c = rng.integers(0, 40), rng.integers(0, 50)
        occ[r : r + 8, c : c + 3] = True
    occ[:3, :3] = occ[-3:, -3:] = False
    gm, gt = GridMap(occ), GridMap(occ.T)
    a, b = 1 + 1j, 48 + 38j
    at, bt = a.imag + 1j * a.real, b.imag + 1j * b.real

    def cost(grid, s, g, **kw):
        try:
            return plan_path(grid, s, g, radius=1.0, **kw).cost
        except NoPathError:
            return None

    uniform = [
        cost(grid, s, g, method=method)
        for method in ("jps", "astar")
        for grid, s, g in ((gm, a, b), (gm, b, a), (gt, at, bt))
    ]
    weighted = [cost(gm, a, b, preferred_radius=2.0), cost(gt, at, bt, preferred_radius=2.0)]
    assert len({c is None for c in uniform + weighted}) == 1  # all found, or none
    if uniform[0] is not None:
        assert np.ptp(uniform) <= 1e-9 and np.ptp(weighted) <= 1e-9
        assert weighted[0] >= uniform[0] - 1e-9


# ---------------------------------------------------------------------------- shortcut


def test_shortcut_straightens_open_ground():
    gm = GridMap.from_ascii(BLOCK)
    p = plan_path(gm, 0 + 3j, 8 + 3j, radius=1.0, method="astar")  # hugs the block's top
    s = shortcut(p, gm, radius=1.0)
    assert s.method == "astar+shortcut" and len(s) == 4  # taut already: only collinear cells go
    assert s.length == pytest.approx(p.length)
    assert s.min_clearance >= 1.0
    assert dense_clearance(gm, s.waypoints, 0.05) >= 1.0
    assert shortcut(s, gm).method == "astar+shortcut"
    j = plan_path(gm, 0 + 3j, 8 + 3j, radius=1.0)  # another route of the same cost
    sj = shortcut(j, gm, radius=1.0)
    assert j.cost == pytest.approx(p.cost) and sj.method == "jps+shortcut"
    assert sj.length <= j.length + 1e-9 and dense_clearance(gm, sj.waypoints, 0.05) >= 1.0
    free = GridMap.from_array(np.zeros((20, 20), bool))
    line = shortcut(plan_path(free, 2 + 2j, 17 + 9j, radius=1.0), free)
    assert len(line) == 2 and line.length == pytest.approx(abs(15 + 7j))
    with pytest.raises(InputError, match="plan it for this radius"):
        shortcut(p, gm, radius=3.0)
    assert json.loads(json.dumps(s.to_dict()))["method"] == "astar+shortcut"
    assert "astar+shortcut" in s.summary()


def test_shortcut_respects_preference():
    gm = GridMap.from_ascii(SLOT)
    wide = plan_path(gm, 6 + 4j, 18 + 4j, radius=1.0, preferred_radius=2.0, preferred_weight=10)
    s = shortcut(wide, gm)
    assert len(s) < len(wide) and s.length < wide.length
    assert s.cost <= wide.length + 1e-9  # never dearer than the stretch it replaces
    assert s.cells[:, 0].max() >= 10  # still round the wall's end, not through the slot


# ----------------------------------------------------------------------- speed profile


def test_speed_profile_straight_line():
    prof = speed_profile([0, 4], speed=1.0, max_accel=1.0, dt=0.1)
    t, p, v = prof
    assert prof.duration == pytest.approx(5.0)
    assert t[-1] == pytest.approx(5.0) and p[-1] == 4 and v[-1] == 0
    assert np.abs(v).max() == pytest.approx(1.0)
    assert np.all(np.diff(p.real) >= -1e-12)
    dv = np.abs(np.diff(v)) / 0.1
    assert dv.max() <= 1.0 + 1e-9
    # the velocities are the derivative of the positions (trapezoid rule is exact here)
    assert np.allclose(np.diff(p), 0.5 * (v[1:] + v[:-1]) * 0.1, atol=1e-9)


def test_speed_profile_corner():
    dt, a = 0.05, 2.0
    square = [0, 3, 3 + 3j]
    prof = speed_profile(square, speed=1.5, max_accel=a, dt=dt)
    assert prof.corner_speeds[0] == 0 and prof.corner_speeds[-1] == 0
    assert prof.corner_speeds[1] == pytest.approx(a * dt / SQRT2)  # 90 degree turn
    _, p, v = prof
    speed = np.abs(v)
    assert speed.max() <= 1.5 + 1e-12
    corner = np.argmin(np.abs(p - square[1]))
    assert speed[corner] <= 0.2
    dv = np.abs(np.diff(v)) / dt
    assert dv.max() <= 2 * a + 1e-9  # turn within a*dt plus the tangential change
    assert p[-1] == 3 + 3j
    # mean velocity over each interval vs the samples: within the velocity change
    assert np.abs(np.diff(p) / dt - 0.5 * (v[1:] + v[:-1])).max() <= 2 * a * dt
    assert "slowest corner" in prof.summary()
    assert json.loads(json.dumps(prof.to_dict()))["duration"] == pytest.approx(prof.duration)


def test_speed_profile_from_path_and_degenerate():
    gm = GridMap.from_ascii(BLOCK)
    p = plan_path(gm, 0 + 3j, 8 + 3j, radius=1.0)
    prof = speed_profile(p, speed=1.0, max_accel=0.5, dt=0.1)
    assert prof.positions[0] == p.waypoints[0] and prof.positions[-1] == p.waypoints[-1]
    # arclength covered equals the path length
    assert np.abs(np.diff(prof.positions)).sum() == pytest.approx(p.length, rel=1e-3)
    still = speed_profile([1 + 1j, 1 + 1j], speed=1.0, max_accel=1.0, dt=0.1)
    assert still.duration == 0 and still.positions.tolist() == [1 + 1j]
    with pytest.raises(InputError, match="max_accel"):
        speed_profile([0, 1], speed=1.0, max_accel=0, dt=0.1)


def test_node_velocities_eq16():
    v = node_velocities(np.array([0, 1, 1 + 1j, 2 + 2j]), dt=0.5)
    assert v.tolist() == [2, 2j, 2 + 2j]
    gm = GridMap.from_ascii(BLOCK, resolution=0.5)
    p = plan_path(gm, 0 + 1.5j, 4 + 1.5j, radius=0.5)
    vel = node_velocities(p, dt=1.0)
    assert set(np.round(np.abs(vel), 9)) <= {0.5, round(0.5 * SQRT2, 9)}


# ---------------------------------------------------------- compiled search: import, cache

#: The kernels' module and the package copy a child process imports.
_PACKAGE = Path(lapform.__file__).parent

_CHILD_KERNELS = """
import json, sys, warnings
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from lapform import _astar
import numpy as np
cls, narrow = _astar.grid_classes(np.array([0.0, 1.0, 2.0, 3.0]), 2, 2, 1.0, 2.5)
stats = _astar.grid_classes.stats
print(json.dumps({
    "file": _astar.__file__,
    "classes": cls.reshape(4, 4)[1:-1, 1:-1].tolist(),
    "narrow": int(narrow),
    "cache_path": stats.cache_path,
    "hits": len(stats.cache_hits),
    "misses": len(stats.cache_misses),
    "warnings": [f"{w.category.__name__}: {w.message}" for w in caught],
}))
"""


def _child_env(**extra: str) -> dict[str, str]:
    """The environment without numba settings (a cache directory would bypass the test)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONDONTWRITEBYTECODE="1", **extra)
    return env


def _bound_by_file_modes():
    """A ``preexec_fn`` that makes a root child respect chmod (None for other users).

    Root ignores file modes through CAP_DAC_OVERRIDE; dropping it from the bounding set
    before exec leaves the child root but unable to write where the modes forbid it.
    """
    if os.geteuid() != 0:
        return None
    if not sys.platform.startswith("linux"):
        pytest.skip("running as root, where chmod does not stop writes, and not on Linux")
    libc = ctypes.CDLL(None, use_errno=True)

    def drop():
        if libc.prctl(24, 1, 0, 0, 0) != 0:  # PR_CAPBSET_DROP, CAP_DAC_OVERRIDE
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP, CAP_DAC_OVERRIDE)")

    return drop


def _run_child(code: str, env: dict[str, str], cwd: Path, preexec) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        preexec_fn=preexec,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_does_not_load_numba_until_a_path_is_planned():
    # Warm the cache here (compiled or loaded), so the fresh child below shows whether a
    # first call loads every kernel instead of compiling it.
    gm = GridMap.from_array(np.zeros((5, 5), bool))
    plan_path(gm, 0, 4 + 4j, radius=0)
    plan_path(gm, 0, 4 + 4j, radius=0, method="astar")
    from lapform import _astar

    if _astar.jps.stats.cache_path is None:
        pytest.skip("numba has no writable cache directory here (see lapform._numba)")
    code = """
import json, sys
import numpy as np
import lapform
lapform.plan_path, lapform.GridMap, lapform.PlannedPath
import lapform.planning
before = "numba" in sys.modules
gm = lapform.GridMap(np.zeros((5, 5), bool))
lapform.plan_path(gm, 0, 4 + 4j, radius=0)
lapform.plan_path(gm, 0, 4 + 4j, radius=0, method="astar")
from lapform import _astar
kernels = (_astar.grid_classes, _astar.jps, _astar.astar)
print(json.dumps({
    "before": before,
    "after": "numba" in sys.modules,
    "misses": sum(len(k.stats.cache_misses) for k in kernels),
    "hits": [len(k.stats.cache_hits) for k in kernels],
}))
"""
    out = _run_child(code, _child_env(), Path.cwd(), None)
    assert out["before"] is False and out["after"] is True
    assert out["misses"] == 0 and out["hits"] == [1, 1, 1]  # loaded, none compiled


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="file modes as on POSIX")
def test_numba_cache_from_a_read_only_install(tmp_path):
    # A copy of the package that nobody may write to, as a system-wide install: numba
    # cannot use its __pycache__ and must fall back to the user-wide cache directory
    # ($XDG_CACHE_HOME/numba); with that unwritable too, the planner warns and compiles.
    # One kernel stands for all: numba picks the cache directory per source file.
    preexec = _bound_by_file_modes()
    site, cache, home = tmp_path / "site", tmp_path / "cache", tmp_path / "home"
    shutil.copytree(_PACKAGE, site / "lapform", ignore=shutil.ignore_patterns("__pycache__"))
    home.mkdir()
    locked = [site, home, *(p for p in site.rglob("*"))]
    try:
        for p in locked:
            p.chmod(0o555 if p.is_dir() else 0o444)
        probe = "open(__import__('sys').argv[1] + '/probe', 'w')"
        try:
            blocked = subprocess.run(
                [sys.executable, "-c", probe, str(site / "lapform")],
                capture_output=True,
                preexec_fn=preexec,
                check=False,
            )
        except (OSError, subprocess.SubprocessError) as err:  # prctl refused
            pytest.skip(f"running as root, where chmod does not stop writes: {err}")
        if blocked.returncode == 0:
            pytest.skip("chmod does not stop this user writing (root without CAP_SETPCAP?)")
        files = sorted(site.rglob("*"))
        env = _child_env(PYTHONPATH=str(site), HOME=str(home), XDG_CACHE_HOME=str(cache))

        first = _run_child(_CHILD_KERNELS, env, tmp_path, preexec)
        assert Path(first["file"]).parent == site / "lapform"  # the copy, not the source tree
        assert first["classes"] == [[0, 2], [2, 1]] and first["narrow"] == 2
        assert Path(first["cache_path"]).parent == cache / "numba"
        assert (first["misses"], first["hits"], first["warnings"]) == (1, 0, [])
        assert sorted(site.rglob("*")) == files  # nothing written into the install
        again = _run_child(_CHILD_KERNELS, env, tmp_path, preexec)
        assert (again["misses"], again["hits"]) == (0, 1)  # loaded, not compiled

        env["XDG_CACHE_HOME"] = str(home / "cache")  # inside the read-only home
        nowhere = _run_child(_CHILD_KERNELS, env, tmp_path, preexec)
        assert nowhere["cache_path"] is None and nowhere["classes"] == first["classes"]
        assert len(nowhere["warnings"]) == 1
        assert nowhere["warnings"][0].startswith("LapformWarning: numba cannot cache")
        assert "NUMBA_CACHE_DIR" in nowhere["warnings"][0]
    finally:
        for p in locked:
            p.chmod(0o755 if p.is_dir() else 0o644)
