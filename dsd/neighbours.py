"""Which known robots can matter to a robot's own cell: an exact filter.

A robot's modified Dijkstra needs as sources only the neighbours that could claim part of its
cell; passing every robot it has heard of makes each decision cost the whole map. The filter
is exact (the robot's cell, distances, gradient and next cell are the same as with every
candidate) because of a lower bound on the metric of eq. 9:

    any path from a robot j standing on the VGVD to a cell x costs at least
    ``W2 |p_j - x| + (W1 - W2) h(x)``

where ``h(x)`` is the length of the shortest grid path from x to a VGVD cell: after the path
last leaves the VGVD at some cell v every edge costs W1, so with ``g`` the length of that
part (at least ``h(x)``, and at least ``|v - x|``) the cost is at least
``W2 |p_j - v| + W1 g >= W2 |p_j - x| + (W1 - W2) g``.

If that bound exceeds ``d*_me(x)`` for every cell x of the robot's cell computed *without* j
(a superset of its true cell), j cannot own or tie any of it, so leaving j out changes
nothing. :func:`relevant_sources` starts from the nearest candidates and adds any that fail
the test until none does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .dijkstra import (
    DijkstraResult,
    Gradient,
    LocalResult,
    modified_dijkstra,
    result_from_labels,
    source_ranks,
)
from .environment import Environment
from .fields import cell_from_fields, field_pool

if TYPE_CHECKING:
    from .crowd import Crowd

__all__ = [
    "ClaimBound",
    "OwnSearch",
    "claim_possible",
    "claim_reach",
    "own_search",
    "relevant_sources",
    "vgvd_distance",
]


def vgvd_distance(env: Environment) -> NDArray[np.float64]:
    """``h``: the length in metres of the shortest grid path from each cell to a VGVD cell,
    every edge at its W1 cost (cached; ``inf`` where no VGVD cell can be reached).

    It is at least the Euclidean distance to the nearest VGVD cell centre, and any path
    leaving the VGVD at ``v`` for ``x`` costs at least ``W1 h(x)`` after ``v``; so
    ``W2 |p_j - x| + (W1 - W2) h(x)`` is still a lower bound of the cost from ``j`` (module
    docstring), and a far tighter one behind walls, where the nearest VGVD cell as the
    crow flies is in the next room.
    """
    cache = env.__dict__.setdefault("_cache", {})
    h = cache.get("vgvd_distance")
    if h is None:
        R, C = env.shape
        V = R * C
        src = np.flatnonzero(env.vgvd.ravel()).astype(np.int64)
        dist = np.full(V, np.iinfo(np.int64).max, np.int64)
        if src.size:
            dist = K.whole_grid_search(
                R,
                C,
                env.edges.ravel(),
                np.zeros(V, np.bool_),  # no W2 edge: every edge at its W1 cost
                env.ticks,
                src,
                np.arange(src.size, dtype=np.int64),
            )[0]
        reach = dist != np.iinfo(np.int64).max
        h = np.where(reach, dist.astype(np.float64) * env.tick / env.w1, np.inf).reshape(R, C)
        h.setflags(write=False)
        cache["vgvd_distance"] = h
    return h


class _CellLike(Protocol):
    def cell_vertices(self) -> NDArray[np.int64]: ...
    def cell_distances(self) -> NDArray[np.float64]: ...


def _claim_bound(
    env: Environment, res: _CellLike
) -> tuple[NDArray[np.floating[Any]], NDArray[np.floating[Any]], NDArray[np.float64]]:
    """``(x, y, bound)`` over the robot's cell: a robot at ``p`` might claim cell ``q`` only
    if ``W2 |p - q| <= bound(q)``, ``d*_me(q) - (W1 - W2) h(q)`` with a relative guard."""
    R, C = env.shape
    return K.claim_bound(
        res.cell_vertices(), res.cell_distances(), vgvd_distance(env).ravel(), R, C,
        float(env.cell_size), float(env.w1 - env.w2), 1 + 1e-9, 1e-12,
    )  # fmt: skip


def _columns(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The x and y of ``pts`` (shape ``(n, 2)``), each contiguous: a kernel is compiled per
    memory layout, and a column of one point is contiguous where one of several is not (two
    compilations of one kernel, the second in the middle of a run)."""
    pts = np.asarray(pts, np.float64)
    return np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])


class ClaimBound:
    """The bound of the module docstring over one robot's cell, kept: which robots standing
    on the VGVD might claim part of it, and how far from the robot they can be."""

    def __init__(self, env: Environment, res: _CellLike) -> None:
        self.w2 = float(env.w2)
        self.x, self.y, self.bound = _claim_bound(env, res)

    def may_claim(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        """For each point of ``pts`` (metres, shape ``(n, 2)``), whether a robot standing
        on the VGVD there might claim part of the cell."""
        xs, ys = _columns(pts)
        return K.may_claim(self.x, self.y, self.bound, xs, ys, self.w2, False)

    def any_claim(self, pts: NDArray[np.float64]) -> bool:
        """Whether a robot on the VGVD at any of ``pts`` might claim part of the cell."""
        xs, ys = _columns(pts)
        got = K.may_claim(self.x, self.y, self.bound, xs, ys, self.w2, True)
        return bool(got.any())

    def reach(self, centre: NDArray[np.float64]) -> float:
        """Metres from ``centre`` (the robot's cell centre) beyond which no robot can claim
        any of the cell, from the cell's farthest side."""
        if self.x.size == 0:
            return 0.0
        return float(
            K.claim_reach(self.x, self.y, self.bound, float(centre[0]), float(centre[1]), self.w2)
        )


def claim_possible(
    env: Environment, res: DijkstraResult, candidates: Sequence[tuple[int, int]]
) -> NDArray[np.bool_]:
    """For each candidate cell, whether a robot there might claim part of ``res``'s cell."""
    if not candidates:
        return np.zeros(0, dtype=bool)
    return ClaimBound(env, res).may_claim(env.centres(candidates))


def claim_reach(env: Environment, res: _CellLike, centre: NDArray[np.float64]) -> float:
    """Metres from ``centre`` (the robot's cell centre) beyond which no robot can claim any
    of the robot's cell: :func:`claim_possible`'s bound, from the cell's farthest side."""
    return ClaimBound(env, res).reach(centre)


#: how many of the nearest known robots a robot's own search starts with
FIRST_SOURCES = 8


def relevant_sources(
    env: Environment,
    me_cell: tuple[int, int],
    me_id: int,
    others: Sequence[tuple[int, tuple[int, int]]],
    *,
    first: int = FIRST_SOURCES,
    gradient: Gradient = "line17",
) -> tuple[DijkstraResult, list[int]]:
    """The robot's early-stopped modified Dijkstra with only the neighbours that matter.

    Parameters
    ----------
    others
        ``(id, cell)`` of the known robots standing on the VGVD.
    first
        How many of the nearest candidates to start with.

    Returns
    -------
    (result, ids)
        The result (source 0 is the robot) and the ids used as sources, in order.
    """
    ids = np.fromiter((i for i, _ in others), np.int64, len(others))
    cells = np.array([c for _, c in others], dtype=np.int64).reshape(len(others), 2)
    if ids.size == 0:
        return _search(env, me_cell, [me_id], cells, gradient), [me_id]
    pts = env.centres(cells)
    near = _nearest_first(pts, env.centre(me_cell))
    return _add_claimants(
        env, me_cell, me_id, ids, cells, pts, near[:first], near[first:], gradient
    )


def _nearest_first(pts: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices of the points ``pts`` by distance from ``p``, ties in their given order (the
    one order both filters pick their first candidates in)."""
    return np.argsort(np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]), kind="stable")


def _add_claimants(
    env: Environment,
    me_cell: tuple[int, int],
    me_id: int,
    ids: NDArray[np.int64],
    cells: NDArray[np.int64],
    pts: NDArray[np.float64],
    chosen: NDArray[np.int64],
    rest: NDArray[np.int64],
    gradient: Gradient,
    res: DijkstraResult | None = None,
) -> tuple[DijkstraResult, list[int]]:
    """The search from ``me`` and the candidates ``chosen`` (indices into ``ids``), adding
    those of ``rest`` (in that order) that might claim part of the cell until none does;
    ``res``: the search from ``me`` and ``chosen`` alone, if already done."""
    while True:
        used = [me_id, *ids[chosen].tolist()]
        if res is None:
            res = _search(env, me_cell, used, cells[chosen], gradient)
        if rest.size == 0:
            return res, used
        need = ClaimBound(env, res).may_claim(pts[rest])
        if not need.any():
            return res, used
        chosen = np.concatenate([chosen, rest[need]])
        rest = rest[~need]
        res = None


def _search(
    env: Environment,
    me_cell: tuple[int, int],
    used: list[int],
    cells: NDArray[np.int64],
    gradient: Gradient,
) -> DijkstraResult:
    """The early-stopped search from ``me_cell`` (id ``used[0]``) and ``cells`` (ids
    ``used[1:]``); from kept single-source fields where the map allows (:mod:`dsd.fields`:
    the same cell, labels, gradient and next cell, bit for bit; its labels are those of
    the robot's cell only)."""
    srcs = [me_cell, *((int(r), int(c)) for r, c in cells.tolist())]
    pool = field_pool(env)
    if pool is not None:
        src = np.array([env.flat(c) for c in srcs], dtype=np.int64)
        ranks = source_ranks(env, srcs, used)
        got = cell_from_fields(pool, src, ranks, 0)
        if got is not None:
            verts, dist, first, border = got
            owner = np.zeros(verts.size, np.int32)
            labels = LocalResult(verts, dist, owner, first, -1, -1, math.nan, border)
            return result_from_labels(env, labels, src[:1], 0, me_cell, gradient, False)
    res = modified_dijkstra(env, srcs, 0, ids=used, early_stop=True, gradient=gradient)
    if pool is not None:
        pool.searched(res.settled_count)
    return res


class OwnSearch(NamedTuple):
    """What :func:`own_search` found: the search, the metres from the robot's cell centre
    to the farthest source it used (0 with none: those sources shaped the cell), and the
    ids of the robots whose cells border the robot's.

    ``bordering`` is what the cell depends on, beside robots that might claim part of it:
    a source that labels no vertex next to the cell could be left out and the cell would
    stay the same (vertex by vertex, with its d* and first vertices). Were it left out,
    the robot's wavefront would gain ground only through a vertex next to the cell, and
    each of those keeps the label of a bordering robot, whose own shortest paths there run
    through vertices it owns, which keep its labels. So while the robot and every
    bordering robot keep their cells, and no other robot on the VGVD stands where it
    might claim part of the cell (:class:`ClaimBound`), the cell is the same.
    """

    result: DijkstraResult
    shaped: float
    bordering: frozenset[int]


def own_search(
    env: Environment,
    crowd: Crowd,
    robot: int,
    cell: tuple[int, int],
    gradient: Gradient = "line17",
) -> OwnSearch:
    """:func:`relevant_sources` for robot ``robot`` standing at ``cell``, among the crowd's
    other robots on the VGVD (see :class:`OwnSearch`)."""
    res, used = _local_relevant(env, crowd, robot, cell, gradient)
    bordering = frozenset(used[s] for s in res.bordering() or () if s > 0)
    if len(used) == 1:
        return OwnSearch(res, 0.0, bordering)
    pts = crowd.centres[[crowd.index[i] for i in used[1:]]]
    return OwnSearch(res, float(np.hypot(*(pts - env.centre(cell)).T).max()), bordering)


def _local_relevant(
    env: Environment, crowd: Crowd, robot: int, cell: tuple[int, int], gradient: Gradient
) -> tuple[DijkstraResult, list[int]]:
    """:func:`relevant_sources` over the crowd's robots on the VGVD but ``robot``, looking only at
    those near the cell: the same sources in the same order, so the same result.

    The :data:`FIRST_SOURCES` nearest are found by widening a place query until it holds
    that many (its robots, in crowd order, sorted stably by distance, begin as the sorted
    list of all of them does). Every robot that the filter could add afterwards is within
    :func:`claim_reach` of the first search's cell: adding sources only shrinks the robot's
    cell and leaves its d* as it was, so that reach only shrinks too."""
    centre = env.centre(cell)
    total = crowd.count_on_vgvd - (1 if _on_vgvd_in(crowd, robot) else 0)
    if total == 0:
        return _search(env, cell, [robot], crowd.rc[:0], gradient), [robot]
    radius = 8.0 * env.cell_size
    while True:
        idx = crowd.near(centre, radius, exclude=(robot,), on_vgvd=True)
        if idx.size >= min(FIRST_SOURCES, total):
            break
        radius *= 2.0
    chosen = idx[_nearest_first(crowd.centres[idx], centre)[:FIRST_SOURCES]]
    used = [robot, *crowd.ids[chosen].tolist()]
    res = _search(env, cell, used, crowd.rc[chosen], gradient)
    if total == chosen.size:
        return res, used
    wide = claim_reach(env, res, centre)
    idx = crowd.near(centre, wide * (1 + 1e-6) + 1e-6, exclude=(robot,), on_vgvd=True)
    cand = idx[_nearest_first(crowd.centres[idx], centre)]
    cand = cand[~np.isin(cand, chosen)]
    if cand.size == 0:
        return res, used
    local = np.concatenate([chosen, cand])
    return _add_claimants(
        env,
        cell,
        robot,
        crowd.ids[local],
        crowd.rc[local],
        crowd.centres[local],
        np.arange(chosen.size),
        np.arange(chosen.size, local.size),
        gradient,
        res,
    )


def _on_vgvd_in(crowd: Crowd, robot: int) -> bool:
    k = crowd.index.get(int(robot))
    return k is not None and bool(crowd.on_vgvd[k])
