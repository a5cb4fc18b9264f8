from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from dsd import Environment, GraphError, modified_dijkstra, tessellate
from dsd.cost import tessellation_cost
from tests.dsd.helpers import graph_csr, random_env, random_sources


def corridor_env(n: int = 5, vgvd: bool = True) -> Environment:
    free = np.ones((1, n), bool)
    return Environment.from_arrays(free, free & vgvd, 1.0, w1=10, w2=1, cell_size=0.5)


def test_hand_checked_corridor() -> None:
    env = corridor_env(5)
    res = modified_dijkstra(env, [(0, 0), (0, 4)], 0)
    # the middle cell is a tie; source 0 has the smaller cell, so it wins
    assert res.owner.tolist() == [[0, 0, 0, 1, 1]]
    assert np.allclose(res.distance, [[0, 0.5, 1.0, 0.5, 0]])
    assert res.first_vertex[0, :, 1].tolist() == [-1, 1, 1, 3, -1]
    # I = sum phi d (P(s) - P(p)): cells 1 and 2 have s = cell 1, 0.5 m east of the robot
    assert np.allclose(res.gradient, [(0.5 + 1.0) * 0.5, 0.0])
    assert res.next_cell == (0, 1)
    # eq. 12: the first edge's direction times its weight (W2 = 1 on this all-VGVD corridor)
    eq12 = modified_dijkstra(env, [(0, 0), (0, 4)], 0, gradient="eq12")
    assert np.allclose(eq12.gradient, [(0.5 + 1.0) * 1.0, 0.0])


def test_the_two_gradients_weigh_first_edges_off_the_vgvd_and_diagonals_differently() -> None:
    # A robot on the VGVD (top row, middle) with the row below off it. Cell (1, 1) is first
    # reached southwards (d* = 10: W1); (1, 0) and (1, 2) through the VGVD neighbours (d* =
    # 1 + 10), so their first edges are the VGVD ones (W2), and east and west cancel.
    free = np.ones((2, 3), bool)
    vgvd = np.array([[True, True, True], [False, False, False]])
    env = Environment.from_arrays(free, vgvd, 1.0, w1=10, w2=1, cell_size=1.0)
    cases = [(env, (0, 1), [0.0, -10.0 * 1.0], [0.0, -10.0 * 10.0])]
    # A diagonal first edge, cell (1, 1) of a 2 x 2 room with the VGVD at the robot only:
    # line 17 pulls by the edge's length (sqrt 2), eq. 12 by W1 in its direction; the two
    # straight ones (d* = 10) by 1 and by W1.
    free = np.ones((2, 2), bool)
    vgvd = np.array([[True, False], [False, False]])
    diag = Environment.from_arrays(free, vgvd, 1.0, w1=10, w2=1, cell_size=1.0)
    d = 10.0 * np.sqrt(2)
    e12 = 100 + d * 10 / np.sqrt(2)
    cases.append((diag, (0, 0), [10 + d, -10 - d], [e12, -e12]))
    for e, p, line17, eq12 in cases:
        for g, want in (("line17", line17), ("eq12", eq12)):
            for method in ("fast", "plain"):
                res = modified_dijkstra(e, [p], 0, method=method, gradient=g)  # type: ignore[arg-type]
                assert np.allclose(res.gradient, want), (p, g, method, res.gradient)


def test_w1_off_the_vgvd() -> None:
    free = np.ones((1, 4), bool)
    vgvd = np.array([[True, True, False, False]])
    env = Environment.from_arrays(free, vgvd, 1.0, w1=10, w2=1, cell_size=1.0)
    res = modified_dijkstra(env, [(0, 0)], 0)
    # VGVD-VGVD edge costs W2 * 1, the others W1 * 1
    assert np.allclose(res.distance, [[0, 1, 11, 21]])


def test_adjacent_sources_first_vertex() -> None:
    # The paper's line 9/24 would label cells behind source B with first vertex B itself.
    env = corridor_env(6)
    res = modified_dijkstra(env, [(0, 0), (0, 1)], 0)
    assert res.owner.tolist() == [[0, 1, 1, 1, 1, 1]]
    assert res.first_vertex[0, 2:, 1].tolist() == [2, 2, 2, 2]


def _alignment(env: Environment, p: tuple[int, int], u: tuple[int, int] | None, g: object) -> float:
    if u is None:
        return -np.inf
    d = np.array([u[1] - p[1], p[0] - u[0]], dtype=float)
    return float(d @ np.asarray(g) / np.hypot(*d))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 6), st.sampled_from(["line17", "eq12"]))
def test_fast_equals_plain_and_scipy(seed: int, n: int, gradient: str) -> None:
    env = random_env(seed)
    sources = random_sources(env, seed, n)
    me = seed % len(sources)
    fast = modified_dijkstra(env, sources, me, gradient=gradient)  # type: ignore[arg-type]
    # the plain version shares no code with the kernels: lines 1-25 in Python, summing as
    # cells settle (the fast one sums in flat order: equal up to rounding)
    plain = modified_dijkstra(env, sources, me, method="plain", gradient=gradient)  # type: ignore[arg-type]
    assert np.array_equal(fast.owner, plain.owner)
    assert np.array_equal(fast.distance, plain.distance)
    assert np.array_equal(fast.first_vertex, plain.first_vertex)
    assert np.allclose(fast.gradient, plain.gradient, rtol=1e-9, atol=1e-9)
    assert fast.cell_cost == pytest.approx(plain.cell_cost, rel=1e-9, abs=1e-12)
    if fast.next_cell != plain.next_cell:  # only where two steps align equally, to rounding
        p = sources[me]
        a = _alignment(env, p, fast.next_cell, fast.gradient)
        b = _alignment(env, p, plain.next_cell, fast.gradient)
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9), (fast.next_cell, plain.next_cell)
    # distances against an independent solver on an explicit graph with float costs
    g = graph_csr(env.edges, env.free, (env.w1, env.w2, env.cell_size), env.vgvd)
    flat = [r * env.shape[1] + c for r, c in sources]
    ref = sp_dijkstra(g, indices=flat, min_only=True).reshape(env.shape)
    assert np.allclose(
        np.where(np.isinf(ref), -1, ref),
        np.where(np.isinf(fast.distance), -1, fast.distance),
        rtol=1e-9,
        atol=1e-9,
    )
    # every reachable cell has exactly one owner, the unreachable ones none
    assert np.array_equal(fast.owner >= 0, np.isfinite(ref))
    # owners are the argmin source where there is no tie
    each = sp_dijkstra(g, indices=flat).reshape(len(flat), *env.shape)
    srt = np.sort(np.where(np.isinf(each), 1e300, each), axis=0)
    gap = srt[1] - srt[0] if len(flat) > 1 else np.full(env.shape, np.inf)
    clear = (srt[0] < 1e300) & (gap > 1e-6)
    assert np.array_equal(fast.owner[clear], np.argmin(each, axis=0)[clear])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 8))
def test_early_stop_gives_the_same_cell_gradient_and_next_cell(seed: int, n: int) -> None:
    env = random_env(seed, 40, 50)
    sources = random_sources(env, seed, n)
    full = modified_dijkstra(env, sources, 0)
    early = modified_dijkstra(env, sources, 0, early_stop=True)
    mine = full.owner == 0
    assert np.array_equal(early.owner == 0, mine)
    assert np.array_equal(early.distance[mine], full.distance[mine])
    assert np.array_equal(early.gradient, full.gradient)
    assert early.next_cell == full.next_cell
    assert not early.complete and early.settled.sum() <= full.settled.sum()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10**6), st.integers(2, 7))
def test_labels_do_not_depend_on_source_order(seed: int, n: int) -> None:
    env = random_env(seed, p_vgvd=1.0)  # all W2 edges: many exact ties
    sources = random_sources(env, seed, n)
    ids = list(range(len(sources)))
    perm = np.random.default_rng(seed).permutation(len(sources))
    a = modified_dijkstra(env, sources, 0, ids=ids)
    b = modified_dijkstra(
        env,
        [sources[i] for i in perm],
        int(np.flatnonzero(perm == 0)[0]),
        ids=[ids[i] for i in perm],
    )
    ids_a = np.where(a.owner >= 0, np.array(ids)[a.owner], -1)
    ids_b = np.where(b.owner >= 0, np.array([ids[i] for i in perm])[b.owner], -1)
    assert np.array_equal(ids_a, ids_b)
    assert np.array_equal(a.first_vertex, b.first_vertex)
    assert np.allclose(a.gradient, b.gradient)


def test_tessellation_matches_each_robots_own_dijkstra() -> None:
    env = random_env(11, 30, 40)
    cells = random_sources(env, 11, 5)
    t = tessellate(env, cells)
    for i in range(len(cells)):
        r = modified_dijkstra(env, cells, i)
        assert np.array_equal(r.owner, t.owner)
        assert np.allclose(r.gradient, t.gradients[i])
    d = np.where(t.owner >= 0, t.distance, 0.0)
    assert t.cost == pytest.approx(float((d**2 * env.density).sum() * env.cell_area))


@pytest.mark.parametrize("seed", range(6))
def test_the_cost_alone_is_the_tessellations_bit_for_bit(seed: int) -> None:
    env = random_env(seed, 30, 40, w1=float(1 + seed))
    cells = random_sources(env, seed, 2 + seed)
    ids = [7 * i % 11 for i in range(len(cells))]  # ids other than the order: other ties
    assert tessellation_cost(env, cells, ids) == tessellate(env, cells, ids).cost
    assert tessellation_cost(env, cells) == tessellate(env, cells).cost


def test_errors() -> None:
    env = corridor_env(3)
    with pytest.raises(GraphError, match="empty"):
        modified_dijkstra(env, [], 0)
    with pytest.raises(GraphError, match="outside"):
        modified_dijkstra(env, [(5, 5)], 0)
    with pytest.raises(GraphError, match="method"):
        modified_dijkstra(env, [(0, 0)], 0, method="slow")  # type: ignore[arg-type]


@pytest.mark.parametrize("w1", [10.0, 1.5])  # small W1: many equal path lengths, ties
@pytest.mark.parametrize("seed", range(6))
def test_a_bounded_target_search_gives_the_unbounded_labels_whatever_the_bound(
    seed: int, w1: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``target_labels(within=...)`` leaves out what lies on no path that short to the
    targets: each target's distance and owner (ties included) are those of the plain
    search, for bounds that hold (tight or loose) and for bounds that do not (then it
    searches again, once, or with ``labels_within`` says so); a bound that holds never
    settles more, and settles less."""
    from dsd import dijkstra as DJ
    from dsd import fields

    monkeypatch.setattr(fields, "field_pool", lambda env: None)  # the search, not fields
    env = random_env(seed, 40, 46, p_vgvd=0.4, w1=w1)
    rng = np.random.default_rng(seed)
    cells = random_sources(env, seed, 3)
    src = np.array([env.flat(c) for c in cells], np.int64)
    ranks = DJ.source_ranks(env, cells, [2, 0, 1])
    free = np.flatnonzero(env.free.ravel())
    settled: list[int] = []
    real_run = DJ._run

    def counting_run(*args: Any) -> tuple[int, int, int]:
        out = real_run(*args)
        settled.append(out[0])
        return out

    monkeypatch.setattr(DJ, "_run", counting_run)
    saved = 0
    for size in (1, 5, 40):
        c = free[rng.integers(free.size)]
        near = free[np.abs(free // env.shape[1] - c // env.shape[1]) <= 3]
        targets = np.sort(rng.choice(near, size=min(size, near.size), replace=False))
        settled.clear()
        want = DJ.target_labels(env, src, targets, ranks=ranks)
        plain = settled[0]
        reached = want[1] >= 0
        far = int(want[0][reached].max()) if reached.any() else 0
        for within in (far, far + 1, 2 * far + 5, far // 2, 0):
            settled.clear()
            got = DJ.target_labels(env, src, targets, ranks=ranks, within=within)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
            holds = bool(reached.all()) and far <= within
            assert len(settled) == (1 if holds else 2)  # searched again without a bound
            if holds:
                assert settled[0] <= plain
                saved += plain - settled[0]
            alone = DJ.labels_within(env, src, targets, within, ranks=ranks)
            assert (alone is None) == (not holds)  # without searching again, it says so
            assert alone is None or (
                np.array_equal(alone[0], want[0]) and np.array_equal(alone[1], want[1])
            )
    assert saved > 0
    none = np.zeros(0, np.int64)  # no targets: nothing beyond any bound
    for got in (DJ.target_labels(env, src, none, within=0), DJ.labels_within(env, src, none, 0)):
        assert got is not None and got[0].size == 0 and got[1].size == 0
