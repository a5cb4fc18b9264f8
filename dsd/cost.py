"""The deployment functional H* (eq. 11) and the full tessellation GGVD*.

``H* = sum_i sum_{q in GGVD*_i} d*(q, p_i)^2 phi(q) w_bar`` with ``w_bar`` the cell area
in m^2 and d* in cost units (W times metres). Cells no robot can reach do not count.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .dijkstra import Gradient, SearchResult, cell_sums, search, source_ranks, target_labels
from .environment import Environment
from .errors import GraphError
from .fields import field_pool

__all__ = [
    "Tessellation",
    "cell_costs",
    "deployment_cost",
    "forget",
    "region_cost",
    "tessellate",
    "tessellation_cost",
]


@dataclass(frozen=True, eq=False)
class Tessellation:
    """GGVD* of a set of robots, from one multi-source search.

    Attributes
    ----------
    owner : ndarray of int32, shape (rows, cols)
        Index of each cell's robot, -1 where no robot can reach it.
    distance : ndarray of float, shape (rows, cols)
        d* to the owner, ``inf`` where unreachable.
    first : ndarray of int, shape (rows * cols,)
        Flat first vertex of each cell's shortest path (-1 at robots and unreachable cells).
    gradients : ndarray of float, shape (n, 2)
        Every robot's ``I_i`` (Algorithm 2, line 17), as ``(x, y)``.
    costs : ndarray of float, shape (n,)
        Each robot's share of H*.
    cost : float
        H*.
    """

    owner: NDArray[np.int32]
    distance: NDArray[np.float64]
    first: NDArray[np.int64]
    gradients: NDArray[np.float64]
    costs: NDArray[np.float64]
    cost: float


def _cells(env: Environment, cells: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    if len(cells) == 0:
        raise GraphError("no robot cells given")
    out = [env.check_cell(c, f"cells[{i}]") for i, c in enumerate(cells)]
    for i, c in enumerate(out):
        if not env.free[c]:
            raise GraphError(f"cells[{i}] = {c} is not a free cell")
    return out


def tessellate(
    env: Environment,
    cells: Sequence[tuple[int, int]],
    ids: Sequence[int] | None = None,
    gradient: Gradient = "line17",
) -> Tessellation:
    """Owners, distances, first vertices, every robot's gradient and H* in one search."""
    res, costs, grads = _sums(env, cells, ids, gradient)
    R, C = env.shape
    reach = res.owner >= 0
    return Tessellation(
        owner=res.owner.reshape(R, C),
        distance=np.where(reach, res.dist * env.tick, np.inf).reshape(R, C),
        first=res.first,
        gradients=grads,
        costs=costs,
        cost=float(costs.sum()),
    )


def _sums(
    env: Environment,
    cells: Sequence[tuple[int, int]],
    ids: Sequence[int] | None,
    gradient: Gradient,
) -> tuple[SearchResult, NDArray[np.float64], NDArray[np.float64]]:
    """The search of :func:`tessellate`, each robot's share of H* and its gradient."""
    cl = _cells(env, cells)
    res = search(env, cl, ranks=source_ranks(env, cl, ids))
    src = np.array([env.flat(c) for c in cl], dtype=np.int64)
    verts = np.flatnonzero(res.done)
    costs, grads = cell_sums(
        env, verts, res.owner[verts], res.first[verts], res.dist[verts], src, gradient
    )
    return res, costs * env.cell_area, grads


def tessellation_cost(
    env: Environment, cells: Sequence[tuple[int, int]], ids: Sequence[int] | None = None
) -> float:
    """:func:`tessellate`'s H* alone, bit for bit, without the arrays over the map (what
    the world samples while robots move)."""
    return float(_sums(env, cells, ids, "line17")[1].sum())


def deployment_cost(env: Environment, cells: Sequence[tuple[int, int]]) -> float:
    """H* (eq. 11) of robots standing at ``cells``."""
    return tessellation_cost(env, cells)


def cell_costs(env: Environment, source: tuple[int, int], region: NDArray[np.bool_]) -> float:
    """``sum_{q in region} phi(q) d*(q, source)^2 w_bar`` with d* from ``source`` alone.

    The search stops once every cell of ``region`` is settled; unreachable region cells
    make the cost infinite.
    """
    return region_cost(env, source, np.flatnonzero(np.asarray(region, dtype=bool).ravel()))


def region_cost(
    env: Environment,
    source: tuple[int, int],
    verts: NDArray[np.int64],
    *,
    within: int | None = None,
) -> float:
    """:func:`cell_costs` of the region of flat vertices ``verts`` (increasing order), at
    the cost of the search to them rather than of the map.

    ``within``: what the caller knows of d* from ``source`` to the region, in ticks: no
    region vertex farther (a robot's step from its cell: the cell's largest d* plus the
    step). The search then leaves out where no path that short runs
    (:func:`~dsd.dijkstra.target_labels`); the answer is the same with or without it.

    Remembered per map (the last ``_REGION_KEEP`` answers, by the source and a 128-bit
    BLAKE2b digest of the vertex list): the dead-band prices the same step of the same cell
    again and again while a robot's plan is re-made for other reasons (60 % of the calls on
    the office under the virtual clock). It is a pure function, so the answer is the same.
    """
    if verts.size == 0:
        return 0.0
    key = (
        int(source[0]),
        int(source[1]),
        verts.dtype.str,
        hashlib.blake2b(np.ascontiguousarray(verts).tobytes(), digest_size=16).digest(),
    )
    with _REGION_LOCK:
        memo = _REGION_MEMO.get(env)
        if memo is not None and key in memo:
            memo.move_to_end(key)
            return memo[key]
    value = _region_cost(env, source, verts, within)
    with _REGION_LOCK:
        memo = _REGION_MEMO.setdefault(env, OrderedDict())
        memo[key] = value
        if len(memo) > _REGION_KEEP:
            memo.popitem(last=False)
    return value


_REGION_KEEP = 4096
_REGION_LOCK = threading.Lock()
_REGION_MEMO: weakref.WeakKeyDictionary[Environment, OrderedDict[tuple[object, ...], float]] = (
    weakref.WeakKeyDictionary()
)


def forget() -> None:
    """Drop every map's remembered region costs: the next :func:`region_cost` computes, as
    in a new run (a replay that times decisions must not reuse the last one's answers)."""
    with _REGION_LOCK:
        _REGION_MEMO.clear()


def _region_cost(
    env: Environment, source: tuple[int, int], verts: NDArray[np.int64], within: int | None
) -> float:
    v = env.flat(source)
    pool = field_pool(env)
    slots = None
    if pool is not None:  # computed by the pool's own rule while it has room, else if kept
        slots = pool.slots(np.array([v], np.int64)) if pool.has_room() else pool.kept([v])
    if pool is not None and slots is not None:
        # the source's kept field (dsd.fields): the search's distances, without the search
        at = pool.index[verts]
        if bool((at < 0).any()):
            return float("inf")  # an obstacle in the region
        dist = pool.dist[int(slots[0]), at]
        if bool((dist == K.INF).any()):  # where the source does not reach
            return float("inf")
    else:
        dist, owner = target_labels(env, np.array([v], dtype=np.int64), verts, within=within)
        if not (owner >= 0).all():
            return float("inf")  # a region cell the search did not settle: unreachable
    dv = dist.astype(np.float64) * env.tick
    return float(np.dot(dv * dv, env.density.ravel()[verts]) * env.cell_area)
