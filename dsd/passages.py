"""Passages the robot can use at pixel resolution but the cell graph has lost.

The robot-safe pixels (every point at least the robot radius from every obstacle) say where a
robot can go; the cell graph can only go through whole free cells. A passage narrower than a
cell, or a pinch that no chain of free cells follows, splits one component of robot-safe
space into several components of the cell graph, and the robots on one side can never reach
the other. :func:`lost_passages` finds each such split, where it is, and the largest cell
size that keeps it; :func:`dsd.build.start_warnings` turns them into warnings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from .environment import Environment
from .grid import _graph_components, discretise

__all__ = ["LostPassage", "lost_passages", "passage_splits"]


@dataclass(frozen=True)
class LostPassage:
    """A split of one robot-safe component into two cell-graph components.

    Attributes
    ----------
    xy : tuple of float
        Where (metres, image frame): midway between the closest cells of the two sides.
    sides : tuple of int
        Cells on each side (the larger first).
    keep_cell_px : int or None
        The largest ``grid.cell_px`` below the scenario's that joins the two sides, or
        ``None`` if none does.
    """

    xy: tuple[float, float]
    sides: tuple[int, int]
    keep_cell_px: int | None

    def message(self, cell_px: int, resolution: float) -> str:
        s = cell_px * resolution
        keep = (
            f"cells of {self.keep_cell_px * resolution:.3g} m (grid.cell_px: "
            f"{self.keep_cell_px}) keep it"
            if self.keep_cell_px
            else "no smaller cell keeps it"
        )
        return (
            f"passage lost near ({self.xy[0]:.2f}, {self.xy[1]:.2f}) m: robot-safe space joins "
            f"{self.sides[0]} and {self.sides[1]} cells there, but no chain of free "
            f"{s:.3g} m cells does, so robots on one side never reach the other; {keep}"
        )


def _cell_safe_labels(
    free: NDArray[np.bool_], labels_px: NDArray[np.int32], shape_px: tuple[int, int], p: int
) -> NDArray[np.int64]:
    """Per cell: the robot-safe component (pixel label) of its centre; 0 off the graph."""
    H, _W = shape_px
    R, C = free.shape
    top = R * p - H
    rr, cc = np.nonzero(free)
    pr = rr * p - top + p // 2
    pc = cc * p + p // 2
    out = np.zeros((R, C), dtype=np.int64)
    out[rr, cc] = labels_px[np.clip(pr, 0, H - 1), np.clip(pc, 0, labels_px.shape[1] - 1)]
    return out


def _components(free: NDArray[np.bool_], edges: NDArray[np.uint8]) -> NDArray[np.int64]:
    R, C = free.shape
    return _graph_components(R, C, edges.ravel(), free.ravel()).reshape(R, C)


def _pixel_cells(shape_px: tuple[int, int], grid_shape: tuple[int, int], p: int) -> NDArray:
    """Per pixel, the flat index of its cell (the grid pads partial cells at the top)."""
    H, W = shape_px
    R, C = grid_shape
    top = R * p - H
    rows = (np.arange(H) + top) // p
    cols = np.arange(W) // p
    return rows[:, None] * C + cols[None, :]


#: a split: where, the cell graph's component labels, the two components, their sizes
Split = tuple[tuple[float, float], NDArray[np.int64], int, int, dict[int, int]]


def lost_passages(
    env: Environment, *, most: int = 8, splits: list[Split] | None = None
) -> list[LostPassage]:
    """The first ``most`` splits of a robot-safe component by the cell graph (of
    ``splits``, default :func:`passage_splits`, which finds them all), each with where it
    is and which cell size keeps it."""
    if splits is None:
        splits = passage_splits(env)
    return [_passage(env, *split) for split in splits[:most]]


def passage_splits(env: Environment) -> list[Split]:
    """Every split of a robot-safe component by the cell graph: ``(xy, components, big,
    small, sizes)``, cheap to find (what a split costs to describe is its keeping cell
    size, :func:`lost_passages`).

    A passage is a piece of robot-safe pixels outside every free cell that touches cells of
    two cell-graph components; its position is the piece's centroid. A split no such piece
    explains (a pinch between cells whose joining segment is not safe) is placed midway
    between the closest cells of the two sides.
    """
    if env.gvd is None or env.occupancy is None or env.cell_px is None:
        return []
    gvd, occ, p = env.gvd, env.occupancy, env.cell_px
    eight = np.ones((3, 3), dtype=bool)
    labels_px, _n = ndi.label(gvd.safe, structure=eight)
    comp = _components(env.free, env.edges)
    safe_of = _cell_safe_labels(env.free, labels_px, occ.shape, p)
    cell_of_px = _pixel_cells(occ.shape, env.shape, p)
    comp_px = np.where(env.free.ravel()[cell_of_px], comp.ravel()[cell_of_px], -1)
    pieces, _n_pieces = ndi.label(gvd.safe & (comp_px < 0), structure=eight)
    boxes = ndi.find_objects(pieces)
    res = occ.resolution
    H, W = occ.shape
    out: list[Split] = []
    for k in np.unique(safe_of[env.free]):
        if k == 0:
            continue
        ids, sizes = np.unique(comp[(safe_of == k) & env.free], return_counts=True)
        if ids.size < 2:
            continue
        size_of = dict(zip(ids.tolist(), sizes.tolist(), strict=True))
        joined: set[tuple[int, int]] = set()
        in_k = np.unique(pieces[(labels_px == k) & (pieces > 0)])
        for piece in in_k:
            box = boxes[piece - 1]
            assert box is not None
            # the piece's box, one pixel wider each way: its ring lies inside
            r0, r1 = max(box[0].start - 1, 0), min(box[0].stop + 1, H)
            c0, c1 = max(box[1].start - 1, 0), min(box[1].stop + 1, W)
            m = pieces[r0:r1, c0:c1] == piece
            ring = ndi.binary_dilation(m, structure=eight) & ~m
            near = comp_px[r0:r1, c0:c1][ring]
            touch = sorted({int(c) for c in np.unique(near) if c >= 0 and c in size_of})
            if len(touch) < 2:
                continue
            pr, pc = np.nonzero(m)
            pr, pc = pr + r0, pc + c0
            xy = (float((pc.mean() + 0.5) * res), float((H - pr.mean() - 0.5) * res))
            for i, a in enumerate(touch):
                for b in touch[i + 1 :]:
                    if (a, b) in joined:
                        continue
                    joined.add((a, b))
                    big, small = sorted((a, b), key=lambda c: -size_of[c])
                    out.append((xy, comp, big, small, size_of))
        # splits that no uncovered piece explains: the closest cells of the two sides
        order = sorted(size_of, key=lambda c: -size_of[c])
        main = order[0]
        main_xy = env.centres(np.argwhere(comp == main))
        tree = cKDTree(main_xy)
        for side in order[1:]:
            if any(side in pair for pair in joined):
                continue
            side_xy = env.centres(np.argwhere(comp == side))
            d, nearest = tree.query(side_xy)
            j = int(np.argmin(d))
            a_xy, b_xy = main_xy[int(nearest[j])], side_xy[j]
            xy = (float((a_xy[0] + b_xy[0]) / 2), float((a_xy[1] + b_xy[1]) / 2))
            out.append((xy, comp, main, side, size_of))
    return out


def _passage(
    env: Environment,
    xy: tuple[float, float],
    comp: NDArray[np.int64],
    big: int,
    small: int,
    size_of: dict[int, int],
) -> LostPassage:
    """A :class:`LostPassage` at ``xy`` between components ``big`` and ``small``."""
    pts = []
    for c in (big, small):
        cxy = env.centres(np.argwhere(comp == c))
        _d, i = cKDTree(cxy).query(np.array(xy))
        pts.append(cxy[int(i)])
    return LostPassage(
        xy=xy, sides=(size_of[big], size_of[small]), keep_cell_px=_keeping_cell_px(env, *pts)
    )


def _keeping_cell_px(
    env: Environment, a: NDArray[np.float64], b: NDArray[np.float64]
) -> int | None:
    """The largest cell size below the environment's whose graph joins points a and b."""
    assert env.gvd is not None and env.occupancy is not None and env.cell_px is not None
    gvd, occ = env.gvd, env.occupancy
    res = occ.resolution
    for q in range(env.cell_px - 1, 0, -1):
        cg = discretise(occ.free, gvd.safe, gvd.mask, gvd.edt, q)
        if not cg.free.any():
            continue
        comp = _components(cg.free, cg.edges)
        cells = np.argwhere(cg.free)
        R = cg.free.shape[0]
        xy = np.stack([(cells[:, 1] + 0.5) * q * res, (R - cells[:, 0] - 0.5) * q * res], 1)
        _d, (ia, ib) = cKDTree(xy).query(np.stack([a, b]))
        ca, cb = cells[ia], cells[ib]
        if comp[ca[0], ca[1]] == comp[cb[0], cb[1]]:
            return q
    return None
