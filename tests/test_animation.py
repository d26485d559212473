"""The navigation run's animation: a GIF of the frames asked for, showing the run's samples."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from PIL import Image

import lapform
from lapform import InputError
from lapform.animation import NavigationAnimation, animate_navigation, save_animation
from lapform.navigation import navigate
from lapform.planning import GridMap

FRAMES, FPS, DPI = 12, 20, 40


@pytest.fixture(scope="module")
def run():
    """paper-six across an empty 30 x 20 m room: a short, cheap run."""
    return navigate(
        lapform.design("paper-six"),
        GridMap.from_shapes(30, 20, resolution=0.25),
        6 + 10j,
        24 + 10j,
        radius=4.0,
        min_radius=3.0,
        speed=1.0,
        robot_radius=0.2,
    )


@pytest.fixture(scope="module")
def gif(run):
    return animate_navigation(run, frames=FRAMES, fps=FPS, dpi=DPI)


def xy(z):
    return np.column_stack([z.real, z.imag])


def test_a_looping_gif_with_the_frames_and_size_asked(run, gif):
    assert gif[:6] == b"GIF89a"
    im = Image.open(io.BytesIO(gif))
    assert im.format == "GIF" and im.n_frames == FRAMES
    w, h = NavigationAnimation(run, frames=FRAMES).figure.get_size_inches() * DPI
    assert im.size == (int(w), int(h))
    assert im.info["loop"] == 0 and im.info["duration"] == 1000 / FPS
    for k in range(FRAMES):
        im.seek(k)
        assert im.size == (int(w), int(h))
    # twice the resolution, twice the pixels; no close-up, a narrower frame
    big = Image.open(io.BytesIO(animate_navigation(run, frames=2, dpi=2 * DPI)))
    assert abs(big.size[0] - 2 * im.size[0]) <= 1 and abs(big.size[1] - 2 * im.size[1]) <= 1
    alone = Image.open(io.BytesIO(animate_navigation(run, frames=2, dpi=DPI, close_up=False)))
    assert alone.size[1] == im.size[1] and alone.size[0] < 0.75 * im.size[0]


def test_the_same_run_gives_the_same_bytes(run, gif):
    assert animate_navigation(run, frames=FRAMES, fps=FPS, dpi=DPI) == gif
    # nothing that could vary between runs is written: no comment, no timestamp
    info = Image.open(io.BytesIO(gif)).info
    assert set(info) <= {"version", "background", "loop", "duration", "extension"}
    assert b"matplotlib" not in gif.lower() and b"pillow" not in gif.lower()


def test_the_frames_show_the_trajectory_at_their_times(run):
    anim = NavigationAnimation(run, frames=FRAMES)
    t, pos = run.trajectory.timepts, run.trajectory.positions
    # evenly spread over the whole run, each the sample nearest its time
    target = np.linspace(t[0], t[-1], FRAMES)
    assert anim.indices[0] == 0 and anim.indices[-1] == t.size - 1
    assert np.abs(anim.times - target).max() <= 0.5 * np.diff(t).max() + 1e-12
    np.testing.assert_array_equal(anim.times, t[anim.indices])
    for k in (0, FRAMES // 2, FRAMES - 1):
        anim.draw(k)
        i = anim.indices[k]
        z = pos[i]
        for robots in (anim.robots, anim.close_robots):
            np.testing.assert_array_equal(robots.get_offsets(), xy(z))
            # discs of the robots' bodies, in map units
            np.testing.assert_allclose(robots.get_widths(), 2 * run.robot_radius)
        ox, oy = anim.outline.get_data()
        ring = ox + 1j * oy
        assert ring[0] == ring[-1] and set(ring[:-1].tolist()) == set(z.tolist())
        # every trail ends at its robot
        ends = np.array([seg[-1] for seg in anim.trails.get_segments()])
        np.testing.assert_array_equal(ends, xy(z))
        assert f"t = {t[i]:.1f} s" in anim.caption.get_text()
        # the close-up is centred on the team and holds every robot
        x0, x1 = anim.close_up.get_xlim()
        y0, y1 = anim.close_up.get_ylim()
        assert np.all((x0 < z.real) & (z.real < x1) & (y0 < z.imag) & (z.imag < y1))
        cx, cy = anim.disk.get_center()
        assert (x0 + x1) / 2 == pytest.approx(cx) and (y0 + y1) / 2 == pytest.approx(cy)
        # the disk is the best similar formation's: it holds every robot's body up to
        # the formation error
        err = run.trajectory.formation.fit(z).residual
        far = np.abs(z - complex(cx, cy)).max() + run.robot_radius
        assert far <= anim.disk.radius + err + 1e-9
    # the radius as the run's schedule counts it: the full radius at the start
    assert anim.radius[0] == pytest.approx(run.radius, rel=1e-6)
    assert anim.radius.min() >= run.min_radius - 1e-6


def test_a_run_without_a_shape_shows_the_commanded_radius(run):
    bare = dataclasses.replace(run, trajectory=dataclasses.replace(run.trajectory, formation=None))
    anim = NavigationAnimation(bare, frames=FRAMES)
    ts, rad = run.schedule
    np.testing.assert_allclose(anim.radius, np.interp(anim.times, ts, rad))
    assert anim.scale is None and "κ" not in anim.caption.get_text()
    assert "θ = " in anim.caption.get_text()


def test_save_animation_writes_the_gif(run, gif, tmp_path):
    out = save_animation(run, tmp_path / "sub" / "nav", frames=FRAMES, fps=FPS, dpi=DPI)
    assert out == tmp_path / "sub" / "nav.gif" and out.read_bytes() == gif
    with pytest.raises(InputError, match="GIF"):
        save_animation(run, tmp_path / "nav.png")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"frames": 0}, "frames"),
        ({"frames": 2.5}, "frames"),
        ({"fps": 0}, "fps"),
        ({"dpi": float("nan")}, "dpi"),
    ],
)
def test_bad_options_are_refused(run, kwargs, match):
    with pytest.raises(InputError, match=match):
        animate_navigation(run, **kwargs)


def test_only_a_navigation_run_is_animated(run):
    with pytest.raises(InputError, match="NavigationRun"):
        animate_navigation(run.trajectory)
    anim = NavigationAnimation(run, frames=3)
    with pytest.raises(InputError, match="outside"):
        anim.draw(3)


def test_the_report_embeds_the_animation(run, tmp_path):
    from lapform.pipeline import analyse
    from lapform.report import build_report

    s = lapform.load_scenario("paper-six")
    a = analyse(s, run_simulation=False, run_navigation=False, exact=False, run_gain_design=False)
    page = build_report(dataclasses.replace(a, navigation=run), tmp_path / "rep")
    html = page.read_text(encoding="utf-8")
    gif = (tmp_path / "rep" / "figures" / "navigation.gif").read_bytes()
    assert gif[:6] == b"GIF89a" and Image.open(io.BytesIO(gif)).n_frames > 1
    assert html.count("data:image/gif;base64,") == 1
    assert "http" not in html.split("<body>")[1]
