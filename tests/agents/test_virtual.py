"""The virtual clock: asynchronous robots on a clock of the world's own, replayed bit for bit
from the seed whatever runs the agents (tasks, processes, another network namespace)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest

from agents.launch import run_distributed
from dsd import load_scenario
from tests.agents.test_two_hosts import _hosts, _in, _start, _stop
from tests.conftest import SCENARIOS

# loss and a delay of 0.5 +- 0.2 s, as in the shipped fault sweep
FAULTY = [
    "faults.loss=0.3",
    "faults.delay={fixed: 0.3, jitter: uniform, low: 0.0, high: 0.4}",
    "runtime.settle_time=2.0",
    "runtime.max_time=300",
]
# what measures the machine, not the run
TIMING = {"wall_s", "run_s", "loop_s", "tick_lag_s", "cpus", "run_id", "agents"}
TIMING |= {"world_mailbox_high_water", "world_received"}


def _behaviour(folder: Path) -> tuple[bytes, dict]:
    summary = json.loads((folder / "summary.json").read_text())

    def strip(o: object) -> object:
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if k not in TIMING}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o

    return (folder / "trajectories.csv").read_bytes(), strip(summary)  # type: ignore[return-value]


@pytest.mark.slow
@pytest.mark.asyncio
async def test_same_seed_same_run_as_tasks_and_as_processes(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml", FAULTY)
    runs = []
    for k, agents in enumerate(["tasks", "tasks", "processes"]):
        out = tmp_path / f"run{k}"
        s, _ = await run_distributed(sc, out=out, clock="virtual", agents=agents)
        assert s.converged and s.collisions == 0 and s.interferences == 0
        runs.append(_behaviour(out))
    assert runs[0] == runs[1] == runs[2]
    # asynchronous and lossy indeed: copies were lost and delayed, robots decided apart
    msgs = runs[0][1]["messages"]
    assert msgs["lost"] > 0 and msgs["delayed"] > 0
    # another seed, another run
    other = tmp_path / "other"
    await run_distributed(sc, out=other, clock="virtual", seed=sc.seed + 1)
    assert _behaviour(other)[0] != runs[0][0]


@pytest.mark.slow
def test_same_run_with_the_agents_in_another_network_namespace(tmp_path: Path) -> None:
    scen = SCENARIOS / "maze.yaml"
    sets = [a for s in FAULTY for a in ("--set", s)]
    n = load_scenario(scen).n_robots
    with _hosts(1) as ((ns_w, _), (ns_a, world_ip)):
        world_cmd = _in(ns_w, "world", str(scen), "--listen", f"tcp/{world_ip}:7447")
        world_cmd += [*sets, "--clock", "virtual", "--run-id", "virt"]
        world = _start([*world_cmd, "--out", str(tmp_path / "world")])
        host = None
        try:
            assert world.stdout is not None
            assert "listening on" in world.stdout.readline()
            cmd = _in(ns_a, "agent", "--connect", f"tcp/{world_ip}:7447", "--run", "virt")
            keys = str(tmp_path / "world" / "keys")
            host = _start([*cmd, "--robots", f"0-{n - 1}", "--keys", keys])
            out, _ = world.communicate(timeout=300)
            assert world.returncode == 0, out
            h_out, _ = host.communicate(timeout=60)
            assert host.returncode == 0, h_out
        finally:
            _stop([world, *([host] if host else [])])
    sc = load_scenario(scen, FAULTY)
    asyncio.run(run_distributed(sc, out=tmp_path / "here", clock="virtual"))
    assert _behaviour(tmp_path / "world") == _behaviour(tmp_path / "here")


@pytest.mark.slow
@pytest.mark.asyncio
async def test_zero_delay_one_decision_per_tick_is_lockstep_in_phase_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No delay, no jitter, ``agent_hz == world_hz`` and a speed that finishes any step
    within a tick. Then each robot decides once between two ticks, always at its own phase,
    from its own cell at the last tick and every other robot's last pose: sent at that
    robot's own decision time, so one that decided earlier in the interval is heard with its
    cell at this tick, one that decides later with its cell at the tick before. Lockstep is
    the same with every robot heard at this tick: the virtual clock is lockstep taken in
    phase order (Gauss-Seidel where lockstep is Jacobi), with a tick of staleness toward the
    robots later in the order. This test checks exactly that, decision by decision."""
    import agents.robot as robot_mod

    seen: list[tuple[int, int, dict[int, int]]] = []
    orig = robot_mod.RobotAgent._decide

    def spy(self: robot_mod.RobotAgent, **kw: bool) -> object:
        m = self.mind
        assert m is not None
        known = {j: kn.k_sent for j, kn in m.neighbours.known.items()}
        out = orig(self, **kw)
        if isinstance(out, robot_mod.Command):  # (not a request for a wider scope)
            seen.append((self.robot, m.k, known))
        return out

    monkeypatch.setattr(robot_mod.RobotAgent, "_decide", spy)
    hz, cell = 5.0, 0.1  # paper_simple_room's cells are 0.1 m; 1.5 cells a tick: a diagonal
    sets = ["runtime.agent_jitter=0", "runtime.settle_time=2.0", "runtime.max_time=20"]
    sets += [f"runtime.world_hz={hz}", f"runtime.agent_hz={hz}", f"runtime.speed={1.5 * cell * hz}"]
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml", sets)
    s, world = await run_distributed(sc, out=tmp_path / "v", clock="virtual")
    assert s.collisions == 0
    n = world.n
    phase = [float(np.random.default_rng([world.seed, i, 0xA6E7]).uniform(0, 1)) for i in range(n)]
    by_tick: dict[int, list[int]] = {}
    for i, k, known in seen:
        by_tick.setdefault(k, []).append(i)
        if k < 3:
            continue  # the start: poses known from the scenario, not heard yet
        for j, k_sent in known.items():
            assert k_sent == (k if phase[j] < phase[i] else k - 1), (i, j, k, k_sent)
    # once per tick each, in phase order
    ticks = sorted(by_tick)[1:-1]
    assert ticks and all(by_tick[k] == sorted(range(n), key=phase.__getitem__) for k in ticks)
    # and at most one cell per tick
    env = world.env
    cells = np.array([[env.cell_of(p) for p in row] for row in world.recorder.positions])
    assert np.abs(np.diff(cells, axis=0)).max() <= 1
