"""Tests of lapform.plotting: the artists drawn carry the trajectory's and system's numbers."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure

import lapform
from lapform import InputError
from lapform.gains import Region
from lapform.plotting import (
    plot_eigenvalues,
    plot_formation_error,
    plot_scale_rotation,
    plot_trajectories,
    save_figure,
)


@pytest.fixture(scope="module")
def five():
    s = lapform.load_scenario("paper-five")
    return s, lapform.design(s)


@pytest.fixture(scope="module")
def traj5(five):
    s, sysm = five
    return lapform.simulate(
        sysm,
        s.initial_positions,
        timepts=np.linspace(0, 10, 201),
        leader_velocity=s.leader_velocity,
    )


@pytest.fixture(scope="module")
def scaled5(five):
    s, sysm = five
    return lapform.simulate(
        sysm,
        s.initial_positions,
        timepts=np.linspace(0, 10, 201),
        leader_velocity=s.leader_velocity,
        leader_distance=([0.0, 5.0], [1.0, 0.5]),
        scaling_gain=1.0,
    )


@pytest.fixture(scope="module")
def shapeless(five):
    """A run that knows no formation shape (a bare-matrix system's run gets ξ from ker L,
    so the shape is taken away)."""
    s, _ = five
    sysm = lapform.FormationSystem(s.position_laplacian, s.gains, s.velocity_laplacian)
    traj = lapform.simulate(sysm, s.initial_positions, timepts=np.linspace(0, 2, 21))
    return dataclasses.replace(traj, formation=None)


def _twin(ax: Axes) -> Axes:
    (other,) = [a for a in ax.get_shared_x_axes().get_siblings(ax) if a is not ax]
    return other


def _by_gid(ax: Axes, gid: str):
    (line,) = [ln for ln in ax.lines if ln.get_gid() == gid]
    return line


# --------------------------------------------------------------------------- trajectories


def test_trajectories_draw_one_path_per_agent(traj5):
    ax = plot_trajectories(traj5)
    n = traj5.positions.shape[1]
    assert isinstance(ax, Axes)
    assert len(ax.lines) >= n
    for i, line in enumerate(ax.lines[:n]):
        np.testing.assert_array_equal(line.get_xdata(), traj5.positions[:, i].real)
        np.testing.assert_array_equal(line.get_ydata(), traj5.positions[:, i].imag)
    widths = [line.get_linewidth() for line in ax.lines[:n]]
    leaders = list(traj5.leaders)
    assert min(widths[i] for i in leaders) > max(np.delete(widths, leaders))
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x = Re p" and ax.get_ylabel() == "y = Im p"
    assert ax.get_legend() is not None


def test_trajectories_snapshots_are_closed_polygons_at_the_right_samples(traj5):
    ax = plot_trajectories(traj5, snapshots=(0.0, 0.5, 1.0))
    n = traj5.positions.shape[1]
    rings = ax.lines[n:]
    assert len(rings) == 3
    for ring, k in zip(rings, (0, 100, 200), strict=True):
        z = traj5.positions[k]
        np.testing.assert_allclose(ring.get_xdata(), np.append(z, z[0]).real)
        np.testing.assert_allclose(ring.get_ydata(), np.append(z, z[0]).imag)
        assert f"t = {traj5.timepts[k]:.3g} s" in ring.get_label()
    # start (hollow), end of followers, end of leaders, and the middle snapshot's dots
    assert sum(isinstance(c, PathCollection) for c in ax.collections) == 4


def test_trajectories_draw_graph_edges_when_given(five, traj5):
    s, _ = five
    ax = plot_trajectories(traj5, snapshots=(1.0,), graph=s.position_graph)
    (edges,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    segs = edges.get_segments()
    z = traj5.positions[-1]
    assert len(segs) == s.position_graph.m
    for seg, (j, i) in zip(segs, s.position_graph.pairs(), strict=True):
        np.testing.assert_allclose(seg, [[z[j].real, z[j].imag], [z[i].real, z[i].imag]])


@pytest.mark.parametrize("labels", [True, False])
def test_trajectories_labels(traj5, labels):
    ax = plot_trajectories(traj5, labels=labels, snapshots=())
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == (sorted(str(i) for i in range(5)) if labels else [])


def test_trajectories_reject_bad_input(traj5):
    with pytest.raises(InputError, match="fractions"):
        plot_trajectories(traj5, snapshots=(0.0, 1.5))
    with pytest.raises(InputError):
        plot_trajectories(traj5, graph=[(0, 7)])
    with pytest.raises(InputError, match="Trajectory"):
        plot_trajectories(traj5.positions)
    with pytest.raises(TypeError):
        plot_trajectories(traj5, color="red")


def test_trajectories_on_given_axes_without_formation(shapeless):
    ax = Figure().add_subplot()
    assert plot_trajectories(shapeless, ax=ax) is ax
    assert len(ax.lines) >= 5


# --------------------------------------------------------------------------- errors


def test_error_parts_and_log_residual(traj5):
    ax = plot_formation_error(traj5)
    n = traj5.positions.shape[1]
    err = traj5.error_vector()
    assert len(ax.lines) >= 2 * n
    for i in range(n):
        np.testing.assert_array_equal(ax.lines[i].get_ydata(), err[:, i].real)
        np.testing.assert_array_equal(ax.lines[n + i].get_ydata(), err[:, i].imag)
        assert ax.lines[n + i].get_linestyle() == "--"
    twin = _twin(ax)
    assert twin.get_yscale() == "log" and ax.get_yscale() == "linear"
    (resid,) = twin.lines
    np.testing.assert_array_equal(resid.get_ydata(), traj5.formation_error())
    assert "(s)" in ax.get_xlabel()
    assert ax.get_ylabel() and twin.get_ylabel()


def test_error_plot_keeps_the_legend_band_free_of_data(scaled5):
    ax = plot_formation_error(scaled5)
    twin = _twin(ax)
    assert ax.get_legend() is not None
    for a in (ax, twin):
        to_axes = a.transAxes.inverted()
        for line in a.lines:
            if line.get_label().startswith("_"):
                continue
            y = to_axes.transform(line.get_transform().transform(line.get_xydata()))[:, 1]
            assert np.all((y >= 0) & (y <= 0.84))


def test_error_residual_only(traj5):
    ax = plot_formation_error(traj5, parts=False)
    assert ax.get_yscale() == "log"
    (line,) = ax.lines
    np.testing.assert_array_equal(line.get_ydata(), traj5.formation_error())
    assert ax.get_xlabel() == "t (s)"


# --------------------------------------------------------------------------- scale, rotation


def test_scale_rotation_without_scaling(traj5):
    ax_k, ax_t = plot_scale_rotation(traj5)
    np.testing.assert_array_equal(ax_k.lines[0].get_ydata(), traj5.scale())
    assert not any(line.get_linestyle() == "--" for line in ax_k.lines)
    theta = ax_t.lines[0].get_ydata()
    turns = (theta - np.rad2deg(traj5.rotation())) / 360.0
    np.testing.assert_allclose(turns, np.round(turns[0]), atol=1e-9)
    assert -180.0 < theta[-1] <= 180.0
    assert "κ" in ax_k.get_ylabel() and "deg" in ax_t.get_ylabel()
    assert ax_t.get_xlabel() == "t (s)"


def test_scale_rotation_shows_commanded_distance(scaled5):
    fig = Figure()
    axes = fig.subplots(2, 1)
    ax_k, ax_t = plot_scale_rotation(scaled5, axes=axes)
    assert ax_k is axes[0] and ax_t is axes[1]
    (cmd,) = [line for line in ax_k.lines if line.get_linestyle() == "--"]
    xi = scaled5.formation.points
    np.testing.assert_allclose(cmd.get_ydata(), scaled5.leader_distance / abs(xi[1] - xi[0]))
    np.testing.assert_allclose(cmd.get_ydata()[[0, -1]], [1.0, 0.5])
    # the leaders' gap (dotted) settles at rate 4kr² = 1/s; the fitted scale lags behind
    gap = ax_k.lines[1]
    assert gap.get_linestyle() == ":"
    assert abs(gap.get_ydata()[-1] - 0.5) < 5e-3


def test_scale_rotation_rejects_bad_axes(traj5):
    with pytest.raises(InputError, match="pair"):
        plot_scale_rotation(traj5, axes=Figure().add_subplot())


@pytest.mark.parametrize("plot", [plot_formation_error, plot_scale_rotation])
def test_plots_that_need_a_formation_say_so(shapeless, plot):
    assert shapeless.formation is None
    with pytest.raises(InputError, match=r"formation shape.*lapform\.design"):
        plot(shapeless)


# --------------------------------------------------------------------------- spectrum


def test_eigenvalues_of_a_system(five):
    _, sysm = five
    ax = plot_eigenvalues(sysm)
    margin = _by_gid(ax, "margin").get_xdata()[0]
    assert abs(margin - sysm.formation_margin()) <= 1e-12
    assert _by_gid(ax, "imaginary-axis").get_xdata()[0] == 0.0
    b = sysm.blocks()
    lam = np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"])
    dots, squares = [c for c in ax.collections if isinstance(c, PathCollection)]
    np.testing.assert_allclose(
        np.sort_complex(dots.get_offsets() @ [1, 1j]), np.sort_complex(lam), atol=1e-12
    )
    np.testing.assert_allclose(
        np.sort(squares.get_offsets()[:, 0]), np.sort(np.linalg.eigvals(b["H_ff"]).real)
    )
    assert any(f"{margin:.4g}" in t.get_text() for t in ax.texts)
    assert ax.get_xlabel() == "Re λ" and ax.get_ylabel() == "Im λ"
    lo, hi = ax.get_xlim()
    assert lo < 0 < margin < hi


def test_eigenvalues_of_a_matrix_with_gains():
    s = lapform.load_scenario("paper-six")
    ax = plot_eigenvalues(s.position_laplacian, s.gains)
    margin = _by_gid(ax, "margin").get_xdata()[0]
    assert abs(margin - lapform.formation_margin(s.position_laplacian, s.gains)) <= 1e-12
    assert round(margin, 3) == 1.057
    (dots,) = [c for c in ax.collections if isinstance(c, PathCollection)]  # no H_ff
    assert len(dots.get_offsets()) == 4
    unstable = plot_eigenvalues(s.position_laplacian, np.ones(6))
    assert _by_gid(unstable, "margin").get_xdata()[0] < 0


def test_eigenvalues_reject_inconsistent_input(five):
    s, sysm = five
    with pytest.raises(InputError, match="gains"):
        plot_eigenvalues(s.position_laplacian)
    with pytest.raises(InputError, match="own gains"):
        plot_eigenvalues(sysm, s.gains)
    with pytest.raises(InputError, match="velocity=True"):
        plot_eigenvalues(s.position_laplacian, s.gains, velocity=True)
    ax = plot_eigenvalues(sysm, velocity=False)
    assert sum(isinstance(c, PathCollection) for c in ax.collections) == 1


# --------------------------------------------------------------------------- deployment region

#: paper-six's D2 runs a 50 Hz loop and 10 ms of delay (its limits: 0.023 s, 0.0115 s)
REGION = Region(delay=0.01, sample_period=0.02, damping=2.0, max_modulus=15.0, slack=0.1)
BASE_LABELS = ["λ(D_f L_ff)", "λ(H_ff)", "unstable (Re λ ≤ 0)", "formation margin min Re λ"]


@pytest.fixture(scope="module")
def six():
    s = lapform.load_scenario("paper-six")
    return lapform.FormationSystem(s.position_laplacian, s.gains, s.velocity_laplacian)


def _spectra(sysm):
    b = sysm.blocks()
    return np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"]), np.linalg.eigvals(b["H_ff"])


def _curve(ax: Axes, gid: str) -> np.ndarray:
    line = _by_gid(ax, gid)
    return line.get_xdata() + 1j * line.get_ydata()


def _legend_labels(ax: Axes) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_region_boundaries_are_where_the_region_verdict_flips(six):
    ax = plot_eigenvalues(six, region=REGION)
    h = REGION.sample_period * (1 + REGION.slack)
    tau = REGION.delay * (1 + REGION.slack)
    circle = _curve(ax, "region-sample-period")
    centre = 0.5 * (circle.real.max() + circle.real.min())
    radius = 0.5 * (circle.real.max() - circle.real.min())
    assert centre == pytest.approx(1 / h, rel=1e-6) and radius == pytest.approx(1 / h, rel=1e-6)
    np.testing.assert_allclose(np.abs(1 - h * circle), 1.0, atol=1e-12)
    # on each curve the per-point limit Region.violations compares with is exactly the bound
    z = circle[np.abs(circle) > 1e-9]
    np.testing.assert_allclose(2 * z.real / np.abs(z) ** 2, h, rtol=1e-9)
    delay = _curve(ax, "region-delay")
    z = delay[np.abs(delay) > 1e-9]
    np.testing.assert_allclose((np.pi / 2 - np.abs(np.angle(z))) / np.abs(z), tau, rtol=1e-9)
    assert np.abs(delay).max() == pytest.approx(np.pi / (2 * tau))
    rays = _curve(ax, "region-damping")
    z = rays[np.abs(rays) > 0]
    np.testing.assert_allclose(np.sort(np.angle(z)), [-np.arctan(2.0), np.arctan(2.0)])
    xlo, xhi = ax.get_xlim()
    assert np.abs(z).min() > 2 * max(abs(xlo), abs(xhi))  # the rays leave the view
    np.testing.assert_allclose(np.abs(_curve(ax, "region-modulus")), 15.0)
    labels = _legend_labels(ax)
    assert labels[: len(BASE_LABELS)] == BASE_LABELS
    assert labels[len(BASE_LABELS) :] == [
        "delay τ = 0.01 s (+10% slack)",
        "sample period h = 0.02 s (+10% slack)",
        "damping |Im λ| ≤ c Re λ, c = 2",
        "|λ| ≤ ρ = 15",
        "admissible region",
    ]


@pytest.mark.parametrize(
    "region", [REGION, {"delay": 0.01}, {"sample_period": 0.033}, {"max_modulus": 5.0}]
)
def test_region_shading_agrees_with_region_violations(six, region):
    reg = region if isinstance(region, Region) else Region(**region)
    ax = plot_eigenvalues(six, region=region)
    (img,) = ax.images
    assert img.get_gid() == "region-admissible"
    alpha = np.asarray(img.get_array())[..., 3]
    x0, x1, y0, y1 = img.get_extent()
    assert (x0, x1) == ax.get_xlim() and (y0, y1) == ax.get_ylim()
    ny, nx = alpha.shape
    lam, hff = _spectra(six)
    pts = np.concatenate([lam, hff])
    # whole rows and columns of pixels cross every boundary in the view; the rows and
    # columns through the eigenvalues cross it where the verdict is decided
    pr = ((pts.imag - y0) / (y1 - y0) * ny).astype(int)
    pc = ((pts.real - x0) / (x1 - x0) * nx).astype(int)
    rows = np.unique(np.append(np.arange(0, ny, 40), pr))
    cols = np.unique(np.append(np.arange(0, nx, 40), pc))
    r = np.concatenate([np.repeat(rows, nx), np.tile(np.arange(ny), cols.size)])
    c = np.concatenate([np.tile(np.arange(nx), rows.size), np.repeat(cols, ny)])
    centres = x0 + (c + 0.5) * (x1 - x0) / nx + 1j * (y0 + (r + 0.5) * (y1 - y0) / ny)
    inside = np.array([not reg.violations(np.array([z])) for z in centres])
    np.testing.assert_array_equal(alpha[r, c] > 0, inside)
    assert inside.any() and not inside.all()


def test_region_may_be_a_dict_of_its_fields(six):
    a = plot_eigenvalues(six, region=REGION)
    b = plot_eigenvalues(six, region=REGION.to_dict())
    for gid in ("region-delay", "region-sample-period", "region-damping", "region-modulus"):
        np.testing.assert_array_equal(_curve(a, gid), _curve(b, gid))
    with pytest.raises(InputError, match="unknown key"):
        plot_eigenvalues(six, region={"sampling": 0.02})
    with pytest.raises(InputError, match="positive"):
        plot_eigenvalues(six, region={"delay": -1.0})


@pytest.mark.parametrize("region", [None, Region(), {}])
def test_without_region_nothing_of_a_region_is_drawn(six, region):
    ax = plot_eigenvalues(six, region=region)
    assert not [ln for ln in ax.lines if str(ln.get_gid()).startswith("region-")]
    assert len(ax.images) == 0
    assert _legend_labels(ax) == BASE_LABELS
    assert sum(isinstance(c, PathCollection) for c in ax.collections) == 2
    # a region never moves the view: it is fitted to the eigenvalues only
    with_region = plot_eigenvalues(six, region=REGION)
    assert ax.get_xlim() == with_region.get_xlim() and ax.get_ylim() == with_region.get_ylim()


def test_view_is_not_taken_over_by_a_huge_sampling_circle(six):
    ax = plot_eigenvalues(six, region={"sample_period": 1e-3})
    assert _curve(ax, "region-sample-period").real.max() > 1800  # 2/h' = 1818
    lam, hff = _spectra(six)
    pts = np.concatenate([lam, hff])
    (xlo, xhi), (ylo, yhi) = ax.get_xlim(), ax.get_ylim()
    assert np.all((xlo < pts.real) & (pts.real < xhi) & (ylo < pts.imag) & (pts.imag < yhi))
    assert xhi < 1.5 * pts.real.max() and yhi - ylo < 1.5 * np.ptp(pts.imag)


def test_title_gives_each_loops_delay_margin_and_sample_period(six):
    from lapform.gains._region import spectrum_limits

    lam, hff = _spectra(six)
    f, v = spectrum_limits(lam), spectrum_limits(hff)
    ax = plot_eigenvalues(six)
    first, second = ax.get_title().split("\n")
    assert first == (
        f"D_f L_ff: delay margin {f['delay_margin']:.4g} s, "
        f"max sample period {f['max_sample_period']:.4g} s"
    )
    assert first.endswith("0.0115 s, max sample period 0.02295 s")  # the paper's D2
    assert second.startswith("H_ff:") and f"{v['delay_margin']:.4g} s" in second
    assert f"{v['max_sample_period']:.4g} s" in second
    given = Figure().add_subplot()
    given.set_title("team A")
    assert plot_eigenvalues(six, ax=given).get_title().split("\n") == ["team A", first, second]
    s = lapform.load_scenario("paper-six")
    unstable = plot_eigenvalues(s.position_laplacian, np.ones(6))
    assert unstable.get_title() == "D_f L_ff: unstable, no delay or sample-period margin"


# --------------------------------------------------------------------------- output


def test_save_figure_writes_a_png(tmp_path, traj5):
    ax = plot_trajectories(traj5)
    out = save_figure(ax.figure, tmp_path / "deep" / "dir" / "traj.png")
    assert out == tmp_path / "deep" / "dir" / "traj.png"
    data = out.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert save_figure(ax.figure, tmp_path / "plain").suffix == ".png"
    with pytest.raises(InputError, match=r"\.png"):
        save_figure(ax.figure, tmp_path / "traj.pdf")
    with pytest.raises(InputError, match="Figure"):
        save_figure(ax, tmp_path / "x.png")


def test_plotting_does_not_touch_pyplot():
    code = "import sys, lapform.plotting; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
