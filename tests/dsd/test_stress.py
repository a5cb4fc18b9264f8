"""The collision rule's safety and liveness: pairwise proofs by enumeration, and the deadlock
battery (seeded random starts, uniform and packed, on the shipped scenarios' maps)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsd import load_scenario
from dsd.build import build_environment
from dsd.decision import DecisionRule, default_margin, has_way, step_allowed
from dsd.record import segment_min_distance
from dsd.stress import random_starts, run_battery

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
STEPS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]  # the 8 grid steps and staying


def _allowed(rule, p, step, q, way, slack=0.0):  # type: ignore[no-untyped-def]
    t = p + step
    return not step.any() or step_allowed(rule, p, t, q, way=way, slack=slack)


@settings(max_examples=400, deadline=None)
@given(
    st.floats(0.05, 2.0),  # cell size
    st.floats(0.2, 3.0),  # radius in cells
    st.floats(0.0, 3.0),  # extra gap beyond touching, in cells
    st.floats(0.0, 2 * math.pi),  # bearing of the other robot
    st.integers(0, 3),  # round
    st.booleans(),  # uncertain positions
)
def test_no_two_allowed_steps_bring_discs_closer_than_2r(
    s: float, r_cells: float, gap: float, bearing: float, k: int, uncertain: bool
) -> None:
    # Robots i (id 0) and j (id 1) at any distance >= 2r, every pair of one-cell steps (or
    # staying) that the rule allows both of in round k: the discs never overlap along the
    # way (both move linearly over the same interval, as the recorder checks).
    r = r_cells * s
    rule = DecisionRule(radius=r, margin=default_margin(s))
    p = np.array([0.0, 0.0])
    d = 2 * r + gap * s
    q = np.array([d * math.cos(bearing), d * math.sin(bearing)])
    slack = 0.3 * s if uncertain else 0.0
    way_i = has_way(0, 1, k)
    for a, b in itertools.product(STEPS, STEPS):
        ea, eb = np.array(a, float) * s, np.array(b, float) * s
        if not _allowed(rule, p, ea, q, way_i, slack):
            continue
        if not _allowed(rule, q, eb, p, not way_i, slack):
            continue
        dmin = segment_min_distance(p, p + ea, q, q + eb)
        assert dmin >= 2 * r - 1e-9, (a, b, dmin, 2 * r)


@pytest.mark.parametrize(("a", "b"), [(3, 7), (0, 1), (12, 18), (5, 100_000)])
def test_the_right_of_way_comes_in_turns_and_is_agreed(a: int, b: int) -> None:
    ways = [has_way(a, b, k) for k in range(4000)]
    assert all(has_way(b, a, k) != w for k, w in enumerate(ways))  # one of the two, always
    assert all(ways[k] == ways[k + 1] for k in range(0, 4000, 2))  # turns of two rounds
    assert all(sum(ways[k : k + 4]) == 2 for k in range(0, 4000, 4))  # a turn each in four
    assert max(len(list(g)) for w, g in itertools.groupby(ways) if not w) <= 4


def test_a_robot_may_have_the_way_over_one_neighbour_and_not_another() -> None:
    # Robot 18 between 12 and 26 (the packed warehouse below): with one order for all pairs
    # (the smaller id, then the larger) it had the way over 12 exactly when it lacked it over
    # 26, for ever. Now the turns of different pairs are independent.
    turns = range(0, 4000, 2)
    over_both = sum(has_way(18, 12, k) and has_way(18, 26, k) for k in turns) / len(turns)
    over_neither = sum(not has_way(18, 12, k) and not has_way(18, 26, k) for k in turns)
    assert 0.2 < over_both < 0.3
    assert 0.2 < over_neither / len(turns) < 0.3


def test_two_robots_heading_for_each_other_do_not_block_for_ever() -> None:
    # The Nav2 case: 0.2 m discs on 0.05 m cells, each step pointing partly toward
    # the other. The paper's rule blocks both within 2 r + 2 sqrt(2) s = 0.541 m, for ever.
    s = 0.05
    rule = DecisionRule(radius=0.2, margin=default_margin(s))
    p, q = np.array([0.0, 0.0]), np.array([0.53, 0.0])
    ne = np.array([s, s])
    # 0.53 m apart: a step that keeps 2 r + sqrt(2) s is safe whatever the other does
    assert step_allowed(rule, p, p + ne, q, way=False)
    assert step_allowed(rule, q, q - ne, p, way=False)
    # 0.46 m apart, straight at each other: only the robot with the right of way may close
    # in, and only down to 2 r
    q = np.array([0.46, 0.0])
    east = np.array([s, 0.0])
    assert step_allowed(rule, p, p + east, q, way=True)
    assert not step_allowed(rule, p, p + east, q, way=False)
    assert not step_allowed(rule, q, q - east, p, way=False)
    assert not step_allowed(rule, p, p + 2.5 * east, q, way=True)  # would come within 2 r


def test_random_starts_respect_the_spacing_and_the_kind() -> None:
    sc = load_scenario(SCENARIOS / "paper_office.yaml")
    env = build_environment(sc)
    r = sc.robots.radius
    for kind in ("uniform", "packed"):
        a = random_starts(env, 8, radius=r, kind=kind, rng=np.random.default_rng(3))
        b = random_starts(env, 8, radius=r, kind=kind, rng=np.random.default_rng(3))
        assert a == b and len(set(a)) == 8 and all(env.free[c] for c in a)
        xy = env.centres(a)
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert d[np.triu_indices(8, 1)].min() >= 2 * r + env.cell_size - 1e-9
        if kind == "packed":  # all within a few metres of one point
            assert float(np.hypot(*(xy - xy.mean(axis=0)).T).max()) < 4.0


def _check(runs) -> None:  # type: ignore[no-untyped-def]
    bad = [(r.scenario, r.kind, r.seed, r.outcome.line()) for r in runs]
    bad = [b for b, r in zip(bad, runs, strict=True) if r.outcome.name != "converged"]
    assert not bad
    assert sum(r.collisions for r in runs) == 0
    for r in runs:
        assert all(rec.on_vgvd and rec.blocked_by is None for rec in r.outcome.robots)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_simple_room", "aws_small_warehouse", "narrow_corridor"])
def test_small_battery_every_robot_deploys(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    _check(run_battery(sc, range(3)))


@pytest.mark.slow
def test_thirty_robots_packed_in_the_warehouse_deploy() -> None:
    # 0.3 m cells, 30 robots of 0.2 m packed. Seed 2 used to step back and forth for ever
    # (one order of the right of way for all pairs); with that mended, seed 3 waited for
    # ever for a neighbour to make room for a re-partition step that asks it to stay put.
    sc = load_scenario(SCENARIOS / "aws_small_warehouse.yaml", ["grid.cell_px=6"])
    _check(run_battery(sc, [2, 3], ["packed"], n_robots=30, jobs=2))


def test_robots_too_large_for_their_room_rest_pressed_against_each_other() -> None:
    # 8 robots of 0.3 m in the 3.8 m simple room: the optimum would have some closer than
    # the collision rule allows. Each one's descent step was held for ever by a neighbour
    # (``blocked``) and the neighbour gave way, only to want its room back: a 4-iteration
    # cycle to the iteration limit. Now a robot so pressed rests, and once every robot is
    # on the VGVD nobody gives way.
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml", ["robots.radius=0.3"])
    runs = run_battery(sc, [738], n_robots=8)
    _check(runs)
    assert max(r.iterations for r in runs) < 100


@pytest.mark.slow
def test_a_battery_in_two_processes_is_the_same_battery() -> None:
    sc = load_scenario(SCENARIOS / "narrow_corridor.yaml")
    assert run_battery(sc, range(1), jobs=2) == run_battery(sc, range(1))  # one run each


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_battery_every_robot_deploys_on_every_shipped_map(path: Path) -> None:
    # 10 uniform and 10 packed start placements per map, on both CPUs; the README gives the
    # counts of the larger battery in bench/bench_deadlock.py.
    _check(run_battery(load_scenario(path), range(100, 110), jobs=2))


def test_on_the_vgvd_nobody_gives_way_and_H_never_rises() -> None:
    from dsd.build import decision_rule
    from dsd.reference import run_reference

    sc = load_scenario(SCENARIOS / "aws_small_warehouse.yaml")
    env = build_environment(sc)
    rule = decision_rule(sc, env)
    for seed in range(4):
        starts = random_starts(
            env, 10, radius=sc.robots.radius, kind="packed", rng=np.random.default_rng(seed)
        )
        run = run_reference(env, starts, rule, max_iterations=600)
        assert run.converged
        for k in range(1, len(run.H)):
            if not all(env.vgvd[c] for c in run.cells[k - 1]):
                continue
            # a yield is the one step that may raise its robot's cell cost, and nobody
            # gives way once every robot is on the VGVD
            assert not any(d.mode == "yield" for d in run.decisions[k - 1]), (seed, k)
            assert run.H[k] <= run.H[k - 1] * (1 + 1e-12), (seed, k)
