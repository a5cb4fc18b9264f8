"""Figures of environments and runs (matplotlib, headless Agg backend).

All plots are in world coordinates: x along columns, y up, metres, origin lower-left.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .environment import Environment

__all__ = [
    "VECTOR_FORMATS",
    "plot_cost",
    "plot_environment",
    "plot_tessellation",
    "plot_trajectories",
    "save",
]


#: Set by a live viewer that has picked an interactive backend; figures are Agg otherwise.
INTERACTIVE = False


def _mpl():
    import matplotlib

    if not INTERACTIVE:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _extent(env: Environment) -> tuple[float, float, float, float]:
    R, C = env.shape
    return (0.0, C * env.cell_size, 0.0, R * env.cell_size)


def _view(env: Environment) -> tuple[tuple[float, float], tuple[float, float]]:
    """The part of the map the robots can be in, with a margin (a SLAM map is mostly
    unknown around it): ``((x0, x1), (y0, y1))`` metres."""
    R, C = env.shape
    s = env.cell_size
    rows, cols = np.nonzero(env.free)
    if not rows.size:
        return (0.0, C * s), (0.0, R * s)
    pad = max(2, round(0.03 * max(R, C)))
    c0, c1 = max(int(cols.min()) - pad, 0), min(int(cols.max()) + 1 + pad, C)
    r0, r1 = max(int(rows.min()) - pad, 0), min(int(rows.max()) + 1 + pad, R)
    return (c0 * s, c1 * s), ((R - r1) * s, (R - r0) * s)


_GVD_RED = (0.85, 0.05, 0.05)
_GVD_RED8 = tuple(round(255 * v) for v in _GVD_RED)  # the same, in 8 bits
_VGVD_BLUE = (0.2, 0.6, 1.0, 0.35)


@dataclass(frozen=True)
class _PixelView:
    """The part of the map image a figure shows (one pixel of slack each side): its pixel
    rows ``r0:r1`` and columns ``c0:c1`` (row 0 at the top), the cell of each of them, and
    its extent in metres."""

    r0: int
    r1: int
    c0: int
    c1: int
    cell_rows: NDArray[np.int64]
    cell_cols: NDArray[np.int64]
    extent: tuple[float, float, float, float]

    @classmethod
    def of(
        cls, env: Environment, view: tuple[tuple[float, float], tuple[float, float]]
    ) -> _PixelView | None:
        """None for an environment without a pixel map (it is drawn at cell resolution)."""
        occ = env.occupancy
        if occ is None or env.cell_px is None:
            return None
        res = occ.resolution
        H, W = occ.shape
        p = int(env.cell_px)
        (x0, x1), (y0, y1) = view
        c0, c1 = max(int(x0 / res) - 1, 0), min(int(np.ceil(x1 / res)) + 1, W)
        r0, r1 = max(H - int(np.ceil(y1 / res)) - 1, 0), min(H - int(y0 / res) + 1, H)
        # cell (r, c) covers rows r p .. (r + 1) p of the image padded to R p rows at the top
        top = env.shape[0] * p - H
        rows = (np.arange(r0, r1) + top) // p
        cols = np.arange(c0, c1) // p
        extent = (c0 * res, c1 * res, (H - r1) * res, (H - r0) * res)
        return cls(r0, r1, c0, c1, rows, cols, extent)

    def cells(self, per_cell: NDArray[Any]) -> NDArray[Any]:
        """A per-cell array, ``(rows, cols, ...)``, at the view's pixels (each cell's value
        repeated over its pixels: two ``repeat`` calls, far cheaper than fancy indexing)."""
        r, c = self.cell_rows, self.cell_cols
        rows = np.repeat(per_cell[r[0] : r[-1] + 1], np.bincount(r - r[0]), axis=0)
        out: NDArray[Any] = np.repeat(rows[:, c[0] : c[-1] + 1], np.bincount(c - c[0]), axis=1)
        return out

    def cut(self, per_pixel: NDArray[Any]) -> NDArray[Any]:
        """A per-pixel array of the whole image, cut to the view."""
        return per_pixel[self.r0 : self.r1, self.c0 : self.c1]


def _raster(
    env: Environment,
    view: tuple[tuple[float, float], tuple[float, float]],
    *,
    cells: NDArray[np.float64] | None,
    gvd: bool,
) -> tuple[NDArray[np.uint8], tuple[float, float, float, float]]:
    """The map's layers blended into one RGB image: obstacles grey, then ``cells`` (an
    ``(rows, cols, 4)`` RGBA overlay per cell: the VGVD, or each robot's cell), then the GVD
    in red at image resolution; cut to ``view``. Returns the image and its extent (metres).

    One image instead of a layer each: matplotlib resamples every image of a figure twice
    (``bbox_inches="tight"`` draws it once to measure), which was most of a figure's time."""
    px = _PixelView.of(env, view)  # None: no pixel map, drawn at cell resolution
    occ = env.occupancy
    free = env.free if px is None or occ is None else px.cut(occ.free)
    rgb = np.where(free, 1.0, 0.25)[..., None].repeat(3, axis=2)
    if cells is not None:
        up = cells if px is None else px.cells(cells)
        a = up[..., 3:]
        rgb = rgb * (1.0 - a) + up[..., :3] * a
    if px is None:
        return _to_uint8(rgb), _extent(env)
    if gvd and env.gvd is not None:
        rgb[px.cut(_gvd_shown(env, view))] = _GVD_RED
    return _to_uint8(rgb), px.extent


def _to_uint8(rgb: NDArray[np.float64]) -> NDArray[np.uint8]:
    out: NDArray[np.uint8] = np.rint(np.clip(rgb, 0.0, 1.0) * 255.0).astype(np.uint8)
    return out


def _gvd_shown(env: Environment, view: tuple[tuple[float, float], tuple[float, float]]):
    """The GVD mask at image resolution, thickened so it reads at figure size (about 2 px
    of the saved figure wide, whatever the map's size)."""
    from scipy.ndimage import binary_dilation

    assert env.gvd is not None and env.occupancy is not None
    mask = env.gvd.mask
    res = env.occupancy.resolution
    shown = max(view[0][1] - view[0][0], view[1][1] - view[1][0]) / res  # image px in view
    grow = max(0, round(shown / 700) - 1)
    if grow:
        mask = binary_dilation(mask, np.ones((3, 3), bool), iterations=grow)
    return mask


def _background(
    ax,
    env: Environment,
    *,
    vgvd: bool = True,
    density: bool = True,
    cells: NDArray[np.float64] | None = None,
) -> None:
    """Map, VGVD cells (or ``cells``, an RGBA overlay per cell), GVD and density contours."""
    R, C = env.shape
    view = _view(env)
    if vgvd and cells is None:
        cells = np.zeros((R, C, 4))
        cells[env.vgvd] = _VGVD_BLUE
    img, extent = _raster(env, view, cells=cells, gvd=True)
    ax.imshow(img, extent=extent, interpolation="nearest", zorder=0)
    if density:
        density_contours(ax, env)
    (x0, x1), (y0, y1) = view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    _frame_axes(ax, env)


def density_contours(ax, env: Environment) -> Any:
    """The density's contours (None for a density without any)."""
    if not float(env.density.max()) > float(env.density.min()):
        return None
    R, C = env.shape
    s = env.cell_size
    x = (np.arange(C) + 0.5) * s
    y = (R - np.arange(R) - 0.5) * s
    return ax.contour(x, y, env.density, levels=6, colors="darkorange", linewidths=0.7, zorder=3)


def _legend(ax, env: Environment, *, vgvd: bool = True, extra: Sequence = ()) -> None:
    """A legend for what :func:`_background` drew (and ``extra`` handles), below the axes."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    items: list[Any] = [Patch(facecolor=(0.25, 0.25, 0.25), label="obstacle")]
    if vgvd:
        items.append(Patch(facecolor=_VGVD_BLUE, label="VGVD cells (the roadmap)"))
    if env.gvd is not None:
        items.append(Line2D([], [], color=_GVD_RED, lw=2, label="GVD (max clearance)"))
    if float(env.density.max()) > float(env.density.min()):
        items.append(Line2D([], [], color="darkorange", lw=1, label="density (phi) contours"))
    items += list(extra)
    ax.legend(
        handles=items,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.13),
        ncol=min(3, len(items)),
        fontsize=8,
        frameon=False,
    )


def _frame_axes(ax, env: Environment) -> None:
    """Axis labels, and under ``frame: map`` tick labels in the ROS map frame (everything
    is drawn in the image frame; only the labels are shifted by the map's origin)."""
    if env.frame_origin is None:
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        return
    from matplotlib.ticker import FuncFormatter

    ox, oy = env.frame_origin
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v + ox:g}"))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v + oy:g}"))
    ax.set_xlabel("x [m, map frame]")
    ax.set_ylabel("y [m, map frame]")


#: robots are drawn with their ids up to this many; beyond, ids would only hide the map
LABELLED_ROBOTS = 60


def _robots(
    ax,
    points: NDArray[np.float64],
    radius: float,
    colors: Sequence | None = None,
    labels: bool = True,
) -> None:
    """Discs (one collection, so ten thousand robots draw in a second) and ids."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    discs = [Circle((float(x), float(y)), radius) for x, y in points]
    ax.add_collection(
        PatchCollection(
            discs,
            facecolors=list(colors) if colors is not None else "black",
            edgecolors="black",
            linewidths=0.8 if len(discs) <= LABELLED_ROBOTS else 0.2,
            zorder=5,
        )
    )
    if labels and len(points) <= LABELLED_ROBOTS:
        for i, (x, y) in enumerate(points):
            ax.annotate(
                str(i), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7, zorder=6
            )


def _fig(env: Environment):
    plt = _mpl()
    R, C = env.shape
    w = 8.0
    h = max(3.0, min(14.0, w * R / C + 0.8))
    return plt, plt.figure(figsize=(w, h))


def plot_environment(
    env: Environment,
    path: Path,
    *,
    cells: Sequence[tuple[int, int]] = (),
    bad: Sequence[tuple[int, int]] = (),
    radius: float = 0.0,
    title: str = "",
    also: Sequence[str] = (),
) -> None:
    """Map, GVD (red), VGVD (blue cells), density contours and robots; ``bad`` starts (not
    free, overlapping) are marked with a red cross."""
    plt, fig = _fig(env)
    ax = fig.add_subplot(111)
    _background(ax, env)
    if cells:
        _robots(ax, env.centres(cells), radius or env.cell_size / 2)
    extra = []
    if cells:
        from matplotlib.lines import Line2D

        extra.append(
            Line2D([], [], marker="o", ls="", color="black", label="robot start (disc to scale)")
        )
    if bad:
        pts = env.centres(bad)
        extra.append(
            ax.scatter(
                pts[:, 0],
                pts[:, 1],
                s=120,
                marker="x",
                c="red",
                linewidths=2.5,
                zorder=7,
                label="bad start",
            )
        )
    _legend(ax, env, extra=extra)
    ax.set_title(title or "map, GVD, VGVD and density")
    save(fig, path, also)
    plt.close(fig)


# tab10 and tab20 without their reds and oranges: the GVD is drawn red and the density's
# contours orange, and a robot in either colour was lost against them (robot 3, tab10's red)
_TAB10_ROBOTS = (0, 2, 4, 5, 6, 7, 8, 9)
_TAB20_ROBOTS = (0, 1, 4, 5, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19)


#: figure formats besides PNG a run may write (``--figures``): vector, for papers
VECTOR_FORMATS = ("pdf", "svg")


def save(fig: Any, path: Path, also: Sequence[str] = ()) -> None:
    """``path`` (PNG), and the same figure as each of ``also`` (:data:`VECTOR_FORMATS`)
    beside it, e.g. ``cost.pdf``."""
    fig.savefig(path, dpi=130, bbox_inches="tight")
    for ext in also:
        fig.savefig(path.with_suffix(f".{ext}"), bbox_inches="tight")


def _palette(n: int) -> NDArray[np.float64]:
    """A colour per robot, none of them the GVD's red or the density's orange."""
    plt = _mpl()
    small = n <= len(_TAB10_ROBOTS)
    cmap = plt.get_cmap("tab10" if small else "tab20")
    hues = _TAB10_ROBOTS if small else _TAB20_ROBOTS
    return np.array([cmap(hues[i % len(hues)]) for i in range(n)])


def plot_tessellation(
    env: Environment,
    path: Path,
    *,
    owner: NDArray[np.integer],
    cells: Sequence[tuple[int, int]],
    radius: float,
    title: str = "",
    also: Sequence[str] = (),
) -> None:
    """GGVD* cells coloured per robot over the map, with GVD, density and robots."""
    plt, fig = _fig(env)
    ax = fig.add_subplot(111)
    n = len(cells)
    pal = _palette(n)
    rgba = np.zeros((*env.shape, 4))
    ok = owner >= 0
    rgba[ok] = pal[owner[ok]]
    rgba[ok, 3] = 0.45
    _background(ax, env, vgvd=False, cells=rgba)
    _robots(ax, env.centres(cells), radius, colors=list(pal))
    from matplotlib.patches import Patch

    _legend(
        ax,
        env,
        vgvd=False,
        extra=[Patch(facecolor=(0.5, 0.5, 0.5, 0.45), label="a robot's cell, in its colour")],
    )
    ax.set_title(title)
    save(fig, path, also)
    plt.close(fig)


def plot_cost(
    H: Sequence[float],
    path: Path,
    *,
    title: str = "",
    converged_at: float | None = None,
    t: Sequence[float] | None = None,
    also: Sequence[str] = (),
) -> None:
    """H* against iteration, or against time (seconds) when ``t`` gives each sample's."""
    plt = _mpl()
    fig = plt.figure(figsize=(6, 3.5))
    ax = fig.add_subplot(111)
    x = np.arange(len(H)) if t is None else np.asarray(t, dtype=np.float64)
    ax.plot(x, H, lw=1.5)
    if converged_at is not None:
        when = f"{converged_at:g}" if t is None else f"{converged_at:.1f} s"
        ax.axvline(converged_at, color="gray", ls="--", lw=0.8, label=f"at rest after {when}")
        ax.legend()
    ax.set_xlabel("iteration" if t is None else "time (s)")
    ax.set_ylabel("deployment cost (H*)")
    ax.set_title(title or "deployment cost (H*), lower is better")
    ax.grid(alpha=0.3)
    save(fig, path, also)
    plt.close(fig)


def plot_trajectories(
    env: Environment,
    path: Path,
    *,
    positions: ArrayLike,
    radius: float,
    title: str = "",
    also: Sequence[str] = (),
) -> None:
    """Robot trajectories (``positions`` of shape (iterations, n, 2), metres)."""
    pos = np.asarray(positions, dtype=np.float64)
    plt, fig = _fig(env)
    ax = fig.add_subplot(111)
    _background(ax, env)
    from matplotlib.collections import LineCollection

    pal = _palette(pos.shape[1])
    ax.add_collection(LineCollection(list(pos.transpose(1, 0, 2)), colors=pal, lw=1.4, zorder=4))
    ax.scatter(pos[0, :, 0], pos[0, :, 1], marker="x", c=pal, s=36, linewidths=1.2, zorder=4)
    _robots(ax, pos[-1], radius, colors=list(pal))
    from matplotlib.lines import Line2D

    _legend(
        ax,
        env,
        extra=[
            Line2D([], [], marker="x", ls="", color="black", label="start"),
            Line2D([], [], color="black", lw=1.4, label="path"),
            Line2D([], [], marker="o", ls="", color="black", label="end (disc to scale)"),
        ],
    )
    ax.set_title(title or "trajectories")
    save(fig, path, also)
    plt.close(fig)
