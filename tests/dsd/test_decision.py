from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dsd import DecisionRule, Environment, RobotView, decide, tessellate
from dsd.reference import decide_all, run_reference
from tests.dsd.helpers import random_env, random_sources

RULE = DecisionRule(radius=0.2, margin=0.3)


def open_env(rows: int = 9, cols: int = 9, vgvd_row: int = 4) -> Environment:
    free = np.ones((rows, cols), bool)
    vgvd = np.zeros_like(free)
    vgvd[vgvd_row, :] = True
    return Environment.from_arrays(free, vgvd, 1.0, w1=10, w2=1, cell_size=1.0)


def test_off_vgvd_goes_to_the_nearest_free_vgvd_cell() -> None:
    env = open_env()
    d = decide(env, RobotView(0, (1, 4)), [], RULE)
    assert d.mode == "to_vgvd" and d.target == (2, 4)
    # The nearest VGVD cell (4, 4) is taken by another robot: head for (4, 3) or (4, 5)
    # (equal cost; the smaller cell wins) on a path that does not cross (4, 4). Both paths
    # to (4, 3) cost W1 (1 + sqrt 2); the tie goes to the smaller first vertex, (3, 3).
    d2 = decide(env, RobotView(0, (2, 4)), [RobotView(1, (4, 4)), RobotView(2, (4, 1))], RULE)
    assert d2.mode == "to_vgvd" and d2.target == (3, 3)


def test_on_vgvd_follows_line_25_toward_the_mass() -> None:
    free = np.ones((1, 9), bool)
    dens = np.zeros((1, 9))
    dens[0, 7:] = 5.0
    env = Environment.from_arrays(free, free, dens, w1=10, w2=1, cell_size=1.0)
    d = decide(env, RobotView(0, (0, 2)), [], RULE)
    assert d.mode == "gradient" and d.target == (0, 3)
    assert d.gradient is not None and d.gradient[0] > 0


def test_deadband_rests_at_the_optimum_but_the_paper_rule_oscillates() -> None:
    free = np.ones((1, 9), bool)
    env = Environment.from_arrays(free, free, 1.0, w1=10, w2=1, cell_size=1.0)
    rest = decide(env, RobotView(0, (0, 4)), [], RULE)
    assert rest.mode == "rest" and rest.target == (0, 4)
    paper = DecisionRule(radius=0.2, margin=0.3, deadband="none")
    moved = decide(env, RobotView(0, (0, 4)), [], paper)
    assert moved.mode == "gradient" and moved.target != (0, 4)


def test_collision_rule_blocks_only_moves_toward_a_close_robot() -> None:
    free = np.ones((3, 9), bool)
    vgvd = np.zeros_like(free)
    vgvd[1] = True  # neighbours stand in row 0, off the VGVD: not sources, only obstacles
    dens = np.zeros((3, 9))
    dens[1, 8] = 10.0
    env = Environment.from_arrays(free, vgvd, dens, w1=10, w2=1, cell_size=1.0)
    rule = DecisionRule(radius=0.4, margin=1.5)  # engages within 2.3 m
    me = RobotView(0, (1, 2))
    assert decide(env, me, [], rule).target == (1, 3)  # alone, it moves east
    # a neighbour 1.41 m away to the north-east: the move east projects onto it, blocked
    d = decide(env, me, [RobotView(1, (0, 3))], rule)
    assert d.mode == "blocked" and d.blocked_by == 1 and d.target == (1, 2)
    # a neighbour as close to the north-west: negative projection, allowed
    assert decide(env, me, [RobotView(1, (0, 1))], rule).target == (1, 3)
    # 3.16 m to the north-east is out of range, unless its information is 1 m stale
    assert decide(env, me, [RobotView(1, (0, 5))], rule).target == (1, 3)
    assert decide(env, me, [RobotView(1, (0, 5), uncertainty=1.0)], rule).mode == "blocked"


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.integers(2, 6))
def test_property_H_does_not_increase_under_gradient_steps(seed: int, n: int) -> None:
    # All robots on the VGVD and knowing each other: every executed gradient step lowers
    # the cost of the mover's current cell, hence H* (module docstring of dsd.decision).
    env = random_env(seed, 20, 26, p_vgvd=1.0)
    cells = random_sources(env, seed, n)
    rule = DecisionRule(radius=0.1, margin=0.0)  # no blocking: pure gradient steps
    ids = list(range(len(cells)))
    H = tessellate(env, cells, ids).cost
    for _ in range(6):
        ds = decide_all(env, cells, ids, rule)
        new = [d.target for d in ds]
        if len(set(new)) < len(new):
            break  # two robots chose the same cell; the collision rule is off in this test
        H2 = tessellate(env, new, ids).cost
        assert H2 <= H * (1 + 1e-12)
        if any(d.mode == "gradient" for d in ds):
            assert H2 < H
        cells, H = new, H2


def test_reference_run_rests_and_is_deterministic() -> None:
    env = random_env(5, 20, 26, p_vgvd=0.6)
    starts = random_sources(env, 5, 4)
    rule = DecisionRule(radius=0.1, margin=0.0 + 2 * 2**0.5 * env.cell_size)
    a = run_reference(env, starts, rule, max_iterations=300)
    b = run_reference(env, starts, rule, max_iterations=300)
    assert a.converged and a.cells == b.cells and a.H == b.H
    # no two robots ever closer than 2 r at the end of an iteration
    for cells in a.cells:
        pts = env.centres(cells)
        dd = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
        assert dd[~np.eye(len(cells), dtype=bool)].min() >= 2 * rule.radius


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10**6), st.integers(2, 30))
def test_neighbour_filter_is_exact(seed: int, n: int) -> None:
    from dsd.dijkstra import modified_dijkstra
    from dsd.neighbours import relevant_sources

    env = random_env(seed, 40, 60, p_vgvd=0.35, w1=float(1 + seed % 20))
    cells = [c for c in random_sources(env, seed, n) if env.vgvd[c]] or [
        tuple(int(v) for v in np.argwhere(env.vgvd)[0])
    ]
    me, others = cells[0], [(i, c) for i, c in enumerate(cells[1:], start=1)]
    full = modified_dijkstra(env, cells, 0, ids=list(range(len(cells))), early_stop=True)
    res, ids = relevant_sources(env, me, 0, others, first=2)
    assert np.array_equal(res.cell_mask(), full.cell_mask())
    own = full.cell_mask()
    assert np.array_equal(res.distance[own], full.distance[own])
    assert np.array_equal(res.first_vertex[own], full.first_vertex[own])
    assert np.array_equal(res.gradient, full.gradient)
    assert res.next_cell == full.next_cell
    assert ids[0] == 0 and len(ids) <= len(cells)


def test_plan_cache_changes_no_decision() -> None:
    """Along a whole run, each robot deciding with its own cache decides exactly as without."""
    from dsd import PlanCache

    env = random_env(11, 24, 30, p_vgvd=0.5)
    starts = random_sources(env, 11, 6)
    rule = DecisionRule(radius=0.1, margin=2 * 2**0.5 * env.cell_size)
    run = run_reference(env, starts, rule, max_iterations=200)
    caches = [PlanCache() for _ in starts]
    for cells in run.cells:
        views = [RobotView(i, c) for i, c in enumerate(cells)]
        for _ in range(2):  # the second round re-uses every plan
            for k, v in enumerate(views):
                others = views[:k] + views[k + 1 :]
                plain = decide(env, v, others, rule)
                cached = decide(env, v, others, rule, caches[k])
                assert (cached.target, cached.mode, cached.proposed, cached.blocked_by) == (
                    plain.target,
                    plain.mode,
                    plain.proposed,
                    plain.blocked_by,
                )
    assert sum(c.hits for c in caches) >= len(run.cells) * len(starts)
