"""A world that changes while the robots run, over the runtime (issue 36, item 2): the world
stamps each tick with the epoch in force, a robot asks the world for an epoch it does not
have, takes only the world's sealed answer, and decides in it, so that lockstep gives the
reference run byte for byte."""

from __future__ import annotations

import asyncio
import secrets
import threading
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from agents.boot import fetch_epoch
from agents.bus import MemoryNetwork
from agents.config import encode_change
from agents.launch import run_distributed
from agents.world import World
from dsd import load_scenario, run_scenario_reference
from dsd.timeline import with_density
from tests.agents.helpers import client_of
from tests.conftest import SCENARIOS

FAST = ["density.moves.speed=1"]


def _forged(env, payload: bytes | None) -> bytes:  # type: ignore[no-untyped-def]
    """A well-formed answer to an epoch query, of a density of the forger's, with a tag of
    the right length that no key made."""
    what = (payload or b"").decode("ascii", "replace").split("/")
    epoch = int(what[3]) if len(what) == 4 and what[3].isdigit() else 1
    fake = with_density(env, np.full(env.shape, 1.0))
    return encode_change(epoch, fake, env) + secrets.token_bytes(16)


class Forger:
    """A keyless Zenoh client answering every query on the run's map key first, with a
    well-formed change of its own making."""

    def __init__(self, world: World) -> None:
        self.session = client_of(world)
        self.env = world.env_m
        self.answered = 0
        self.queryable = self.session.declare_queryable("dsd/*/world/env", self._answer)

    def _answer(self, query: zenoh.Query) -> None:
        payload = None if query.payload is None else query.payload.to_bytes()
        if payload is not None and b"/epoch/" in payload:
            query.reply(query.key_expr, _forged(self.env, payload))
            self.answered += 1

    def close(self) -> None:
        self.queryable.undeclare()
        self.session.close()


@pytest.mark.slow
@pytest.mark.asyncio
async def test_lockstep_follows_a_moving_density_as_the_reference_does(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "moving_density.yaml", FAST)
    forgers: list[Forger] = []
    try:
        summary, world = await run_distributed(
            sc, out=tmp_path / "run", clock="lockstep", on_ready=lambda w: forgers.append(Forger(w))
        )
    finally:
        for f in forgers:
            f.close()
    ref, _, _ = run_scenario_reference(sc, tmp_path / "ref")
    assert forgers[0].answered > 0, "the forged answers were sent"
    assert (tmp_path / "run" / "trajectories.csv").read_bytes() == (
        tmp_path / "ref" / "trajectories.csv"
    ).read_bytes()
    assert summary.H == ref.H and summary.converged and summary.collisions == 0
    changes = summary.extra["world_changes"]
    assert [c["iteration"] for c in changes] == [c["iteration"] for c in ref.extra["world_changes"]]
    # every robot asked for every epoch once: no forged answer was taken, none was missed
    assert all(c["clients_asked"] == sc.n_robots for c in changes)
    stats = [b.stats for b in world.roster.byes.values()]
    assert all(s.get("epochs") == len(changes) and "epoch_missed" not in s for s in stats)


@pytest.mark.slow
@pytest.mark.asyncio
async def test_the_virtual_clock_follows_a_moving_density(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "moving_density.yaml", FAST)
    summary, world = await run_distributed(sc, out=tmp_path / "run", clock="virtual")
    assert summary.converged and summary.collisions == 0 and summary.interferences == 0
    last = world.world.starts[-1]
    # the world's epochs follow its clock's rounds (a step's time at the speed limit)
    assert world.epoch == len(world.world) - 1
    assert summary.extra["converged_at_s"] > last * world.env.cell_size / world.cfg.speed
    end = np.array(world.arena.xy)
    goal = np.array([66, 20]) * world.env.cell_size
    assert np.hypot(*(end - goal).T).min() < 2.0  # the density was followed to its end


@pytest.mark.asyncio
async def test_a_robot_takes_only_the_worlds_sealed_epoch(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "moving_density.yaml", FAST)
    net = MemoryNetwork()
    secret = secrets.token_bytes(32)
    world = World(sc, net.bus(), run="epochs", clock="lockstep", out=None, seed=0, secret=secret)
    world.declare()
    assert world.links.keys is not None
    key = world.links.keys[2]
    stranger = net.bus()
    asked: list[bytes | None] = []

    def forge(_k: str, payload: bytes | None, reply) -> None:  # type: ignore[no-untyped-def]
        asked.append(payload)
        reply(_forged(world.env_m, payload))

    stranger.serve("dsd/*/world/env", forge)
    done = threading.Event()

    async def pump() -> None:
        while not done.is_set():
            await world.pump(0.01)

    pumping = asyncio.create_task(pump())
    try:
        # an epoch the world has not reached is not answered (nor is the future told)
        got = await asyncio.to_thread(
            fetch_epoch, net.bus(), "epochs", 2, key, world.env_m, 3, timeout=0.5
        )
        assert got is None and asked
        world.enter(12)  # the world moves on to iteration 12: epoch 12
        got = await asyncio.to_thread(fetch_epoch, net.bus(), "epochs", 2, key, world.env_m, 12)
        assert got is not None and np.array_equal(got.density, world.world_m.env(12).density)
        # another robot's key does not open it, and the forged answer is never taken
        other = world.links.keys[3]
        got = await asyncio.to_thread(
            fetch_epoch, net.bus(), "epochs", 2, other, world.env_m, 12, timeout=0.5
        )
        assert got is None
    finally:
        done.set()
        await pumping
    # the forged answers were well formed: only their tags gave them away
    body = _forged(world.env_m, asked[-1])[:-16]
    assert msgpack.unpackb(body)["t"] == "change"


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_door_that_closes_and_opens_in_lockstep_is_the_reference_run(
    tmp_path: Path,
) -> None:
    # issue 36, item 1: the new map reaches the agents as a tagged window of cells, and
    # they re-deploy on it as the reference engine's robots do, byte for byte
    sc = load_scenario(SCENARIOS / "door_closes.yaml")
    summary, world = await run_distributed(sc, out=tmp_path / "run", clock="lockstep")
    ref, _, _ = run_scenario_reference(sc, tmp_path / "ref")
    assert (tmp_path / "run" / "trajectories.csv").read_bytes() == (
        tmp_path / "ref" / "trajectories.csv"
    ).read_bytes()
    assert summary.converged and summary.collisions == 0 and summary.interferences == 0
    assert summary.min_clearance_m == ref.min_clearance_m >= sc.robots.radius
    changes = summary.extra["world_changes"]
    assert [c["iteration"] for c in changes] == [30, 160]
    assert all(c["clients_asked"] == sc.n_robots for c in changes)
    # what a robot is sent is the window of cells the door changed, not the map
    change = world.change(1)
    assert change is not None and len(change) < 0.1 * len(world.boot)
    assert world.arena.env is world.env_now  # moves are checked on the map in force


@pytest.mark.slow
@pytest.mark.asyncio
async def test_the_virtual_clock_redeploys_when_the_door_closes_and_opens(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "door_closes.yaml")
    summary, world = await run_distributed(sc, out=tmp_path / "run", clock="virtual")
    assert summary.converged and summary.collisions == 0 and summary.interferences == 0
    assert summary.min_clearance_m >= sc.robots.radius  # on the map in force at every step
    # the changes came with the rounds (a step's time at the speed limit), none waited
    assert [(c["iteration"], c["waited"]) for c in summary.extra["world_changes"]] == [
        (30, 0),
        (160, 0),
    ]
    assert world.env_now.free is world.world.map_env(2).free  # the door is open again
    stats = [b.stats for b in world.roster.byes.values()]
    assert all(s.get("epochs") == 2 and "epoch_missed" not in s for s in stats)
