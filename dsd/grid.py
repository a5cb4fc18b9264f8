"""Discretisation of a pixel map into the 8-connected grid graph of the paper (Sect. 5.1).

A cell is ``cell_px x cell_px`` pixels. Partial cells at the top and right are *padded*
with obstacle pixels, never cropped, so the grid's lower-left corner stays the map's.

* A cell is **free** only if a robot can stand in it: every pixel of the cell is free
  (a one-pixel wall never vanishes) and the pixels at the cell centre are robot-safe
  (:attr:`dsd.gvd.GvdResult.safe`).
* An **edge** joins 8-neighbouring free cells where every pixel that the segment between the
  two centres touches is robot-safe, so a disc of the robot's radius moving along any edge
  stays clear of every obstacle pixel. A diagonal needs nothing more: its side cells may be
  blocked (a diagonal pinch between two obstacles is often a real map's only passage).
* The **VGVD** is the set of free cells holding a GVD pixel. Digitisation can leave a gap
  (a GVD pixel in a cell whose centre is not safe); within each connected component of the
  free-cell graph the VGVD is therefore made one connected component by adding the free
  cells of the cheapest bridging paths, and a component without any VGVD cell gets the
  cell of largest clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K

__all__ = [
    "CellGrid",
    "bridge_groups",
    "centre_clearance",
    "connect_special",
    "discretise",
    "grid_edges",
    "segment_offsets",
]


@dataclass(frozen=True, eq=False)
class CellGrid:
    """Result of :func:`discretise`.

    Attributes
    ----------
    free, vgvd : ndarray of bool, shape (rows, cols)
    edges : ndarray of uint8, shape (rows, cols)
        Direction bit masks (see :mod:`dsd._kernels`).
    clearance_px : ndarray of float, shape (rows, cols)
        Distance in pixels from the cell centre to the nearest obstacle pixel, within one
        pixel (0 where the centre pixel is an obstacle).
    vgvd_added : int
        Cells added to the VGVD by the connectivity repair.
    """

    free: NDArray[np.bool_]
    vgvd: NDArray[np.bool_]
    edges: NDArray[np.uint8]
    clearance_px: NDArray[np.float64]
    vgvd_added: int


def grid_edges(free: NDArray[np.bool_], *, sides: bool = True) -> NDArray[np.uint8]:
    """8-connected edge masks between free cells.

    With ``sides`` (the default, for grids without a pixel map) a diagonal needs both side
    cells free, so that it never cuts a corner. :func:`discretise` passes ``sides=False``
    and checks every edge's swept segment against the pixels instead.
    """
    R, C = free.shape
    p = np.zeros((R + 2, C + 2), dtype=bool)
    p[1:-1, 1:-1] = free
    edges = np.zeros((R, C), dtype=np.uint8)
    for k in range(8):
        dr, dc = int(K.DIR_DR[k]), int(K.DIR_DC[k])
        e = free & p[1 + dr : R + 1 + dr, 1 + dc : C + 1 + dc]
        if k & 1 and sides:
            e &= p[1 + dr : R + 1 + dr, 1 : C + 1] & p[1 : R + 1, 1 + dc : C + 1 + dc]
        edges |= e.astype(np.uint8) << np.uint8(k)
    return edges


def segment_offsets(cell_px: int, k: int) -> NDArray[np.int64]:
    """Pixel offsets, from a cell's top-left pixel, of every pixel whose closed square meets
    the segment from the cell's centre to the centre of its neighbour in direction ``k``."""
    p = cell_px
    y0 = x0 = p / 2.0
    y1 = y0 + p * int(K.DIR_DR[k])
    x1 = x0 + p * int(K.DIR_DC[k])
    t = np.linspace(0.0, 1.0, 64 * p + 1)
    ys = y0 + (y1 - y0) * t
    xs = x0 + (x1 - x0) * t
    eps = 1e-9
    out = set()
    for y, x in zip(ys, xs, strict=True):
        for yy in {math.floor(y + eps), math.floor(y - eps)}:
            for xx in {math.floor(x + eps), math.floor(x - eps)}:
                out.add((yy, xx))
    return np.array(sorted(out), dtype=np.int64)


def _centre_pixels(p: int) -> list[int]:
    return [p // 2] if p % 2 else [p // 2 - 1, p // 2]


def connect_special(
    free: NDArray[np.bool_],
    edges: NDArray[np.uint8],
    special: NDArray[np.bool_],
    score: NDArray[np.float64],
) -> tuple[NDArray[np.bool_], int]:
    """Make ``special`` one connected component per component of the free-cell graph.

    One multi-source search from all special cells labels each free cell with its nearest
    special component; the cheapest crossings between components (Kruskal) become special
    paths. A free component without special cells gets its cell of highest ``score``.

    Returns the new mask and the number of cells added.
    """
    R, C = free.shape
    special = special & free
    out = special.copy()
    # Components of the free graph, by its own edges (not just pixel adjacency).
    flat_edges = edges.ravel()
    comp = _graph_components(R, C, flat_edges, free.ravel())
    added = 0
    ncomp = int(comp.max()) + 1 if comp.size else 0
    has_special = np.zeros(max(ncomp, 1), dtype=bool)
    has_special[comp[special.ravel() & (comp >= 0)]] = True
    for c_id in np.flatnonzero(~has_special[:ncomp]):
        cells = np.flatnonzero(comp == c_id)
        best = cells[int(np.argmax(score.ravel()[cells]))]
        out.ravel()[best] = True
        added += 1
    spec_comp = _graph_components(R, C, _restrict_edges(R, C, flat_edges, out.ravel()), out.ravel())
    nspec = int(spec_comp.max()) + 1 if spec_comp.size else 0
    if nspec <= ncomp:
        return out, added
    src = np.flatnonzero(out.ravel()).astype(np.int64)
    flat_out = out.ravel()
    for path in bridge_groups(R, C, flat_edges, src, spec_comp[src], nspec):
        for x in path:
            if not flat_out[x]:
                flat_out[x] = True
                added += 1
    return out, added


def bridge_groups(
    rows: int,
    cols: int,
    flat_edges: NDArray[np.uint8],
    src: NDArray[np.int64],
    group: NDArray[np.int64],
    n_groups: int,
) -> list[list[int]]:
    """Shortest paths that join groups of source vertices into one connected set.

    One multi-source search (edge lengths 1 and sqrt 2) labels every reachable vertex with
    the group of its nearest source; the cheapest edges between two groups are taken in
    Kruskal order, and each gives a path: from both ends of the edge back to their sources.
    ``group[i]`` in ``0 .. n_groups - 1`` is the group of ``src[i]``. Returns one path of flat
    vertices (sources included) per join, at most ``n_groups - 1``.
    """
    V = rows * cols
    ticks = np.array([1 << 20, round((1 << 20) * math.sqrt(2.0))] * 2, dtype=np.int64)
    dist, owner, _, pred, *_ = K.whole_grid_search(
        rows, cols, flat_edges, np.zeros(V, np.bool_), ticks, src, src.copy()
    )
    lab = np.where(owner >= 0, group[np.maximum(owner, 0)], -1)
    cands: list[tuple[int, int, int]] = []
    for k in range(4):  # each undirected edge once: E, NE, N, NW
        u = np.flatnonzero((flat_edges >> k) & 1)
        v = u + int(K.DIR_DR[k]) * cols + int(K.DIR_DC[k])
        diff = (lab[u] != lab[v]) & (lab[u] >= 0) & (lab[v] >= 0)
        cands.extend(
            zip(
                (dist[u[diff]] + dist[v[diff]]).tolist(),
                u[diff].tolist(),
                v[diff].tolist(),
                strict=True,
            )
        )
    cands.sort()
    parent = list(range(n_groups))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    paths: list[list[int]] = []
    for _, a, b in cands:
        ra, rb = find(int(lab[a])), find(int(lab[b]))
        if ra == rb:
            continue
        parent[ra] = rb
        path: list[int] = []
        for x in (a, b):
            while x >= 0:
                path.append(x)
                x = int(pred[x])
        paths.append(path)
        if len(paths) == n_groups - 1:
            break
    return paths


def _restrict_edges(
    R: int, C: int, flat_edges: NDArray[np.uint8], mask: NDArray[np.bool_]
) -> NDArray[np.uint8]:
    """Keep only edges whose both ends are in ``mask``."""
    out = np.zeros_like(flat_edges)
    idx = np.flatnonzero(mask)
    for k in range(8):
        has = ((flat_edges[idx] >> k) & 1).astype(bool)
        nb = idx + int(K.DIR_DR[k]) * C + int(K.DIR_DC[k])
        ok = np.zeros(idx.size, dtype=bool)
        ok[has] = mask[nb[has]]
        out[idx[ok]] |= np.uint8(1 << k)
    return out


def _graph_components(
    R: int, C: int, flat_edges: NDArray[np.uint8], mask: NDArray[np.bool_]
) -> NDArray[np.int64]:
    """Connected-component label of each vertex of ``mask`` in the edge graph (-1 outside)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    V = R * C
    us, vs = [], []
    for k in range(4):
        u = np.flatnonzero(((flat_edges >> k) & 1).astype(bool) & mask)
        us.append(u)
        vs.append(u + int(K.DIR_DR[k]) * C + int(K.DIR_DC[k]))
    u = np.concatenate(us) if us else np.zeros(0, np.int64)
    v = np.concatenate(vs) if vs else np.zeros(0, np.int64)
    g = coo_matrix((np.ones(u.size, np.int8), (u, v)), shape=(V, V)).tocsr()
    _, lab = connected_components(g, directed=False)
    out = np.full(V, -1, np.int64)
    idx = np.flatnonzero(mask)
    if idx.size:
        _, dense = np.unique(lab[idx], return_inverse=True)
        out[idx] = dense
    return out


def discretise(
    free_px: NDArray[np.bool_],
    safe_px: NDArray[np.bool_],
    gvd_px: NDArray[np.bool_],
    edt_px: NDArray[np.floating],
    cell_px: int,
    *,
    diagonal_pinches: bool = True,
) -> CellGrid:
    """Cut pixel maps into cells (see the module docstring for the rules).

    ``diagonal_pinches=False`` also asks a diagonal's two side cells to be free (as before
    0.2), which loses a passage that is a diagonal pinch.

    All inputs have the image's shape; they are padded to whole cells here.
    """
    p = int(cell_px)
    H, W = free_px.shape
    R = -(-H // p)
    C = -(-W // p)
    top = R * p - H

    def pad(a: NDArray, fill: object) -> NDArray:
        out = np.full((R * p, C * p), fill, dtype=a.dtype)
        out[top:, :W] = a
        return out

    freep = pad(free_px, False)
    safep = pad(safe_px, False)
    gvdp = pad(gvd_px, False)
    blocks = freep.reshape(R, p, C, p)
    all_free = blocks.all(axis=(1, 3))
    cp = _centre_pixels(p)
    centre_safe = np.ones((R, C), dtype=bool)
    for a in cp:
        for b in cp:
            centre_safe &= safep[a::p, b::p]
    free = all_free & centre_safe
    # A diagonal is an edge wherever the disc's swept segment is robot-safe, whatever the
    # side cells: a diagonal pinch between two obstacles is often the only passage.
    edges = grid_edges(free, sides=not diagonal_pinches)
    # Segment safety: pad the safe image by one cell on each side and test each offset.
    S = np.zeros(((R + 2) * p, (C + 2) * p), dtype=bool)
    S[p:-p, p:-p] = safep
    for k in range(8):
        ok = np.ones((R, C), dtype=bool)
        for dr, dc in segment_offsets(p, k):
            ok &= S[p + dr : p + dr + R * p : p, p + dc : p + dc + C * p : p]
        edges &= ~((~ok).astype(np.uint8) << np.uint8(k))
    # Keep the edge set symmetric (a segment is the same both ways; guard against rounding).
    edges = _symmetrise(edges)
    vgvd = gvdp.reshape(R, p, C, p).any(axis=(1, 3)) & free
    clearance = centre_clearance(edt_px, p)
    vgvd, added = connect_special(free, edges, vgvd, clearance)
    return CellGrid(free=free, vgvd=vgvd, edges=edges, clearance_px=clearance, vgvd_added=added)


def centre_clearance(edt_px: NDArray[np.floating], cell_px: int) -> NDArray[np.float64]:
    """Pixels from each cell's centre to the nearest obstacle pixel (``edt_px`` has the
    image's shape; partial cells are padded at the top and right as in :func:`discretise`)."""
    p = int(cell_px)
    H, W = edt_px.shape
    R = -(-H // p)
    C = -(-W // p)
    edtp = np.zeros((R * p, C * p), dtype=np.float64)
    edtp[R * p - H :, :W] = edt_px
    centre_edt = np.full((R, C), np.inf)
    for a in _centre_pixels(p):
        for b in _centre_pixels(p):
            centre_edt = np.minimum(centre_edt, edtp[a::p, b::p])
    return np.maximum(centre_edt - 0.5, 0.0)


def _symmetrise(edges: NDArray[np.uint8]) -> NDArray[np.uint8]:
    _R, _C = edges.shape
    out = edges.copy()
    for k in range(8):
        dr, dc = int(K.DIR_DR[k]), int(K.DIR_DC[k])
        back = (k + 4) % 8
        has = ((edges >> k) & 1).astype(bool)
        rr, cc = np.nonzero(has)
        nr, nc = rr + dr, cc + dc
        ok = ((edges[nr, nc] >> back) & 1).astype(bool)
        out[rr[~ok], cc[~ok]] &= np.uint8(~(1 << k) & 0xFF)
    return out
