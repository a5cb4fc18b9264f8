"""Animated deployments: frames of cells, GVD, robots and trajectories, and a GIF of them.

One figure is drawn once (map, GVD, density); each frame only updates the cells, the robots
and the trails, so a few hundred frames take seconds. Rendering happens after a run (``dsd
run --animate``) or in the observer's own process (``dsd watch``), never in the run's loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .environment import Environment
from .methods import decision_environment, method_owner
from .plotting import _background, _extent, _fig, _legend, _palette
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
        _background(self.ax, env, vgvd=False, gvd_layer=True)
        from matplotlib.patches import Patch

        _legend(
            self.ax,
            env,
            vgvd=False,
            extra=[Patch(facecolor=(0.5, 0.5, 0.5, 0.4), label="a robot's cell, in its colour")],
        )
        self.pal = _palette(max(n, 1))
        self.cells_img = self.ax.imshow(
            np.zeros((*env.shape, 4)), extent=_extent(env), interpolation="nearest", zorder=1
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
        rgba = np.zeros((*env.shape, 4))
        if cells:
            owner, _ = method_owner(self.env_m, cells, self.method)
            ok = owner >= 0
            rgba[ok] = self.pal[np.asarray(live)[owner[ok]]]
            rgba[ok, 3] = 0.4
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
        self.fig.canvas.draw()
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return Image.fromarray(buf[..., :3].copy())

    def close(self) -> None:
        self.plt.close(self.fig)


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
) -> Path:
    """Write ``path`` (a GIF) from recorded positions (samples x robots x 2, metres); each
    frame's title gives the scenario ``name``, the time and the deployment cost ``H``.
    ``progress``: updated with the frames drawn so far."""
    pos = np.asarray(positions, dtype=np.float64)
    T = pos.shape[0]
    picks = np.unique(np.linspace(0, T - 1, min(T, max_frames)).round().astype(int))
    r = FrameRenderer(env, pos.shape[1], radius, method)
    try:
        frames = []
        for done, k in enumerate(picks):
            if progress is not None:
                progress.update(f"frame {done + 1} of {len(picks)}")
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
    frames[0].save(
        path,
        save_all=True,
        append_images=frames[1:] + [frames[-1]] * int(fps),  # hold the last frame a second
        duration=int(1000 / fps),
        loop=0,
        optimize=True,
    )
    return path
