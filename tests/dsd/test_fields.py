"""Kept single-source fields (:mod:`dsd.fields`) give what the multi-source search gives."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import pytest

from dsd import _kernels as K
from dsd import fields
from dsd.dijkstra import local_search, modified_dijkstra, source_ranks, target_labels
from dsd.neighbours import relevant_sources

from .helpers import random_env, random_sources

T = TypeVar("T")


def _eager(pool: fields.FieldPool) -> None:
    """As if searches covered most of the map: a field pays from its second request."""
    pool.search_cost = fields.REUSE * pool.n / 2


def _asked_twice(f: Callable[..., T | None], *args: object) -> T | None:
    """A field is computed the second time it is asked for: ask again if need be."""
    got = f(*args)
    return f(*args) if got is None else got


@pytest.mark.parametrize("w1", [10.0, 2.0, 1.0])  # small W1: many equal path lengths, ties
@pytest.mark.parametrize("seed", range(8))
def test_a_flooded_cell_is_the_searched_cell(seed: int, w1: float) -> None:
    """Every source's cell, d* and first vertices, and the sources bordering it, against the
    early-stopped search; some sources share a cell (the smaller rank takes it)."""
    env = random_env(seed, 28, 34, p_vgvd=0.35, w1=w1)
    cells = random_sources(env, seed, 9)
    cells += cells[:2]  # two cells hold two robots each
    ids = list(range(len(cells)))
    src = np.array([env.flat(c) for c in cells], np.int64)
    ranks = source_ranks(env, cells, ids)
    pool = fields.FieldPool(env)
    _eager(pool)  # a field is computed the second time it is asked for
    assert fields.cell_from_fields(pool, src, ranks, 0) is None  # asked once: search
    assert pool.computed == 0
    for me in range(len(cells)):
        got = fields.cell_from_fields(pool, src, ranks, me)  # asked again: kept
        assert got is not None
        verts, dist, first, border = got
        want = local_search(env, src, ranks=ranks, me=me, mode=K.MODE_OWN_CELL)
        own = want.owner == me
        assert np.array_equal(verts, want.verts[own])
        assert np.array_equal(dist, want.dist[own])
        assert np.array_equal(first, want.first[own])
        if verts.size:
            # the search's bordering sources are the owners of the rim when it stopped, some
            # perhaps not yet final; the flood's are the final owners: both hold the cell
            full = modified_dijkstra(env, cells, me, ids=ids).owner.ravel()
            C = env.shape[1]
            rim = {
                int(full[v + int(K.DIR_DR[k]) * C + int(K.DIR_DC[k])])
                for v in verts.tolist()
                for k in range(8)
                if (int(env.edges.ravel()[v]) >> k) & 1
            } - {me}
            assert set(np.flatnonzero(border).tolist()) == rim


@pytest.mark.parametrize("seed", range(6))
def test_target_labels_from_fields_are_the_searched_labels(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    env = random_env(seed, 30, 30, p_vgvd=0.4, w1=3.0)
    cells = random_sources(env, seed, 7)
    src = np.array([env.flat(c) for c in cells], np.int64)
    ranks = source_ranks(env, cells, [5 * i % 7 for i in range(len(cells))])
    rng = np.random.default_rng(seed)
    targets = rng.choice(env.free.size, 60, replace=False).astype(np.int64)  # some walls
    pool = fields.field_pool(env)
    assert pool is not None
    _eager(pool)
    for _ in range(10):  # searched until the fields are kept
        got = target_labels(env, src, targets, ranks=ranks)
        if all(int(v) in pool._slot for v in src):
            break
    got = target_labels(env, src, targets, ranks=ranks)
    assert all(int(v) in pool._slot for v in src)
    monkeypatch.setattr(fields, "field_pool", lambda env: None)
    want = target_labels(env, src, targets, ranks=ranks)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_a_small_pool_evicts_and_a_call_beyond_it_searches(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A pool of 16 fields serves 24 robots in turn (evicting the least recently used, never
    one the call needs) and the cells stay right; a call with more sources than it holds
    gets None, and the robot's own search then searches."""
    env = random_env(3, 30, 36, p_vgvd=0.35)
    cells = random_sources(env, 3, 24)
    pool = fields.FieldPool(env, budget=1)
    _eager(pool)
    # robots in turn miss more often than a full pool keeps computing for (MAX_MISS, the
    # test below): here it computes whatever is asked for, so that it evicts
    monkeypatch.setattr(fields, "MAX_MISS", 1.0)
    assert pool.capacity == 16
    for i in range(len(cells)):
        near = [i, *((i + d) % len(cells) for d in range(1, 6))]
        sub = [cells[j] for j in near]
        src = np.array([env.flat(c) for c in sub], np.int64)
        ranks = source_ranks(env, sub, near)
        got = _asked_twice(fields.cell_from_fields, pool, src, ranks, 0)
        assert got is not None
        want = local_search(env, src, ranks=ranks, me=0, mode=K.MODE_OWN_CELL)
        assert np.array_equal(got[0], want.verts[want.owner == 0])
    assert pool.computed > pool.capacity  # it did evict
    src = np.array([env.flat(c) for c in cells[:17]], np.int64)
    assert fields.cell_from_fields(pool, src, np.arange(17), 0) is None
    monkeypatch.setattr(fields, "field_pool", lambda env: pool)
    res, _ = relevant_sources(env, cells[0], 0, list(enumerate(cells))[1:], first=len(cells))
    full = modified_dijkstra(env, cells, 0, ids=list(range(len(cells))))
    assert np.array_equal(res.cell_vertices(), full.cell_vertices())
    assert np.array_equal(res.cell_distances(), full.cell_distances())


def test_a_map_beyond_the_limit_keeps_the_search(monkeypatch: pytest.MonkeyPatch) -> None:
    env = random_env(1, 20, 20)
    assert fields.field_pool(env) is fields.field_pool(env)  # one per map and thread
    kept = fields.field_pool(env)
    fields.forget()  # a cold start
    assert fields.field_pool(env) is not kept
    big = random_env(1, 20, 20)  # another map (the answer is kept per map)
    monkeypatch.setattr(fields, "MAX_FREE", int(np.count_nonzero(big.free)) - 1)
    assert fields.field_pool(big) is None
    assert fields.field_pool(big) is None


def test_a_full_pool_whose_fields_are_not_used_again_stops_computing_them() -> None:
    """Robots that never come back to a cell: once the pool is full and most lookups miss,
    a call that needs a new field gets None (the search), and one whose fields are all
    held still gets them."""
    env = random_env(4, 30, 36, p_vgvd=0.35)
    free = np.flatnonzero(env.free.ravel()).astype(np.int64)
    pool = fields.FieldPool(env, budget=1)  # 16 fields
    _eager(pool)
    got = [_asked_twice(pool.slots, free[i : i + 2]) for i in range(0, 40, 2)]
    assert all(g is not None for g in got[:8])  # filling the pool: computed
    assert got[-1] is None and pool.computed <= 18
    assert pool.slots(free[36:38]) is None  # still missing
    held = next(iter(pool._slot))
    assert pool.slots(np.array([held], np.int64)) is not None


def test_a_field_is_kept_once_asked_for_as_often_as_it_saves_searches() -> None:
    """Searches that settle a tenth of the map: a source's field is computed on about the
    ``REUSE * 10``-th request, not before (until then its callers search)."""
    env = random_env(5, 30, 36)
    pool = fields.FieldPool(env)
    for _ in range(400):
        pool.searched(pool.n / 10)
    worth = math.ceil(fields.REUSE * pool.n / pool.search_cost)
    assert abs(worth - fields.REUSE * 10) <= 1 and worth >= 2
    src = np.flatnonzero(env.free.ravel())[:1].astype(np.int64)
    answers = [pool.slots(src) for _ in range(worth + 2)]
    assert [a is not None for a in answers].index(True) == worth - 1
    assert pool.computed == 1


def test_once_fields_have_paid_a_new_one_is_computed_at_its_first_request() -> None:
    """Ski rental with what the map has shown: while the fields computed have saved less
    than ``PAID`` times their cost a new source waits its turn; once they have saved more
    (robots came back to their cells) it is computed the first time it is asked for."""
    env = random_env(5, 30, 36)
    pool = fields.FieldPool(env)
    for _ in range(400):
        pool.searched(pool.n / 10)
    free = np.flatnonzero(env.free.ravel()).astype(np.int64)
    worth = math.ceil(fields.REUSE * pool.n / pool.search_cost)
    for v in free[: fields._JUDGE]:
        for _ in range(worth):
            got = pool.slots(v[None])
    assert got is not None and pool.computed == fields._JUDGE and pool.served == fields._JUDGE
    new = free[fields._JUDGE : fields._JUDGE + 1]
    assert pool.slots(new) is None  # the fields have not paid yet: searched
    held = free[: fields._JUDGE]
    while pool.served * pool.search_cost < 2 * fields.PAID * pool.n * pool.computed:
        assert pool.slots(held[pool.served % held.size][None]) is not None
    before = pool.computed
    other = free[-1:]
    assert pool.slots(other) is not None and pool.computed == before + 1  # at once
    assert pool.slots(np.concatenate([held[:2], free[-3:-1]])) is not None  # two at once


def test_the_pool_size_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from dsd.errors import DsdError

    env = random_env(2, 20, 20)
    n = int(np.count_nonzero(env.free))
    monkeypatch.setenv("DSD_FIELDS_MIB", "1")
    assert fields.FieldPool(env).capacity == max(16, 2**20 // (16 * n))
    monkeypatch.setenv("DSD_FIELDS_MIB", "lots")
    with pytest.raises(DsdError, match="DSD_FIELDS_MIB: a whole number of MiB, got 'lots'"):
        fields.FieldPool(env)


@pytest.mark.parametrize("seed", range(6))
def test_a_region_cost_from_a_kept_field_is_the_searched_one(seed: int) -> None:
    """The dead-band's cost of a region from a source: bit for bit what the search to the
    region gives, unreachable and obstacle cells included (infinite)."""
    from dsd.cost import _region_cost

    env = random_env(seed, 26, 30, p_block=0.3, p_vgvd=0.4)
    fields.forget()
    pool = fields.field_pool(env)
    assert pool is not None
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(env.free.ravel())
    for source in random_sources(env, seed, 6):
        regions = [np.sort(rng.choice(free, size=n, replace=False)) for n in (1, 12, 80)]
        regions.append(np.sort(np.append(regions[1], np.flatnonzero(~env.free.ravel())[0])))
        for verts in regions:
            dist, owner = target_labels(env, np.array([env.flat(source)], np.int64), verts)
            if (owner >= 0).all():
                dv = dist.astype(np.float64) * env.tick
                want = float(np.dot(dv * dv, env.density.ravel()[verts]) * env.cell_area)
            else:
                want = math.inf
            pool.keep([env.flat(source)])
            got = _region_cost(env, source, verts, None)
            assert got == want or (math.isinf(got) and math.isinf(want))
    fields.forget()


def test_a_map_and_its_fields_go_once_nothing_else_holds_the_map() -> None:
    """The pool of a map is kept per map, weakly: a process that makes runs one after the
    other must not keep every run's map and fields (it kept 64 MiB a run)."""
    import gc
    import weakref

    env = random_env(3, 20, 24, p_vgvd=0.4)
    pool = fields.field_pool(env)
    assert pool is not None
    pool.keep([int(np.flatnonzero(env.free.ravel())[0])])
    gone_env, gone_pool = weakref.ref(env), weakref.ref(pool)
    del env, pool
    gc.collect()
    assert gone_env() is None and gone_pool() is None
