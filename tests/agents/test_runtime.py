"""The distributed runtime end to end: real Zenoh sessions on loopback, real processes."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents import keys
from agents.bus import MemoryNetwork
from agents.config import encode_bootstrap
from agents.launch import run_distributed
from agents.messages import State, decode
from agents.robot import RobotAgent, warm_up
from agents.transport import open_bus
from agents.world import World
from dsd import DecisionRule, Environment, load_scenario, run_reference
from dsd.build import build_environment, margin
from dsd.decision import PlanCache, RobotView, decide
from dsd.errors import DsdError
from dsd.record import Summary
from tests.agents.helpers import variant
from tests.conftest import SCENARIOS, shipped_reference
from tests.dsd.helpers import random_env, random_sources


def reference(name: str):  # type: ignore[no-untyped-def]
    summary, run, _ = shipped_reference(name)
    return summary, run


async def run_in_memory(net: MemoryNetwork, world: World) -> Summary:
    """``world`` and one agent per robot, as tasks on the in-memory network ``net``."""
    world.declare()
    agents = [RobotAgent(net.bus(), run=world.run_id, robot=i) for i in range(world.n)]
    async with asyncio.TaskGroup() as tg:
        wt = tg.create_task(world.run())
        for a in agents:
            tg.create_task(a.run())
    return wt.result()


def cells_per_iteration(world: World) -> list[list[tuple[int, int]]]:
    return [[world.env.cell_of(p) for p in pts] for pts in world.recorder.positions]


@pytest.mark.slow
@pytest.mark.asyncio
async def test_world_and_agents_on_the_in_memory_bus() -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    net = MemoryNetwork()
    world = World(sc, net.bus(), run="mem", clock="lockstep", out=None, seed=0)
    summary = await run_in_memory(net, world)
    ref, run = reference("maze")
    assert summary.H == ref.H
    assert cells_per_iteration(world) == run.cells
    assert sorted(summary.extra["byes"]) == list(range(world.n))


@pytest.mark.asyncio
async def test_a_new_clock_is_one_registration() -> None:
    # issue 11: a clock is a loop over the world's parts, registered by name
    from agents.world.clocks import CLOCKS, lockstep
    from dsd.clocks import CLOCK_SPECS

    async def three_rounds(w: World) -> tuple[bool, int | None, str]:
        """Lockstep, but only three iterations (a toy)."""
        w.sc = dataclasses.replace(w.sc, run=dataclasses.replace(w.sc.run, max_iterations=3))
        return await lockstep(w)

    # a clock is a spec (what differs between clocks, dsd.clocks) and a loop
    CLOCK_SPECS["three_rounds"] = dataclasses.replace(CLOCK_SPECS["lockstep"], name="three_rounds")
    CLOCKS["three_rounds"] = three_rounds
    try:
        sc = load_scenario(SCENARIOS / "maze.yaml")
        net = MemoryNetwork()
        world = World(sc, net.bus(), run="mem", clock="three_rounds", out=None, seed=0)
        # its agents read the same spec: they decide on each deliver, as under lockstep
        assert world.cfg.clock == "three_rounds"
        summary = await run_in_memory(net, world)
        ref, _ = reference("maze")
        assert summary.H == ref.H[:4] and summary.outcome == "max_iterations"
    finally:
        del CLOCKS["three_rounds"], CLOCK_SPECS["three_rounds"]
    with pytest.raises(DsdError, match="clock must be one of lockstep, realtime"):
        World(sc, MemoryNetwork().bus(), run="m", clock="three_rounds", out=None, seed=0)


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("name", ["paper_simple_room", "paper_office", "aws_small_warehouse"])
async def test_lockstep_reproduces_the_reference_exactly(name: str, tmp_path: Path) -> None:
    # the warehouse's ten robots start 1 m apart: robots give way and take turns there
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    summary, world = await run_distributed(sc, out=tmp_path / "run", clock="lockstep")
    ref, run = reference(name)
    assert summary.converged and summary.iterations_to_converge == ref.iterations_to_converge
    assert summary.outcome == ref.outcome == "converged"
    assert summary.extra["final"] == ref.extra["final"]
    assert summary.H == ref.H
    assert cells_per_iteration(world) == run.cells
    assert summary.collisions == 0 and summary.interferences == 0
    msgs = summary.extra["messages"]
    # scoped delivery (issue 33): every copy made arrives, and no decision read beyond its
    # scope without widening it
    assert msgs["delivered"] == msgs["copies"] <= msgs["sent"] * (world.n - 1)
    assert summary.extra["scoped"]["agent_scope_short"] == 0
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["finished"] and data["messages"]["lost"] == 0


@pytest.mark.slow
@pytest.mark.asyncio
async def test_agents_as_processes(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    summary, world = await run_distributed(sc, out=tmp_path, clock="lockstep", agents="processes")
    ref, run = reference("maze")
    assert summary.H == ref.H
    assert cells_per_iteration(world) == run.cells
    assert all(p.returncode == 0 for p in world.processes)  # type: ignore[attr-defined]


@pytest.mark.slow
@pytest.mark.asyncio
async def test_agents_as_tasks_of_two_host_processes(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    summary, world = await run_distributed(
        sc, out=tmp_path, clock="lockstep", agents="hosts", hosts=2
    )
    ref, run = reference("maze")
    assert summary.H == ref.H
    assert cells_per_iteration(world) == run.cells
    assert len(world.processes) == 2  # type: ignore[attr-defined]
    assert all(p.returncode == 0 for p in world.processes)  # type: ignore[attr-defined]
    assert summary.extra["byes"] == list(range(world.n))


@pytest.mark.asyncio
async def test_hosts_refuse_faults_that_kill_one_robot(tmp_path: Path) -> None:
    sc = variant(tmp_path, "maze", faults={"robots": [{"robot": 1, "at": 3, "do": "crash"}]})
    with pytest.raises(DsdError, match=r"faults\.robots: crash kill or start one robot's agent"):
        await run_distributed(sc, out=None, clock="lockstep", agents="hosts")


@pytest.mark.slow
@pytest.mark.asyncio
async def test_realtime_paper_simple_room_converges(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml")
    summary, _world = await run_distributed(sc, out=tmp_path, clock="realtime")
    ref, _ = reference("paper_simple_room")
    assert summary.converged, summary.stop_reason
    assert summary.collisions == 0 and summary.interferences == 0
    assert summary.H_final < 1.10 * ref.H_final
    # the tick lag is measured (and held to a target) by bench/bench_runtime.py, not here:
    # a timing bound in a test fails on a busy machine
    assert summary.extra["tick_lag_s"]["ticks"] > 0
    assert summary.extra["messages"]["delivered"] > 0


@pytest.mark.slow
@pytest.mark.asyncio
async def test_sigkilled_agent_is_seen_and_survivors_recover_its_area(tmp_path: Path) -> None:
    sc = variant(tmp_path, "paper_simple_room", runtime={"neighbour_timeout": 3})
    victim, kill_at = 2, 25
    killed = asyncio.Event()

    async def killer(world: World) -> None:
        while world.k < kill_at:
            await asyncio.sleep(0.01)
        os.kill(world.processes[victim].pid, signal.SIGKILL)  # type: ignore[attr-defined]
        killed.set()

    tasks = []
    summary, world = await run_distributed(
        sc,
        out=tmp_path / "run",
        clock="lockstep",
        agents="processes",
        on_ready=lambda w: tasks.append(asyncio.create_task(killer(w))),
    )
    assert killed.is_set()
    crashes = summary.extra["crashes"]
    assert [c["robot"] for c in crashes] == [victim]
    seen_at = crashes[0]["iteration"]
    assert kill_at <= seen_at <= kill_at + 3
    assert summary.converged and summary.collisions == 0 and summary.interferences == 0
    # The survivors re-cover: from their positions when the crash was seen, a reference run
    # of the four survivors ends at (about) the same cost.
    env = build_environment(sc)
    survivors = [i for i in range(world.n) if i != victim]
    at_crash = [env.cell_of(world.recorder.positions[seen_at][i]) for i in survivors]
    rule = DecisionRule(radius=sc.robots.radius, margin=margin(sc, env))
    ref = run_reference(env, at_crash, rule, ids=survivors, max_iterations=500)
    assert ref.converged
    assert summary.H_final == pytest.approx(ref.H[-1], rel=0.05)
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["crashes"][0]["robot"] == victim


@pytest.mark.slow
@pytest.mark.asyncio
async def test_two_runs_on_one_network_do_not_cross_talk(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    # One network: a router that outlives both runs; both worlds join it, and so does an
    # observer that subscribes to every run's state.
    net = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    obs = None
    try:
        ep = net.locators()
        obs = open_bus(mode="client", connect=ep)
        seen: dict[str, set[str]] = {}
        obs.subscribe("dsd/*/state", lambda k, b: seen.setdefault(k.split("/")[1], set()).add(k))
        (sa, wa), (sb, wb) = await asyncio.gather(
            *(
                run_distributed(
                    sc, out=tmp_path / rid, clock="lockstep", run_id=rid, world_connect=ep
                )
                for rid in ("runA", "runB")
            )
        )
    finally:
        if obs is not None:
            obs.close()
        net.close()
    ref, run = reference("maze")
    for s, w in ((sa, wa), (sb, wb)):
        assert s.H == ref.H
        assert cells_per_iteration(w) == run.cells
        assert s.extra["messages"]["world_dropped"] == {}
        assert s.extra["messages"]["delivered"] == s.extra["messages"]["copies"]
    assert seen == {"runA": {keys.state("runA")}, "runB": {keys.state("runB")}}


@pytest.mark.slow
def test_state_messages_describe_the_run(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    states: list[State] = []
    net = MemoryNetwork()
    obs = net.bus()
    obs.subscribe(keys.state("obs"), lambda k, b: states.append(decode(b)))  # type: ignore[arg-type]

    async def go() -> None:
        world = World(sc, net.bus(), run="obs", clock="lockstep", out=None, seed=0)
        world.declare()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(world.run())
            for i in range(world.n):
                tg.create_task(RobotAgent(net.bus(), run="obs", robot=i).run())

    asyncio.run(go())
    ref, run = reference("maze")
    assert [s.k for s in states] == list(range(len(run.cells)))
    assert [list(s.cells) for s in states] == run.cells
    assert np.allclose([s.H for s in states], ref.H)


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_run_id_already_on_the_network_is_refused(tmp_path: Path) -> None:
    # issue 16, item 6: a second world of one run id took the first one's robots as its own
    sc = load_scenario(SCENARIOS / "maze.yaml")
    net = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    try:
        ep = net.locators()
        first_up = asyncio.Event()
        first = asyncio.create_task(
            run_distributed(
                sc,
                out=tmp_path / "a",
                clock="lockstep",
                run_id="dup",
                world_connect=ep,
                on_ready=lambda w: first_up.set(),
            )
        )
        await first_up.wait()
        with pytest.raises(DsdError, match="--run-id dup: a world of that run is already"):
            await run_distributed(
                sc, out=tmp_path / "b", clock="lockstep", run_id="dup", world_connect=ep
            )
        summary, _ = await first
        assert summary.outcome == "converged"  # the first run did not notice
        assert not (tmp_path / "b").exists()
    finally:
        net.close()


@pytest.mark.parametrize("seed", range(4))
def test_warming_up_changes_no_decision(seed: int) -> None:
    """An agent takes the decision path once before it says hello (agents.robot.warm_up);
    what that fills in (the map's caches, the region-cost memo) must change nothing that
    a robot then decides. Two copies of one map: one warmed, one not."""
    warm, cold = random_env(seed, 30, 40), random_env(seed, 30, 40)
    rule = DecisionRule(radius=0.2, margin=0.05)
    warm_up(warm, rule, (90, 91))
    cells = random_sources(warm, seed, 6)
    caches = {e: [PlanCache() for _ in cells] for e in ("warm", "cold")}
    for rnd in range(3):
        views = [RobotView(i, c) for i, c in enumerate(cells)]
        got = [
            [decide(env, v, views, rule, caches[name][v.id], round=rnd) for v in views]
            for name, env in (("warm", warm), ("cold", cold))
        ]
        said = [[(d.target, d.mode, d.blocked_by) for d in ds] for ds in got]
        assert said[0] == said[1]
        cells = [d.target for d in got[0]]


def test_warming_up_a_map_without_a_roadmap_or_without_cells_off_it() -> None:
    rule = DecisionRule(radius=0.2, margin=0.05)
    free = np.ones((6, 8), bool)
    for vgvd in (np.zeros_like(free), free.copy()):
        env = Environment.from_arrays(free, vgvd, 1.0, w1=10.0, w2=1.0, cell_size=0.5)
        warm_up(env, rule, (10, 11))  # nothing to take the path from, or no way off: no error


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_late_agent_is_timed_out_and_the_world_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A live agent whose command comes after the step timeout (as when a first-use
    compile stalled two hosts' agents in CI) stays where it is that iteration: the run
    goes on, differs from the reference run, and the world's closing lines say why. The
    agent is made late by holding its command of iteration 3 back for 2 s, twice the step
    timeout (its heartbeats go on: it is late, not dead)."""
    from agents.cli import _print_result

    sc = variant(tmp_path, "maze", runtime={"step_timeout": 1.0})
    ref, _ = reference("maze")
    late, send = 2, RobotAgent._command

    def command(self: RobotAgent, cmd: Any, pose: Any = None) -> None:
        if self.robot == late and self.mind is not None and self.mind.k == 3:
            asyncio.get_running_loop().call_later(2.0, send, self, cmd, pose)
        else:
            send(self, cmd, pose)

    monkeypatch.setattr(RobotAgent, "_command", command)
    summary, _ = await run_distributed(sc, out=None, clock="lockstep")
    assert summary.extra["timeouts"] >= 1  # robot 2 in iteration 3
    assert summary.extra["crashes"] == []  # late, not dead
    assert summary.finished and summary.collisions == 0
    assert summary.H[:3] == ref.H[:3] and summary.H != ref.H
    _print_result(summary, tmp_path)
    said = capsys.readouterr().out
    n = summary.extra["timeouts"]
    assert f"dsd: {n} robot message{'s' if n > 1 else ''} missed the step timeout" in said, said
    assert "not the one its clock reproduces (under lockstep, the reference run)" in said


@pytest.mark.asyncio
async def test_an_agent_refuses_a_clock_it_does_not_know() -> None:
    # issue 37: an agent ran the realtime loop for any clock name it did not know
    from agents.config import run_config
    from agents.robot import AgentError
    from dsd.build import start_cells

    sc = load_scenario(SCENARIOS / "maze.yaml")
    env = build_environment(sc)
    cfg = run_config(sc, env, run="r1", clock="lockstep", seed=0, starts=start_cells(sc, env))
    boot = encode_bootstrap(env, dataclasses.replace(cfg, clock="sometimes"))
    net = MemoryNetwork()
    world_bus = net.bus()
    world_bus.serve(keys.env("r1"), lambda key, payload, reply: reply(boot))
    agent = RobotAgent(net.bus(), run="r1", robot=0, bootstrap_timeout=5)
    with pytest.raises(AgentError, match="the clock 'sometimes', which this agent does not"):
        await agent.run()
