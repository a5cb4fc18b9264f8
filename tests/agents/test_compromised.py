"""A compromised robot, holding its own key, can neither exhaust nor stall the world, nor
make it tell a false story (issue 34, items 3 to 5).

The compromised agent is the real :class:`agents.robot.RobotAgent` with one method replaced
for robot 1 (what it sends, not how the runtime works, is what these tests are about); the
world, the links and the other agents are the real ones over Zenoh.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import pytest

from agents import keys
from agents.auth import seal_counted
from agents.launch import run_distributed
from agents.messages import Beat, Command, Pose, encode
from agents.robot import RobotAgent
from agents.transport import open_bus
from agents.world import World
from agents.world.arena import Arena
from agents.world.clocks import MISSED_STEPS
from agents.world.links import MAX_UP_BYTES
from agents.world.localisation import Localiser
from dsd import build_environment, load_scenario, run_scenario_reference, start_cells
from tests.agents.helpers import until_iteration
from tests.conftest import SCENARIOS

MEGABYTE_BEATS = 300


@pytest.mark.slow
@pytest.mark.asyncio
async def test_correctly_tagged_megabytes_never_reach_the_worlds_mailbox(tmp_path: Path) -> None:
    """Item 3: 2 740 tagged 1 MB heartbeats took the world to 1.86 GiB, queued before their
    size was looked at. Now each is dropped on the transport thread, unread and unqueued."""
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml")
    sent = threading.Event()

    def flood(world: World) -> None:
        bus = open_bus(mode="client", connect=world.endpoint)
        try:
            until_iteration(world, 2, poll=0.005)
            assert world.keys is not None
            key = keys.up(world.run_id, 1)
            body = encode(Beat(1)) + bytes(1 << 20)  # a beat, padded to a megabyte
            for i in range(MEGABYTE_BEATS):
                bus.publish(key, seal_counted(world.keys[1], key, 2**40 + i, body))
            sent.set()
        finally:
            bus.close()

    summary, _world = await run_distributed(
        sc,
        out=tmp_path / "run",
        clock="lockstep",
        on_ready=lambda w: threading.Thread(target=flood, args=(w,), daemon=True).start(),
    )
    assert sent.is_set()
    m = summary.extra["messages"]
    assert m["world_dropped"].get("oversized") == MEGABYTE_BEATS
    assert m["world_mailbox_dropped"] == 0 and summary.extra["crashes"] == []
    run_scenario_reference(sc, tmp_path / "ref")
    got = (tmp_path / "run" / "trajectories.csv").read_bytes()
    assert got == (tmp_path / "ref" / "trajectories.csv").read_bytes()


def test_no_message_a_robot_sends_comes_near_the_size_limit() -> None:
    big_bye_stats = {f"counter_number_{i:02d}": 2**62 for i in range(30)}
    from agents.messages import Bye, Decided

    for msg in (
        Bye(9999, big_bye_stats),
        Decided(
            9999,
            2**60,
            2**40,
            1e300,
            (99999, 99999),
            (-1e300, 1e300),
            (99999, 99999),
            "to_vgvd",
            9999,
        ),
        Pose(9999, 2**60, 2**40, 1e300, (99999, 99999), (-1e300, 1e300)),
    ):
        assert len(encode(msg)) + 8 + 16 < MAX_UP_BYTES / 8  # counter and tag


def _silent(orig: Any) -> Any:
    """Robot 1 says hello and beats (its heartbeat thread runs) but never sends a pose or a
    command; the others run as they do."""

    async def loop(self: RobotAgent, box: Any) -> None:
        if self.robot != 1:
            return await orig(self, box)
        while True:
            for data in await box.get_all():
                msg = self._take(data)
                if type(msg).__name__ == "Stop":
                    return

    return loop


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("clock", ["lockstep", "virtual"])
async def test_a_robot_that_only_beats_is_crashed_and_the_run_goes_on(
    tmp_path: Path, clock: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Item 4: hello and heartbeats, never a pose or a command, held every iteration for the
    step timeouts (600 iterations would have taken 3.3 h). After MISSED_STEPS misses in a
    row the robot is crashed, and the run ends as the other robots deploy."""
    name = "_lockstep" if clock == "lockstep" else "_virtual"
    monkeypatch.setattr(RobotAgent, name, _silent(getattr(RobotAgent, name)))
    sc = load_scenario(
        SCENARIOS / "paper_simple_room.yaml",
        ["runtime.step_timeout=1", "runtime.settle_time=2.0", "runtime.max_time=300"],
    )
    summary, _w = await run_distributed(sc, out=None, clock=clock)
    crashes = summary.extra["crashes"]
    assert [(c["robot"], c["cause"]) for c in crashes] == [(1, "unresponsive")], crashes
    assert summary.extra["timeouts"] == MISSED_STEPS
    assert summary.converged and summary.collisions == 0, summary.stop_reason


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_robot_that_says_it_yields_to_a_far_robot_blames_nobody(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Item 5: a compromised robot reporting every command as ``yield`` to a robot far from
    it ended the run ``deadlocked (held back: 1 by 0)``. A claim the truth cannot bear is
    dropped: the run ends on what the robots did, and nobody is blamed."""
    orig = RobotAgent._decide

    def lying(self: RobotAgent, **kw: bool) -> object:
        cmd = orig(self, **kw)
        m = self.mind
        if self.robot != 1 or m is None or m.xy is None or not isinstance(cmd, Command):
            return cmd
        known, xy = m.neighbours.known, m.xy
        far = max(known, key=lambda j: math.dist(known[j].xy, xy), default=0)
        return Command(1, cmd.seq, cmd.k, m.cell, "yield", far)

    monkeypatch.setattr(RobotAgent, "_decide", lying)
    sc = load_scenario(SCENARIOS / "paper_office.yaml")
    summary, _w = await run_distributed(sc, out=None, clock="lockstep")
    assert summary.outcome != "deadlocked"
    assert summary.extra["messages"]["world_dropped"].get("misreported", 0) > 0
    assert all(r["blocked_by"] is None for r in summary.extra["final"]), summary.extra["final"]
    assert summary.collisions == 0 and summary.interferences == 0


def test_a_pose_stamped_at_another_time_than_its_tick_is_refused() -> None:
    """Item 5: a pose of time 1e300 made neighbours keep a dead robot's pose for ever."""
    sc = load_scenario(SCENARIOS / "maze.yaml")
    env = build_environment(sc)
    starts = [(int(r), int(c)) for r, c in start_cells(sc, env)]
    for clock in ("lockstep", "realtime"):
        loc = Localiser(
            env, Arena(env, starts, sc.robots.radius), sigma=0.0, seed=0, clock=clock, keep=4
        )
        tick = loc.tick(1, 7, 7.0)
        pose = Pose(1, 5, 7, tick.time, tick.cell, tick.xy)
        assert loc.plausible(1, pose)
        for t in (1e300, 6.0, 7.5):
            assert not loc.plausible(1, Pose(1, 5, 7, t, tick.cell, tick.xy))
