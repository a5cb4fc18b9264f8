"""A stranger with no key who knows only the documented key expressions (issue 34, items 1
and 2) cannot stop a run through Zenoh's query and liveliness semantics.

- **The bootstrap.** A queryable of the stranger's on ``dsd/*/world/env`` answers every query
  a little after the world, with a fresh timestamp. Zenoh's default consolidation kept one
  reply per key, the stranger's, so every agent saw only a reply with a wrong tag and no run
  started ("only 0 of N agents joined").
- **Liveliness.** The stranger declares the world's token and every robot's, then withdraws
  them. Zenoh delivered the withdrawal to the world's own session although the genuine
  tokens were still declared: agents that are tasks stopped ("the world is gone") and the
  world took every robot for crashed ("liveliness lost").

Both attacks run together, with agents as tasks and as processes, under every clock. Lockstep
must give the reference run byte for byte, the virtual clock its own clean run; the realtime
clock, a run that ends at rest with no crash.
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import pytest
import zenoh

from agents import keys
from agents.launch import run_distributed
from agents.world import World
from dsd import Scenario, Summary, load_scenario, run_scenario_reference
from tests.agents.helpers import client_of
from tests.agents.test_virtual import _behaviour
from tests.conftest import SCENARIOS

SHORT = ["runtime.settle_time=2.0", "runtime.max_time=300"]


class Stranger:
    """A keyless Zenoh client on the world's endpoint: a late-answering queryable on every
    run's environment key from the start, and, once the run is under way, the world's and
    every robot's liveliness tokens declared and withdrawn."""

    def __init__(self, world: World) -> None:
        self.session = client_of(world)
        self.world = world
        self.answered = 0
        self.withdrawn = threading.Event()
        self.done = threading.Event()
        self.queryable = self.session.declare_queryable("dsd/*/world/env", self._late)
        self.thread = threading.Thread(target=self._tokens, daemon=True)
        self.thread.start()

    def _late(self, query: zenoh.Query) -> None:  # Zenoh's thread: answer from another one
        def answer() -> None:
            try:
                ts = self.session.new_timestamp()
                query.reply(query.key_expr, b"\x93forged bootstrap" + bytes(64), timestamp=ts)
                self.answered += 1
            except Exception:  # the session closed meanwhile
                pass
            finally:
                query.drop()

        threading.Timer(0.02, answer).start()

    def _tokens(self) -> None:
        w = self.world
        deadline = time.monotonic() + 120
        while w.k < 3 and time.monotonic() < deadline and not self.done.is_set():
            time.sleep(0.005)
        live = self.session.liveliness()
        for _ in range(3):  # three rounds: the run must ride out each
            toks = [live.declare_token(keys.world_alive(w.run_id))]
            toks += [live.declare_token(keys.alive(w.run_id, i)) for i in range(w.n)]
            time.sleep(0.3)
            for t in toks:
                t.undeclare()
            time.sleep(0.5)
        self.withdrawn.set()

    def close(self) -> None:
        self.done.set()
        self.thread.join(30)
        self.queryable.undeclare()
        self.session.close()


async def _attacked(sc: Scenario, out: Path, clock: str, agents: str) -> tuple[Summary, World]:
    strangers: list[Stranger] = []
    try:
        summary, world = await run_distributed(
            sc,
            out=out,
            clock=clock,
            agents=agents,
            on_ready=lambda w: strangers.append(Stranger(w)),
        )
    finally:
        for s in strangers:
            await asyncio.to_thread(s.close)
    assert strangers[0].answered > 0, "the forged replies were sent"
    assert strangers[0].withdrawn.is_set(), "the tokens were declared and withdrawn in the run"
    return summary, world


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("agents", ["tasks", "processes"])
@pytest.mark.parametrize("clock", ["lockstep", "virtual", "realtime"])
async def test_a_stranger_can_neither_hijack_the_bootstrap_nor_fake_a_death(
    tmp_path: Path, clock: str, agents: str
) -> None:
    # realtime: the attack is over within 3 s; 15 s of run show that nobody left
    sc = load_scenario(
        SCENARIOS / "paper_simple_room.yaml",
        SHORT if clock != "realtime" else ["runtime.max_time=15"],
    )
    summary, world = await _attacked(sc, tmp_path / "attacked", clock, agents)
    assert summary.extra["crashes"] == [], summary.extra["crashes"]
    assert summary.finished and sorted(summary.extra["byes"]) == list(range(sc.n_robots))
    assert summary.collisions == 0 and summary.interferences == 0
    if agents == "tasks":
        # the withdrawals did reach the world's session, and were found to be no death
        hints = sum(b.stats.get("world_token_hints", 0) for b in world.roster.byes.values())
        assert hints >= sc.n_robots and world.roster.token_hints >= sc.n_robots
    if clock == "realtime":
        assert summary.stop_reason == "max_time"  # no agent stopped, no robot was lost
        return
    assert summary.converged, summary.stop_reason
    attacked = _behaviour(tmp_path / "attacked")
    if clock == "lockstep":
        run_scenario_reference(sc, tmp_path / "ref")
        assert attacked[0] == (tmp_path / "ref" / "trajectories.csv").read_bytes()
    elif clock == "virtual":
        await run_distributed(sc, out=tmp_path / "clean", clock="virtual", agents="tasks")
        clean = _behaviour(tmp_path / "clean")
        assert attacked[0] == clean[0]
