"""Animated deployments: frames of cells, GVD, robots and trajectories, and a GIF of them.

One figure is drawn once (map, axes, legend) and kept as pixels; each frame restores them and
draws only the cells, the GVD and contours above them, the robots and the trails. Rendering
happens after a run (``dsd run --animate``) or in the observer's own process (``dsd
watch``), never in the run's loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .environment import Environment
from .methods import decision_environment, method_owner
from .plotting import (
    _GVD_RED8,
    _background,
    _extent,
    _fig,
    _gvd_shown,
    _legend,
    _palette,
    _PixelView,
    _view,
    density_contours,
)
from .progress import Progress

__all__ = ["FrameRenderer", "write_gif"]


class FrameRenderer:
    """Draws frames of one environment; :meth:`frame` returns an RGB ``PIL.Image``."""

    def __init__(self, env: Environment, n: int, radius: float, method: str = "gvd") -> None:
        from matplotlib.patches import Circle

        self.env = env
        self.env_m = decision_environment(env, method)
        self.method = method
        self.radius = radius
        self.plt, self.fig = _fig(env)
        self.ax = self.fig.add_subplot(111)
        self.fig.subplots_adjust(left=0.09, right=0.98, top=0.95, bottom=0.2)
        _background(self.ax, env, vgvd=False)
        from matplotlib.patches import Patch

        _legend(
            self.ax,
            env,
            vgvd=False,
            extra=[Patch(facecolor=(0.5, 0.5, 0.5, 0.4), label="a robot's cell, in its colour")],
        )
        self.pal = _palette(max(n, 1))
        # each frame's cells, at the map's pixels with the GVD over them (one image: the GVD
        # must lie above the cells, and every image a frame draws is resampled)
        self._pal8 = np.rint(self.pal * 255).astype(np.uint8)
        view = _view(env)
        self._px = _PixelView.of(env, view)
        self._gvd = None
        shape, extent = env.shape, _extent(env)
        if self._px is not None:
            px = self._px
            shape, extent = (px.r1 - px.r0, px.c1 - px.c0), px.extent
            if env.gvd is not None:
                self._gvd = px.cut(_gvd_shown(env, view))
        self.cells_img = self.ax.imshow(
            np.zeros((*shape, 4), np.uint8), extent=extent, interpolation="nearest", zorder=1
        )
        self.trails = [
            self.ax.plot([], [], color=self.pal[i], lw=1.2, zorder=4)[0] for i in range(n)
        ]
        self.discs = []
        for i in range(n):
            c = Circle((0, 0), radius, facecolor=self.pal[i], edgecolor="black", lw=0.8, zorder=5)
            self.ax.add_patch(c)
            self.discs.append(c)
        # robot ids beside the discs (up to as many robots as the still figures label)
        from .plotting import LABELLED_ROBOTS

        self.ids = [
            self.ax.annotate(
                str(i), (0, 0), xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=6
            )
            for i in range(n if n <= LABELLED_ROBOTS else 0)
        ]
        self.title = self.ax.set_title("")
        # Blitting: the map, the axes and the legend are drawn once and kept as pixels; a
        # frame restores them and draws only what lies above the map (its cells, the GVD and
        # the contours over them, trails, robots, ids, title). Every artist drawn in full,
        # each frame, took most of a GIF's time (its text and the map's image).
        from matplotlib.axis import Axis
        from matplotlib.spines import Spine

        legend = self.ax.get_legend()
        self._above = sorted(
            (
                a
                for a in self.ax.get_children()
                if a.get_zorder() >= 1
                and a is not legend
                and a is not self.ax.patch
                and not isinstance(a, Axis | Spine)
            ),
            key=lambda a: a.get_zorder(),
        )
        self._spines = list(self.ax.spines.values())
        for a in self._above:
            a.set_animated(True)
        self.fig.canvas.draw()
        self._still = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self._density = env.density
        self._contours = next((a for a in self._above if _is_contours(a)), None)

    def in_world(self, env: Environment) -> FrameRenderer:
        """A renderer for the frames to come in ``env``, the world in force where it changes
        (:mod:`dsd.timeline`): this one with ``env``'s density, or, on a new map, a new one
        (this one closed)."""
        if env.free is self.env.free:
            self.set_density(env)
            return self
        self.close()
        return FrameRenderer(env, len(self.discs), self.radius, self.method)

    def set_density(self, env: Environment) -> None:
        """Draw the density of ``env`` (the world in force, when it changes: dsd.timeline)
        from the next frame on."""
        if env.density is self._density:
            return
        self._density = env.density
        if self._contours is not None:
            self._above.remove(self._contours)
            self._contours.remove()
        self._contours = density_contours(self.ax, env)
        if self._contours is not None:
            self._contours.set_animated(True)
            self._above.append(self._contours)
            self._above.sort(key=lambda a: a.get_zorder())

    def frame(
        self,
        points: NDArray[np.float64],
        trail: NDArray[np.float64] | None,
        alive: Sequence[bool] | NDArray[np.bool_] | None = None,
        title: str = "",
    ) -> Any:
        from PIL import Image

        env = self.env
        n = len(points)
        live = [i for i in range(n) if alive is None or alive[i]]
        cells = [env.cell_of(points[i]) for i in live]
        rgba = np.zeros((*env.shape, 4), np.uint8)
        if cells:
            owner, _ = method_owner(self.env_m, cells, self.method)
            ok = owner >= 0
            rgba[ok] = self._pal8[np.asarray(live)[owner[ok]]]
            rgba[ok, 3] = 102  # 0.4 of 255
        if self._px is not None:
            rgba = self._px.cells(rgba)
            if self._gvd is not None:
                rgba[self._gvd] = (*_GVD_RED8, 255)  # the GVD's red, above the cells
        self.cells_img.set_data(rgba)
        for i in range(n):
            self.discs[i].center = (float(points[i][0]), float(points[i][1]))
            self.discs[i].set_visible(i in live)
            if i < len(self.ids):
                self.ids[i].xy = self.discs[i].center
                self.ids[i].set_visible(i in live)
            if trail is not None:
                self.trails[i].set_data(trail[:, i, 0], trail[:, i, 1])
        self.title.set_text(title)
        canvas = self.fig.canvas
        canvas.restore_region(self._still)
        for a in self._above:
            self.ax.draw_artist(a)
        for s in self._spines:  # the frame, over the cells at the axes' edge
            self.ax.draw_artist(s)
        canvas.blit(self.fig.bbox)  # a window shows it (a file canvas: nothing to do)
        buf = np.asarray(canvas.buffer_rgba())
        return Image.fromarray(buf[..., :3].copy())

    def close(self) -> None:
        self.plt.close(self.fig)


def _is_contours(artist: Any) -> bool:
    from matplotlib.contour import ContourSet

    return isinstance(artist, ContourSet)


def write_gif(
    env: Environment,
    path: Path,
    positions: Sequence[NDArray[np.float64]],
    radius: float,
    *,
    method: str = "gvd",
    times: Sequence[float] | None = None,
    alive: Sequence[Sequence[bool]] | Sequence[NDArray[np.bool_]] | None = None,
    fps: float = 8.0,
    max_frames: int = 160,
    H: Sequence[float] | None = None,
    name: str = "",
    progress: Progress | None = None,
    world: Callable[[int], Environment] | None = None,
) -> Path:
    """Write ``path`` (a GIF) from recorded positions (samples x robots x 2, metres); each
    frame's title gives the scenario ``name``, the time and the deployment cost ``H``.
    ``progress``: updated with the frames drawn so far. ``world(k)``: the environment in
    force at sample ``k``, where the world changes (:mod:`dsd.timeline`): each frame draws
    its density."""
    pos = np.asarray(positions, dtype=np.float64)
    T = pos.shape[0]
    picks = np.unique(np.linspace(0, T - 1, min(T, max_frames)).round().astype(int))
    r = FrameRenderer(env, pos.shape[1], radius, method)
    try:
        frames = []
        for done, k in enumerate(picks):
            if progress is not None:
                progress.update(f"frame {done + 1} of {len(picks)}")
            if world is not None:
                r = r.in_world(world(int(k)))
            label = f"t = {times[k]:.1f} s" if times is not None else f"iteration {k}"
            cost = f", deployment cost (H*) {H[k]:.4g}" if H is not None else ""
            head = f"{name}: " if name else ""
            frames.append(
                r.frame(
                    pos[k],
                    pos[: k + 1],
                    None if alive is None else alive[k],
                    f"{head}{label}{cost} ({method})",
                )
            )
    finally:
        r.close()
        if progress is not None:
            progress.done()
    # One palette for every frame, from the first and the last (every robot's colour, its
    # cells' and the map's are in both), each frame mapped to it without dithering: PIL's
    # own median cut of each frame took most of a GIF's time.
    from PIL import Image

    w, h = frames[0].size
    both = Image.new("RGB", (w, 2 * h))
    both.paste(frames[0], (0, 0))
    both.paste(frames[-1], (0, h))
    palette = both.quantize(256, method=Image.Quantize.FASTOCTREE)
    mapped = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    mapped[0].save(
        path,
        save_all=True,
        append_images=mapped[1:] + [mapped[-1]] * int(fps),  # hold the last frame a second
        duration=int(1000 / fps),
        loop=0,
        optimize=True,
    )
    return path
