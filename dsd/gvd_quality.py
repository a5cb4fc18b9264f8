"""How clean a GVD is: the figures that show combs, ladders and broken roadmaps.

A GVD of a real map should have, per component of robot-safe space that a robot can use, one
connected piece; no cycle that goes round no obstacle (every cycle of a true GVD encloses an
obstacle: a cycle around free space only is a *ladder* rung of digitisation noise); and no
dead end shorter than the pruning length. *Combs* (parallel spurs off a slanted or noisy
wall) show as many end points and spurs. :func:`gvd_quality` measures all of it; ``dsd
inspect`` prints it and every run's ``summary.json`` has it under ``graph.gvd_quality``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

__all__ = ["GvdQuality", "gvd_quality"]

_EIGHT = np.ones((3, 3), dtype=bool)
_OFFS = ((0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1), (1, 0), (1, 1))


@dataclass(frozen=True)
class GvdQuality:
    """Figures of one GVD (lengths in metres).

    Attributes
    ----------
    usable_components : int
        Components of robot-safe space with at least ``min_area_px`` pixels.
    gvd_components : int
        Connected pieces of the GVD.
    components_without_one_gvd : int
        Usable safe components whose GVD is not exactly one piece (should be 0).
    end_points, junctions : int
        GVD pixels with one neighbour, and with three or more.
    length_m : float
        Length of the GVD along its pixels (1 or sqrt(2) pixels per step, each pair of
        neighbours counted once).
    spurs : int
        Dead ends: branches from an end point to a junction.
    shortest_spur_m, median_spur_m : float or None
        Their shortest and median length.
    cycles : int
        Independent cycles: regions of the image enclosed by the GVD.
    empty_cycles : int
        Enclosed regions that hold no obstacle or unknown pixel (should be 0).
    """

    usable_components: int
    gvd_components: int
    components_without_one_gvd: int
    end_points: int
    junctions: int
    length_m: float
    spurs: int
    shortest_spur_m: float | None
    median_spur_m: float | None
    cycles: int
    empty_cycles: int

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float):
                d[k] = round(v, 4)
        return d


def _spur_lengths(g: NDArray[np.bool_], deg: NDArray[np.int64]) -> list[float]:
    """Length (pixels) of every branch from an end point to a junction."""
    R, C = g.shape
    out = []
    for r0, c0 in zip(*np.nonzero(g & (deg == 1)), strict=True):
        pr, pc, r, c = -1, -1, int(r0), int(c0)
        length = 0.0
        while True:
            nxt = None
            for dr, dc in _OFFS:
                ar, ac = r + dr, c + dc
                if 0 <= ar < R and 0 <= ac < C and g[ar, ac] and (ar, ac) != (pr, pc):
                    nxt = (ar, ac)
                    break
            if nxt is None:
                break
            length += 1.0 if (nxt[0] == r or nxt[1] == c) else math.sqrt(2.0)
            d = deg[nxt]
            if d >= 3:
                out.append(length)
                break
            if d == 1:
                break  # a simple path: two ends, no spur
            pr, pc, (r, c) = r, c, nxt
    return out


def gvd_quality(
    gvd: NDArray[np.bool_],
    free: NDArray[np.bool_],
    safe: NDArray[np.bool_],
    *,
    resolution: float,
    min_area_px: int = 1,
) -> GvdQuality:
    """Measure the GVD ``gvd`` of the free-space image ``free`` (robot-safe pixels ``safe``).

    ``min_area_px``: safe components smaller than this are too small to use (``dsd`` passes
    one grid cell's area) and are not asked to hold a GVD piece.
    """
    g = np.asarray(gvd, dtype=bool)
    gi = g.astype(np.int64)
    deg = ndi.convolve(gi, np.ones((3, 3), dtype=np.int64), mode="constant") - gi
    deg = np.where(g, deg, 0)
    # length: every neighbouring pair once (E, NE, N, NW would double count, so 4 of 8)
    orth = int((g[:, :-1] & g[:, 1:]).sum() + (g[:-1, :] & g[1:, :]).sum())
    diag = g[:-1, :-1] & g[1:, 1:]
    anti = g[:-1, 1:] & g[1:, :-1]
    # a diagonal step beside an orthogonal corner is not a separate piece of the line
    corner_d = diag & (g[:-1, 1:] | g[1:, :-1])
    corner_a = anti & (g[:-1, :-1] | g[1:, 1:])
    n_diag = int((diag & ~corner_d).sum() + (anti & ~corner_a).sum())
    length_px = orth + math.sqrt(2.0) * n_diag
    gl, n_gvd = ndi.label(g, structure=_EIGHT)
    sl, n_safe = ndi.label(safe, structure=_EIGHT)
    sizes = np.bincount(sl.ravel(), minlength=n_safe + 1)
    usable = [k for k in range(1, n_safe + 1) if sizes[k] >= min_area_px]
    bad = 0
    for k in usable:
        pieces = np.unique(gl[(sl == k) & g])
        if pieces.size != 1:
            bad += 1
    # cycles: regions of non-GVD pixels (4-connected) that the GVD encloses, i.e. that do not
    # reach the image border
    padded = np.pad(~g, 1, constant_values=True)
    bl, nb = ndi.label(padded)
    outside = np.unique(np.concatenate([bl[0], bl[-1], bl[:, 0], bl[:, -1]]))
    enclosed = np.setdiff1d(np.arange(1, nb + 1), outside)
    blocked = np.pad(~np.asarray(free, dtype=bool), 1, constant_values=True)
    has_obstacle = np.bincount(bl[blocked], minlength=nb + 1) > 0
    empty = int((~has_obstacle[enclosed]).sum()) if enclosed.size else 0
    spurs = _spur_lengths(g, deg)
    res = float(resolution)
    return GvdQuality(
        usable_components=len(usable),
        gvd_components=int(n_gvd),
        components_without_one_gvd=bad,
        end_points=int((deg == 1).sum()),
        junctions=int((deg >= 3).sum()),
        length_m=length_px * res,
        spurs=len(spurs),
        shortest_spur_m=min(spurs) * res if spurs else None,
        median_spur_m=float(np.median(spurs)) * res if spurs else None,
        cycles=int(enclosed.size),
        empty_cycles=empty,
    )
