"""Regenerate, in the spirit of the paper's Figures 4-7, the simulated runs as PNG files.

Run from the repository root::

    python analysis/paper_figures.py              # writes reports/paper/*.png
    python analysis/paper_figures.py -o out/dir

Runs (initial positions, leader velocity V0 and duration from the built-in scenarios):

- fig4: five robots (``paper-five``, L1, H1, D1), leaders at V0 for 20 s;
- fig5: six robots (``paper-six``, L2, H2, D2), leaders at V0 for 30 s;
- fig6: five robots; at t = 10 s the leaders change velocities for 2 s so the line between
  them turns by +45° and halves in length, then both return to V0: the formation rotates
  and shrinks (no scaling term: the leaders' motion alone does it);
- fig7: five robots with the scaling law (eq. 17, k = 1): the desired leader distance
  r = 1 shrinks to 0.5 at t = 10 s and is restored to 1 at t = 20 s (30 s run, ten
  seconds past the scenario's duration so the restored formation can settle);
- eigenvalues: spectra of D_f L_ff and H_ff of both systems, and of L2_ff without gains
  (D = I), which is unstable.

Prints the final formation error ‖e(T)‖ of every run and the files written; takes a few
seconds.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

import lapform
from lapform.plotting import (
    plot_eigenvalues,
    plot_formation_error,
    plot_scale_rotation,
    plot_trajectories,
    save_figure,
)

SAMPLES_PER_SECOND = 100
TURN_START, TURN_LENGTH = 10.0, 2.0  # fig6: the leaders' manoeuvre
TURN_ANGLE, TURN_SCALE = np.deg2rad(45.0), 0.5
SHRINK_AT, RESTORE_AT, FIG7_DURATION = 10.0, 20.0, 30.0  # fig7: changes of r
SCALING_GAIN = 1.0


def _timepts(duration: float) -> np.ndarray:
    return np.linspace(0.0, duration, round(duration * SAMPLES_PER_SECOND) + 1)


def _formation_panel(ax, traj, when: float, graph, title: str, halfwidth=None) -> None:
    """One configuration at time ``when``: agents, sensing graph, best similar formation.

    ``halfwidth`` fixes the view to a square of that half-width around the agents'
    centroid, so panels drawn with the same value show sizes to the same scale.
    """
    t, p = traj
    k = int(np.abs(t - when).argmin())
    z = p[k]
    fit = traj.formation.fit(z)
    target = traj.formation.similar(fit.c1, fit.c2)
    cmap = matplotlib.colormaps["tab10"]
    for j, i in graph.pairs():
        ax.annotate(
            "",
            xy=(z[i].real, z[i].imag),
            xytext=(z[j].real, z[j].imag),
            arrowprops={"arrowstyle": "->", "color": "0.55", "lw": 0.9, "shrinkA": 5, "shrinkB": 5},
        )
    ax.scatter(
        target.real,
        target.imag,
        s=110,
        facecolors="none",
        edgecolors="black",
        linestyle=":",
        label="best similar formation",
        zorder=3,
    )
    for i, zi in enumerate(z):
        lead = i in traj.leaders
        ax.scatter(
            zi.real,
            zi.imag,
            s=120 if lead else 45,
            marker="*" if lead else "o",
            color=cmap(i),
            edgecolors="black" if lead else "none",
            linewidths=0.5,
            zorder=4,
        )
        ax.annotate(str(i), (zi.real, zi.imag), xytext=(5, 4), textcoords="offset points")
    ax.set_title(f"{title}, t = {t[k]:.3g} s, ‖e‖ = {fit.residual:.2g}", fontsize=10)
    ax.set_xlabel("x = Re p")
    ax.set_ylabel("y = Im p")
    if halfwidth is None:
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.15)
    else:
        c = z.mean()
        ax.set_xlim(c.real - halfwidth, c.real + halfwidth)
        ax.set_ylim(c.imag - halfwidth, c.imag + halfwidth)
        ax.set_aspect("equal", adjustable="box")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def _formation_figure(traj, scenario, label: str) -> Figure:
    """Figures 4 and 5: paths, errors, and the initial, middle and final formations."""
    fig = Figure(figsize=(14.0, 9.0), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=[1.25, 1.0])
    ax_p = fig.add_subplot(grid[0, 0])
    ax_e = fig.add_subplot(grid[0, 1:])
    plot_trajectories(traj, ax=ax_p, graph=scenario.position_graph)
    ax_p.set_title("(a) trajectories, formations at start, middle, end")
    plot_formation_error(traj, ax=ax_e)
    ax_e.set_title("(b) formation errors e_i = p_i − (c1 + c2 ξ_i) and residual ‖e‖")
    t = traj.timepts
    moments = ((t[0], "(c) initial"), ((t[0] + t[-1]) / 2, "(d) middle"), (t[-1], "(e) final"))
    for col, (when, name) in enumerate(moments):
        _formation_panel(fig.add_subplot(grid[1, col]), traj, when, scenario.position_graph, name)
    fig.suptitle(label, fontsize=13)
    return fig


def _motion_figure(traj, scenario, label: str, moments) -> Figure:
    """Figures 6 and 7: paths, errors, scale and rotation, and formations at ``moments``.

    ``moments`` are (time, title) pairs; their formations are drawn to one scale.
    """
    fig = Figure(figsize=(14.0, 12.5), layout="constrained")
    grid = fig.add_gridspec(4, 3, height_ratios=[1.0, 1.0, 1.0, 1.3])
    ax_p = fig.add_subplot(grid[:3, 0])
    ax_e = fig.add_subplot(grid[0, 1:])
    ax_k = fig.add_subplot(grid[1, 1:], sharex=ax_e)
    ax_t = fig.add_subplot(grid[2, 1:], sharex=ax_e)
    t = traj.timepts
    fracs = [(when - t[0]) / (t[-1] - t[0]) for when, _ in moments]
    plot_trajectories(traj, ax=ax_p, graph=scenario.position_graph, snapshots=[0.0, *fracs])
    ax_p.set_title("(a) trajectories")
    plot_formation_error(traj, ax=ax_e)
    ax_e.set_title("(b) formation errors and residual ‖e‖")
    plot_scale_rotation(traj, axes=(ax_k, ax_t))
    ax_k.set_title("(c) scale κ(t)")
    ax_t.set_title("(d) rotation θ(t)")
    p = traj.positions
    idx = [int(np.abs(t - when).argmin()) for when, _ in moments]
    spread = max(float(np.abs(p[k] - p[k].mean()).max()) for k in idx)
    for col, (when, name) in enumerate(moments):
        ax = fig.add_subplot(grid[3, col])
        _formation_panel(ax, traj, when, scenario.position_graph, name, halfwidth=1.35 * spread)
    fig.suptitle(label, fontsize=13)
    return fig


def _eigen_figure(five, six, six_scenario) -> Figure:
    fig = Figure(figsize=(15.0, 4.8), layout="constrained")
    axes = fig.subplots(1, 3)
    plot_eigenvalues(five, ax=axes[0])
    axes[0].set_title("five robots: D1 L1_ff and H1_ff")
    plot_eigenvalues(six, ax=axes[1])
    axes[1].set_title("six robots: D2 L2_ff and H2_ff")
    plot_eigenvalues(six_scenario.position_laplacian, np.ones(six.n), ax=axes[2])
    axes[2].set_title("six robots without gains: L2_ff (D = I) is unstable")
    fig.suptitle("Closed-loop eigenvalues of the follower blocks", fontsize=13)
    return fig


def _turn_schedule(scenario):
    """Leaders' velocities for fig6: a 2 s manoeuvre that turns and shrinks their line."""
    v0 = scenario.leader_velocity
    r1, r2 = scenario.leaders
    gap = scenario.initial_positions[r2] - scenario.initial_positions[r1]  # kept until t = 10
    dv = gap * (TURN_SCALE * np.exp(1j * TURN_ANGLE) - 1) / TURN_LENGTH
    times = [0.0, TURN_START, TURN_START + TURN_LENGTH]
    return times, [[v0, v0], [v0 - dv / 2, v0 + dv / 2], [v0, v0]]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="reports/paper", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)
    start = time.perf_counter()

    s5 = lapform.load_scenario("paper-five")
    s6 = lapform.load_scenario("paper-six")
    sys5, sys6 = lapform.design(s5), lapform.design(s6)

    runs = {
        "fig4 five robots": lapform.simulate(
            sys5,
            s5.initial_positions,
            timepts=_timepts(s5.duration),
            leader_velocity=s5.leader_velocity,
        ),
        "fig5 six robots": lapform.simulate(
            sys6,
            s6.initial_positions,
            timepts=_timepts(s6.duration),
            leader_velocity=s6.leader_velocity,
        ),
        "fig6 rotate and shrink at 10 s": lapform.simulate(
            sys5,
            s5.initial_positions,
            timepts=_timepts(s5.duration),
            leader_velocity=_turn_schedule(s5),
        ),
        "fig7 shrink at 10 s, restore at 20 s": lapform.simulate(
            sys5,
            s5.initial_positions,
            timepts=_timepts(FIG7_DURATION),
            leader_velocity=s5.leader_velocity,
            leader_distance=([0.0, SHRINK_AT, RESTORE_AT], [1.0, 0.5, 1.0]),
            scaling_gain=SCALING_GAIN,
        ),
    }
    t4, t5, t6, t7 = runs.values()
    fig6_label = (
        f"Figure 6: five robots; at t = {TURN_START:g} s the leaders turn their line by "
        f"{np.rad2deg(TURN_ANGLE):+.0f}° and halve it within {TURN_LENGTH:g} s"
    )
    fig7_label = (
        f"Figure 7: five robots with the scaling law (k = {SCALING_GAIN:g}): r = 1 → 0.5 at "
        f"t = {SHRINK_AT:g} s → 1 at t = {RESTORE_AT:g} s"
    )
    figures = {
        "fig4_five_robots.png": _formation_figure(t4, s5, "Figure 4: five robots (L1, H1, D1)"),
        "fig5_six_robots.png": _formation_figure(t5, s6, "Figure 5: six robots (L2, H2, D2)"),
        "fig6_rotate_shrink.png": _motion_figure(
            t6,
            s5,
            fig6_label,
            (
                (TURN_START, "(e) before the turn"),
                (TURN_START + TURN_LENGTH, "(f) leaders done"),
                (s5.duration, "(g) final"),
            ),
        ),
        "fig7_shrink_restore.png": _motion_figure(
            t7,
            s5,
            fig7_label,
            (
                (SHRINK_AT, "(e) before shrinking"),
                (RESTORE_AT, "(f) shrunk"),
                (FIG7_DURATION, "(g) restored"),
            ),
        ),
        "eigenvalues.png": _eigen_figure(sys5, sys6, s6),
    }
    written = [save_figure(fig, out / name) for name, fig in figures.items()]

    print(f"{'run':40s} {'method':>9s} {'T (s)':>6s} {'final ‖e‖':>11s} {'κ(T)':>7s} {'θ(T)':>8s}")
    for name, traj in runs.items():
        theta = np.rad2deg(np.angle(traj.fit().c2[-1]))
        print(
            f"{name:40s} {traj.method:>9s} {traj.timepts[-1]:6.1f} "
            f"{traj.formation_error()[-1]:11.3e} {traj.scale()[-1]:7.4f} {theta:7.2f}°"
        )
    print()
    print(
        f"formation margin: five robots {sys5.formation_margin():.4g}, six robots "
        f"{sys6.formation_margin():.4g}"
    )
    print()
    for path in written:
        print(f"wrote {path}")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
