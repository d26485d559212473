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

Prints, for every run: reached, path length, smallest radius used, minimum clearance
of any robot and the number of collisions.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import lapform
from lapform import plotting
from lapform.navigation import grid_map_of, navigate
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
        path = plan_path(gm, START, GOAL, radius=radius)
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


def animate(run, gm, path: Path, frames: int = 80) -> Path:
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots()
    plotting.plot_map(gm, ax=ax, inflate=(run.min_radius,))
    pos = run.trajectory.positions
    idx = np.linspace(0, pos.shape[0] - 1, frames).astype(int)
    dots = ax.scatter(pos[0].real, pos[0].imag, s=25, c="#1f77b4", zorder=3)
    (ring,) = ax.plot([], [], color="black", lw=0.8)
    title = ax.set_title("")

    def draw(k):
        p = pos[idx[k]]
        dots.set_offsets(np.column_stack([p.real, p.imag]))
        closed = np.append(p, p[0])
        ring.set_data(closed.real, closed.imag)
        title.set_text(f"t = {run.trajectory.timepts[idx[k]]:.1f} s")
        return dots, ring, title

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    anim.save(path, writer=PillowWriter(fps=12), dpi=70)
    return path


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
            written.append(animate(run, demo_map, out / "fig12_demo_map_six.gif"))
    written += [out / f"{r[0]}.png" for r in rows]
    print(
        f"{'figure':<26} {'system':<11} {'R':>5} {'reached':>8} {'path m':>7} "
        f"{'R used':>7} {'min clear m':>11} {'collisions':>10} {'s':>5}"
    )
    for name, label, radius, reached, length, rmin, clear, coll, sec in rows:
        print(
            f"{name:<26} {label:<11} {radius:5g} {'yes' if reached else 'NO':>8} "
            f"{length:7.1f} {rmin:7.2f} {clear:11.3f} {coll:10d} {sec:5.1f}"
        )
    for p in written:
        print(f"wrote {p}")
    print(f"total {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
