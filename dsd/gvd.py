"""Generalized Voronoi Diagram of the obstacles, at image resolution.

The rule works on nearest obstacle *points*, not on labelled obstacle components, so it is
right on building maps whose walls all touch the border (one single obstacle component, for
which a component-based GVD is empty). It follows the dynamic-Voronoi rule of Lau, Sprunk and
Burgard (2013): a free pixel is on the GVD when a 4-neighbour's nearest obstacle pixel lies
more than ``min_separation_px`` away from its own. Then:

1. *clearance cut*: only "robot-safe" pixels are kept, those every point of which lies at
   least ``robot_radius`` from every obstacle pixel (``edt - sqrt(2) >= radius`` in pixels,
   a conservative bound: the pixel's own half-diagonal plus the obstacle pixel's);
2. *thinning* to one pixel (Guo-Hall, topology preserving; identical to
   :func:`skimage.morphology.thin`, restricted to the GVD band so it costs little);
3. *repair*: within each 8-connected component of robot-safe pixels ("a free-space
   component that can hold a robot") the GVD is made one component — fragments smaller than
   a spur beside a larger piece are digitisation noise and dropped, remaining gaps are
   bridged by shortest paths inside the component, and a component with no GVD pixel gets
   its pixel of largest clearance;
4. *empty cycles*: a region enclosed by the GVD that holds no obstacle pixel is filled and
   thinned again into a line (every cycle of a true GVD goes round an obstacle);
5. *spur pruning*: dead-end branches from an end point to a junction shorter than
   ``prune_px`` are removed. Only branches that end in a junction are removed, and only their
   pixels of at most two neighbours, so pruning never disconnects the GVD nor deletes a
   component.

Pixels outside the image count as obstacles (the map's outer wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray
from scipy import ndimage as ndi

from .distance import Distance, obstacle_distance
from .errors import MapError
from .grid import bridge_groups, grid_edges

__all__ = ["GvdResult", "compute_gvd"]

_SQRT2 = math.sqrt(2.0)


def _thin_luts() -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8]]:
    """Guo-Hall lookup tables (as in scikit-image) and the simple-point table G1."""

    def bits(n: int) -> list[bool]:
        return [bool(n >> i & 1) for i in range(8)]

    def g1(n: int) -> bool:
        b = bits(n)
        return sum(1 for i in (0, 2, 4, 6) if not b[i] and (b[i + 1] or b[(i + 2) % 8])) == 1

    def g2(n: int) -> bool:
        b = bits(n)
        n1 = sum(1 for k in (1, 3, 5, 7) if b[k] or b[k - 1])
        n2 = sum(1 for k in (1, 3, 5, 7) if b[k] or b[(k + 1) % 8])
        return min(n1, n2) in (2, 3)

    def g3(n: int) -> bool:
        b = bits(n)
        return not ((b[1] or b[2] or not b[7]) and b[0])

    def g3p(n: int) -> bool:
        b = bits(n)
        return not ((b[5] or b[6] or not b[3]) and b[4])

    lut1 = np.array([g1(n) and g2(n) and g3(n) for n in range(256)], dtype=np.uint8)
    lut2 = np.array([g1(n) and g2(n) and g3p(n) for n in range(256)], dtype=np.uint8)
    simple = np.array([g1(n) for n in range(256)], dtype=np.uint8)
    return lut1, lut2, simple


_LUT1, _LUT2, _SIMPLE = _thin_luts()


@njit(cache=True, inline="always")
def _code(img, r, c):
    return (
        img[r, c + 1]
        | (img[r - 1, c + 1] << 1)
        | (img[r - 1, c] << 2)
        | (img[r - 1, c - 1] << 3)
        | (img[r, c - 1] << 4)
        | (img[r + 1, c - 1] << 5)
        | (img[r + 1, c] << 6)
        | (img[r + 1, c + 1] << 7)
    )


@njit(cache=True, parallel=True)
def _mark(fr, fc, min_edt, sep_sq, out):
    """Mark robot-safe pixels whose nearest obstacle point differs from a 4-neighbour's.

    ``fr, fc`` is the feature transform of the padded image (obstacle border of one pixel),
    ``out`` a zeroed uint8 image of the same shape.
    """
    R, C = fr.shape
    for r in prange(1, R - 1):
        for c in range(1, C - 1):
            orr = fr[r, c]
            occ = fc[r, c]
            d2 = (r - orr) * (r - orr) + (c - occ) * (c - occ)
            if d2 == 0 or math.sqrt(d2) < min_edt:
                continue
            for k in range(4):
                nr = r + (0, -1, 0, 1)[k]
                nc = c + (1, 0, -1, 0)[k]
                a = fr[nr, nc]
                b = fc[nr, nc]
                if a == nr and b == nc:
                    continue
                if (a - orr) * (a - orr) + (b - occ) * (b - occ) > sep_sq:
                    out[r, c] = 1
                    break


@njit(cache=True)
def _band(img):
    """List the set pixels of a padded image (row and column arrays)."""
    R, C = img.shape
    n = 0
    for r in range(1, R - 1):
        for c in range(1, C - 1):
            if img[r, c]:
                n += 1
    rr = np.empty(n, np.int64)
    cc = np.empty(n, np.int64)
    i = 0
    for r in range(1, R - 1):
        for c in range(1, C - 1):
            if img[r, c]:
                rr[i] = r
                cc[i] = c
                i += 1
    return rr, cc


@njit(cache=True)
def _thin(img, rr, cc, lut1, lut2):
    """Guo-Hall thinning restricted to the listed pixels (same result as skimage's ``thin``
    when the list holds every set pixel)."""
    n = rr.shape[0]
    dels = np.empty(n, np.int64)
    changed = True
    while changed:
        changed = False
        for sub in range(2):
            lut = lut1 if sub == 0 else lut2
            k = 0
            for i in range(n):
                r = rr[i]
                c = cc[i]
                if img[r, c] and lut[_code(img, r, c)]:
                    dels[k] = i
                    k += 1
            for j in range(k):
                img[rr[dels[j]], cc[dels[j]]] = 0
            if k > 0:
                changed = True


@njit(cache=True)
def _unstair(img, rr, cc, simple):
    """Sequential sweep: drop staircase corners (simple points with two perpendicular
    4-neighbours) so that the pixels of a line have exactly two neighbours."""
    for i in range(rr.shape[0]):
        r = rr[i]
        c = cc[i]
        if not img[r, c]:
            continue
        e = img[r, c + 1]
        nn = img[r - 1, c]
        w = img[r, c - 1]
        s = img[r + 1, c]
        if (e and nn) or (nn and w) or (w and s) or (s and e):
            code = _code(img, r, c)
            cnt = 0
            for b in range(8):
                cnt += (code >> b) & 1
            if cnt >= 2 and simple[code]:
                img[r, c] = 0


def _skeletonise(band: NDArray[np.uint8]) -> None:
    rr, cc = _band(band)
    _thin(band, rr, cc, _LUT1, _LUT2)
    _unstair(band, rr, cc, _SIMPLE)


@njit(cache=True, inline="always")
def _degree(img, r, c):
    return (
        img[r, c + 1]
        + img[r - 1, c + 1]
        + img[r - 1, c]
        + img[r - 1, c - 1]
        + img[r, c - 1]
        + img[r + 1, c - 1]
        + img[r + 1, c]
        + img[r + 1, c + 1]
    )


@njit(cache=True)
def _prune(img, rr, cc, max_len):
    """Remove end-point-to-junction branches shorter than ``max_len`` pixels. Returns count."""
    n = rr.shape[0]
    path_r = np.empty(n + 1, np.int64)
    path_c = np.empty(n + 1, np.int64)
    removed = 0
    for _ in range(64):
        removed_pass = 0
        for i in range(n):
            r0 = rr[i]
            c0 = cc[i]
            if not img[r0, c0] or _degree(img, r0, c0) != 1:
                continue
            m = 0
            pr = -1
            pc = -1
            r = r0
            c = c0
            length = 0.0
            ok = False
            while True:
                path_r[m] = r
                path_c[m] = c
                m += 1
                # the one neighbour that is not where we came from
                nr = -1
                nc = -1
                for k in range(8):
                    ar = r + (0, -1, -1, -1, 0, 1, 1, 1)[k]
                    ac = c + (1, 1, 0, -1, -1, -1, 0, 1)[k]
                    if img[ar, ac] and not (ar == pr and ac == pc):
                        nr = ar
                        nc = ac
                        break
                if nr < 0:
                    break  # an isolated line: never delete a whole component
                length += 1.0 if (nr == r or nc == c) else 1.4142135623730951
                if length > max_len:
                    break
                dg = _degree(img, nr, nc)
                if dg >= 3:
                    ok = True
                    break
                if dg == 1:
                    break  # reached the other end of a simple path
                pr = r
                pc = c
                r = nr
                c = nc
            if ok:
                for j in range(m):
                    img[path_r[j], path_c[j]] = 0
                removed_pass += m
        removed += removed_pass
        if removed_pass == 0:
            break
    return removed


@dataclass(frozen=True, eq=False)
class GvdResult:
    """The GVD of a free-space image.

    Attributes
    ----------
    mask : ndarray of bool, shape (rows, cols)
        One-pixel-wide GVD.
    edt : ndarray of float32, shape (rows, cols)
        Distance in pixels from each pixel centre to the nearest obstacle pixel centre
        (0 on obstacles), the image border counting as obstacle.
    safe : ndarray of bool, shape (rows, cols)
        Robot-safe pixels: every point of them is at least the robot radius from every
        obstacle pixel.
    components : int
        Number of 8-connected components of ``safe``; the GVD has exactly one per component.
    bridged : int
        GVD components joined by the repair step (0 on most maps).
    seeded : int
        Safe components that had no GVD pixel and got their point of largest clearance.
    pruned_px : int
        Pixels removed by spur pruning, including isolated fragments smaller than a spur
        that lie beside a larger GVD piece of the same safe component.
    empty_cycles_filled : int
        Cycles that went round no obstacle, filled in before the last thinning.
    """

    mask: NDArray[np.bool_]
    edt: NDArray[np.float32]
    safe: NDArray[np.bool_]
    components: int
    bridged: int
    seeded: int
    pruned_px: int
    empty_cycles_filled: int = 0


def _bridge(
    gvd: NDArray[np.uint8],
    safe: NDArray[np.bool_],
    labels_safe: NDArray[np.int32],
    comp: int,
    slc: tuple[slice, slice],
) -> int:
    """Join the GVD components inside safe component ``comp`` by shortest safe paths
    (:func:`dsd.grid.bridge_groups` on the pixel graph). Returns the number of joins."""
    sub_safe = (labels_safe[slc] == comp) & safe[slc]
    sub_gvd = gvd[slc].astype(bool) & sub_safe
    glab, ng = ndi.label(sub_gvd, structure=np.ones((3, 3), dtype=bool))
    if ng <= 1:
        return 0
    R, C = sub_safe.shape
    src = np.flatnonzero(sub_gvd).astype(np.int64)
    paths = bridge_groups(
        R, C, grid_edges(sub_safe).ravel(), src, glab.ravel()[src].astype(np.int64) - 1, ng
    )
    sub = gvd[slc]
    for path in paths:
        for x in path:
            sub[x // C, x % C] = 1
    return len(paths)


def compute_gvd(
    free: NDArray[np.bool_],
    *,
    robot_radius_px: float,
    min_separation_px: float = 3.0,
    prune_px: float = 20.0,
    fill_empty_cycles: bool = True,
    distance: Distance | None = None,
) -> GvdResult:
    """Compute the GVD of ``free`` at image resolution (``distance``: its transforms, made
    already, as :func:`dsd.distance.updated_distance` makes them after a change of the map).

    Parameters
    ----------
    free : ndarray of bool, shape (rows, cols)
        True where the map is free.
    robot_radius_px : float
        Robot radius in pixels; no GVD pixel is closer than this to an obstacle.
    min_separation_px : float
        Two neighbouring pixels lie on the GVD when their nearest obstacle pixels are more
        than this many pixels apart (a lambda-medial axis). Larger values ignore rougher
        walls and the staircase of slanted digital walls, whose nearest pixels jump by a
        few pixels. Any GVD point that joins two sides of a passage a robot can use has
        its nearest points at least ``2 * robot_radius_px`` apart, so values up to that
        never cut a passage; :func:`dsd.build_environment` uses that, the robot diameter
        (at least 3 pixels).
    prune_px : float
        Dead-end branches shorter than this (pixels, along the branch) are removed.
    fill_empty_cycles : bool
        Fill cycles that go round no obstacle (step 4 of the module docstring); off only to
        show what they look like.

    Returns
    -------
    GvdResult
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise MapError(f"`free` must be a 2-D boolean image, got shape {free.shape}")
    if not (math.isfinite(robot_radius_px) and robot_radius_px >= 0):
        raise MapError(f"`robot_radius_px` must be a non-negative number, got {robot_radius_px!r}")
    if not (math.isfinite(min_separation_px) and min_separation_px >= 1):
        raise MapError(f"`min_separation_px` must be at least 1, got {min_separation_px!r}")
    if not (math.isfinite(prune_px) and prune_px >= 0):
        raise MapError(f"`prune_px` must be a non-negative number, got {prune_px!r}")
    if distance is None:
        edt_p, feat = obstacle_distance(free)
    elif distance.free.shape != free.shape or not np.array_equal(distance.free, free):
        raise MapError("`distance` is not of this map")
    else:
        edt_p, feat = distance.edt, distance.feat
    min_edt = float(robot_radius_px) + _SQRT2
    safe_p = edt_p >= min_edt
    band = np.zeros(edt_p.shape, dtype=np.uint8)
    _mark(feat[0], feat[1], min_edt, float(min_separation_px) ** 2, band)
    del feat
    _skeletonise(band)

    safe = safe_p[1:-1, 1:-1]
    labels, ncomp = ndi.label(safe, structure=np.ones((3, 3), dtype=bool))
    gvd = band[1:-1, 1:-1]
    gvd &= safe.astype(np.uint8)
    bridged = 0
    seeded = 0
    dropped = 0
    if ncomp:
        gmask = gvd.astype(bool)
        gl, ngl = ndi.label(gmask, structure=np.ones((3, 3), dtype=bool))
        gsize = np.bincount(gl.ravel(), minlength=ngl + 1)
        # Each GVD component lies inside one safe component (GVD pixels are safe).
        g_comp = np.zeros(ngl + 1, dtype=np.int64)
        g_comp[gl[gmask]] = labels[gmask]
        # Fragments shorter than a spur, beside a larger GVD piece of the same safe
        # component, are digitisation noise: drop them instead of bridging them in.
        best = np.zeros(ncomp + 1, dtype=np.int64)
        np.maximum.at(best, g_comp[1:], gsize[1:])
        small = (gsize < max(prune_px, 2.0)) & (gsize < best[g_comp])
        small[0] = False
        if small.any():
            kill = small[gl]
            gvd[kill] = 0
            dropped = int(kill.sum())
        kept = np.flatnonzero(~small[1:]) + 1
        per_comp = np.bincount(g_comp[kept], minlength=ncomp + 1)
        slices = ndi.find_objects(labels)
        edt = edt_p[1:-1, 1:-1]
        for comp in range(1, ncomp + 1):
            if per_comp[comp] == 0:
                slc = slices[comp - 1]
                sub = np.where(labels[slc] == comp, edt[slc], -1.0)
                r, c = np.unravel_index(int(np.argmax(sub)), sub.shape)
                gvd[slc[0].start + r, slc[1].start + c] = 1
                seeded += 1
            elif per_comp[comp] > 1:
                bridged += _bridge(gvd, safe, labels, comp, slices[comp - 1])
    filled = _fill_empty_cycles(band, free, safe) if fill_empty_cycles else 0
    if bridged or filled:
        _skeletonise(band)
    rr, cc = _band(band)
    pruned = _prune(band, rr, cc, float(prune_px))
    return GvdResult(
        mask=band[1:-1, 1:-1].astype(bool),
        edt=edt_p[1:-1, 1:-1],
        safe=safe,
        components=int(ncomp),
        bridged=int(bridged),
        seeded=int(seeded),
        pruned_px=int(pruned) + dropped,
        empty_cycles_filled=int(filled),
    )


def _fill_empty_cycles(
    band: NDArray[np.uint8], free: NDArray[np.bool_], safe: NDArray[np.bool_]
) -> int:
    """Fill every region the GVD encloses that holds no obstacle pixel; returns how many.

    A cycle of a true GVD goes round an obstacle. One that encloses free space only is
    digitisation noise (a one-pixel hole left by thinning, a ladder rung between two
    nearly parallel bisectors); filled in, the next thinning turns it into a line, which
    keeps the GVD connected.
    """
    inner = band[1:-1, 1:-1]
    labels, n = ndi.label(np.pad(inner == 0, 1, constant_values=True))
    if n == 0:
        return 0
    lab = labels[1:-1, 1:-1]
    outside = np.zeros(n + 1, dtype=bool)
    outside[np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))] = True
    has_obstacle = np.bincount(lab[~free], minlength=n + 1) > 0
    empty = ~outside & ~has_obstacle
    empty[0] = False
    if not empty.any():
        return 0
    fill = empty[lab] & safe
    inner[fill] = 1
    return int(empty.sum())
