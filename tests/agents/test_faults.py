"""Each fault model happens as configured.

The statistics are measured on the channel itself over 10^4 copies; the schedules and the
reproducibility on real runs (real Zenoh sessions on loopback, agents as tasks or processes).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.bus import MemoryNetwork
from agents.channel import Channel, ChannelStats
from agents.launch import run_distributed
from agents.world import World
from dsd import Environment, ScenarioError, build_environment, load_scenario
from dsd.scenario import FaultsSpec, LossSpec, PartitionSpec
from tests.agents.helpers import variant
from tests.conftest import SCENARIOS, shipped_reference


def binomial_ok(k: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(k - n * p) <= z * math.sqrt(max(n * p * (1 - p), 1e-12)) + 1


def flood(ch: Channel, n_msgs: int, receivers: int = 1) -> None:
    pos = np.zeros((receivers + 1, 2))
    for k in range(n_msgs):
        ch.send(0, k, float(k), list(range(receivers + 1)), pos)


# -- the channel, 10^4 copies ----------------------------------------------------------------
def test_gilbert_elliott_loss_rate_and_burst_length() -> None:
    ls = LossSpec.of("gilbert_elliott", p_good_bad=0.05, p_bad_good=0.25, loss_bad=1.0)
    ch = Channel(FaultsSpec(loss=ls), lockstep=True, seed=4, n=2)
    flood(ch, 20_000)
    got = sorted(ch.due(1, 1e9))  # type: ignore[type-var]
    lost = np.ones(20_000, bool)
    lost[np.asarray(got, dtype=int)] = False
    assert abs(lost.mean() - ls.mean) < 0.03  # stationary share: 1/6
    # bursts: mean run length of losses is 1 / p_bad_good = 4 (Bernoulli at 1/6 gives 1.2)
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    runs = edges[1::2] - edges[::2]
    assert 3.5 < runs.mean() < 4.5


def test_duplication_rate_and_duplicates_arrive() -> None:
    ch = Channel(FaultsSpec(duplicate=0.2), lockstep=False, seed=5)
    flood(ch, 10_000)
    assert binomial_ok(ch.stats.duplicated, 10_000, 0.2)
    got = ch.due(1, 1e9)
    assert len(got) == 10_000 + ch.stats.duplicated == ch.stats.delivered
    assert len(set(got)) == 10_000  # type: ignore[arg-type]


def test_line_of_sight_blocks_through_walls_only() -> None:
    free = np.ones((20, 20), bool)
    free[5:15, 10] = False  # a wall with gaps at both ends
    env = Environment.from_arrays(
        free, np.zeros_like(free), np.ones(free.shape), w1=10.0, w2=1.0, cell_size=0.5
    )
    ch = Channel(FaultsSpec(line_of_sight=True), lockstep=True, seed=0, n=3, env=env)
    pos = env.centres([(2, 5), (10, 15), (2, 15)])  # 1: behind the wall; 2: past its end
    ch.send(0, "x", 0.0, [0, 1, 2], pos)
    assert ch.due(1, 0.0) == [] and ch.due(2, 0.0) == ["x"]
    assert ch.stats.no_line_of_sight == 1


def test_partition_cuts_only_across_groups_while_active() -> None:
    part = PartitionSpec(groups=((0, 1), (2,)), start=10.0, end=20.0)
    ch = Channel(FaultsSpec(partitions=(part,)), lockstep=True, seed=0, n=4)
    pos = np.zeros((4, 2))
    for t in (5.0, 15.0, 25.0):
        ch.send(0, t, t, [0, 1, 2, 3], pos)
    assert ch.due(1, 1e9) == [5.0, 15.0, 25.0]  # same group
    assert ch.due(2, 1e9) == [5.0, 25.0]  # other group: cut while active
    assert ch.due(3, 1e9) == [5.0, 15.0, 25.0]  # in no group: hears everyone
    assert ch.stats.partitioned == 1


def test_localisation_noise_has_the_configured_spread(tmp_path: Path) -> None:
    sc = variant(tmp_path, "maze", faults={"localization": {"sigma": 0.1}})
    world = World(sc, MemoryNetwork().bus(), run="loc", clock="lockstep", out=None, seed=3)
    draws = np.array([world.localiser.localise(0)[1] for _ in range(10_000)]) - world.xy[0]
    assert np.all(np.abs(draws.mean(axis=0)) < 0.005)
    assert np.all(np.abs(draws.std(axis=0) - 0.1) < 0.005)
    cells = {world.localiser.localise(0)[0] for _ in range(200)}
    assert len(cells) > 1 and all(world.env.free[c] for c in cells)


def test_a_holding_robot_averages_its_fixes_and_a_moving_one_does_not(tmp_path: Path) -> None:
    from agents.belief import Fix
    from agents.messages import Command

    env = build_environment(variant(tmp_path, "maze"))
    free = [tuple(int(v) for v in c) for c in np.argwhere(env.free)]
    cell = next(c for c in free if all(env.free[n] for n in env.neighbours(c)))  # type: ignore[arg-type]
    x, y = (float(v) for v in env.centre(cell))  # type: ignore[arg-type]
    fix = Fix(env)
    assert fix.update(cell, (x + 0.3, y), 0.0) == (
        cell,
        (x + 0.3, y),
    )  # moving: each fix stands alone
    assert fix.update(cell, (x - 0.3, y), 0.0)[1] == (x - 0.3, y)
    fix.command(Command(0, 1, 1, cell, "rest"))
    rng = np.random.default_rng(0)
    errs = []
    for _n in range(400):
        z = (x + float(rng.normal(0, 0.25)), y + float(rng.normal(0, 0.25)))
        c, est = fix.update(cell, z, 0.0)
        errs.append(math.hypot(est[0] - x, est[1] - y))
    assert errs[-1] < 4 * 0.25 / math.sqrt(400) and c == cell  # sigma / sqrt(n), in its cell
    fix.command(Command(0, 2, 1, cell, "gradient"))
    assert fix.update(cell, (x + 0.2, y), 0.0)[1] == (x + 0.2, y)
    # fixes that agree give exactly that fix (a noise-free robot's belief is the truth)
    fix.command(Command(0, 1, 1, cell, "rest"))
    for _n in range(50):
        assert fix.update(cell, (x + 0.1, y - 0.2), 0.0) == (
            env.cell_of((x + 0.1, y - 0.2)),
            (x + 0.1, y - 0.2),
        )


def test_a_realtime_robot_tracks_itself_with_its_motion_and_its_fixes(tmp_path: Path) -> None:
    from agents.belief import Track
    from agents.messages import Command

    env = build_environment(variant(tmp_path, "maze"))
    free = [tuple(int(v) for v in c) for c in np.argwhere(env.free)]
    a = next(c for c in free if (c[0], c[1] + 1) in env.neighbours(c))  # type: ignore[arg-type]
    b = (a[0], a[1] + 1)
    pa, pb = (np.asarray(env.centre(c), float) for c in (a, b))  # type: ignore[arg-type]
    sigma, speed, dt = 0.25, 1.0, 0.05
    rng = np.random.default_rng(1)
    tr = Track(env, sigma, speed)
    tr.update(a, (float(pa[0]), float(pa[1])), 0.0)
    # holding: the belief converges on the true point
    for n in range(1, 201):
        z = pa + rng.normal(0, sigma, 2)
        c, est = tr.update(a, (float(z[0]), float(z[1])), n * dt)
    assert math.dist(est, pa) < 0.05 and c == a
    # moving to b at the speed limit: the belief follows the motion, not the noise
    tr.command(Command(0, 1, 1, b, "gradient"))
    t, truth, errs = 200 * dt, pa.copy(), []
    for _n in range(40):
        t += dt
        d = pb - truth
        truth = truth + d * min(1.0, speed * dt / max(float(np.hypot(*d)), 1e-12))
        z = truth + rng.normal(0, sigma, 2)
        c, est = tr.update(a, (float(z[0]), float(z[1])), t)
        errs.append(math.dist(est, truth))
    assert max(errs[-10:]) < 0.5 * sigma and c == b


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("seed", [0, 1])
async def test_noise_of_half_a_cell_still_comes_to_rest_safely(tmp_path: Path, seed: int) -> None:
    # Before robots averaged their fixes at rest and the world took "stay" as no motion, no
    # such run came to rest (the believed cell kept changing and the world drove the robot
    # there) and the simple room saw 11-22 interferences. Since the collision rule takes
    # each position as uncertain by sigma (and so gives no right of way) such runs take
    # longer: 184-433 iterations in seeds 0-3 (before: 164-173), so more than the
    # scenario's 400.
    sc = variant(
        tmp_path,
        "paper_simple_room",
        faults={"localization": {"sigma": 0.026}},
        run={"max_iterations": 1000},
    )
    s, _w = await run_distributed(sc, out=None, clock="lockstep", seed=seed)
    ref, _run, _env = shipped_reference("paper_simple_room")
    assert s.converged
    assert s.collisions == 0 and s.interferences == 0
    assert s.H_final <= 1.05 * ref.H_final


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("seed", [0, 1, 2])
async def test_under_the_realtime_worlds_kinematics_too(tmp_path: Path, seed: int) -> None:
    # The realtime world (disc motion, fixes every tick, agents on their own jittered rate),
    # on the virtual clock so that the run is the same every time and takes seconds, not the
    # minutes of wall time that a noisy run needs to come to rest. Without the motion-model
    # filter no such run came to rest (after 30 s each robot still wandered over 28-36
    # cells); with it, seeds 0-2 come to rest after 103, 92 and 58 s (simulated).
    sc = variant(
        tmp_path,
        "paper_simple_room",
        faults={"localization": {"sigma": 0.026}},
        runtime={"max_time": 200},
    )
    s, _w = await run_distributed(sc, out=None, clock="virtual", seed=seed)
    ref, _run, _env = shipped_reference("paper_simple_room")
    assert s.converged, s.stop_reason
    assert s.collisions == 0 and s.interferences == 0
    assert s.H_final <= 1.05 * ref.H_final
    assert s.extra["messages"]["world_dropped"] == {}  # no fix-based pose taken for a lie


# -- the schedule is checked when the scenario loads -----------------------------------------
@pytest.mark.parametrize(
    ("faults", "key", "words"),
    [
        (
            {"robots": [{"robot": 1, "at": 5, "do": "restart"}]},
            "faults.robots[0].do",
            "crashed robot",
        ),
        (
            {"robots": [{"robot": 1, "at": 5, "do": "crash"}, {"robot": 1, "at": 9, "do": "join"}]},
            "faults.robots[1].do",
            "first event",
        ),
        ({"robots": [{"robot": 9, "at": 5, "do": "crash"}]}, "faults.robots", "does not exist"),
        ({"robots": [{"robot": 1, "at": 5, "do": "explode"}]}, "faults.robots[0].do", "crash"),
        (
            {"partitions": [{"groups": [[0, 1], [1, 2]], "start": 1}]},
            "faults.partitions[0].groups[1]",
            "two groups",
        ),
        (
            {"partitions": [{"groups": [[0], [1]], "start": 5, "end": 2}]},
            "faults.partitions[0].end",
            "after start",
        ),
        ({"loss": {"model": "gilbert_elliott", "p_good_bad": 0.1}}, "faults.loss.p_bad_good", ""),
    ],
)
def test_fault_schedule_errors_name_file_and_key(
    tmp_path: Path, faults: dict, key: str, words: str
) -> None:
    with pytest.raises(ScenarioError) as ei:
        variant(tmp_path, "maze", faults=faults)
    assert ei.value.key == key and words in str(ei.value)
    assert "maze-variant.yaml" in str(ei.value)


# -- real runs -----------------------------------------------------------------------------
FAULTY = {
    "delay": {"fixed": 0, "jitter": "uniform", "low": 0, "high": 2},
    "loss": 0.2,
    "duplicate": 0.1,
}


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_seed_reproduces_a_faulty_lockstep_run_exactly(tmp_path: Path) -> None:
    sc = variant(tmp_path, "maze", faults=FAULTY)
    a, wa = await run_distributed(sc, out=None, clock="lockstep", seed=11)
    b, wb = await run_distributed(sc, out=None, clock="lockstep", seed=11)
    c, _ = await run_distributed(sc, out=None, clock="lockstep", seed=12)
    assert a.H == b.H and a.H != c.H
    assert all(
        np.array_equal(p, q)
        for p, q in zip(wa.recorder.positions, wb.recorder.positions, strict=True)
    )
    m = a.extra["messages"]
    channel = ChannelStats().as_dict()  # the channel's counts (not the mailbox's timing)
    assert {k: m[k] for k in channel} == {k: b.extra["messages"][k] for k in channel}
    # what the channel says it did is what the agents saw
    assert m["agent_copies_received"] == m["delivered"]
    assert binomial_ok(m["lost"], m["copies"], 0.2)
    assert binomial_ok(m["duplicated"], m["copies"] - m["lost"], 0.1)
    assert a.collisions == 0 and a.interferences == 0 and a.converged


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("agents", ["tasks", "processes"])
async def test_scheduled_crash_then_restart(tmp_path: Path, agents: str) -> None:
    events = [{"robot": 3, "at": 10, "do": "crash"}, {"robot": 3, "at": 30, "do": "restart"}]
    sc = variant(tmp_path, "maze", faults={"robots": events})
    s, world = await run_distributed(sc, out=None, clock="lockstep", agents=agents)
    assert s.extra["crashes"][0] == {
        "robot": 3,
        "iteration": 10,
        "time": 10.0,
        "cause": "scheduled crash",
    }
    log = [(e["robot"], e["event"], e["iteration"]) for e in s.extra["faults"]]
    assert (3, "crash", 10) in log and (3, "restart requested", 30) in log
    joined = [e for e in s.extra["faults"] if e["event"] == "joined"]
    assert joined and joined[0]["iteration"] >= 30
    # the robot stood still (out of the arena) while down, then moved on
    pos = world.recorder.positions
    assert all(np.array_equal(pos[k][3], pos[10][3]) for k in range(10, 30))
    assert s.converged and s.collisions == 0 and s.interferences == 0
    assert sorted(s.extra["byes"]) == [0, 1, 2, 3]
    if agents == "processes":
        rcs = [p.returncode for p in world.processes]  # type: ignore[attr-defined]
        assert rcs.count(-9) == 1 and rcs.count(0) == 4  # the first robot 3 was SIGKILLed


@pytest.mark.slow
@pytest.mark.asyncio
async def test_freeze_and_late_join(tmp_path: Path) -> None:
    events = [
        {"robot": 1, "at": 3, "do": "freeze"},
        {"robot": 1, "at": 15, "do": "unfreeze"},
        {"robot": 2, "at": 8, "do": "join"},
    ]
    sc = variant(tmp_path, "maze", faults={"robots": events})
    s, world = await run_distributed(sc, out=None, clock="lockstep")
    pos = world.recorder.positions
    assert all(np.array_equal(pos[k][1], pos[3][1]) for k in range(3, 15))  # frozen: still
    assert not np.array_equal(pos[-1][1], pos[3][1])  # and moving again afterwards
    joined = [e for e in s.extra["faults"] if e["event"] == "joined"]
    assert [(e["robot"], e["iteration"]) for e in joined] == [(2, 8)]
    assert s.extra["messages"]["world_dropped"].get("from_frozen", 0) == 0  # it was silent
    assert s.converged and s.collisions == 0 and s.interferences == 0


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_crash_does_not_end_the_run_while_its_ghost_blocks_the_survivors(
    tmp_path: Path,
) -> None:
    # The office with robot 3 crashing at iteration 46 used to end "at rest after 62
    # iterations" with H* 1.129e5: the dead robot's last pose blocked every survivor for the
    # few iterations before it expired, just long enough for the rest test. A robot held
    # back is not at rest, so the run now goes on and ends where a crash at 45 or 50 does.
    ends = {}
    for at in (45, 46):
        sc = variant(
            tmp_path, "paper_office", faults={"robots": [{"robot": 3, "at": at, "do": "crash"}]}
        )
        s, _ = await run_distributed(sc, out=None, clock="lockstep")
        assert s.outcome == "converged" and s.collisions == 0 and s.interferences == 0
        assert [r["robot"] for r in s.extra["final"] if not r["alive"]] == [3]
        ends[at] = s.H_final
    assert ends[46] == pytest.approx(ends[45], rel=1e-3)
    assert ends[46] < 9e4  # not the early 1.129e5


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("seed", [0, 5])
async def test_packed_starts_under_loss_and_delay_stay_safe(tmp_path: Path, seed: int) -> None:
    # Ten robots packed at the minimum spacing, 20 % loss and 1-3 iterations of delay: every
    # robot decides from stale, partial information. Before robots knew where the others
    # started (from the bootstrap) they moved blind for the first iterations and the world
    # had to stop 10-12 moves per run.
    from dsd.build import build_environment
    from dsd.stress import random_starts

    base = load_scenario(SCENARIOS / "aws_small_warehouse.yaml")
    env = build_environment(base)
    rng = np.random.default_rng([seed, 1])
    starts = random_starts(env, base.n_robots, radius=base.robots.radius, kind="packed", rng=rng)
    sc = variant(
        tmp_path,
        "aws_small_warehouse",
        robots={"positions": [[float(x), float(y)] for x, y in env.centres(starts)]},
        faults={"loss": 0.2, "delay": {"fixed": 1, "jitter": "uniform", "low": 0, "high": 2}},
    )
    s, _ = await run_distributed(sc, out=None, clock="lockstep", seed=seed)
    assert s.collisions == 0 and s.interferences == 0
    assert s.outcome == "converged"
