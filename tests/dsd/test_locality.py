"""Local decisions (issue 12): the place index, the reusable search scratch, the shared
tessellation and the plan cache's reach give the same decisions as looking at everything."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsd import Environment, build_environment, load_scenario
from dsd import _kernels as K
from dsd.build import decision_rule
from dsd.crowd import Crowd
from dsd.decision import PlanCache, RobotView, decide
from dsd.dijkstra import _scratch, local_search, modified_dijkstra, search
from dsd.errors import GraphError
from dsd.methods import decision_environment
from dsd.neighbours import _local_relevant, own_search, relevant_sources
from dsd.reference import decide_all
from dsd.stress import random_starts

from .helpers import random_env, random_sources

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("like", ["none", "same cells", "a cell changed"])
@pytest.mark.parametrize("n", [6, 60])  # a small crowd tests every robot, a large one a strip
@pytest.mark.parametrize("seed", range(6))
def test_near_is_a_brute_force_range_query(seed: int, n: int, like: str) -> None:
    """Also for a crowd built like an earlier one (an agent's next decision: what depends
    on cells taken from it when no cell changed), whose earlier answers were asked for."""
    env = random_env(seed, 30, 40)
    rng = np.random.default_rng(seed)
    cells = random_sources(env, seed, n)

    def views_at(cells: list[tuple[int, int]]) -> list[RobotView]:
        return [
            RobotView(
                i,
                c,
                position=tuple(env.centre(c) + rng.normal(0, 0.2, 2)) if i % 3 == 0 else None,
                uncertainty=float(rng.random()) if i % 4 == 0 else 0.0,
            )
            for i, c in enumerate(cells)
        ]

    earlier = None
    if like != "none":
        earlier = Crowd(env, views_at(cells))
        for k in range(n):  # answers kept for the points a decision asks about
            for by in ("cell", "position"):
                earlier.near(earlier.centres[k], 3.0, by=by)
        if like == "a cell changed":
            cells = [*cells[1:], cells[0]]
    views = views_at(cells)
    crowd = Crowd(env, views, like=earlier)
    if earlier is not None:  # the arrays are shared only when no cell changed
        assert (crowd.centres is earlier.centres) == (like == "same cells")
    for _ in range(40):
        p = rng.random(2) * (env.shape[1] * env.cell_size, env.shape[0] * env.cell_size)
        r = float(rng.random() * 8)
        skip = {int(i) for i in rng.choice(len(views), 3)}
        for by, pts in (("cell", crowd.centres), ("position", crowd.xy)):
            for on in (False, True):
                want = [
                    k
                    for k in range(len(views))
                    if np.hypot(*(pts[k] - p)) < r
                    and views[k].id not in skip
                    and (env.vgvd[views[k].cell] or not on)
                ]
                assert crowd.near(p, r, exclude=skip, by=by, on_vgvd=on).tolist() == want
    for k in range(n):  # the points asked about before
        for by, pts in (("cell", crowd.centres), ("position", crowd.xy)):
            want = [j for j in range(n) if np.hypot(*(pts[j] - crowd.centres[k])) < 3.0]
            assert crowd.near(crowd.centres[k], 3.0, by=by).tolist() == want


def test_a_crowd_names_the_robot_at_fault() -> None:
    env = random_env(0)
    with pytest.raises(GraphError, match="robot 7 cell"):
        Crowd(env, [RobotView(1, (0, 0)), RobotView(7, (0, 999))])
    with pytest.raises(GraphError, match="distinct"):
        Crowd(env, [RobotView(1, (0, 0)), RobotView(1, (1, 1))])


@pytest.mark.parametrize("seed", range(8))
def test_local_search_equals_the_whole_grid_search_and_leaves_its_scratch_clean(
    seed: int,
) -> None:
    env = random_env(seed, 28, 33)
    rng = np.random.default_rng(seed)
    src_cells = random_sources(env, seed, 5)
    src = np.array([env.flat(c) for c in src_cells], dtype=np.int64)
    V = env.shape[0] * env.shape[1]
    blocked = np.zeros(V, bool)
    blocked[rng.choice(V, V // 10, replace=False)] = True
    target = np.zeros(V, bool)
    target[rng.choice(V, 12, replace=False)] = True
    for mode in (K.MODE_FULL, K.MODE_OWN_CELL, K.MODE_FIRST_TARGET, K.MODE_SETTLE_TARGETS):
        whole = search(env, src_cells, me=0, mode=mode, target=target, blocked=blocked)
        loc = local_search(
            env,
            src,
            me=0,
            mode=mode,
            targets=np.flatnonzero(target),
            blocked=np.flatnonzero(blocked),
        )
        done = np.flatnonzero(whole.done)
        assert np.array_equal(loc.verts, done)
        assert np.array_equal(loc.dist, whole.dist[done])
        assert np.array_equal(loc.owner, whole.owner[done])
        assert np.array_equal(loc.first, whole.first[done])
        assert loc.hit == whole.hit
        sc = _scratch(env)
        assert (sc.dist == np.iinfo(np.int64).max).all() and (sc.owner == -1).all()
        assert not sc.done.any() and not sc.mark.any() and (sc.first == -1).all()


@pytest.mark.parametrize("seed", range(10))
def test_the_shared_tessellation_is_each_robots_own_search(seed: int) -> None:
    """Bit for bit: cell, gradient, cell cost and next cell of every robot on the VGVD."""
    env = random_env(seed, 30, 36, p_vgvd=0.35)
    cells = random_sources(env, seed, 14)
    crowd = Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)], shared=True)
    on = [i for i, c in enumerate(cells) if env.vgvd[c]]
    for i in on:
        mine = crowd.own_cells().of(i)
        res, _ = relevant_sources(env, cells[i], i, [(j, cells[j]) for j in on if j != i])
        full = modified_dijkstra(
            env,
            [cells[i]] + [cells[j] for j in on if j != i],
            0,
            ids=[i] + [j for j in on if j != i],
        )
        for other in (res, full):
            assert np.array_equal(mine.cell_vertices(), other.cell_vertices())
            assert np.array_equal(mine.cell_distances(), other.cell_distances())
            assert mine.gradient.tobytes() == other.gradient.tobytes()
            assert mine.cell_cost == other.cell_cost
            assert mine.next_cell == other.next_cell


@pytest.mark.parametrize("seed", range(8))
def test_own_search_looks_near_yet_picks_the_sources_a_look_at_all_picks(seed: int) -> None:
    """The crowd's own search finds the nearest candidates and the claimants by place
    queries; the list-based filter sorts every candidate. Same sources in the same order,
    so the same cell, from the robot's cell and from steps it might take (not its crowd
    cell: the re-partition price searches from there)."""
    env = random_env(seed, 40, 48, p_vgvd=0.35)
    cells = random_sources(env, seed, 40)
    crowd = Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)])
    on = [j for j, c in enumerate(cells) if env.vgvd[c]]
    for i in range(len(cells)):
        for at in (cells[i], *env.neighbours(cells[i])[:2]):
            res, used = _local_relevant(env, crowd, i, at, "line17")
            want, ids = relevant_sources(env, at, i, [(j, cells[j]) for j in on if j != i])
            assert used == ids
            assert np.array_equal(res.cell_vertices(), want.cell_vertices())
            assert np.array_equal(res.cell_distances(), want.cell_distances())
            assert res.gradient.tobytes() == want.gradient.tobytes()
            assert res.next_cell == want.next_cell
            shaped = own_search(env, crowd, i, at).shaped
            far = [float(np.hypot(*(env.centre(cells[j]) - env.centre(at)))) for j in ids[1:]]
            assert shaped == max(far, default=0.0)


@pytest.mark.parametrize("name", ["maze", "narrow_corridor", "paper_simple_room"])
def test_cached_plans_and_shared_cells_decide_as_a_plain_look_at_everything(name: str) -> None:
    """Packed starts, 60 iterations: the reference engine (shared crowd, plan caches whose
    reach leaves far robots out), every robot deciding alone from a list of views with a
    cache of its own (as an agent does: plans and prices kept while the robots they rely
    on stay), and with no cache, take the same decisions. A cache reach that forgot the
    robots shaping a cell failed this on the maze."""
    sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    env = build_environment(sc)
    rule = decision_rule(sc, env)
    denv = decision_environment(env, sc.method)
    for seed in range(2):
        rng = np.random.default_rng([seed, 1])
        n = len(sc.robots.starts)
        cells = random_starts(env, n, radius=sc.robots.radius, kind="packed", rng=rng)
        ids = list(range(len(cells)))
        caches = [PlanCache() for _ in ids]
        own = [PlanCache() for _ in ids]
        for it in range(1, 61):
            shared = decide_all(denv, cells, ids, rule, caches, round=it)
            views = [RobotView(i, c) for i, c in zip(ids, cells, strict=True)]
            alone = [
                decide(denv, v, views[:k] + views[k + 1 :], rule, round=it)
                for k, v in enumerate(views)
            ]
            cached = [
                decide(denv, v, views[:k] + views[k + 1 :], rule, own[k], round=it)
                for k, v in enumerate(views)
            ]
            assert shared == alone == cached, f"{name} seed {seed} iteration {it}"
            cells = [d.target for d in shared]


def test_remembered_region_costs_are_the_costs(monkeypatch: pytest.MonkeyPatch) -> None:
    import dsd.cost as cost

    env = random_env(7, 30, 40)
    free = np.flatnonzero(env.free.ravel())
    rng = np.random.default_rng(7)
    cells = [tuple(int(x) for x in np.unravel_index(v, env.shape)) for v in free[:5]]
    regions = [np.sort(rng.choice(free, 40, replace=False)) for _ in range(6)]
    monkeypatch.setattr(cost, "_REGION_KEEP", 8)  # small: entries get pushed out
    for _ in range(3):
        for c in cells:
            for r in regions:
                assert cost.region_cost(env, c, r) == cost._region_cost(env, c, r, None)
    assert len(cost._REGION_MEMO[env]) <= 8


def _free_cells(env: Environment) -> list[tuple[int, int]]:
    """Every free cell of ``env``, row by row."""
    return [(int(r), int(c)) for r, c in np.argwhere(env.free)]


def _a_step(
    env: Environment, cells: list[tuple[int, int]], rng: np.random.Generator
) -> tuple[int, tuple[int, int]] | None:
    """A random robot and a random VGVD step of it, or None where the robot drawn is off
    the VGVD or has no such step."""
    me = int(rng.integers(len(cells)))
    steps = [c for c in env.neighbours(cells[me]) if env.vgvd[c]]
    if not env.vgvd[cells[me]] or not steps:
        return None
    return me, steps[int(rng.integers(len(steps)))]


def _same_cell(a: object, b: object) -> bool:
    return (
        np.array_equal(a.cell_vertices(), b.cell_vertices())  # type: ignore[attr-defined]
        and np.array_equal(a.cell_distances(), b.cell_distances())  # type: ignore[attr-defined]
        and a.gradient.tobytes() == b.gradient.tobytes()  # type: ignore[attr-defined]
        and a.next_cell == b.next_cell  # type: ignore[attr-defined]
        and a.cell_cost == b.cell_cost  # type: ignore[attr-defined]
    )


@pytest.mark.parametrize("seed", range(6))
def test_a_cell_stays_while_its_bordering_robots_stay_and_no_robot_may_claim_it(
    seed: int,
) -> None:
    """What a kept plan rests on (:class:`dsd.neighbours.OwnSearch`), tried against a fresh
    search: one robot at a time moves anywhere (onto the VGVD or off it, or away). Whenever
    it borders neither the cell before nor, where it lands, might claim part of it, the
    fresh cell is the same, bit for bit. Both kinds of move occur, and moves of bordering
    robots do change cells (the rule is not idle)."""
    from dsd.neighbours import ClaimBound

    env = random_env(seed, 34, 40, p_vgvd=0.35)
    cells = random_sources(env, seed, 16)
    free = _free_cells(env)
    rng = np.random.default_rng([seed, 5])
    kept = changed_by_bordering = 0
    for trial in range(200):
        crowd = Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)])
        me = int(rng.integers(len(cells)))
        if not env.vgvd[cells[me]]:
            continue
        before = own_search(env, crowd, me, cells[me])
        claims = ClaimBound(env, before.result)
        j = int(rng.choice([k for k in range(len(cells)) if k != me]))
        moved = list(cells)
        moved[j] = free[int(rng.integers(len(free)))]
        gone = trial % 7 == 0  # or it leaves the crowd altogether
        views = [RobotView(i, c) for i, c in enumerate(moved) if not (gone and i == j)]
        after = own_search(env, Crowd(env, views), me, cells[me])
        claims_there = (
            not gone and env.vgvd[moved[j]] and bool(claims.may_claim(env.centres([moved[j]]))[0])
        )
        if j not in before.bordering and not claims_there and before.result.cell_vertices().size:
            assert _same_cell(before.result, after.result), f"trial {trial}"
            kept += 1
        elif j in before.bordering and not _same_cell(before.result, after.result):
            changed_by_bordering += 1
        cells = moved if rng.uniform() < 0.5 else cells  # wander on now and then
    assert kept >= 15 and changed_by_bordering >= 5, (kept, changed_by_bordering)


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_a_kept_repartition_price_is_the_price(seed: int, shared: bool) -> None:
    """:class:`dsd.repartition.Reliance`: one robot moves anywhere; whenever the price of a
    robot's step relies on nothing it changed, pricing it afresh gives the same change of
    H* and the same robots touched. Also where a shared crowd prices from its tessellation
    (its price relies on the final owners next to the step's cell)."""
    from dsd.repartition import priced_gain

    env = random_env(seed, 34, 40, p_vgvd=0.35)
    cells = random_sources(env, seed, 14)
    free = _free_cells(env)
    rng = np.random.default_rng([seed, 6])
    kept = 0
    for trial in range(80):
        crowd = Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)], shared=shared)
        drawn = _a_step(env, cells, rng)
        if drawn is None:
            continue
        me, step = drawn
        gain, relies = priced_gain(env, crowd, me, step)
        if relies is None:
            continue
        j = int(rng.choice([k for k in range(len(cells)) if k != me]))
        moved = list(cells)
        moved[j] = free[int(rng.integers(len(free)))]
        again, _ = priced_gain(
            env, Crowd(env, [RobotView(i, c) for i, c in enumerate(moved)], shared=shared), me, step
        )
        spoilt = env.vgvd[moved[j]] and relies.spoilt_by(env, env.centres([moved[j]]))
        if j not in relies.robots and not spoilt:
            assert (again.delta, again.before, again.touched) == (
                gain.delta,
                gain.before,
                gain.touched,
            ), f"trial {trial}"
            kept += 1
        cells = moved if rng.uniform() < 0.5 else cells
    assert kept >= 10, kept


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_claim_bound_is_the_numpy_one_bit_for_bit(seed: int) -> None:
    """The claim bound, its reach and the claim test are compiled loops; they must give
    the floats the array expressions of the bound's definition give (a robot's sources,
    and so every kept plan's reach, follow from them), and the test must be the plain
    test of every candidate against every vertex."""
    from dsd.neighbours import ClaimBound, vgvd_distance

    env = random_env(seed, 34, 40, p_vgvd=0.35)
    cells = random_sources(env, seed, 9)
    res = own_search(env, Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)]), 0, cells[0])
    verts, dist = res.result.cell_vertices(), res.result.cell_distances()
    R, C = env.shape
    s = env.cell_size
    x = ((verts % C) + 0.5) * s
    y = (R - verts // C - 0.5) * s
    slack = dist - (env.w1 - env.w2) * vgvd_distance(env).ravel()[verts]
    bound = slack * (1 + 1e-9) + 1e-12
    cb = ClaimBound(env, res.result)
    for got, want in ((cb.x, x), (cb.y, y), (cb.bound, bound)):
        assert got.tobytes() == want.tobytes()
    centre = env.centre(cells[0])
    want_reach = float(np.max(np.hypot(x - centre[0], y - centre[1]) + bound / env.w2))
    assert cb.reach(centre) == want_reach
    rng = np.random.default_rng(seed)
    ang, rad = rng.random(300) * 2 * np.pi, rng.random(300) * 1.5 * want_reach
    pts = centre + np.column_stack([np.cos(ang), np.sin(ang)]) * rad[:, None]
    plain = (env.w2 * np.hypot(x[None] - pts[:, :1], y[None] - pts[:, 1:]) <= bound[None]).any(1)
    assert cb.may_claim(pts).tolist() == plain.tolist() and 0 < plain.sum() < len(pts)
    assert cb.any_claim(pts) and not cb.any_claim(pts[~plain])


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_a_price_does_not_change_with_robots_beyond_what_it_depends_on(
    seed: int, shared: bool
) -> None:
    """:attr:`dsd.repartition.Gain.depends`, which keys a kept price: a robot that stays
    farther than it from the pricing robot, before and after it moves, leaves the price
    as it was (on a map large enough for prices not to depend on every robot)."""
    from dsd.repartition import priced_gain

    env = random_env(seed, 60, 80, p_vgvd=1.0)  # W1 costs no longer reach across the map
    cells = random_sources(env, seed, 40)
    free = _free_cells(env)
    rng = np.random.default_rng([seed, 7])
    beyond = 0
    for trial in range(60):
        crowd = Crowd(env, [RobotView(i, c) for i, c in enumerate(cells)], shared=shared)
        drawn = _a_step(env, cells, rng)
        if drawn is None:
            continue
        me, step = drawn
        gain, _ = priced_gain(env, crowd, me, step)
        centre = env.centre(cells[me])
        far = [
            j for j in range(len(cells))
            if j != me and np.hypot(*(env.centre(cells[j]) - centre)) > gain.depends
        ]  # fmt: skip
        if not far:
            continue
        j = far[int(rng.integers(len(far)))]
        land = [c for c in free if np.hypot(*(env.centre(c) - centre)) > gain.depends]
        moved = list(cells)
        moved[j] = land[int(rng.integers(len(land)))]
        views = [RobotView(i, c) for i, c in enumerate(moved)]
        again, _ = priced_gain(env, Crowd(env, views, shared=shared), me, step)
        assert (again.delta, again.before, again.touched) == (
            gain.delta,
            gain.before,
            gain.touched,
        ), f"trial {trial}"
        beyond += 1
        cells = moved
    assert beyond >= 10, beyond
