"""An animated GIF of a navigation run: watch the team pass the corridor.

:func:`animate_navigation` draws a :class:`~lapform.navigation.NavigationRun` frame by
frame and returns the GIF's bytes; :func:`save_animation` writes them to a file. Each
frame shows the whole map with the planned path and, beside it, a close-up that follows
the team; in both, every robot is a disc of its body radius at true scale, with the
formation's outline, its enclosing disk and a trail behind every robot. A caption gives
the time, the formation's radius (and scale) and its rotation.
:class:`NavigationAnimation` holds the figure and its artists, frame by frame.

The figure is built once with the Figure API (no pyplot state) and its static part (the
map, the path, the axes) is rendered once: a frame only changes the data of its artists
and draws them over that background (blitting), and matplotlib's
``matplotlib.animation.PillowWriter`` writes the frames (Pillow ships with
matplotlib: no ffmpeg is needed). All frames share one palette. The same run gives the
same bytes: a GIF written by Pillow carries no timestamp. This module imports
matplotlib, so it is not re-exported by ``lapform``; import it as ``lapform.animation``.

Examples
--------
>>> import lapform
>>> from lapform.animation import animate_navigation
>>> from lapform.navigation import navigate
>>> gm = lapform.GridMap.from_shapes(30, 20, resolution=0.25)
>>> run = navigate(lapform.design("paper-six"), gm, 6 + 10j, 24 + 10j, radius=4,
...                min_radius=3, speed=1, robot_radius=0.2)
>>> gif = animate_navigation(run, frames=4, dpi=40)
>>> gif[:6]
b'GIF89a'
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.artist import Artist
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from .exceptions import InputError

__all__ = ["NavigationAnimation", "animate_navigation", "save_animation"]

#: Defaults: 120 frames at 10 frames per second (the whole run in 12 s of animation) and
#: 72 dpi (with the default panel height of 3.2 inches, frames about 230 pixels high).
FRAMES, FPS, DPI, HEIGHT = 120, 10.0, 72.0, 3.2
#: The trail behind every robot covers this fraction of the run, drawn with at most
#: ``TRAIL_POINTS`` samples.
TRAIL, TRAIL_POINTS = 0.12, 40
#: The close-up is this many full formation radii across.
CLOSE_UP = 2.8
#: Margins around the panels and the gap between them (inches): left, right, bottom,
#: top (the caption), gap.
_MARGINS = (0.7, 0.15, 0.45, 0.3, 0.12)
#: The colour of obstacle cells in ``lapform.plotting.plot_map`` (the close-up shows
#: the outside of the map, which counts as occupied, in it).
_WALL = (0.15, 0.15, 0.15)


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _positive(value, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = float("nan")
    if not (np.isfinite(out) and out > 0):
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return out


def _outline_order(shape, first: np.ndarray) -> np.ndarray:
    """The robots in order around the shape: by angle about the shape's centroid.

    Similar formations keep that cyclic order, so one order serves the whole run; without
    a known shape the first configuration's is used.
    """
    pts = np.asarray(shape.points if shape is not None else first, dtype=complex)
    return np.argsort(np.angle(pts - pts.mean()), kind="stable")


def _nice(length: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``length``."""
    power = 10.0 ** np.floor(np.log10(length))
    return float(max(m for m in (1, 2, 5) if m * power <= length * (1 + 1e-12)) * power)


def _rgba(rgb: np.ndarray) -> np.ndarray:
    """An RGB image of floats in [0, 1] as opaque uint8 RGBA."""
    rgb = np.asarray(rgb, dtype=float)
    out = np.full((*rgb.shape[:-1], 4), 255, dtype=np.uint8)
    out[..., :3] = np.round(255 * np.clip(rgb[..., :3], 0, 1))
    return out


class _SharedPaletteWriter(PillowWriter):
    """:class:`PillowWriter` that takes each frame from the blitted Agg canvas as it is
    (no redraw) and gives every frame one palette, made from a few frames spread over
    the run (the GIF then needs no colour table per frame, and colours do not flicker).
    """

    def grab_frame(self, **savefig_kwargs) -> None:
        from PIL import Image

        canvas = self.fig.canvas
        size = canvas.get_width_height(physical=True)
        rgba = Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        self._frames.append(rgba.convert("RGB"))  # a copy: the canvas is drawn over next

    def finish(self) -> None:
        from PIL import Image

        frames = self._frames
        picks = [
            frames[k] for k in np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)
        ]
        w, h = picks[0].size
        montage = Image.new("RGB", (w, h * len(picks)))
        for k, im in enumerate(picks):
            montage.paste(im, (0, k * h))
        palette = montage.quantize(
            colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE
        )
        self._frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in frames]
        super().finish()


class NavigationAnimation:
    """The figure and artists of a navigation run's animation, drawn frame by frame.

    Parameters
    ----------
    run : NavigationRun
        A run of :func:`lapform.navigation.navigate` (continuous or deployed loop).
    frames : int
        Number of frames; their times are spread evenly over the run, and each shows the
        run's sample nearest its time (the samples themselves, not interpolated).
    height : float
        Height of the panels in inches; the map panel's width follows the map's aspect.
    close_up : bool
        Draw the close-up that follows the team beside the map, ``CLOSE_UP`` full
        formation radii across.

    Attributes
    ----------
    figure : Figure
    axes : Axes
        The whole map.
    close_up : Axes or None
        The panel that follows the team (the same artists as on the map, prefixed
        ``close_``, and the map drawn again).
    view : Rectangle or None
        The close-up's window, drawn on the map.
    indices : ndarray of int, shape (frames,)
        The trajectory sample each frame shows.
    times : ndarray, shape (frames,)
        The time of each frame (``run.trajectory.timepts[indices]``).
    radius, scale, rotation : ndarray, shape (frames,)
        The formation's radius κ·ρ + robot radius (ρ the shape's enclosing radius, as in
        the run's schedule), scale κ and rotation θ (rad) at each frame: those of the best
        similar formation of ξ, or the commanded ones for a run whose trajectory has no
        shape (``scale`` is then ``None``).
    robots : Collection
        One disc per robot on the map, of radius ``run.robot_radius`` in map units (dots
        when the robots have no body); its offsets are the robots' positions.
    outline : Line2D
        The closed polygon through the robots in their order around the shape.
    disk : Circle
        The enclosing disk (robot bodies included) of the best similar formation; the
        robots stray from it by at most the formation error.
    trails : LineCollection
        One polyline per robot over the last ``TRAIL`` of the run.
    caption : Text
        Time, the formation's radius and scale, and its rotation.

    Raises
    ------
    InputError
        Not a navigation run, or ``frames`` not a positive integer.
    """

    def __init__(
        self, run, *, frames: int = FRAMES, height: float = HEIGHT, close_up: bool = True
    ) -> None:
        from .navigation import enclosing_circle

        traj = getattr(run, "trajectory", None)
        if traj is None or not hasattr(run, "grid_map") or not hasattr(run, "path"):
            raise InputError(
                f"animate_navigation needs a NavigationRun (from lapform.navigation.navigate), "
                f"got {type(run).__name__}"
            )
        frames = _positive_int(frames, "frames")
        height = _positive(height, "height")
        self.run = run
        t = np.asarray(traj.timepts, dtype=float)
        pos = np.asarray(traj.positions, dtype=complex)
        self._t, self._pos = t, pos
        target = np.linspace(t[0], t[-1], frames)
        if t.size > 1:
            idx = np.clip(np.searchsorted(t, target), 1, t.size - 1)
            # the nearer of the two samples around each frame's time
            self.indices = np.where(target - t[idx - 1] <= t[idx] - target, idx - 1, idx)
        else:
            self.indices = np.zeros(frames, dtype=np.int64)
        self.times = t[self.indices]
        self._trail_len = TRAIL * (t[-1] - t[0])

        shape = getattr(traj, "formation", None)
        shown = pos[self.indices]
        body = float(run.robot_radius)
        if shape is not None:
            centre, rho = enclosing_circle(shape.points)
            fit = shape.fit(shown)
            self.scale = np.abs(fit.c2)
            self.rotation = np.angle(fit.c2)
            self.radius = self.scale * rho + body
            self._centres = fit.c1 + fit.c2 * centre
        else:
            ts, rad = run.schedule
            self.radius = np.interp(self.times, ts, rad)
            self.scale = None
            rot = run.rotation
            self.rotation = None if rot is None else np.interp(self.times, rot[0], rot[1])
            self._centres = np.array([enclosing_circle(z)[0] for z in shown])
        self._order = _outline_order(shape, pos[0])

        gm = run.grid_map
        x0, x1, y0, y1 = gm.extent
        left, right, bottom, top, gap = _MARGINS
        map_w = height * (x1 - x0) / (y1 - y0)
        fig_w = left + map_w + right + ((gap + height) if close_up else 0.0)
        fig_h = bottom + height + top
        fig = Figure(figsize=(fig_w, fig_h))
        ax = fig.add_axes((left / fig_w, bottom / fig_h, map_w / fig_w, height / fig_h))
        self.figure, self.axes = fig, ax
        self._window = CLOSE_UP * float(run.radius)
        self._animated: list[Artist] = []
        self._panel(ax, "", static=True)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        self.close_up = self.view = None
        if close_up:
            zx = (left + map_w + gap) / fig_w
            zc = fig.add_axes((zx, bottom / fig_h, height / fig_w, height / fig_h))
            self.close_up = zc
            self._panel(zc, "close_", static=False)
            zc.set_facecolor(_WALL)  # the outside of the map counts as occupied
            zc.set_xticks([])
            zc.set_yticks([])
            # the panel always spans the same width: its scale bar, below it, is static
            bar = _nice(self._window / 4)
            y_bar = 0.5 * bottom / fig_h
            x_end = zx + (bar / self._window) * height / fig_w
            fig.add_artist(
                Line2D([zx, x_end], [y_bar, y_bar], color="black", lw=2.5, solid_capstyle="butt")
            )
            fig.text(x_end + 0.05 / fig_w, y_bar, f"{bar:g} m", fontsize=7, va="center")
            fig.text(
                zx + height / fig_w,
                1 - 0.5 * top / fig_h,
                f"close-up, {self._window:.3g} m across",
                fontsize=7,
                ha="right",
                va="center",
            )
            self.view = Rectangle(
                (0.0, 0.0), self._window, self._window, fill=False, ec="#1f77b4", lw=0.8, zorder=6
            )
            ax.add_patch(self.view)
            self._animated.append(self.view)
        self.caption = fig.text(left / fig_w, 1 - 0.5 * top / fig_h, " ", fontsize=8, va="center")
        self._animated.append(self.caption)
        for art in self._animated:
            art.set_animated(True)
        self.draw(0)

    def _panel(self, ax, prefix: str, *, static: bool) -> None:
        """The map, the path and the team's artists on one axes (``prefix`` + name)."""
        from . import plotting

        run = self.run
        n = self._pos.shape[1]
        if static:
            plotting.plot_map(run.grid_map, ax=ax)
            self._map_rgba = _rgba(ax.images[0].get_array())
            back = []
        else:
            # the close-up shows a crop of the map, cut for each frame (see _crop)
            x0, _, y0, _ = run.grid_map.extent
            self._crop_origin = complex(x0, y0)
            back = [ax.imshow(self._map_rgba[:1, :1], origin="lower", interpolation="nearest")]
            ax.set_aspect("equal")
        wp = np.asarray(run.path.waypoints)
        back += [
            *ax.plot(wp.real, wp.imag, "--", color="#d62728", lw=1.0, alpha=0.8, zorder=2),
            *ax.plot(wp[-1].real, wp[-1].imag, "*", color="#d62728", ms=10, zorder=2),
        ]
        colors = plotting._agent_colors(n)
        trails = LineCollection(
            [np.zeros((0, 2))] * n, colors=colors, linewidths=1.0, alpha=0.8, zorder=3
        )
        ax.add_collection(trails)
        disk = Circle((0.0, 0.0), 1.0, fill=False, ls=":", lw=0.9, ec="0.35", zorder=4)
        ax.add_patch(disk)
        (outline,) = ax.plot([], [], "-", color="black", lw=0.8, alpha=0.8, zorder=4)
        leaders = set(getattr(run.trajectory, "leaders", ()))
        edge = ["black" if i in leaders else "none" for i in range(n)]
        xy = np.column_stack([self._pos[0].real, self._pos[0].imag])
        if run.robot_radius > 0:
            d = np.full(n, 2.0 * run.robot_radius)
            robots = EllipseCollection(
                d,
                d,
                np.zeros(n),
                units="xy",
                offsets=xy,
                offset_transform=ax.transData,
                facecolors=colors,
                edgecolors=edge,
                linewidths=0.5,
                zorder=5,
            )
            ax.add_collection(robots)
        else:
            robots = ax.scatter(xy[:, 0], xy[:, 1], s=9, c=colors, zorder=5)
        team = [trails, disk, outline, robots]
        for name, art in zip(("trails", "disk", "outline", "robots"), team, strict=True):
            setattr(self, prefix + name, art)
        # the close-up's background moves with the team: it is drawn every frame
        self._animated.extend(team if static else [*back, *team])

    def _crop(self, c: complex, half: float) -> None:
        """Give the close-up's image the map cells within ``half`` of ``c`` (and one more).

        A small uint8 image is cheap to resample every frame; cells outside the map are
        drawn as walls.
        """
        res = self.run.grid_map.resolution
        rows, cols = self._map_rgba.shape[:2]
        rel = (c - self._crop_origin) / res
        c0, c1 = int(np.floor(rel.real - half / res)) - 1, int(np.ceil(rel.real + half / res)) + 1
        r0, r1 = int(np.floor(rel.imag - half / res)) - 1, int(np.ceil(rel.imag + half / res)) + 1
        crop = np.empty((r1 - r0, c1 - c0, 4), dtype=np.uint8)
        crop[...] = _rgba(np.array([_WALL]))[0]
        rr0, rr1, cc0, cc1 = max(r0, 0), min(r1, rows), max(c0, 0), min(c1, cols)
        if rr0 < rr1 and cc0 < cc1:
            crop[rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0] = self._map_rgba[rr0:rr1, cc0:cc1]
        image = self.close_up.images[0]
        image.set_data(crop)
        o = self._crop_origin
        image.set_extent(
            (o.real + c0 * res, o.real + c1 * res, o.imag + r0 * res, o.imag + r1 * res)
        )

    @property
    def frames(self) -> int:
        """The number of frames."""
        return int(self.indices.size)

    @property
    def artists(self) -> list[Artist]:
        """The artists a frame draws over the static background, in drawing order."""
        return list(self._animated)

    def _caption(self, k: int) -> str:
        parts = [f"t = {self.times[k]:.1f} s", f"R = {self.radius[k]:.2f} m"]
        if self.scale is not None:
            parts.append(f"κ = {self.scale[k]:.2f}")
        if self.rotation is not None:
            parts.append(f"θ = {round(float(np.degrees(self.rotation[k]))):d}°")
        return "   ".join(parts)

    def draw(self, k: int) -> list[Artist]:
        """Set every artist to frame ``k`` (nothing is drawn yet); returns :attr:`artists`.

        Raises
        ------
        InputError
            ``k`` outside ``0 .. frames − 1``.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.frames:
            raise InputError(f"frame {k!r} is outside 0..{self.frames - 1}")
        i = int(self.indices[k])
        z = self._pos[i]
        xy = np.column_stack([z.real, z.imag])
        ring = z[np.append(self._order, self._order[0])]
        c = complex(self._centres[k])
        lo = int(np.searchsorted(self._t, self._t[i] - self._trail_len))
        take = np.unique(np.linspace(lo, i, min(TRAIL_POINTS, i - lo + 1)).round().astype(int))
        trail = [np.column_stack([s.real, s.imag]) for s in self._pos[take].T]
        for prefix in ("", "close_") if self.close_up is not None else ("",):
            getattr(self, prefix + "robots").set_offsets(xy)
            getattr(self, prefix + "outline").set_data(ring.real, ring.imag)
            disk = getattr(self, prefix + "disk")
            disk.set_center((c.real, c.imag))
            disk.set_radius(float(self.radius[k]))
            getattr(self, prefix + "trails").set_segments(trail)
        if self.close_up is not None:
            half = self._window / 2
            self._crop(c, half)
            self.close_up.set_xlim(c.real - half, c.real + half)
            self.close_up.set_ylim(c.imag - half, c.imag + half)
            self.view.set_xy((c.real - half, c.imag - half))
        self.caption.set_text(self._caption(k))
        return self.artists

    def to_gif(self, *, fps: float = FPS, dpi: float = DPI) -> bytes:
        """Every frame, in order, as a looping GIF written by ``PillowWriter``.

        The static part of the figure is rendered once; each frame restores it and
        draws :attr:`artists` over it.
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fps = _positive(fps, "fps")
        dpi = _positive(dpi, "dpi")
        fig = self.figure
        fig.set_dpi(dpi)
        canvas = FigureCanvasAgg(fig)
        writer = _SharedPaletteWriter(fps=fps)
        with tempfile.TemporaryDirectory(prefix="lapform-gif-") as tmp:
            out = Path(tmp) / "navigation.gif"
            with writer.saving(fig, out, dpi):
                canvas.draw()  # the animated artists are left out of this
                background = canvas.copy_from_bbox(fig.bbox)
                for k in range(self.frames):
                    canvas.restore_region(background)
                    for art in self.draw(k):
                        fig.draw_artist(art)
                    writer.grab_frame()
            return out.read_bytes()


def animate_navigation(
    run,
    *,
    frames: int = FRAMES,
    fps: float = FPS,
    dpi: float = DPI,
    height: float = HEIGHT,
    close_up: bool = True,
) -> bytes:
    """An animated GIF of a navigation run.

    Parameters
    ----------
    run : NavigationRun
        A run of :func:`lapform.navigation.navigate` (continuous or deployed loop).
    frames : int
        Number of frames, spread evenly in time over the whole run (default 120).
    fps : float
        Frames per second (default 10: the whole run in 12 s). GIF frame delays are
        whole hundredths of a second, so 10, 20, 25 or 50 keep the pace exact.
    dpi : float
        Resolution; with ``height`` it sets the size in pixels.
    height : float
        Height of the panels in inches (default 3.2); the map panel's width follows the
        map's aspect, the close-up is square.
    close_up : bool
        Add the panel that follows the team, where the robots' bodies are large enough
        to see (default).

    Returns
    -------
    bytes
        The GIF (``GIF89a``, looping), a few hundred kB at the defaults. The same run
        gives the same bytes.

    Raises
    ------
    InputError
        Not a navigation run, or a non-positive number of frames, rate or size.

    See Also
    --------
    NavigationAnimation : the figure and its artists, frame by frame.
    save_animation : write the GIF to a file.

    Notes
    -----
    Cost: the map and the axes are rendered once; a frame draws the team's artists (and
    the close-up's map) over them, about 10 ms at the defaults, and the frames are then
    quantised to one palette. The trajectory is indexed at the frames' samples, never
    re-plotted.
    """
    anim = NavigationAnimation(run, frames=frames, height=height, close_up=close_up)
    return anim.to_gif(fps=fps, dpi=dpi)


def save_animation(run, path, **options) -> Path:
    """Write :func:`animate_navigation`'s GIF of ``run`` to ``path``.

    Parameters
    ----------
    run : NavigationRun
    path : str or pathlib.Path
        The file to write; ``.gif`` is appended when it has no suffix. Missing parent
        folders are created.
    **options
        ``frames``, ``fps``, ``dpi``, ``height``, ``close_up`` of
        :func:`animate_navigation`.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        A suffix other than ``.gif``, or bad options.
    """
    out = Path(path)
    if out.suffix == "":
        out = out.with_suffix(".gif")
    if out.suffix.lower() != ".gif":
        raise InputError(f"save_animation writes GIF files; {out.name} should end in .gif")
    data = animate_navigation(run, **options)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return out
