"""How far a robot's centre is from the nearest obstacle: exactly, against the map's pixels.

The environment's ``clearance`` field is one number per cell, from the cell's centre pixels
to the nearest obstacle pixel's *centre*, less half a pixel: up to ``sqrt(2) / 2 - 1/2`` of a
pixel optimistic on a diagonal, and blind to where in its cell a robot stands. The summaries'
``min_clearance_m`` is a safety figure, so it is measured here instead: from the robot's own
point to the nearest point of any obstacle pixel's square (a pixel that is not free in the
map as loaded, before speckle removal, and everything outside the image).

The nearest point of the obstacles lies on the square of an obstacle pixel that touches a
free pixel (edge or corner), so only those squares are kept, in a k-d tree of their centres.
A point's nearest square is among the centres within ``d + sqrt(2)/2 - 1/2`` pixels of it,
``d`` its nearest centre's distance: the distance to a unit square is its centre's distance
less between 1/2 (straight on) and ``sqrt(2)/2`` (on its diagonal).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import binary_dilation
from scipy.spatial import cKDTree

from .environment import Environment

__all__ = ["ExactClearance", "exact_clearance"]

_SLACK = math.sqrt(0.5) - 0.5  # how much nearer than its centre a square's corner can be


class ExactClearance:
    """Distances (metres) from world points to the obstacle pixels' squares of one map.

    Parameters
    ----------
    free
        The map's free pixels as loaded, ``(H, W)``, row 0 at the top.
    resolution
        Metres per pixel.
    """

    def __init__(self, free: NDArray[np.bool_], resolution: float) -> None:
        H, W = free.shape
        padded = np.zeros((H + 2, W + 2), dtype=bool)  # outside the image is obstacle
        padded[1:-1, 1:-1] = free
        touching = ~padded & binary_dilation(padded, np.ones((3, 3), dtype=bool))
        rows, cols = np.nonzero(touching)
        # centres in pixel units: u along columns, v down the rows, the image's (0, 0) corner
        # at the origin (the padding ring lies at -1 .. 0 and at W .. W + 1)
        self._centres = np.column_stack([cols - 0.5, rows - 0.5]).astype(np.float64)
        self._tree = cKDTree(self._centres) if len(rows) else None
        self._free = padded
        self.height = H
        self.resolution = float(resolution)

    def __call__(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance of each ``(n, 2)`` world point (x right, y up, metres) to the nearest
        obstacle square, in metres; 0 for a point on or inside one."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self._tree is None or not len(pts):
            return np.full(len(pts), math.inf)
        res = self.resolution
        uv = np.column_stack([pts[:, 0] / res, self.height - pts[:, 1] / res])
        near, _ = self._tree.query(uv)
        out = np.empty(len(uv))
        for i, cand in enumerate(self._tree.query_ball_point(uv, near + _SLACK + 1e-9)):
            gap = np.abs(self._centres[cand] - uv[i]) - 0.5
            np.maximum(gap, 0.0, out=gap)
            out[i] = float(np.sqrt((gap * gap).sum(axis=1)).min())
        # a point within an obstacle pixel (or off the image) is at 0, wherever the free
        # pixels are; the padded image's pixel (v + 1, u + 1) holds point (u, v)
        inside = np.clip(np.floor(uv).astype(np.int64) + 1, 0, np.array(self._free.shape)[::-1] - 1)
        out[~self._free[inside[:, 1], inside[:, 0]]] = 0.0
        return out * res


def exact_clearance(env: Environment) -> ExactClearance | None:
    """The environment's :class:`ExactClearance`, built once; None for an environment made
    from cell arrays (no pixel map: its ``clearance`` is infinite)."""
    got: ExactClearance | None = env.__dict__.get("_exact_clearance")
    if got is None and env.occupancy is not None:
        occ = env.occupancy
        free = occ.raw_free if occ.raw_free is not None else occ.free
        got = ExactClearance(free, occ.resolution)
        object.__setattr__(env, "_exact_clearance", got)
    return got
