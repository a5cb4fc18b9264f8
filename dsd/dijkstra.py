"""The modified Dijkstra of Algorithm 2, and the one search engine behind it.

:func:`modified_dijkstra` runs one multi-source wavefront from a robot and the neighbours it
knows, and returns the owner of every cell (the GGVD*), its distance d*, the first vertex of
its shortest path, the robot's gradient ``I_i`` (line 17) and its next cell (line 25).

Two implementations give identical owners, distances and first vertices:

* ``method="fast"`` — the compiled kernel of :mod:`dsd._kernels`; with ``early_stop=True``
  it stops as soon as no heap entry belongs to the robot, so its cost scales with the
  robot's cell, not with the map;
* ``method="plain"`` — a line-by-line transcription of Algorithm 2 in Python, kept as the
  reference for tests.

Deviations from the paper's pseudo-code, both deliberate:

* Line 9 seeds ``eta(q) = q`` for the neighbours of *every* source and line 24 copies
  ``eta`` only when it is set, which gives a wrong first vertex when two sources are
  adjacent (the neighbour source's ``eta`` is itself). Here the first vertex of ``w`` reached
  from ``q`` is ``w`` if ``q`` is a source and ``eta(q)`` otherwise — the intent of lines 9-24.
* Ties (equal d*) are broken canonically: the source of smaller rank wins (rank = order by
  cell, then robot id), then the smaller first vertex, then the smaller predecessor. Edge
  costs are integers (see :class:`~dsd.environment.Environment`), so ties are exact and two
  robots that know the same sources compute the same cells.
"""

from __future__ import annotations

import heapq
import math
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .environment import Environment
from .errors import GraphError

__all__ = [
    "GRADIENTS",
    "DijkstraResult",
    "Gradient",
    "LocalResult",
    "SearchResult",
    "cell_sums",
    "labels_within",
    "local_search",
    "modified_dijkstra",
    "result_from_labels",
    "search",
    "source_ranks",
    "target_labels",
]

_INF = np.iinfo(np.int64).max

Gradient = Literal["line17", "eq12"]
#: The two forms of the robot's gradient the paper gives. Line 17 of Algorithm 2 adds
#: ``phi(q) d*(q) (P(s) - P(p))``: each cell pulls along its first edge by that edge's length.
#: Eq. 12 differentiates H* (eq. 11): the pull is the first edge's direction times its weight,
#: W2 when both ends are on the VGVD and W1 otherwise. They disagree wherever a first edge
#: leaves the VGVD (a factor W1/W2) or is diagonal (a factor sqrt 2).
GRADIENTS: dict[str, int] = {"line17": K.GRAD_LINE17, "eq12": K.GRAD_EQ12}


def cell_sums(
    env: Environment,
    verts: NDArray[np.int64],
    owner: NDArray[Any],
    first: NDArray[np.int64],
    dist: NDArray[np.int64],
    src: NDArray[np.int64],
    gradient: Gradient = "line17",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each source's share of H* (not yet times the cell area) and its gradient, from the
    labels of settled vertices ``verts`` (increasing flat order): :func:`_kernels.accumulate`."""
    form = GRADIENTS.get(gradient)
    if form is None:
        raise GraphError(f"`gradient` must be one of {', '.join(GRADIENTS)}, got {gradient!r}")
    return K.accumulate(
        env.shape[1], verts, owner, first, dist, env.density.ravel(), src, env.tick,
        env.cell_size, len(src), env.vgvd.ravel(), float(env.w1), float(env.w2), form,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class SearchResult:
    """Raw output of the search core, flat arrays over ``rows * cols`` vertices.

    ``dist`` is in integer ticks (``INT64_MAX`` where not settled); ``order[:n_settled]``
    lists the settled vertices in settling order.
    """

    dist: NDArray[np.int64]
    owner: NDArray[np.int32]
    first: NDArray[np.int64]
    pred: NDArray[np.int64]
    order: NDArray[np.int64]
    n_settled: int
    hit: int
    done: NDArray[np.bool_]

    @property
    def settled(self) -> NDArray[np.int64]:
        """Settled vertices in settling order."""
        return self.order[: self.n_settled]


def source_ranks(
    env: Environment, cells: Sequence[tuple[int, int]], ids: Sequence[int] | None
) -> NDArray[np.int64]:
    """Tie-break ranks: sources ordered by (flat cell, id)."""
    n = len(cells)
    idv = list(range(n)) if ids is None else [int(i) for i in ids]
    if len(idv) != n:
        raise GraphError(f"got {len(idv)} ids for {n} sources")
    if len(set(idv)) != n:
        raise GraphError(f"source ids must be distinct, got {idv}")
    keys = sorted(range(n), key=lambda i: (env.flat(cells[i]), idv[i]))
    rank = np.empty(n, dtype=np.int64)
    rank[keys] = np.arange(n)
    return rank


def _vertices(mask: NDArray[np.bool_] | None) -> NDArray[np.int64]:
    if mask is None:
        return _NONE
    return np.flatnonzero(np.asarray(mask, dtype=bool).ravel()).astype(np.int64)


_NONE = np.zeros(0, np.int64)


def search(
    env: Environment,
    sources: Sequence[tuple[int, int]],
    *,
    ranks: NDArray[np.int64] | None = None,
    me: int = -1,
    mode: int = K.MODE_FULL,
    target: NDArray[np.bool_] | None = None,
    blocked: NDArray[np.bool_] | None = None,
) -> SearchResult:
    """Run the search core on ``env`` (see :mod:`dsd._kernels` for the modes), with arrays
    over the whole grid; :func:`local_search` costs only what the search reaches.

    ``blocked`` cells are never entered (sources are entered even when blocked)."""
    R, C = env.shape
    src = np.array([env.flat(c) for c in sources], dtype=np.int64)
    rk = np.arange(len(src), dtype=np.int64) if ranks is None else ranks
    dist, owner, first, pred, order, done, n_settled, hit = K.whole_grid_search(
        R,
        C,
        env.edges.ravel(),
        env.vgvd.ravel(),
        env.ticks,
        src,
        rk,
        me=int(me),
        mode=int(mode),
        targets=_vertices(target),
        blocked=_NONE if blocked is None else np.setdiff1d(_vertices(blocked), src),
    )
    return SearchResult(dist, owner, first, pred, order, int(n_settled), int(hit), done)


@dataclass(frozen=True, eq=False)
class LocalResult:
    """What :func:`local_search` settled, as arrays over the settled vertices only.

    ``verts`` are the settled vertices in increasing flat index and ``dist`` (ticks),
    ``owner``, ``first`` their labels; ``hit`` and ``hit_first`` the target reached in
    ``MODE_FIRST_TARGET`` and its first vertex (-1 if none); ``reach``, in that mode only (NaN
    otherwise), the largest distance in metres from the first source's cell centre to a
    vertex the search wrote (which bounds every vertex whose target or blocked status could
    have changed the result); ``bordering``, in ``MODE_OWN_CELL`` only, which sources label
    a vertex next to the robot's cell (:func:`dsd._kernels.bordering_owners`).
    """

    verts: NDArray[np.int64]
    dist: NDArray[np.int64]
    owner: NDArray[np.int32]
    first: NDArray[np.int64]
    hit: int
    hit_first: int
    reach: float
    bordering: NDArray[np.bool_] | None = None


class _Scratch:
    """One thread's reusable per-vertex arrays for one environment, kept in their reset
    state between searches (each search resets what it wrote)."""

    def __init__(self, V: int) -> None:
        self.dist = np.full(V, _INF, np.int64)
        self.owner = np.full(V, -1, np.int32)
        self.first = np.full(V, -1, np.int64)
        self.pred = np.full(V, -1, np.int64)
        self.order = np.empty(V, np.int64)
        self.done = np.zeros(V, np.bool_)
        self.touched = np.empty(V, np.int64)
        self.mark = np.zeros(V, np.uint8)


_LOCAL = threading.local()


def _scratch(env: Environment) -> _Scratch:
    per_env = getattr(_LOCAL, "per_env", None)
    if per_env is None:
        per_env = _LOCAL.per_env = weakref.WeakKeyDictionary()
    sc = per_env.get(env)
    if sc is None:
        R, C = env.shape
        sc = per_env[env] = _Scratch(R * C)
    return sc


def _run(
    env: Environment,
    sc: _Scratch,
    src: NDArray[np.int64],
    ranks: NDArray[np.int64] | None,
    me: int,
    mode: int,
    targets: NDArray[np.int64],
    excluded: NDArray[np.int64],
    vgvd_targets: bool,
    blocked: NDArray[np.int64],
    bound: int = K.INF,
) -> tuple[int, int, int]:
    """One search on ``sc`` (the caller resets it): ``(n_settled, hit, n_touched)``."""
    R, C = env.shape
    rk = np.arange(len(src), dtype=np.int64) if ranks is None else ranks
    if blocked.size:
        blocked = blocked[~np.isin(blocked, src)]
    n_settled, hit, n_touched = K.dijkstra_grid(
        R,
        C,
        env.edges.ravel(),
        env.vgvd.ravel(),
        env.ticks,
        src,
        rk,
        int(me),
        int(mode),
        targets,
        excluded,
        vgvd_targets,
        blocked,
        int(bound),
        sc.mark,
        sc.dist,
        sc.owner,
        sc.first,
        sc.pred,
        sc.order,
        sc.done,
        sc.touched,
    )
    return int(n_settled), int(hit), int(n_touched)


Labels = tuple[NDArray[np.int64], NDArray[np.int32]]


def target_labels(
    env: Environment,
    src: NDArray[np.int64],
    targets: NDArray[np.int64],
    *,
    ranks: NDArray[np.int64] | None = None,
    within: int | None = None,
) -> Labels:
    """The labels of ``targets`` (flat vertices) from the sources ``src``: each one's
    distance in ticks (``INT64_MAX`` where no source reaches it) and owner (an index into
    ``src``; -1 there). The search is :func:`local_search`'s ``MODE_SETTLE_TARGETS`` and so
    are the labels; only the targets' are read, not every vertex settled on the way. Where
    the map allows, they come from kept single-source fields instead (:mod:`dsd.fields`):
    the same labels.

    ``within``: a distance (ticks) the caller expects every target within; the search then
    leaves out what lies on no path that short (:func:`dsd._kernels.dijkstra_grid`'s
    ``bound``). The labels are the same: should a target come out beyond it, or unsettled,
    the search is made again without it."""
    got = _field_labels(env, src, targets, ranks)
    if got is None:
        got = _searched_labels(env, src, targets, ranks, within)
    if got is None:  # a target beyond `within`: again, without it
        got = _searched_labels(env, src, targets, ranks, None)
    assert got is not None
    return got


def labels_within(
    env: Environment,
    src: NDArray[np.int64],
    targets: NDArray[np.int64],
    within: int,
    *,
    ranks: NDArray[np.int64] | None = None,
) -> Labels | None:
    """:func:`target_labels` with ``within``, or None where a target lies beyond it (the
    caller has a better next step than the search without it)."""
    got = _field_labels(env, src, targets, ranks)
    return got if got is not None else _searched_labels(env, src, targets, ranks, within)


def _field_labels(
    env: Environment,
    src: NDArray[np.int64],
    targets: NDArray[np.int64],
    ranks: NDArray[np.int64] | None,
) -> Labels | None:
    """:func:`target_labels` from kept fields, or None where the pool does not give them."""
    from .fields import field_pool  # it searches with this module

    pool = field_pool(env)
    slots = None if pool is None else pool.slots(src)
    if pool is None or slots is None:
        return None
    rk = np.arange(len(src), dtype=np.int64) if ranks is None else ranks
    labels: Labels = K.field_labels(pool.index, pool.dist, slots, rk, targets)
    return labels


def _searched_labels(
    env: Environment,
    src: NDArray[np.int64],
    targets: NDArray[np.int64],
    ranks: NDArray[np.int64] | None,
    within: int | None,
) -> Labels | None:
    """:func:`target_labels` by the search, or None where a target lies beyond ``within``."""
    from .fields import field_pool

    bound = K.INF if within is None else int(within)
    sc = _scratch(env)
    n_settled, _, n_touched = _run(
        env, sc, src, ranks, -1, K.MODE_SETTLE_TARGETS, targets, _NONE, False, _NONE, bound
    )
    pool = field_pool(env)
    if pool is not None:
        pool.searched(n_settled)
    try:
        dist, owner, ok = K.target_results(targets, sc.done, sc.dist, sc.owner, bound)
        if bound != K.INF and not ok:
            return None
        return dist, owner
    finally:
        K.reset(sc.touched, n_touched, sc.dist, sc.owner, sc.first, sc.pred, sc.done)


def local_search(
    env: Environment,
    src: NDArray[np.int64],
    *,
    ranks: NDArray[np.int64] | None = None,
    me: int = -1,
    mode: int = K.MODE_OWN_CELL,
    targets: NDArray[np.int64] = _NONE,
    excluded: NDArray[np.int64] = _NONE,
    vgvd_targets: bool = False,
    blocked: NDArray[np.int64] = _NONE,
) -> LocalResult:
    """The search core on flat source vertices ``src``, at a cost proportional to what it
    reaches: the per-vertex arrays are this thread's scratch for ``env``, reset after use.

    ``targets`` (flat vertices) and, with ``vgvd_targets``, every VGVD vertex not in
    ``excluded`` are the targets of the target modes; ``blocked`` vertices are never entered
    (sources are entered even when blocked).
    """
    sc = _scratch(env)
    n_settled, hit, n_touched = _run(
        env, sc, src, ranks, me, mode, targets, excluded, vgvd_targets, blocked
    )
    C = env.shape[1]
    try:
        verts, dist, owner, first = K.settled_labels(
            sc.order, n_settled, C, sc.done, sc.dist, sc.owner, sc.first
        )
        reach = math.nan
        if mode == K.MODE_FIRST_TARGET and n_touched:
            touched = sc.touched[:n_touched]
            r0, c0 = divmod(int(src[0]), C)
            dr, dc = touched // C - r0, touched % C - c0
            reach = math.sqrt(int((dr * dr + dc * dc).max())) * env.cell_size
        elif mode == K.MODE_FIRST_TARGET:
            reach = 0.0
        bordering = None
        if mode == K.MODE_OWN_CELL and me >= 0:
            bordering = K.bordering_owners(
                sc.order, n_settled, C, env.edges.ravel(), sc.owner, int(me), len(src)
            )
        return LocalResult(
            verts,
            dist,
            owner,
            first,
            int(hit),
            int(sc.first[hit]) if hit >= 0 else -1,
            reach,
            bordering,
        )
    finally:
        K.reset(sc.touched, n_touched, sc.dist, sc.owner, sc.first, sc.pred, sc.done)


class DijkstraResult:
    """Output of :func:`modified_dijkstra` for robot ``me``.

    The per-cell arrays are built on first access, so a robot that only needs its gradient
    and next cell pays nothing for them.

    Attributes
    ----------
    owner : ndarray of int, shape (rows, cols)
        Index into ``sources`` of each cell's owner; -1 where unreachable (or, with
        ``early_stop``, not settled before the stop — see ``settled``).
    distance : ndarray of float, shape (rows, cols)
        d* (cost units: W times metres); ``inf`` where unreachable / not settled.
    first_vertex : ndarray of int, shape (rows, cols, 2)
        ``(row, col)`` of the first vertex after the owner on each cell's shortest path;
        -1 at sources and unsettled cells.
    gradient : ndarray of float, shape (2,)
        ``I_me`` of line 17, an ``(x, y)`` vector.
    next_cell : tuple of int or None
        Line 25's choice before any dead-band, or None if the robot has no VGVD neighbour.
    settled : ndarray of bool, shape (rows, cols)
        Cells whose labels are final. Without ``early_stop`` all reachable cells.
    complete : bool
        False when the search stopped early.
    cell_cost : float
        ``sum phi d*^2 w_bar`` over the robot's own cell.
    """

    def __init__(
        self,
        env: Environment,
        labels: LocalResult,
        gradient: NDArray[np.float64],
        next_cell: tuple[int, int] | None,
        cell_cost: float,
        complete: bool,
        me: int,
    ) -> None:
        self._env = env
        self._labels = labels
        self.gradient = gradient
        self.next_cell = next_cell
        self.cell_cost = cell_cost
        self.complete = complete
        self.me = me

    def _full(self, values: NDArray[Any], fill: object, dtype: type) -> NDArray[Any]:
        R, C = self._env.shape
        out: NDArray[Any] = np.full(R * C, fill, dtype=dtype)
        out[self._labels.verts] = values
        return out.reshape(R, C)

    @cached_property
    def settled(self) -> NDArray[np.bool_]:
        return self._full(np.ones(self._labels.verts.size, bool), False, np.bool_)

    @cached_property
    def owner(self) -> NDArray[np.int64]:
        return self._full(self._labels.owner, -1, np.int64)

    @cached_property
    def distance(self) -> NDArray[np.float64]:
        d = self._labels.dist.astype(np.float64) * self._env.tick
        return self._full(d, np.inf, np.float64)

    @cached_property
    def first_vertex(self) -> NDArray[np.int64]:
        C = self._env.shape[1]
        fv = self._full(self._labels.first, -1, np.int64).ravel()
        rc = np.stack([np.where(fv >= 0, fv // C, -1), np.where(fv >= 0, fv % C, -1)], axis=-1)
        return rc.reshape(*self._env.shape, 2)

    @cached_property
    def _own(self) -> NDArray[np.bool_]:
        return self._labels.owner == self.me

    def cell_mask(self) -> NDArray[np.bool_]:
        """The robot's own cell GGVD*_me as a boolean image."""
        R, C = self._env.shape
        out = np.zeros(R * C, bool)
        out[self.cell_vertices()] = True
        return out.reshape(R, C)

    def cell_vertices(self) -> NDArray[np.int64]:
        """Flat indices of the robot's own cell, in increasing order."""
        return self._labels.verts[self._own]

    @property
    def settled_count(self) -> int:
        """How many vertices the search settled."""
        return int(self._labels.verts.size)

    def bordering(self) -> list[int] | None:
        """The sources (indices) that label a vertex next to the robot's cell, if the search
        stopped early (else None): with only them and the robot as sources the cell would be
        the same (:func:`dsd.neighbours.own_search`)."""
        b = self._labels.bordering
        return None if b is None else np.flatnonzero(b).tolist()

    def cell_distances(self) -> NDArray[np.float64]:
        """d* of the robot's own cell's vertices (aligned with :meth:`cell_vertices`)."""
        return self._labels.dist[self._own].astype(np.float64) * self._env.tick

    def cell_farthest(self) -> int | None:
        """The largest d* of the robot's own cell, in ticks (None for an empty cell)."""
        d = self._labels.dist[self._own]
        return int(d.max()) if d.size else None


def _check_sources(env: Environment, sources: Sequence[object], me: int) -> list[tuple[int, int]]:
    if len(sources) == 0:
        raise GraphError("`sources` is empty")
    cells = [env.check_cell(s, f"sources[{i}]") for i, s in enumerate(sources)]
    for i, c in enumerate(cells):
        if not env.free[c]:
            raise GraphError(f"sources[{i}] = {c} is not a free cell")
    if not 0 <= int(me) < len(cells):
        raise GraphError(f"`me` must index `sources` (0..{len(cells) - 1}), got {me!r}")
    return cells


def line_25(
    env: Environment, me_cell: tuple[int, int], grad: NDArray[np.float64]
) -> tuple[int, int] | None:
    """The VGVD neighbour of ``me_cell`` best aligned with ``grad`` (first on ties)."""
    s = env.cell_size
    best: tuple[int, int] | None = None
    best_val = -np.inf
    for u in env.neighbours(me_cell):
        if not env.vgvd[u]:
            continue
        ux = (u[1] - me_cell[1]) * s
        uy = -(u[0] - me_cell[0]) * s
        val = (ux * grad[0] + uy * grad[1]) / float(np.hypot(ux, uy))
        if val > best_val:
            best_val = val
            best = u
    return best


def modified_dijkstra(
    env: Environment,
    sources: Sequence[tuple[int, int]],
    me: int,
    *,
    ids: Sequence[int] | None = None,
    method: Literal["fast", "plain"] = "fast",
    early_stop: bool = False,
    gradient: Gradient = "line17",
) -> DijkstraResult:
    """Algorithm 2 for robot ``sources[me]``.

    Parameters
    ----------
    env
        The environment.
    sources
        ``(row, col)`` cells: the robot and the neighbours it knows on the VGVD.
    me
        Index of the robot in ``sources``.
    ids
        Robot ids for tie-breaking (default: positions in ``sources``). Give them when
        several robots must agree on their common boundaries.
    method
        ``"fast"`` (compiled) or ``"plain"`` (the Python reference).
    early_stop
        Fast method only: stop once the robot's own cell is settled.
    gradient
        ``"line17"`` (Algorithm 2 as written) or ``"eq12"`` (the gradient of eq. 12); see
        :data:`GRADIENTS`.
    """
    if method not in ("fast", "plain"):
        raise GraphError(f"`method` must be 'fast' or 'plain', got {method!r}")
    cells = _check_sources(env, sources, me)
    ranks = source_ranks(env, cells, ids)
    src = np.array([env.flat(c) for c in cells], dtype=np.int64)
    if gradient not in GRADIENTS:
        raise GraphError(f"`gradient` must be one of {', '.join(GRADIENTS)}, got {gradient!r}")
    if method == "plain":
        if early_stop:
            raise GraphError("`early_stop` is only available with method='fast'")
        dist, owner, first, done, grad_i, cost = _plain(env, cells, ranks, int(me), gradient)
        verts = np.flatnonzero(done)
        labels = LocalResult(verts, dist[verts], owner[verts], first[verts], -1, -1, math.nan)
        step = _plain_line_25(env, cells[me], grad_i)
        return DijkstraResult(
            env, labels, np.array(grad_i, dtype=np.float64), step, cost, True, int(me)
        )
    mode = K.MODE_OWN_CELL if early_stop else K.MODE_FULL
    labels = local_search(env, src, ranks=ranks, me=int(me), mode=mode)
    return result_from_labels(env, labels, src, int(me), cells[me], gradient, not early_stop)


def result_from_labels(
    env: Environment,
    labels: LocalResult,
    src: NDArray[np.int64],
    me: int,
    me_cell: tuple[int, int],
    gradient: Gradient,
    complete: bool,
) -> DijkstraResult:
    """Robot ``me``'s :class:`DijkstraResult` from the labels of a search from ``src``: its
    gradient, line 25's next cell and its cell's cost, summed over the labels."""
    costs, grads = cell_sums(
        env, labels.verts, labels.owner, labels.first, labels.dist, src, gradient
    )
    grad = np.array(grads[me])
    return DijkstraResult(
        env,
        labels,
        grad,
        line_25(env, me_cell, grad),
        float(costs[me]) * env.cell_area,
        complete,
        me,
    )


def _plain(
    env: Environment,
    cells: list[tuple[int, int]],
    rank: NDArray[np.int64],
    me: int,
    gradient: Gradient,
) -> tuple[
    NDArray[np.int64],
    NDArray[np.int32],
    NDArray[np.int64],
    NDArray[np.bool_],
    tuple[float, float],
    float,
]:
    """Algorithm 2, lines 1-24, in plain Python (with the two documented deviations), the
    robot's gradient of lines 16-17 (or eq. 12) and its cell's share of H* summed as the
    cells settle; nothing of the compiled kernels. Returns ``(d*, o, eta, settled, I,
    cost)``."""
    R, C = env.shape
    V = R * C
    Ix, Iy = 0.0, 0.0  # line 4
    cost = 0.0
    p_me = env.flat(cells[me])
    px, py = env.centre(cells[me])
    phi = env.density.ravel().tolist()
    d = [_INF] * V  # line 1
    o = [-1] * V  # line 2
    eta = [-1] * V  # line 3
    pred = [-1] * V
    ticks = [int(t) for t in env.ticks]
    vg = env.vgvd.ravel().tolist()
    nbrs = [
        [env.flat(u) for u in env.neighbours(env.unflat(v))] if env.free.ravel()[v] else []
        for v in range(V)
    ]
    for i, c in enumerate(cells):  # lines 5-7
        v = env.flat(c)
        if d[v] == 0 and rank[o[v]] <= rank[i]:
            continue
        d[v] = 0
        o[v] = i
    heap = [(0, env.flat(c)) for i, c in enumerate(cells) if o[env.flat(c)] == i]  # line 10
    heapq.heapify(heap)
    done = [False] * V
    order: list[int] = []
    while heap:  # line 11
        dq, q = heapq.heappop(heap)  # lines 12-13
        if done[q] or dq != d[q]:
            continue
        done[q] = True
        order.append(q)
        k = o[q]  # line 14
        s = eta[q]  # line 15
        if k == me:
            d_m = dq * env.tick
            cost += phi[q] * d_m * d_m * env.cell_area
        if s >= 0 and k == me:  # line 16
            sx, sy = env.centre(env.unflat(s))
            if gradient == "line17":  # line 17: I += phi(q) d*(q) (P(s) - P(p_i))
                Ix += phi[q] * (dq * env.tick) * (sx - px)
                Iy += phi[q] * (dq * env.tick) * (sy - py)
            else:  # eq. 12: the first edge's direction, weighted W2 on the VGVD, else W1
                w = env.w2 if (vg[p_me] and vg[s]) else env.w1
                norm = math.hypot(sx - px, sy - py)
                Ix += phi[q] * (dq * env.tick) * w * (sx - px) / norm
                Iy += phi[q] * (dq * env.tick) * w * (sy - py) / norm
        for w in nbrs[q]:  # line 18
            if done[w]:
                continue
            diag = (w - q) not in (1, -1, C, -C)
            d2 = dq + ticks[int(diag) + 2 * int(vg[q] and vg[w])]  # line 19
            f_new = w if dq == 0 else s
            key_new = (d2, int(rank[k]), f_new, q)
            key_old = (d[w], int(rank[o[w]]) if o[w] >= 0 else -1, eta[w], pred[w])
            if key_new < key_old or d[w] == _INF:  # line 20, with canonical ties
                d[w] = d2  # line 21
                o[w] = k  # line 22
                eta[w] = f_new  # lines 23-24
                pred[w] = q
                heapq.heappush(heap, (d2, w))
    done_mask = np.zeros(V, dtype=bool)
    done_mask[np.array(order, dtype=np.int64)] = True
    return (
        np.array(d, dtype=np.int64),
        np.array(o, dtype=np.int32),
        np.array(eta, dtype=np.int64),
        done_mask,
        (Ix, Iy),
        cost,
    )


def _plain_line_25(
    env: Environment, p: tuple[int, int], grad_i: tuple[float, float]
) -> tuple[int, int] | None:
    """Line 25 in plain Python: the VGVD neighbour of ``p`` whose unit direction has the
    largest dot product with ``grad_i`` (I_i; the first of equal ones, in neighbour order)."""
    px, py = env.centre(p)
    best, best_val = None, -math.inf
    for u in env.neighbours(p):  # N_G(p_i) ...
        if not env.vgvd[u]:  # ... intersected with the VGVD
            continue
        ux, uy = env.centre(u)
        n = math.hypot(ux - px, uy - py)
        val = ((ux - px) * grad_i[0] + (uy - py) * grad_i[1]) / n
        if val > best_val:
            best, best_val = u, val
    return best
