"""Single-source distance fields, kept: the robot's cell without a multi-source search.

Under the canonical tie rule of :mod:`dsd._kernels` a multi-source search gives vertex ``v``
to the source ``s`` of smallest ``(d_s(v), rank_s)``, ``d_s`` the distance from ``s`` alone.
So robot ``i``'s cell is a pointwise function of single-source distances,

    v in cell_i  iff  (d_i(v), rank_i) < (d_j(v), rank_j) for every other source j,

and so are its labels: d* is ``d_i``, and the first vertex is the one of ``i``'s own search,
because every shortest path from ``i`` to a vertex of its cell stays in the cell (were a
vertex ``w`` of one such path in another's cell, that robot would reach the end of the path
no later than ``i`` and rank first there too). The cell is also connected through those
paths, so a flood from ``i`` over the vertices ``i`` wins finds all of it.

A single-source field depends on nothing but the map and the source's cell, and robots
stand on, and step to, the same few VGVD cells again and again: the office under the
virtual clock asks for about 8 000 own cells and re-partition prices, from some 360
distinct cells. :class:`FieldPool` keeps the fields of one map (distances and first vertices over
its free cells, least recently used out first), and :func:`cell_from_fields` floods a
cell from them. The answers are those of the search, bit for bit; they cost the flood
(the cell and its rim) instead of the search (every vertex nearer than the cell's farthest,
around every source: on the office five times the cell).

Maps of more than :data:`MAX_FREE` free cells keep the search: there a field would cost
megabytes and the pool would hold too few of them. So does a call that needs a field not
yet asked for often enough to pay (a field covers the map, a search only what it reaches),
or missing from a full pool while most lookups miss (many robots on a large map, moving).
"""

from __future__ import annotations

import math
import os
import threading
import weakref
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .environment import Environment
from .errors import DsdError

__all__ = ["MAX_FREE", "POOL_BYTES", "FieldPool", "cell_from_fields", "field_pool", "forget"]

#: free cells beyond which a map keeps the multi-source search (a field is 16 bytes a cell)
MAX_FREE = 60_000
#: bytes the fields of one map may take, per thread (the office's run of 8 189 decisions
#: under the virtual clock asks for 361 fields, 45 MiB); ``DSD_FIELDS_MIB`` sets it
POOL_BYTES = 64 * 2**20


def _budget() -> int:
    """:data:`POOL_BYTES`, or ``DSD_FIELDS_MIB`` MiB when that is set."""
    text = os.environ.get("DSD_FIELDS_MIB")
    if text is None:
        return POOL_BYTES
    if not text.strip().isdigit():
        raise DsdError(f"environment variable DSD_FIELDS_MIB: a whole number of MiB, got {text!r}")
    return int(text) * 2**20


#: the share of field lookups that miss beyond which a full pool stops computing fields:
#: there every new field pushes out one that may be asked for again. At 0.5, 100 agents
#: as tasks on the realtime scale benchmark's map (a pool of about 110 fields) computed
#: 2 547 fields of 5 ms in 20 s, half their decision time, and decided 0.92 times a
#: second each; at 0.1 the pool computes 111 and then serves, and they decide 1.45 times
MAX_MISS = 0.1
_WINDOW = 4096
#: how many searches' worth of requests a field must have had before it is computed: a
#: field asked for that often is likely to be asked for again (robots keep their cells).
#: At 1, the searches made while waiting cost what the field costs (ski rental: never more
#: than twice what knowing the future would have cost)
REUSE = 1.0
#: once the fields computed have saved this many times what they cost, a missing field is
#: computed at its first request (:meth:`FieldPool.slots`)
PAID = 1.0
#: fields computed before the pool judges whether its fields pay
_JUDGE = 16

_INF = np.iinfo(np.int64).max


class FieldPool:
    """The single-source fields of one map, by source vertex: ``dist[slot]`` (ticks,
    ``INT64_MAX`` where unreachable) and ``first[slot]`` (flat first vertex, -1 at the
    source and where unreachable) over the free cells, in the order of ``index``.

    Not thread-safe: :func:`field_pool` gives each thread its own. It refers to its map
    weakly: :func:`field_pool` keeps it in a dictionary keyed weakly by the map, which a
    strong reference back would keep alive, with the pool's fields, for good (64 MiB a run
    in a process that makes runs one after another)."""

    def __init__(self, env: Environment, budget: int | None = None) -> None:
        self._env = weakref.ref(env)
        free = np.flatnonzero(env.free.ravel())
        self.index = np.full(env.free.size, -1, np.int64)
        self.index[free] = np.arange(free.size)
        self.n = int(free.size)
        budget = _budget() if budget is None else budget
        self.capacity = max(16, budget // max(1, 16 * self.n))
        self.dist = np.empty((0, self.n), np.int64)
        self.first = np.empty((0, self.n), np.int64)
        self._slot: OrderedDict[int, int] = OrderedDict()  # source vertex -> slot, LRU first
        self._asked: OrderedDict[int, int] = OrderedDict()  # not kept: asked for how often
        #: vertices a search settles, on average (the searches fields would replace): no
        #: field is worth computing before some searches have shown what they cost
        self.search_cost = 0.0
        self.computed = 0
        self.served = 0  # calls answered from kept fields
        self.lookups = 0
        self.misses = 0
        self._density: NDArray[np.float64] | None = None

    @property
    def env(self) -> Environment:
        env = self._env()
        if env is None:  # the map is gone: so is every caller that could reach this pool
            raise ReferenceError("the FieldPool's environment no longer exists")
        return env

    def slots(self, src: NDArray[np.int64]) -> NDArray[np.int64] | None:
        """The slots holding the fields of the source vertices ``src`` (free cells), or
        None: the caller searches instead.

        A field covers the map, a search what it reaches (:meth:`searched` keeps the
        average), so a field is computed only for a source asked for as often, recently, as
        it takes to save that many searches, and at least twice (the first time, the call
        gets None). Once the fields computed have saved :data:`PAID` times what they cost
        (``served`` calls' searches against ``computed`` fields), a missing field is
        computed the first time it is asked for: on this map, fields are used again. Nor
        when they are more than the pool holds, or when the pool is full and its fields are
        not being used again (:data:`MAX_MISS`)."""
        vs = src.tolist()
        got = self.kept(vs)
        if got is not None:  # the common case: every field kept
            self._count(len(set(vs)), 0)
            return got
        held = self._slot
        want = set(vs)
        missing = [v for v in want if v not in held]
        self._count(len(want), len(missing))
        if len(want) > self.capacity:
            return None
        if len(held) + len(missing) > self.capacity and self.misses > MAX_MISS * self.lookups:
            return None
        # a field covers the map, a search what it reaches: a field is worth the searches
        # it saves once asked for this often, or at once where fields have paid so far
        if (
            self.computed >= _JUDGE
            and self.served * self.search_cost >= PAID * self.n * self.computed
        ):
            worth = 1
        else:
            worth = max(2, math.ceil(REUSE * self.n / max(1.0, self.search_cost)))
        short = False
        for v in missing:
            asked = self._asked.pop(v, 0) + 1
            if asked >= worth:
                self._compute(v, want)
            else:
                self._asked[v] = asked
                short = True
        while len(self._asked) > 4 * self.capacity:
            self._asked.popitem(last=False)
        if short:
            return None
        return self._take(vs)

    def keep(self, vs: list[int]) -> NDArray[np.int64]:
        """The slots of the fields of the vertices ``vs`` (free cells), each computed now if
        it is not kept (warming a pool, or testing what reads it)."""
        want = set(vs)
        if len(want) > self.capacity:
            raise DsdError(f"{len(want)} fields asked for, the pool holds {self.capacity}")
        for v in want:
            if v not in self._slot:
                self._compute(v, want)
        return self._take(vs)

    def has_room(self) -> bool:
        """Whether a new field would not push an old one out."""
        return len(self._slot) < self.capacity

    def kept(self, vs: list[int]) -> NDArray[np.int64] | None:
        """The slots of the fields of the vertices ``vs`` if every one is kept, else None;
        never computes one (for callers with an answer of their own to fall back on)."""
        held = self._slot
        if all(v in held for v in vs):
            return self._take(vs)
        return None

    @property
    def density(self) -> NDArray[np.float64]:
        """The map's density over the free cells, in the fields' order."""
        if self._density is None:
            self._density = self.env.density.ravel()[np.flatnonzero(self.env.free.ravel())]
        return self._density

    def _count(self, lookups: int, misses: int) -> None:
        self.lookups += lookups
        self.misses += misses
        if self.lookups > _WINDOW:  # a moving window: the recent lookups count
            self.lookups //= 2
            self.misses //= 2

    def _take(self, vs: list[int]) -> NDArray[np.int64]:
        """The slots of the kept fields ``vs``, now the most recently used."""
        self.served += 1
        held = self._slot
        for v in vs:
            held.move_to_end(v)
        return np.array([held[v] for v in vs], np.int64).reshape(len(vs))

    def searched(self, n_settled: float) -> None:
        """Count a search that a field could have replaced: ``n_settled`` vertices."""
        self.search_cost += 0.05 * (n_settled - self.search_cost)

    def _new_slot(self, keep: set[int]) -> int:
        used = len(self._slot)
        if used < self.dist.shape[0]:
            return used
        if used < self.capacity:
            rows = min(self.capacity, max(16, 2 * used))
            for name in ("dist", "first"):
                old = getattr(self, name)
                grown = np.empty((rows, self.n), np.int64)
                grown[:used] = old[:used]
                setattr(self, name, grown)
            return used
        for v in self._slot:  # least recently used first; never one this call needs
            if v not in keep:
                return self._slot.pop(v)
        raise AssertionError("a pool that holds fewer fields than one call needs")

    def _compute(self, v: int, keep: set[int]) -> None:
        """Compute and keep the field of ``v``, in a slot none of ``keep`` holds."""
        s = self._new_slot(keep)
        self._fill(s, v)
        self._slot[v] = s

    def _fill(self, slot: int, v: int) -> None:
        from .dijkstra import local_search  # dijkstra imports this module's users

        res = local_search(self.env, np.array([v], np.int64), mode=K.MODE_FULL)
        self.dist[slot].fill(_INF)
        self.first[slot].fill(-1)
        at = self.index[res.verts]
        self.dist[slot, at] = res.dist
        self.first[slot, at] = res.first
        self.computed += 1


_LOCAL = threading.local()
_ABSENT = object()


def field_pool(env: Environment) -> FieldPool | None:
    """This thread's :class:`FieldPool` for ``env``, or None if the map is too large (the
    answer is kept, so the map's free cells are counted once)."""
    per_env = getattr(_LOCAL, "per_env", None)
    if per_env is None:
        per_env = _LOCAL.per_env = weakref.WeakKeyDictionary()
    got = per_env.get(env, _ABSENT)  # one weak-key lookup, not two
    if got is not _ABSENT:
        return got
    pool = None if int(np.count_nonzero(env.free)) > MAX_FREE else FieldPool(env)
    per_env[env] = pool
    return pool


def forget() -> None:
    """Drop this thread's pools: the next call on any map starts cold, as a new run's
    decisions do (a replay that times decisions must not reuse the last one's fields)."""
    _LOCAL.per_env = None


def cell_from_fields(
    pool: FieldPool,
    src: NDArray[np.int64],
    ranks: NDArray[np.int64],
    me: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]] | None:
    """Source ``me``'s cell among the sources ``src`` (flat vertices, tie ranks ``ranks``):
    its vertices (increasing), their d* (ticks) and first vertices, as an early-stopped
    multi-source search labels them, and which sources own a vertex next to it. None if the
    pool does not give every source's field (:meth:`FieldPool.slots`): then search."""
    slots = pool.slots(src)
    if slots is None:
        return None
    env = pool.env
    from .dijkstra import _scratch

    mark = _scratch(env).mark  # all zero between searches; the flood leaves it so
    verts, border = K.flood_cell(
        env.shape[1], env.edges.ravel(), pool.index, pool.dist, slots, ranks, int(me),
        int(src[me]), mark,
    )  # fmt: skip
    at = pool.index[verts]
    return verts, pool.dist[slots[me], at], pool.first[slots[me], at], border
