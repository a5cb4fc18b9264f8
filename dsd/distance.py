"""The distance and feature transforms of a map: each pixel's distance to its nearest
obstacle pixel and which one that is (the GVD's first stage, :mod:`dsd.gvd`), and their
update after a change of the map (:func:`updated_distance`), recomputed only where the
change reaches and equal to computing them anew.

Pixels outside the image count as obstacles (the map's outer wall): the transforms are of
the image padded by one obstacle pixel on each side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray
from scipy import ndimage as ndi

from .errors import MapError

__all__ = ["Distance", "obstacle_distance", "updated_distance"]


def obstacle_distance(free: NDArray[np.bool_]) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """Euclidean distance (pixels) to the nearest obstacle pixel and the feature transform.

    Returns ``(edt, features)`` for the image padded by one obstacle pixel on each side:
    ``edt`` has shape ``(rows + 2, cols + 2)``, ``features`` shape ``(2, rows + 2, cols + 2)``
    (row and column of the nearest obstacle pixel, padded coordinates).
    """
    padded = np.zeros((free.shape[0] + 2, free.shape[1] + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    feat = np.empty((2, *padded.shape), dtype=np.int32)
    ndi.distance_transform_edt(padded, return_distances=False, return_indices=True, indices=feat)
    edt = _edt_from_features(feat[0], feat[1])
    return edt, feat


@dataclass(frozen=True, eq=False)
class Distance:
    """The distance and feature transforms of a map (:func:`obstacle_distance`), kept so
    that a change of the map updates them where it can reach (:func:`updated_distance`)."""

    free: NDArray[np.bool_]
    edt: NDArray[np.float32]
    feat: NDArray[np.int32]

    @classmethod
    def of(cls, free: NDArray[np.bool_]) -> Distance:
        edt, feat = obstacle_distance(free)
        return cls(free, edt, feat)


def updated_distance(d: Distance, free: NDArray[np.bool_]) -> Distance:
    """The transforms of ``free`` (the map of ``d`` changed somewhere), equal to
    :meth:`Distance.of` ``(free)``, recomputed only where a change can reach.

    A pixel's nearest obstacle can change only if an obstacle appeared no farther from it
    than its nearest one was (its distance to the changed pixels' box is at most its old
    distance, ties included), or its nearest obstacle was in the box. The transforms are
    recomputed on a crop around those pixels, grown until every one of them is nearer its
    obstacle than the crop's edge (so that no obstacle outside, nor a tie with one, is
    missed); elsewhere they are kept. scipy's feature transform breaks ties between
    equidistant obstacle pixels alike on the crop and on the whole map: checked on random
    changes of every shipped map (``tests/dsd/test_gvd_update.py``), as is the equality.
    """
    if free.shape != d.free.shape:
        raise MapError(f"a changed map must keep its shape {d.free.shape}, got {free.shape}")
    diff = free != d.free
    rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
    if rows.size == 0:
        return Distance(free, d.edt, d.feat)
    # the box of changed pixels, in padded coordinates (half-open)
    r0, r1, c0, c1 = int(rows[0]) + 1, int(rows[-1]) + 2, int(cols[0]) + 1, int(cols[-1]) + 2
    fr, fc = d.feat
    R, C = d.edt.shape
    # (never empty: the changed pixels themselves are reached)
    br0, br1, bc0, bc1 = (int(v) for v in _reached(fr, fc, r0, r1, c0, c1))
    padded = np.zeros((R, C), dtype=bool)
    padded[1:-1, 1:-1] = free
    pr, pc = np.mgrid[br0:br1, bc0:bc1]
    margin = 8
    while True:
        cr0, cr1 = max(br0 - margin, 0), min(br1 + margin, R)
        cc0, cc1 = max(bc0 - margin, 0), min(bc1 + margin, C)
        crop = padded[cr0:cr1, cc0:cc1]
        whole = cr0 == 0 and cc0 == 0 and cr1 == R and cc1 == C
        if crop.all() and not whole:
            margin *= 2  # no obstacle in the crop yet
            continue
        sub = np.empty((2, *crop.shape), dtype=np.int32)
        ndi.distance_transform_edt(crop, return_distances=False, return_indices=True, indices=sub)
        gr = sub[0][br0 - cr0 : br1 - cr0, bc0 - cc0 : bc1 - cc0] + cr0
        gc = sub[1][br0 - cr0 : br1 - cr0, bc0 - cc0 : bc1 - cc0] + cc0
        if whole:
            break
        d2 = (pr - gr) ** 2 + (pc - gc) ** 2
        # how far each pixel is from the crop's edge where the crop is not the image's
        edge = np.full(pr.shape, np.iinfo(np.int64).max, dtype=np.int64)
        if cr0 > 0:
            edge = np.minimum(edge, pr - cr0 + 1)
        if cr1 < R:
            edge = np.minimum(edge, cr1 - pr)
        if cc0 > 0:
            edge = np.minimum(edge, pc - cc0 + 1)
        if cc1 < C:
            edge = np.minimum(edge, cc1 - pc)
        if bool((d2 < edge * edge).all()):
            break
        margin *= 2
    feat = d.feat.copy()
    feat[0][br0:br1, bc0:bc1] = gr
    feat[1][br0:br1, bc0:bc1] = gc
    edt = d.edt.copy()
    # (the kernel measures from the window's own indices: features shifted to match)
    edt[br0:br1, bc0:bc1] = _edt_from_features(gr - br0, gc - bc0)
    return Distance(free, edt, feat)


@njit(cache=True, parallel=True)
def _reached(fr, fc, r0, r1, c0, c1):
    """The box ``(rows, cols)`` half-open of every pixel the change in the box
    ``[r0, r1) x [c0, c1)`` can reach: its distance to the box is at most its distance to
    its nearest obstacle (ties included), or that obstacle is in the box."""
    R, C = fr.shape
    lo = np.full(R, C, np.int64)  # per row, the first and last column reached
    hi = np.full(R, -1, np.int64)
    for r in prange(R):
        dr = max(r0 - r, r - (r1 - 1), 0)
        for c in range(C):
            a, b = fr[r, c], fc[r, c]
            dc = max(c0 - c, c - (c1 - 1), 0)
            near = (r - a) * (r - a) + (c - b) * (c - b)
            if dr * dr + dc * dc <= near or (r0 <= a < r1 and c0 <= b < c1):
                if lo[r] == C:
                    lo[r] = c
                hi[r] = c
    br0, br1, bc0, bc1 = R, 0, C, 0
    for r in range(R):
        if hi[r] >= 0:
            br0 = min(br0, r)
            br1 = r + 1
            bc0 = min(bc0, lo[r])
            bc1 = max(bc1, hi[r] + 1)
    return br0, br1, bc0, bc1


@njit(cache=True, parallel=True)
def _edt_from_features(fr, fc):
    R, C = fr.shape
    out = np.empty((R, C), np.float32)
    for r in prange(R):
        for c in range(C):
            dr = r - fr[r, c]
            dc = c - fc[r, c]
            out[r, c] = math.sqrt(dr * dr + dc * dc)
    return out
