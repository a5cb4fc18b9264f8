"""A roadmap brought by the user (``gvd.roadmap``), in place of the GVD (issue 36, item 4).

The paper's conclusion names roadmaps other than the GVD; the method needs of its roadmap
only what the GVD gives it: cells where robots are safe, one connected piece in each part of
the free space a robot can reach. A user's roadmap is an image drawn on the map's own pixels
(the same width and height as ``map.image``, or as the ROS map's image): a pixel brighter
than mid-grey (and not transparent) is on the roadmap. What it draws where a robot cannot
stand (closer to an obstacle than the robot's radius) is left out, as the GVD's pixels are;
what is left must be one 8-connected piece within each 8-connected region of robot-safe
pixels that it touches, or the load fails naming the region. A region it leaves out holds
no roadmap, as a region the GVD misses would: a robot starting there is warned that it
cannot reach the roadmap (:func:`dsd.build.start_warnings`).

The roadmap then goes where the GVD's pixels go (:func:`dsd.grid.discretise`): VGVD cells,
W2 edges, every figure and recording.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi

from .errors import MapError
from .gvd import GvdResult
from .maps import _read_pixels

__all__ = ["user_roadmap"]

_EIGHT = np.ones((3, 3), dtype=bool)


def user_roadmap(path: Path, gvd: GvdResult, resolution: float) -> GvdResult:
    """``gvd`` with its mask replaced by the roadmap drawn in ``path`` (module docstring);
    ``resolution`` (m/px) only words the errors.

    Raises
    ------
    MapError
        If the image cannot be read, has not the map's size, draws nothing a robot can stand
        on, or draws a region's roadmap in more than one piece.
    """
    grey, alpha = _read_pixels(path)
    H, W = gvd.safe.shape
    if grey.shape != (H, W):
        raise MapError(
            f"{path}: the roadmap is {grey.shape[1]} x {grey.shape[0]} pixels, the map "
            f"{W} x {H}: draw it on the map's own pixels"
        )
    drawn = grey > 127.5
    if alpha is not None:
        drawn &= ~alpha
    mask = drawn & gvd.safe
    if not mask.any():
        raise MapError(
            f"{path}: no pixel of the roadmap is where a robot can stand (of "
            f"{int(drawn.sum())} drawn, all closer to an obstacle than the robot's radius)"
        )
    regions, _ = ndi.label(gvd.safe, structure=_EIGHT)
    pieces, n = ndi.label(mask, structure=_EIGHT)
    # each piece lies in one region (roadmap pixels are safe); a region with two is cut
    region_of = np.zeros(n + 1, dtype=np.int64)
    region_of[pieces[mask]] = regions[mask]
    seen: dict[int, int] = {}
    for piece in range(1, n + 1):
        reg = int(region_of[piece])
        if reg in seen:
            r, c = np.argwhere(pieces == piece)[0]
            r0, c0 = np.argwhere(pieces == seen[reg])[0]
            raise MapError(
                f"{path}: the roadmap is in more than one piece within one region a robot "
                f"can reach: one at pixel (row {r0}, col {c0}), another at (row {r}, col {c}) "
                f"({c * resolution:.2f} m, {r * resolution:.2f} m from the image's top left); "
                "join them, or robots on one could never reach the other"
            )
        seen[reg] = piece
    return dataclasses.replace(gvd, mask=mask, bridged=0, seeded=0, pruned_px=0)
