"""Navigation figures in the spirit of the paper's Figures 8-12, for both paper systems.

Run from the repository root::

    python analysis/paper_navigation.py            # figures into reports/paper/
    python analysis/paper_navigation.py -o DIR

- Figure 8: A* on a map with block obstacles, explored cells and path, for a point robot
  and for the formation as a disk of radius R = 5 (obstacles inflated by R).
- Figures 9-10: the whole formation following planned paths for R = 8 and R = 12 (a
  larger formation has to take a wider route).
- Figure 11: a corridor narrower than the formation: shrink, pass, restore.
- Figure 12: global navigation through the built-in demo map (blocks and a corridor),
  with an animation (GIF) of the six-robot run.
- Figure 13: an elongated formation (six robots, 2:1, leaders at the ends) through a
  corridor 7 m wide: narrower than its 9.4 m enclosing disk, wider than its 4.9 m
  end-on width. Allowed to turn, it passes end-on at full size; kept broadside, it has
  to shrink. The two runs side by side, and an animation (GIF) of each.

Prints, for every run: reached, path length, smallest radius used, minimum clearance
of any robot and the number of collisions; then, for the elongated formation with and
without rotation and for the paper-six demo navigation (its scenario's [navigation]
options, deployed loop with the safety filter): time to goal, smallest scale used (as
the formation's radius), rotation range, minimum clearance, minimum distance between
robots and attempts.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _common import table
from matplotlib.figure import Figure

import lapform
from lapform import plotting
from lapform.animation import save_animation
from lapform.navigation import grid_map_of, navigate, navigate_scenario
from lapform.planning import GridMap, plan_path

ROBOT = 0.2
START, GOAL = 14 + 50j, 146 + 50j


def blocks_map() -> GridMap:
    """160 x 110 m with blocks; streets 18 m wide (R = 8 fits) and 28 m wide (R = 12 fits)."""
    cols = [(30, 48), (66, 80), (108, 122)]
    rows = [(18, 36), (64, 82)]
    rects = [(x0, y0, x1, y1) for x0, x1 in cols for y0, y1 in rows]
    rects.append((52, 42, 62, 58))  # a block in the middle street, between 18 m gaps
    return GridMap.from_shapes(160, 110, rectangles=rects, resolution=0.5)


def corridor_map() -> GridMap:
    """70 x 40 m split by a wall with a 6 m corridor."""
    return GridMap.from_shapes(
        70, 40, rectangles=[(33, 0, 37, 17), (33, 23, 37, 40)], resolution=0.25
    )


def fig8(out: Path) -> Path:
    gm = blocks_map()
    fig = Figure(figsize=(13, 5), layout="constrained")
    for ax, radius in zip(fig.subplots(1, 2), (0.5, 5.0), strict=True):
        path = plan_path(gm, START, GOAL, radius=radius, method="astar")  # the paper's search
        plotting.plot_map(gm, ax=ax, inflate=(radius,), explored=path.explored)
        wp = path.waypoints
        ax.plot(wp.real, wp.imag, color="#d62728", lw=2)
        ax.set_title(f"A*, R = {radius:g} m: {path.length:.1f} m, {path.expanded} cells expanded")
    p = out / "fig8_astar.png"
    fig.savefig(p, dpi=110)
    return p


def run_and_save(system, gm, start, goal, radius, min_radius, name, out, rows, label):
    t0 = time.perf_counter()
    run = navigate(
        system, gm, start, goal, radius=radius, min_radius=min_radius, speed=1.5, robot_radius=ROBOT
    )
    seconds = time.perf_counter() - t0
    figs = plotting.navigation_figures(run)
    fig = Figure(figsize=(13, 5.2), layout="constrained")
    # re-draw the run and the radius schedule side by side in one file
    axs = fig.subplots(1, 2, width_ratios=(1.6, 1))
    plotting.plot_map(gm, ax=axs[0], inflate=(min_radius,))
    pos = run.trajectory.positions
    for i in range(pos.shape[1]):
        axs[0].plot(pos[:, i].real, pos[:, i].imag, lw=1)
    for k in np.linspace(0, pos.shape[0] - 1, 8).astype(int):
        ring = np.append(pos[k], pos[k, 0])
        axs[0].plot(ring.real, ring.imag, color="black", lw=0.7)
    axs[0].set_title(f"{label}: R = {radius:g} m, R_min = {min_radius:g} m")
    t, rad = run.schedule
    axs[1].plot(t, rad, label="formation radius")
    clear = gm.clearance_at(pos) - ROBOT
    axs[1].plot(run.trajectory.timepts, clear.min(axis=1), label="min robot clearance")
    axs[1].axhline(0, color="black", lw=0.8)
    axs[1].set_xlabel("t (s)")
    axs[1].set_ylabel("m")
    axs[1].legend(fontsize=8)
    p = out / f"{name}.png"
    fig.savefig(p, dpi=110)
    del figs
    rows.append(
        (
            name,
            label,
            radius,
            run.reached,
            run.path.length,
            float(rad.min()),
            float(run.min_clearance.min()),
            len(run.collisions),
            seconds,
        )
    )
    return run


def long_team():
    """Six robots in a 2:1 formation (4 m long along x, 2 m wide), leaders at the ends."""
    shape = np.array([-2, 2, -1 + 1j, 1 + 1j, -1 - 1j, 1 - 1j])
    edges = [(0, 2), (1, 2), (0, 3), (1, 3), (0, 4), (1, 4), (0, 5), (1, 5), (2, 3), (4, 5)]
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, bound=2.0, seed=0)
    return lapform.FormationSystem(lap, gains, edges)


def long_corridor_map(gap: float = 7.0) -> GridMap:
    """60 x 40 m split by a wall (x 28-32) with one corridor ``gap`` metres wide."""
    lo, hi = 20 - gap / 2, 20 + gap / 2
    return GridMap.from_shapes(
        60, 40, rectangles=[(28, 0, 32, lo), (28, hi, 32, 40)], resolution=0.25
    )


#: The elongated team: radius 4.7 m at full size (κ = 2.25: 9 m long, 4.5 m wide, with
#: 0.2 m bodies), down to 2.7 m, preferring to go broadside (θ = 90°).
LONG = {
    "radius": 4.7,
    "min_radius": 2.7,
    "robot_radius": ROBOT,
    "speed": 1.0,
    "heading": np.pi / 2,
}


def fig13(out: Path, system, gm: GridMap) -> tuple[list, list[Path]]:
    """The elongated formation with and without rotation: ``(runs, files written)``."""
    runs = []
    for rotate in (True, False):
        t0 = time.perf_counter()
        run = navigate(system, gm, 8 + 20j, 52 + 20j, rotate=rotate, **LONG)
        runs.append(
            (
                f"2:1 formation, {'rotate' if rotate else 'no rotation'}",
                run,
                time.perf_counter() - t0,
            )
        )
    fig = Figure(figsize=(13, 7.5), layout="constrained")
    grid = fig.subplots(2, 2, height_ratios=(1.6, 1))
    shape = system.shape().points
    order = np.argsort(np.angle(shape - shape.mean()))  # the outline around the shape
    degrees = np.concatenate([np.degrees(run.rotation[1]) for _, run, _ in runs])
    rot_lim = (10 * np.floor(degrees.min() / 10) - 10, 10 * np.ceil(degrees.max() / 10) + 10)
    for col, (label, run, _) in enumerate(runs):
        ax = grid[0, col]
        plotting.plot_map(gm, ax=ax)
        pos = run.trajectory.positions
        colors = plotting._agent_colors(pos.shape[1])
        for i in range(pos.shape[1]):
            ax.plot(pos[:, i].real, pos[:, i].imag, color=colors[i], lw=0.9)
        for k in np.linspace(0, pos.shape[0] - 1, 9).astype(int):
            ring = pos[k, np.append(order, order[0])]
            ax.plot(ring.real, ring.imag, color="black", lw=0.7)
        r = run.schedule[1]
        ax.set_title(
            f"{label}: smallest radius {r.min():.2f} m, min clearance "
            f"{run.min_clearance.min():.2f} m",
            fontsize=10,
        )
        a1 = grid[1, col]
        a1.plot(run.schedule[0], r, color="#1f77b4")
        a1.axhline(LONG["radius"], color="grey", ls=":", lw=1)
        a1.axhline(LONG["min_radius"], color="grey", ls="--", lw=1)
        a1.set_ylim(0, LONG["radius"] + 0.5)
        a1.set_xlabel("t (s)")
        a1.set_ylabel("commanded radius (m)", color="#1f77b4")
        a2 = a1.twinx()
        a2.plot(run.rotation[0], np.degrees(run.rotation[1]), color="#2ca02c")
        a2.set_ylabel("commanded rotation θ (deg)", color="#2ca02c")
        a2.set_ylim(*rot_lim)
    p = out / "fig13_long_corridor.png"
    fig.savefig(p, dpi=110)
    written = [p]
    for (_, run, _), tag in zip(runs, ("rotate", "no_rotation"), strict=True):
        written.append(save_animation(run, out / f"fig13_long_corridor_{tag}.gif"))
    return runs, written


def fmt_run(label: str, run, seconds: float) -> list[str]:
    """One row of the footprint table."""
    theta = np.degrees(run.rotation[1])
    return [
        label,
        "yes" if run.reached else "NO",
        "never" if run.time_to_goal is None else f"{run.time_to_goal:.1f}",
        f"{run.schedule[1].min():.2f}",
        f"{theta.min():.0f} .. {theta.max():.0f}",
        f"{run.min_clearance.min():.3f}",
        f"{run.min_inter_robot_distance:.3f}",
        str(run.attempts),
        f"{seconds:.1f}",
    ]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(Path("reports") / "paper"))
    args = parser.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    written = [fig8(out)]
    systems = {name: lapform.design(name) for name in ("paper-five", "paper-six")}
    rows = []
    gm = blocks_map()
    for name, system in systems.items():
        short = name.split("-")[1]
        for radius, fig in ((8.0, "fig9"), (12.0, "fig10")):
            run_and_save(
                system,
                gm,
                START,
                GOAL,
                radius,
                radius,
                f"{fig}_R{radius:g}_{short}",
                out,
                rows,
                name,
            )
        run_and_save(
            system,
            corridor_map(),
            8 + 20j,
            62 + 20j,
            5.0,
            2.6,
            f"fig11_corridor_{short}",
            out,
            rows,
            name,
        )
    demo = lapform.load_scenario("paper-six")
    demo_map = grid_map_of(demo.navigation)
    nav = demo.navigation
    for name, system in systems.items():
        short = name.split("-")[1]
        run = run_and_save(
            system,
            demo_map,
            nav["start"],
            nav["goal"],
            nav["radius"],
            nav["min_radius"],
            f"fig12_demo_map_{short}",
            out,
            rows,
            name,
        )
        if short == "six":
            written.append(save_animation(run, out / "fig12_demo_map_six.gif"))
    written += [out / f"{r[0]}.png" for r in rows]
    footprint, files = fig13(out, long_team(), long_corridor_map(7.0))
    written += files
    t0 = time.perf_counter()
    demo_run = navigate_scenario(systems["paper-six"], nav)
    footprint.append(("paper-six demo (deployed, safety)", demo_run, time.perf_counter() - t0))
    print(
        f"{'figure':<26} {'system':<11} {'R':>5} {'reached':>8} {'path m':>7} "
        f"{'R used':>7} {'min clear m':>11} {'collisions':>10} {'s':>5}"
    )
    for name, label, radius, reached, length, rmin, clear, coll, sec in rows:
        print(
            f"{name:<26} {label:<11} {radius:5g} {'yes' if reached else 'NO':>8} "
            f"{length:7.1f} {rmin:7.2f} {clear:11.3f} {coll:10d} {sec:5.1f}"
        )
    print()
    print("Elongated formation (2:1) through a 7 m corridor, and the paper-six demo navigation")
    header = [
        "run",
        "reached",
        "time to goal s",
        "smallest radius m",
        "rotation deg",
        "min clearance m",
        "min robot dist m",
        "attempts",
        "compute s",
    ]
    print(table(header, [fmt_run(*r) for r in footprint], left=(0,)))
    print()
    for p in written:
        print(f"wrote {p}")
    print(f"total {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
