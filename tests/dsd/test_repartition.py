"""The default rest rule: descent steps, and steps priced after re-partitioning
(:mod:`dsd.repartition`, item 3 of :mod:`dsd.decision`)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsd import DecisionRule, RobotView, tessellate
from dsd import _kernels as K
from dsd.cost import region_cost
from dsd.crowd import Crowd
from dsd.fields import field_pool, forget
from dsd.reference import decide_all, run_reference
from dsd.repartition import cannot_lower, move_gain, priority
from tests.conftest import SCENARIOS, shipped_reference
from tests.dsd.helpers import random_env, random_sources

FREE_MOVES = DecisionRule(radius=0.1, margin=0.0)  # no collision rule: every step is taken


@settings(max_examples=200, deadline=None)
@given(st.sets(st.integers(0, 60)), st.sets(st.integers(0, 60)))
def test_the_cells_before_and_after_a_step_merge_as_union1d_and_isin(a: set, b: set) -> None:
    old = np.array(sorted(a), np.int64)
    new = np.array(sorted(b), np.int64)
    verts, in_old, in_new = K.merge_sorted(old, new)
    union = np.union1d(old, new)
    assert verts.dtype == np.int64 and np.array_equal(verts, union)
    assert np.array_equal(in_old, np.isin(union, old))
    assert np.array_equal(in_new, np.isin(union, new))


def _on_vgvd(env, seed: int, n: int) -> list[tuple[int, int]]:
    return [c for c in random_sources(env, seed, n) if env.vgvd[c]]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(2, 9), st.sampled_from([1.0, 0.5, 0.3]))
def test_move_gain_is_the_change_of_H_star_and_names_the_cells_it_changes(
    seed: int, n: int, p_vgvd: float
) -> None:
    env = random_env(seed, 18, 22, p_vgvd=p_vgvd, w1=float(1 + seed % 12))
    cells = _on_vgvd(env, seed, n)
    if len(cells) < 2:
        return
    ids = list(range(len(cells)))
    before = tessellate(env, cells, ids)
    views = [RobotView(i, c) for i, c in zip(ids, cells, strict=True)]
    for shared in (True, False):
        crowd = Crowd(env, views, shared=shared)
        for k in ids:
            for step in env.neighbours(cells[k]):
                if not env.vgvd[step] or step in cells:
                    continue
                gain = move_gain(env, crowd, k, step)
                moved = list(cells)
                moved[k] = step
                after = tessellate(env, moved, ids)
                assert gain.delta == pytest.approx(after.cost - before.cost, rel=1e-9, abs=1e-9)
                changed = before.owner != after.owner
                others = set(before.owner[changed].tolist()) | set(after.owner[changed].tolist())
                assert gain.touched == others - {k, -1}


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 10**6),
    st.integers(2, 12),
    st.sampled_from([1.0, 0.5, 0.3]),
    st.booleans(),
)
def test_a_shared_crowd_prices_a_step_from_its_tessellation_bit_for_bit(
    seed: int, n: int, p_vgvd: float, stacked: bool
) -> None:
    """In a shared crowd the step's cell and the nearest others come from the one
    tessellation (:meth:`dsd.crowd.OwnCells.at_step`), not from two searches: the same
    change of H*, the same scale, the same robots touched and the same reach, bit for bit,
    also with robots sharing a cell and steps onto another robot's cell (ties everywhere:
    integer edge costs on a small grid); off-VGVD robots stand by, as in a run."""
    from dsd.repartition import priced_gain

    forget()  # no kept fields: both crowds search where they do not use the tessellation
    env = random_env(seed, 16, 20, p_vgvd=p_vgvd, w1=float(1 + seed % 12))
    cells = random_sources(env, seed, n)
    if stacked:
        cells[-1] = cells[0]  # two robots on one cell
    views = [RobotView(i, c) for i, c in enumerate(cells)]
    alone, shared = Crowd(env, views), Crowd(env, views, shared=True)
    for k, c in enumerate(cells):
        if not env.vgvd[c]:
            continue
        for step in env.neighbours(c):
            if not env.vgvd[step]:
                continue
            a, ra = priced_gain(env, alone, k, step)
            b, rb = priced_gain(env, shared, k, step)
            got, want = (
                (b.delta, b.before, b.touched, b.reach),
                (a.delta, a.before, a.touched, a.reach),
            )
            assert got == want
            assert (ra is None) == (rb is None)
            if rb is not None and ra is not None:
                # what the price relies on: the same cell and nearest others; a robot far
                # enough away to be left out by one is left out by a bound that holds
                assert np.array_equal(rb.claims.x, ra.claims.x)
                assert np.array_equal(rb.claims.bound, ra.claims.bound)
                for x, y in zip(rb.near, ra.near, strict=True):
                    assert np.array_equal(x, y)
    forget()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 9), st.sampled_from([1.0, 0.5, 0.3]))
def test_the_fields_give_the_change_of_H_star_and_prove_only_steps_that_do_not_lower_it(
    seed: int, n: int, p_vgvd: float
) -> None:
    forget()
    env = random_env(seed, 18, 22, p_vgvd=p_vgvd, w1=float(1 + seed % 12))
    cells = _on_vgvd(env, seed, n)
    if not cells:
        return
    ids = list(range(len(cells)))
    before = tessellate(env, cells, ids)
    pool = field_pool(env)
    assert pool is not None
    crowd = Crowd(env, [RobotView(i, c) for i, c in zip(ids, cells, strict=True)])
    for k in ids:
        for step in env.neighbours(cells[k]):
            if not env.vgvd[step]:
                continue
            moved = list(cells)
            moved[k] = step
            change = tessellate(env, moved, ids).cost - before.cost
            others = [env.flat(c) for j, c in enumerate(cells) if j != k]
            slots = pool.keep([env.flat(step), env.flat(cells[k]), *others])
            delta, scale, ok = K.step_change(pool.dist, slots[0], slots[1], slots[2:], pool.density)
            assert ok
            got = delta * env.tick**2 * env.cell_area
            assert got == pytest.approx(change, rel=1e-9, abs=1e-9 * before.cost)
            proved = cannot_lower(env, crowd, k, step)  # every field is kept now
            assert proved == (delta >= 1e-10 * scale)
            if proved:
                assert not move_gain(env, crowd, k, step).lowers
    forget()


def _repartition_moves(env, cells, ids, decisions) -> int:
    """Moves that did not lower the mover's own cell's cost with the partition held."""
    tes = tessellate(env, cells, ids)
    n = 0
    for k, d in enumerate(decisions):
        if d.target == cells[k]:
            continue
        own = np.flatnonzero((tes.owner == k).ravel())
        if region_cost(env, d.target, own) >= tes.costs[k] * (1 - 1e-12):
            n += 1
    return n


@pytest.mark.slow
def test_H_never_rises_while_robots_take_repartition_steps_in_the_same_round() -> None:
    # Random maps with every robot on the VGVD and no collision rule: every round's moves
    # are descent or re-partition steps, several of them at once. H* must fall whenever
    # something moves (dsd.decision, item 3), and re-partition steps must happen (else
    # this test would test nothing).
    repartitions = together = 0
    for seed in range(40):
        small = seed < 28
        rows, cols, n = (18, 22, 4 + seed % 9) if small else (30, 40, 20 + seed % 15)
        env = random_env(seed, rows, cols, p_vgvd=(1.0, 0.5, 0.3)[seed % 3], w1=float(1 + seed % 9))
        cells = _on_vgvd(env, seed, n)
        if len(set(cells)) < 2:
            continue
        ids = list(range(len(cells)))
        H = tessellate(env, cells, ids).cost
        for k in range(150):
            ds = decide_all(env, cells, ids, FREE_MOVES, round=k)
            new = [d.target for d in ds]
            if len(set(new)) < len(new) or new == cells:
                break
            r = _repartition_moves(env, cells, ids, ds)
            repartitions += r
            together += r >= 2
            H2 = tessellate(env, new, ids).cost
            assert H2 < H, f"seed {seed}, round {k}: H* {H} -> {H2}"
            cells, H = new, H2
    assert repartitions >= 40 and together >= 3


def test_two_steps_that_each_lower_H_but_raise_it_together_are_not_taken_together() -> None:
    # Found by search: robots 1 and 4 each lower H* by stepping alone, touch the same cells,
    # and raise H* when both step. The turn-taking lets at most one of them go.
    seed = 1779
    env = random_env(seed, 16, 20, p_vgvd=1.0, p_block=0.1, w1=float(1 + seed % 10))
    cells = _on_vgvd(env, seed, 3 + seed % 8)
    ids = list(range(len(cells)))
    crowd = Crowd(env, [RobotView(i, c) for i, c in zip(ids, cells, strict=True)], shared=True)
    descent = decide_all(env, cells, ids, DecisionRule(radius=0.1, margin=0.0, deadband="descent"))
    g1, g4 = (move_gain(env, crowd, i, descent[i].proposed) for i in (1, 4))
    assert descent[1].mode == descent[4].mode == "rest"
    assert g1.lowers and g4.lowers and (g1.touched | {1}) & (g4.touched | {4})
    both = list(cells)
    both[1], both[4] = g1.step, g4.step
    H0 = tessellate(env, cells, ids).cost
    assert tessellate(env, both, ids).cost > H0
    for k in range(8):
        ds = decide_all(env, cells, ids, FREE_MOVES, round=k)
        assert not (ds[1].target == g1.step and ds[4].target == g4.step)
        assert tessellate(env, [d.target for d in ds], ids).cost < H0


def test_priority_puts_every_robot_first_now_and_then() -> None:
    robots = range(12)
    firsts = {max(robots, key=lambda i: priority(i, k)) for k in range(400)}
    assert firsts == set(robots)
    assert all(priority(i, k) == priority(i, k) for i, k in itertools.product(robots, range(5)))


def test_a_robot_rests_only_when_no_step_lowers_H_star() -> None:
    # At rest under the default rule, no robot's line-25 step lowers H* even after the
    # cells are re-drawn; under the own-cell dead-band alone some robots' steps still do.
    env = random_env(11, 24, 30, p_vgvd=0.4, w1=6.0)
    starts = _on_vgvd(env, 11, 9)
    ids = list(range(len(starts)))
    rule = DecisionRule(radius=0.1, margin=2 * 2**0.5 * env.cell_size)
    run = run_reference(env, starts, rule, max_iterations=400)
    assert run.converged
    end = run.cells[-1]
    crowd = Crowd(env, [RobotView(i, c) for i, c in zip(ids, end, strict=True)], shared=True)
    for i, d in enumerate(decide_all(env, end, ids, rule, round=run.iterations)):
        assert d.mode == "rest"
        if d.proposed is not None:
            assert not move_gain(env, crowd, i, d.proposed).lowers


SHIPPED = sorted(p.stem for p in SCENARIOS.glob("*.yaml"))  # the experiments are in a folder


# door_closes: once the door opens again the default rule rests 14 % above the paper's
# restless rule (8.430e4 against a mean of 7.382e4): a poor rest point of the kind issue 35,
# item 4 is about (from paper-like starts the office rests up to 1.44 x above). Kept as a
# strict expected failure, so that the fix shows.
_POOR_REST = pytest.mark.xfail(
    strict=True, reason="issue 35 item 4: a poor rest point after the door opens (1.14 x)"
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=_POOR_REST) if n == "door_closes" else n for n in SHIPPED]
)
def test_the_default_rule_rests_within_one_percent_of_the_paper_rule(name: str) -> None:
    # Issue 14: the final H* of the rule that rests is at most 1 % above the paper's
    # restless rule's mean over its last 50 iterations, on every shipped scenario.
    ours, _run, _env = shipped_reference(name)
    paper, _run, _env = shipped_reference(name, "run.deadband=none")
    assert ours.converged
    assert ours.H[-1] <= 1.01 * float(np.mean(paper.H[-50:]))
