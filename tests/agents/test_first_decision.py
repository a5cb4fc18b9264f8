"""A realtime run is not at rest before every robot has decided: on a machine too busy for
the agents' first decisions within ``runtime.settle_time``, the robots stood still only
because none had decided, and the run ended there (300 agents as tasks of one process:
``stuck`` after 6.5 s of world time, no robot having moved)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

import agents.robot as robot_mod
from agents.launch import run_distributed
from dsd import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.slow
@pytest.mark.asyncio
async def test_slow_first_decisions_do_not_end_a_realtime_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    orig = robot_mod.RobotAgent._decide
    first: set[int] = set()

    def slow_first(self: robot_mod.RobotAgent, **kw: bool) -> object:
        if self.robot not in first:  # each first decision outlasts the settle time
            first.add(self.robot)
            time.sleep(1.0)
        return orig(self, **kw)

    monkeypatch.setattr(robot_mod.RobotAgent, "_decide", slow_first)
    sc = load_scenario(
        SCENARIOS / "paper_simple_room.yaml", ["runtime.settle_time=0.5", "runtime.max_time=20"]
    )
    s, world = await run_distributed(sc, out=None, clock="realtime")
    # the five first decisions take 5 s on the one decision thread, then the robots move (the
    # room takes about 80 s to rest in realtime); before, it ended at once, "stuck"
    assert s.outcome != "stuck" and s.extra["loop_s"] > 5.0, (s.outcome, s.extra["loop_s"])
    assert sorted(world.last) == list(range(world.n))  # every robot decided
    assert s.H_final < s.H[0] and s.collisions == 0  # and they deployed
