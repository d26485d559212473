"""Figures of simulated runs and closed-loop spectra (Wu et al. 2023, Figs. 4-12).

The figures follow those of the paper (:ref:`concepts-references`).

Every function draws on a :class:`matplotlib.axes.Axes` it is given, or on a new
:class:`matplotlib.figure.Figure` it creates without pyplot, and returns the axes, so
figures can be composed and saved from scripts and tests with no display and no global
matplotlib state. This module imports matplotlib, so it is not re-exported by
``lapform``; import it as ``lapform.plotting``.

- :func:`plot_trajectories`: the robots' paths in the plane, with the formation drawn at
  chosen fractions of the run (Figures 4a-f, 5a-f of the paper).
- :func:`plot_formation_error`: per-agent errors from the best similar formation and the
  total residual over time (Figures 4b-c, 5b-c).
- :func:`plot_scale_rotation`: the fitted scale κ(t) and rotation θ(t), with the
  commanded leader distance of a scaling run (Figures 6, 7).
- :func:`plot_eigenvalues`: the spectrum of D_f L_ff (and H_ff) with the formation margin,
  each loop's delay margin and sample-period bound, and a deployment region's boundary.
- :func:`save_figure`: write a PNG.

Examples
--------
>>> import numpy as np, lapform
>>> from lapform import plotting
>>> s = lapform.load_scenario("paper-five")
>>> traj = lapform.simulate(lapform.design(s), s.initial_positions,
...                         timepts=np.linspace(0, 5, 51), leader_velocity=s.leader_velocity)
>>> ax = plotting.plot_trajectories(traj)
>>> ax.get_xlabel()
'x = Re p'
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .exceptions import InputError

if TYPE_CHECKING:
    from .gains import Region

__all__ = [
    "navigation_figures",
    "plot_eigenvalues",
    "plot_formation_error",
    "plot_map",
    "plot_scale_rotation",
    "plot_trajectories",
    "save_figure",
]

_LEADER_WIDTH = 2.6
_FOLLOWER_WIDTH = 1.2


# --------------------------------------------------------------------------- helpers


def _new_axes(ax: Axes | None, figsize: tuple[float, float]) -> Axes:
    if ax is None:
        return Figure(figsize=figsize, layout="constrained").add_subplot()
    if not isinstance(ax, Axes):
        raise InputError(f"ax must be a matplotlib Axes, got {type(ax).__name__}")
    return ax


def _check_trajectory(traj, what: str, *, needs_formation: bool) -> None:
    from ._simulate import Trajectory

    if not isinstance(traj, Trajectory):
        raise InputError(
            f"{what} needs a lapform Trajectory (from lapform.simulate), got {type(traj).__name__}"
        )
    if needs_formation and traj.formation is None:
        raise InputError(
            f"{what} needs the formation shape ξ to measure against, but this trajectory "
            f"has none (traj.formation is None). Simulate a system that knows its shape: "
            f"build it with lapform.design(scenario), or from "
            f"lapform.laplacian_from_matrix(L, formation) instead of a bare matrix"
        )


def _agent_colors(n: int) -> list:
    """One colour per agent: tab10 for small teams, a continuous map beyond ten."""
    import matplotlib

    if n <= 10:
        cmap = matplotlib.colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = matplotlib.colormaps["turbo"]
    return [cmap(v) for v in np.linspace(0.05, 0.95, n)]


def _snapshot_indices(timepts: np.ndarray, snapshots) -> np.ndarray:
    try:
        fracs = np.atleast_1d(np.asarray(snapshots, dtype=float))
    except (TypeError, ValueError):
        fracs = np.array([np.nan])
    if fracs.ndim != 1 or not np.all(np.isfinite(fracs)) or np.any((fracs < 0) | (fracs > 1)):
        raise InputError(
            f"snapshots are fractions of the run in [0, 1] (0 = start, 1 = end), got {snapshots!r}"
        )
    target = timepts[0] + fracs * (timepts[-1] - timepts[0])
    return np.abs(timepts[None, :] - target[:, None]).argmin(axis=1)


def _band_limits(lo: float, hi: float, top_free: float) -> tuple[float, float]:
    """Axis limits that put [lo, hi] between 4 % and (1 − top_free) of the axis height."""
    if not hi > lo:
        lo, hi = lo - 0.5 * max(abs(lo), 1e-12), hi + 0.5 * max(abs(hi), 1e-12)
    scale = (hi - lo) / (1.0 - top_free - 0.04)
    bottom = lo - 0.04 * scale
    return bottom, bottom + scale


# --------------------------------------------------------------------------- trajectories


def plot_trajectories(
    traj,
    *,
    ax: Axes | None = None,
    snapshots: Sequence[float] = (0.0, 0.5, 1.0),
    labels: bool = True,
    graph=None,
) -> Axes:
    """Draw the robots' paths in the plane with the formation at chosen moments.

    Parameters
    ----------
    traj : Trajectory
        A simulated run (:func:`lapform.simulate`).
    ax : Axes, optional
        Where to draw; by default a new figure's only axes.
    snapshots : sequence of float
        Fractions of the run (0 = first sample, 1 = last) at which the formation is drawn
        as a closed shape; the sample nearest each fraction is used. ``()`` draws none.
    labels : bool
        Write every agent's index next to its final position.
    graph : EdgeList or sequence of (j, i), optional
        A sensing graph (i receives from j). When given, each snapshot draws the graph's
        edges as segments between the agents; otherwise the polygon through the agents in
        index order, closed.

    Returns
    -------
    Axes
        With one line per agent path (``ax.lines[:n]``, in agent order), the snapshot
        shapes, start (hollow) and end (filled) markers and a legend. x is Re p, y is
        Im p, with equal aspect.

    Raises
    ------
    InputError
        Not a Trajectory, a snapshot fraction outside [0, 1], or a graph with an agent
        index outside the team.

    Notes
    -----
    Leaders' paths are drawn thicker and end in a star. Cost O(n·T) to draw.
    """
    _check_trajectory(traj, "plot_trajectories", needs_formation=False)
    ax = _new_axes(ax, (6.0, 5.0))
    t, p = traj
    n = p.shape[1]
    leaders = list(traj.leaders)
    colors = _agent_colors(n)
    idx = _snapshot_indices(t, snapshots)
    edges = None
    if graph is not None:
        from .graph import as_edge_list

        el = as_edge_list(graph, n=n)
        if el.n != n:
            raise InputError(f"graph has {el.n} nodes but the trajectory has {n} agents")
        edges = np.column_stack([el.sources, el.targets])

    lines = ax.plot(p.real, p.imag)
    for i, line in enumerate(lines):
        lead = i in leaders
        line.set(
            color=colors[i],
            linewidth=_LEADER_WIDTH if lead else _FOLLOWER_WIDTH,
            zorder=3 if lead else 2,
            label=f"_agent {i}",
        )

    grays = np.linspace(0.65, 0.0, max(idx.size, 1))
    styles = [":", "--", "-", "-."]
    snap_handles = []
    for k, ti in enumerate(idx):
        style = {
            "color": str(grays[k]),
            "linestyle": styles[k % len(styles)] if idx.size > 1 else "-",
            "linewidth": 1.1,
            "zorder": 4,
            "label": f"formation at t = {t[ti]:.3g} s",
        }
        z = p[ti]
        if edges is None:
            ring = np.append(z, z[0])
            (art,) = ax.plot(ring.real, ring.imag, **style)
        else:
            seg = np.stack(
                [
                    np.column_stack([z[edges[:, 0]].real, z[edges[:, 0]].imag]),
                    np.column_stack([z[edges[:, 1]].real, z[edges[:, 1]].imag]),
                ],
                axis=1,
            )
            art = LineCollection(seg, **style)
            ax.add_collection(art)
        snap_handles.append(art)
        if 0 < ti < t.size - 1:
            ax.scatter(z.real, z.imag, s=12, c=colors, zorder=5, linewidths=0)

    follow = np.setdiff1d(np.arange(n), leaders)
    ax.scatter(
        p[0].real, p[0].imag, s=36, facecolors="white", edgecolors=colors, zorder=6, linewidths=1.4
    )
    ax.scatter(
        p[-1, follow].real, p[-1, follow].imag, s=36, c=[colors[i] for i in follow], zorder=6
    )
    ax.scatter(
        p[-1, leaders].real,
        p[-1, leaders].imag,
        s=150,
        marker="*",
        c=[colors[i] for i in leaders],
        edgecolors="black",
        linewidths=0.6,
        zorder=7,
    )
    if labels:
        for i in range(n):
            ax.annotate(
                str(i),
                xy=(p[-1, i].real, p[-1, i].imag),
                xytext=(5, 4),
                textcoords="offset points",
                color=colors[i],
                fontsize=9,
                fontweight="bold",
                zorder=8,
            )

    handles = [
        Line2D([], [], color="0.35", linewidth=_LEADER_WIDTH, label="leader path"),
        Line2D([], [], color="0.35", linewidth=_FOLLOWER_WIDTH, label="follower path"),
        Line2D(
            [], [], linestyle="none", marker="o", mfc="white", mec="0.3", mew=1.4, label="start"
        ),
        Line2D([], [], linestyle="none", marker="o", color="0.3", label="end (follower)"),
        Line2D(
            [], [], linestyle="none", marker="*", ms=11, color="0.3", mec="k", label="end (leader)"
        ),
        *snap_handles,
    ]
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.85)
    ax.set_xlabel("x = Re p")
    ax.set_ylabel("y = Im p")
    ax.set_aspect("equal", adjustable="box")
    ax.margins(0.08)  # room for the index labels beside the final positions
    ax.grid(True, alpha=0.3)
    return ax


# --------------------------------------------------------------------------- errors


def plot_formation_error(traj, *, ax: Axes | None = None, parts: bool = True) -> Axes:
    """Draw the formation error over time: per-agent parts and the total residual.

    The error of agent i is e_i(t) = p_i(t) − (c1(t) + c2(t)·ξ_i), its offset from the
    best similar formation (:meth:`Trajectory.error_vector`); the residual is
    ‖e(t)‖ (:meth:`Trajectory.formation_error`).

    Parameters
    ----------
    traj : Trajectory
        A simulated run with a formation shape.
    ax : Axes, optional
        Where to draw; by default a new figure's only axes.
    parts : bool
        True: draw Re e_i (solid) and Im e_i (dashed) of every agent on ``ax`` (linear
        scale) and the residual on a log-scale twin axes sharing ``ax``'s x-axis
        (``[a for a in ax.get_shared_x_axes().get_siblings(ax) if a is not ax]``).
        False: draw only the residual, on ``ax`` itself, log scale.

    Returns
    -------
    Axes
        The axes of the parts (``parts=True``) or of the residual (``parts=False``).

    Raises
    ------
    InputError
        Not a Trajectory, or a trajectory without a formation shape.

    Notes
    -----
    Agents have the colours of :func:`plot_trajectories`. With ``parts=True`` the top
    band of both axes is kept free of data for the legend, since the curves leave no
    corner empty. Cost O(n·T).
    """
    _check_trajectory(traj, "plot_formation_error", needs_formation=True)
    ax = _new_axes(ax, (7.0, 4.0))
    t = traj.timepts
    resid = traj.formation_error()
    resid_style = {"color": "black", "linewidth": 2.0, "label": "residual ‖e(t)‖"}
    if not parts:
        ax.plot(t, resid, **resid_style)
        ax.set_yscale("log")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("residual ‖e(t)‖ (log scale)")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        return ax

    err = traj.error_vector()
    n = err.shape[1]
    colors = _agent_colors(n)
    re_lines = ax.plot(t, err.real, linewidth=1.2)
    im_lines = ax.plot(t, err.imag, linewidth=1.2, linestyle="--")
    for i in range(n):
        re_lines[i].set(color=colors[i], label=f"Re e_{i}")
        im_lines[i].set(color=colors[i], label=f"Im e_{i}")
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error e_i(t) (Re solid, Im dashed)")
    ax.grid(True, alpha=0.3)
    ax.set_xlim(t[0], t[-1])

    twin = ax.twinx()
    twin.plot(t, resid, **resid_style, zorder=5)
    twin.set_yscale("log")
    twin.set_ylabel("residual ‖e(t)‖ (log scale)")
    # the parts are the primary data: keep them above the twin's (transparent) patch
    ax.set_zorder(twin.get_zorder() + 1)
    ax.patch.set_visible(False)

    lead = set(traj.leaders)
    # beyond ten agents the colours come from a continuous map: a key per agent won't help
    handles = [
        Line2D([], [], color=colors[i], label=f"{i} (leader)" if i in lead else f"{i}")
        for i in range(n if n <= 10 else 0)
    ]
    handles += [
        Line2D([], [], color="0.3", label="Re e_i"),
        Line2D([], [], color="0.3", linestyle="--", label="Im e_i"),
        Line2D([], [], color="black", linewidth=2.0, label="‖e‖ (right, log)"),
    ]
    # The curves fill the whole time span (the residual falls from top left to bottom
    # right, the parts hug zero), so no corner is free: both axes keep a band at the top
    # free of data and the legend lies there, in at most two rows.
    rows = 1 if len(handles) <= 9 else 2
    ncols = -(-len(handles) // rows)
    top_free = 0.08 + 0.09 * rows
    parts_all = np.concatenate([err.real.ravel(), err.imag.ravel()])
    ax.set_ylim(*_band_limits(float(parts_all.min()), float(parts_all.max()), top_free))
    positive = resid[resid > 0]
    if positive.size:
        lo, hi = _band_limits(
            float(np.log10(positive.min())), float(np.log10(positive.max())), top_free
        )
        twin.set_ylim(10.0**lo, 10.0**hi)
    ax.legend(
        handles=handles,
        loc="upper center",
        fontsize=8,
        ncols=ncols,
        framealpha=0.85,
        borderaxespad=0.3,
        columnspacing=1.2,
        handlelength=1.8,
    )
    return ax


# --------------------------------------------------------------------------- scale, rotation


def plot_scale_rotation(traj, *, axes: Sequence[Axes] | None = None) -> tuple[Axes, Axes]:
    """Draw the fitted scale κ(t) and rotation θ(t) of the formation.

    κ(t) = |c2(t)| and θ(t) = arg c2(t) come from the best similar formation at every
    sample (:meth:`Trajectory.scale`, :meth:`Trajectory.rotation`). Dotted: what the
    leaders alone impose, |p_r2 − p_r1| / |ξ_r2 − ξ_r1| and
    arg((p_r2 − p_r1) / (ξ_r2 − ξ_r1)). Dashed, for a scaling run: the commanded scale
    r(t) / |ξ_r2 − ξ_r1|.

    Parameters
    ----------
    traj : Trajectory
        A simulated run with a formation shape.
    axes : pair of Axes, optional
        Where to draw κ and θ; by default a new figure with two rows sharing t.

    Returns
    -------
    (Axes, Axes)
        The scale axes and the rotation axes (θ in degrees). On a new figure the two share
        t and only the rotation axes is labelled with it.

    Raises
    ------
    InputError
        Not a Trajectory, a trajectory without a formation shape, or ``axes`` that is not
        a pair of Axes.

    Notes
    -----
    θ is unwrapped (continuous), then shifted by a whole number of turns so that its final
    value lies in (−180°, 180°]; unwrapping alone keeps the branch of the first sample's
    fit, which is arbitrary.
    """
    _check_trajectory(traj, "plot_scale_rotation", needs_formation=True)
    shared = axes is None
    if shared:
        fig = Figure(figsize=(7.0, 5.0), layout="constrained")
        ax_k, ax_t = fig.subplots(2, 1, sharex=True)
    else:
        pair = tuple(axes) if isinstance(axes, Sequence | np.ndarray) else ()
        if len(pair) != 2 or not all(isinstance(a, Axes) for a in pair):
            raise InputError("axes must be a pair of matplotlib Axes (scale, rotation)")
        ax_k, ax_t = pair
    t = traj.timepts
    xi = traj.formation.points
    r1, r2 = traj.leaders
    base = xi[r2] - xi[r1]
    ratio = (traj.positions[:, r2] - traj.positions[:, r1]) / base

    ax_k.plot(t, traj.scale(), color="C0", linewidth=2.0, label="κ(t) = |c2| (fit)")
    ax_k.plot(t, np.abs(ratio), color="C0", linewidth=1.0, linestyle=":", label="leaders' gap")
    if traj.leader_distance is not None:
        ax_k.plot(
            t,
            np.asarray(traj.leader_distance) / abs(base),
            color="C3",
            linewidth=1.4,
            linestyle="--",
            label="commanded r(t)/|ξ_r1 − ξ_r2|",
        )
    ax_k.set_ylabel("scale κ")
    if not shared:
        ax_k.set_xlabel("t (s)")
    ax_k.grid(True, alpha=0.3)
    ax_k.legend(loc="best", fontsize=8)

    theta = np.rad2deg(traj.rotation())
    turns = np.round(theta[-1] / 360.0)
    if theta[-1] - 360.0 * turns <= -180.0:
        turns -= 1
    theta = theta - 360.0 * turns
    lead = np.rad2deg(np.unwrap(np.angle(ratio)))
    lead = lead - 360.0 * np.round((lead[-1] - theta[-1]) / 360.0)
    ax_t.plot(t, theta, color="C1", linewidth=2.0, label="θ(t) = arg c2 (fit)")
    ax_t.plot(t, lead, color="C1", linewidth=1.0, linestyle=":", label="leaders' line")
    ax_t.set_ylabel("rotation θ (deg)")
    ax_t.set_xlabel("t (s)")
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(loc="best", fontsize=8)
    return ax_k, ax_t


# --------------------------------------------------------------------------- spectrum

#: Points on each region boundary curve (circles and the delay curve).
_BOUNDARY_POINTS = 2049
#: Pixels along the longer side of the admissible-set shading.
_SHADE_PIXELS = 480
#: RGBA of the admissible-set shading (tab:cyan, light).
_ADMISSIBLE = (0.09, 0.75, 0.81, 0.14)


def _region_conditions(region) -> list[tuple[str, str, str]]:
    """``(name, gid, legend label)`` of each condition the region sets, in a fixed order."""
    slack = f" (+{region.slack:.0%} slack)" if region.slack > 0 else ""
    out = []
    if region.delay is not None:
        out.append(("delay", "region-delay", f"delay τ = {region.delay:g} s{slack}"))
    if region.sample_period is not None:
        out.append(
            (
                "sample_period",
                "region-sample-period",
                f"sample period h = {region.sample_period:g} s{slack}",
            )
        )
    if region.damping is not None:
        out.append(
            ("damping", "region-damping", f"damping |Im λ| ≤ c Re λ, c = {region.damping:g}")
        )
    if region.max_modulus is not None:
        out.append(("max_modulus", "region-modulus", f"|λ| ≤ ρ = {region.max_modulus:g}"))
    return out


def _region_boundary(region, name: str, reach: float) -> np.ndarray:
    """The boundary curve of one condition as complex points (λ-plane).

    The delay and sample-period conditions are those :meth:`Region.violations` checks:
    τ' = (1 + slack)·τ and h' = (1 + slack)·h. ``reach`` is how far the damping rays run.
    """
    if name == "delay":
        # |φ| + τ' r = π/2, r from 0 to π/(2τ'): the upper half, then its mirror image
        tau = region.delay * (1 + region.slack)
        r = np.linspace(0.0, 0.5 * np.pi / tau, _BOUNDARY_POINTS // 2 + 1)
        upper = r * np.exp(1j * (0.5 * np.pi - tau * r))
        return np.concatenate([upper, np.conj(upper[-2::-1])])
    theta = np.linspace(0.0, 2 * np.pi, _BOUNDARY_POINTS)
    if name == "sample_period":
        # |1 − h'λ| = 1: the circle through 0 with centre 1/h'
        h = region.sample_period * (1 + region.slack)
        return (1.0 + np.exp(1j * theta)) / h
    if name == "damping":
        slope = np.exp(1j * np.arctan(region.damping))
        return np.array([reach * slope, 0.0, reach * np.conj(slope)])
    return region.max_modulus * np.exp(1j * theta)


def _region_mask(region, lam: np.ndarray) -> np.ndarray:
    """Boolean array: which points ``lam`` satisfy every condition (and Re λ > 0)."""
    ok = lam.real > 0
    r = np.abs(lam)
    if region.delay is not None:
        ok &= np.abs(np.angle(lam)) + region.delay * (1 + region.slack) * r <= 0.5 * np.pi
    if region.sample_period is not None:
        ok &= np.abs(1.0 - region.sample_period * (1 + region.slack) * lam) <= 1.0
    if region.damping is not None:
        ok &= np.abs(lam.imag) <= region.damping * lam.real
    if region.max_modulus is not None:
        ok &= r <= region.max_modulus
    return ok


def _draw_region(ax: Axes, region, xlim, ylim) -> list:
    """Shade the admissible set over the view and draw each condition's boundary.

    Returns the legend handles: the boundaries, then a patch for the shading.
    """
    from matplotlib.patches import Patch

    # long enough for the damping rays to leave the view
    reach = 4.0 * float(np.hypot(max(map(abs, xlim)), max(map(abs, ylim))))
    handles = []
    # (colour, style, width): near 0 the delay curve is Re λ ≈ τ' Im² and the sampling
    # circle Re λ ≈ h' Im²/2, one on the other when h = 2τ: the delay curve is wider
    looks = {
        "delay": ("C1", "-", 2.6),
        "sample_period": ("C4", "-.", 1.4),
        "damping": ("C5", ":", 1.6),
        "max_modulus": ("C8", "--", 1.4),
    }
    for name, gid, label in _region_conditions(region):
        z = _region_boundary(region, name, reach)
        color, style, width = looks[name]
        (line,) = ax.plot(
            z.real,
            z.imag,
            color=color,
            linestyle=style,
            linewidth=width,
            zorder=3,
            gid=gid,
            label=label,
        )
        handles.append(line)
    (x0, x1), (y0, y1) = xlim, ylim
    aspect = (y1 - y0) / (x1 - x0)
    nx = _SHADE_PIXELS if aspect <= 1 else max(int(_SHADE_PIXELS / aspect), 2)
    ny = _SHADE_PIXELS if aspect >= 1 else max(int(_SHADE_PIXELS * aspect), 2)
    # pixel centres, so that pixel (i, j) shows exactly the point it is computed at
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    inside = _region_mask(region, xs[None, :] + 1j * ys[:, None])
    rgba = np.zeros((ny, nx, 4))
    rgba[..., :3] = _ADMISSIBLE[:3]
    rgba[..., 3] = np.where(inside, _ADMISSIBLE[3], 0.0)
    ax.imshow(
        rgba,
        origin="lower",
        extent=(x0, x1, y0, y1),
        aspect="auto",
        interpolation="nearest",
        zorder=0,
        gid="region-admissible",
    )
    handles.append(Patch(facecolor=_ADMISSIBLE, label="admissible region"))
    return handles


def _limits_line(name: str, lam: np.ndarray) -> str:
    from .gains._region import spectrum_limits

    lim = spectrum_limits(lam)
    if lam.size and lam.real.min() <= 0:
        return f"{name}: unstable, no delay or sample-period margin"
    return (
        f"{name}: delay margin {lim['delay_margin']:.4g} s, "
        f"max sample period {lim['max_sample_period']:.4g} s"
    )


def plot_eigenvalues(
    system_or_matrix,
    gains=None,
    *,
    ax: Axes | None = None,
    leaders=None,
    velocity: bool | None = None,
    region: Region | dict | None = None,
) -> Axes:
    """Draw the eigenvalues of D_f L_ff in the complex plane with the formation margin.

    Parameters
    ----------
    system_or_matrix : FormationSystem, ComplexLaplacian or (n, n) array_like
        A closed loop, or a position Laplacian L (then ``gains`` is required).
    gains : GainDesign or array_like of complex, optional
        The gains d (n values, or one per follower) for a Laplacian; a FormationSystem
        carries its own.
    ax : Axes, optional
        Where to draw; by default a new figure's only axes.
    leaders : pair of int, optional
        The leaders of a plain matrix (default (0, 1)); for a FormationSystem they must
        match its own.
    velocity : bool, optional
        Also draw the eigenvalues of H_ff (squares). Default: when given a
        FormationSystem. True needs a FormationSystem.
    region : Region or dict, optional
        A deployment region (:class:`lapform.gains.Region`, or a dict of its fields).
        Its conditions apply to every eigenvalue drawn, of D_f L_ff and of H_ff alike.

    Returns
    -------
    Axes
        The eigenvalues (Re λ on x, Im λ on y), the imaginary axis (gid
        ``"imaginary-axis"``), a dashed vertical line at the margin min Re λ(D_f L_ff)
        (gid ``"margin"``) annotated with its value, and the unstable half-plane shaded.
        The title gives each loop's delay margin min (π/2 − |arg λ|)/|λ| and largest
        sample period min 2 Re λ/|λ|² (below any title ``ax`` already had). With a
        region: one line per condition set, on the boundary of that condition as
        :meth:`Region.violations` checks it, with τ' = (1 + slack)·τ and
        h' = (1 + slack)·h — the delay curve |arg λ| + τ'|λ| = π/2 (gid
        ``"region-delay"``), the sampling circle |1 − h'λ| = 1 of centre and radius
        1/h' (``"region-sample-period"``), the damping rays at ±arctan c
        (``"region-damping"``), the circle |λ| = ρ (``"region-modulus"``) — each
        labelled in the legend, and the admissible set shaded lightly (an image, gid
        ``"region-admissible"``).

    Raises
    ------
    InputError
        A Laplacian without gains, gains or other leaders with a FormationSystem, or
        ``velocity=True`` without one; a region that is neither a Region nor a dict of
        its fields; bad matrices or gains as in :func:`lapform.gain_spectrum`.

    Notes
    -----
    One dense eigenvalue problem per matrix: O(k³) for k followers. The view is fitted
    to the eigenvalues, the origin and the margin, never to the region, whose boundary
    may run beyond it (a sampling circle of radius 1/h' can be far larger than the
    spectrum); the shading is evaluated on a fixed grid of pixels over that view.

    Examples
    --------
    >>> import lapform
    >>> from lapform import plotting
    >>> s = lapform.load_scenario("paper-six")
    >>> ax = plotting.plot_eigenvalues(
    ...     s.position_laplacian, s.gains, region={"delay": 0.01, "sample_period": 0.02}
    ... )
    >>> ax.get_title()
    'D_f L_ff: delay margin 0.0115 s, max sample period 0.02295 s'
    >>> [t.get_text() for t in ax.get_legend().get_texts()][-3:]
    ['delay τ = 0.01 s (+10% slack)', 'sample period h = 0.02 s (+10% slack)', 'admissible region']
    """
    from .gains import gain_spectrum
    from .gains._region import as_region
    from .system import FormationSystem

    region = as_region(region)
    hff = None
    if isinstance(system_or_matrix, FormationSystem):
        sysm = system_or_matrix
        if gains is not None:
            raise InputError(
                "a FormationSystem carries its own gains; to try other gains pass its "
                "Laplacian instead: plot_eigenvalues(system.L, gains)"
            )
        if leaders is not None and tuple(leaders) != tuple(sysm.leaders):
            raise InputError(f"leaders={tuple(leaders)} but the system's are {sysm.leaders}")
        b = sysm.blocks(sparse=False)
        lam = np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"])
        if velocity is None or velocity:
            hff = np.linalg.eigvals(b["H_ff"])
    else:
        if gains is None:
            raise InputError(
                "plot_eigenvalues of a Laplacian needs its gains d: "
                "plot_eigenvalues(L, gains), or pass a FormationSystem"
            )
        if velocity:
            raise InputError("velocity=True needs a FormationSystem: a Laplacian alone has no H_ff")
        lam = gain_spectrum(system_or_matrix, gains, leaders=leaders)
    # a new figure with a region gets room on the right for the longer legend
    outside = ax is None and region.active
    ax = _new_axes(ax, (8.0, 4.5) if outside else (5.5, 4.5))
    margin = float(lam.real.min())

    ax.scatter(lam.real, lam.imag, s=46, color="C0", zorder=5, label="λ(D_f L_ff)")
    pts = [lam]
    if hff is not None:
        ax.scatter(
            hff.real,
            hff.imag,
            s=52,
            marker="s",
            facecolors="none",
            edgecolors="C2",
            linewidths=1.5,
            zorder=4,
            label="λ(H_ff)",
        )
        pts.append(hff)
    allpts = np.concatenate([*pts, [0.0, margin]])
    xlo, xhi = float(allpts.real.min()), float(allpts.real.max())
    ylo, yhi = float(allpts.imag.min()), float(allpts.imag.max())
    span = max(xhi - xlo, yhi - ylo, 1e-3)
    pad = 0.12 * span
    xlim, ylim = (xlo - pad, xhi + pad), (ylo - pad, yhi + pad)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.axvspan(xlo - pad, 0.0, color="C3", alpha=0.07, linewidth=0, label="unstable (Re λ ≤ 0)")
    ax.axvline(0.0, color="black", linewidth=0.9, gid="imaginary-axis")
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.axvline(
        margin,
        color="C3",
        linestyle="--",
        linewidth=1.3,
        gid="margin",
        label="formation margin min Re λ",
    )
    # the label lies beside the line on the side with more room, never past the axes
    right = margin <= 0.5 * (xlim[0] + xlim[1])
    ax.annotate(
        f"margin = {margin:.4g}",
        xy=(margin, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(4 if right else -4, -14),
        textcoords="offset points",
        ha="left" if right else "right",
        color="C3",
        fontsize=9,
        bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none", "alpha": 0.8},
    )
    extra = _draw_region(ax, region, xlim, ylim) if region.active else []
    title = [_limits_line("D_f L_ff", lam)]
    if hff is not None:
        title.append(_limits_line("H_ff", hff))
    if ax.get_title():
        title.insert(0, ax.get_title())
    ax.set_title("\n".join(title), fontsize=9)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    handles += [h for h in extra if h not in handles]
    where = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)} if outside else {"loc": "best"}
    ax.legend(handles=handles, fontsize=8, framealpha=0.85, **where)
    return ax


# --------------------------------------------------------------------------- output


def save_figure(fig: Figure, path) -> Path:
    """Write a figure as a PNG (120 dpi), creating missing parent directories.

    Parameters
    ----------
    fig : Figure
    path : str or pathlib.Path
        The file to write; ``.png`` is appended when it has no suffix.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        Not a Figure, or a path with a suffix other than ``.png``.
    """
    if not isinstance(fig, Figure):
        raise InputError(f"save_figure needs a matplotlib Figure, got {type(fig).__name__}")
    out = Path(path)
    if out.suffix == "":
        out = out.with_suffix(".png")
    if out.suffix.lower() != ".png":
        raise InputError(f"save_figure writes PNG files; {out.name} should end in .png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, format="png")
    return out


def plot_map(grid_map, *, ax: Axes | None = None, inflate=(), explored=None) -> Axes:
    """The occupancy grid in world coordinates, with inflated obstacles shaded.

    Parameters
    ----------
    grid_map : GridMap
    ax : Axes, optional
    inflate : sequence of float
        Radii whose inflated obstacles are drawn as lighter bands (e.g. the formation's
        full and smallest radius).
    explored : ndarray of bool, optional
        Cells an A* search expanded, drawn in pale blue.
    """
    ax = _new_axes(ax, (7.0, 6.0))
    x0, x1, y0, y1 = grid_map.extent
    img = np.ones((*grid_map.shape, 3))
    if explored is not None:
        img[np.asarray(explored, dtype=bool)] = (0.85, 0.92, 1.0)
    for r, shade in zip(sorted(inflate, reverse=True), (0.9, 0.8, 0.7), strict=False):
        band = grid_map.inflated(r) & ~grid_map.occupied
        img[band] = np.minimum(img[band], shade)
    img[grid_map.occupied] = (0.15, 0.15, 0.15)
    ax.imshow(img, origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def navigation_figures(run) -> list[tuple[str, Figure, str]]:
    """The figures of a :class:`~lapform.navigation.NavigationRun`.

    Returns ``[(name, figure, caption), ...]``: the planned path over the explored cells
    and inflated obstacles, the robots' trajectories with formation snapshots, and the
    radius schedule with every robot's clearance.
    """
    gm = run.grid_map
    out = []
    ax = plot_map(gm, inflate=(run.radius, run.min_radius), explored=run.path.explored)
    wp = run.path.waypoints
    ax.plot(wp.real, wp.imag, "-", color="#d62728", lw=2, label=f"path ({run.path.length:.1f} m)")
    ax.plot(wp[0].real, wp[0].imag, "o", color="#2ca02c", ms=8, label="start")
    ax.plot(wp[-1].real, wp[-1].imag, "*", color="#d62728", ms=12, label="goal")
    ax.set_title("A* path of the formation's centre (obstacles inflated by R and R_min)")
    ax.legend(loc="best", fontsize=8)
    out.append(
        (
            "navigation_path",
            ax.figure,
            "Planned path over the explored cells; grey bands: obstacles inflated by the "
            "full and the smallest formation radius.",
        )
    )

    ax = plot_map(gm, inflate=(run.min_radius,))
    tr = run.trajectory
    pos = tr.positions
    colors = _agent_colors(pos.shape[1])
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i].real, pos[:, i].imag, color=colors[i], lw=1.0)
    t = tr.timepts
    for frac in np.linspace(0, 1, 7):
        k = round(frac * (t.size - 1))
        ring = np.append(pos[k], pos[k, 0])
        ax.plot(ring.real, ring.imag, "-", color="black", lw=0.7, alpha=0.7)
        ax.scatter(pos[k].real, pos[k].imag, s=12, c=colors, zorder=3)
    ax.set_title(
        f"robots' trajectories, formations at 7 times; min clearance "
        f"{run.min_clearance.min():.2f} m, collisions {len(run.collisions)}"
    )
    out.append(
        (
            "navigation_run",
            ax.figure,
            "Robot trajectories with the formation every sixth of the run; no robot may "
            "touch an obstacle.",
        )
    )

    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    a1, a3, a2 = fig.subplots(3, 1, sharex=True)
    ts, rad = run.schedule
    a1.plot(ts, rad, color="#1f77b4", label="commanded formation radius")
    a1.axhline(run.radius, color="grey", ls=":", lw=1, label="R")
    a1.axhline(run.min_radius, color="grey", ls="--", lw=1, label="R_min")
    a1.set_ylabel("radius (m)")
    a1.legend(loc="best", fontsize=8)
    if run.rotation is not None:
        tr_t, theta = run.rotation
        a3.plot(tr_t, np.degrees(theta), color="#2ca02c", label="commanded rotation θ")
    a3.set_ylabel("rotation (deg)")
    a3.legend(loc="best", fontsize=8)
    clear = gm.clearance_at(pos) - run.robot_radius
    a2.plot(t, clear.min(axis=1), color="#d62728", label="min clearance over robots")
    a2.axhline(0, color="black", lw=0.8)
    a2.set_xlabel("t (s)")
    a2.set_ylabel("clearance (m)")
    a2.legend(loc="best", fontsize=8)
    a1.set_title("turn and shrink to fit narrow passages, restore after them")
    out.append(
        (
            "navigation_radius",
            fig,
            "Scale (as the formation's radius) and rotation commanded along the path, and "
            "the smallest robot clearance over time.",
        )
    )
    if run.safety is not None:
        sf = run.safety
        times, change = sf["activity"]
        fig = Figure(figsize=(8.0, 4.5), layout="constrained")
        a1, a2 = fig.subplots(2, 1, sharex=True)
        a1.plot(times, change, color="#9467bd", lw=0.8)
        a1.set_ylabel("filter change (m/s)")
        a1.set_title(
            f"safety filter: active on {100 * sf['filter_active_fraction']:.1f} % of steps, "
            f"{len(sf['stops'])} stops"
        )
        dist = tr.min_distance
        a2.plot(tr.timepts, dist, color="#1f77b4", lw=0.8, label="closest pair")
        a2.axhline(sf["safety_distance"], color="#d62728", ls="--", lw=1, label="d_s")
        a2.axhline(2 * run.robot_radius, color="black", lw=0.8, label="bodies touch")
        a2.set_ylim(0, max(3 * sf["safety_distance"], 1.2 * sf["safety_distance"]))
        a2.set_xlabel("t (s)")
        a2.set_ylabel("distance (m)")
        a2.legend(loc="best", fontsize=8)
        out.append(
            (
                "navigation_safety",
                fig,
                "Safety filter: the largest change to a robot's command, and the closest "
                "pair of robots against the safety distance, over the run.",
            )
        )
    return out
