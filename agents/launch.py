"""Launching a distributed run: the world plus its agents, as tasks or processes.

``run_distributed`` opens the world's router-mode session (loopback, an OS-chosen port, unless
told otherwise), reads back the endpoint it listens on, starts the world and then the agents —
as asyncio tasks with one Zenoh client session each, or as OS processes spawned (never forked)
with ``python -m agents.cli agent`` — and returns the summary once the world has finished,
every agent has said bye, and every session is closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import signal
import sys
from pathlib import Path

from dsd.record import Summary
from dsd.scenario import Scenario

from .robot import RobotAgent
from .transport import open_bus
from .world import World

__all__ = ["agent_main", "new_run_id", "run_distributed"]

log = logging.getLogger("dsd.launch")


def new_run_id() -> str:
    return "r" + secrets.token_hex(6)


async def agent_main(
    *,
    connect: list[str],
    run: str,
    robot: int,
    zenoh_config: Path | None = None,
    bootstrap_timeout: float = 60.0,
) -> dict:
    """One agent with its own client session; the session is always closed."""
    bus = await asyncio.to_thread(
        open_bus, mode="client", connect=connect, config_file=zenoh_config
    )
    try:
        return await RobotAgent(
            bus, run=run, robot=robot, bootstrap_timeout=bootstrap_timeout
        ).run()
    finally:
        await asyncio.to_thread(bus.close)


async def _agent_task(connect: list[str], run: str, robot: int, cfg: Path | None) -> None:
    try:
        await agent_main(connect=connect, run=run, robot=robot, zenoh_config=cfg)
    except asyncio.CancelledError:
        raise
    except Exception:  # one broken agent must not take the run down: the world sees it leave
        log.exception("agent %d failed", robot)


async def run_distributed(
    scenario: Scenario,
    *,
    out: Path | None,
    clock: str,
    agents: str = "tasks",
    seed: int | None = None,
    listen: str = "tcp/127.0.0.1:0",
    zenoh_config: Path | None = None,
    run_id: str | None = None,
    on_ready: object = None,
    world_connect: list[str] | None = None,
) -> tuple[Summary, World]:
    """Run ``scenario`` over Zenoh; returns the summary and the world (for its recorder).

    ``world_connect`` joins the world's router to an existing Zenoh network (other routers),
    e.g. to put several runs on one network or to let observers elsewhere watch.
    """
    if agents not in ("tasks", "processes", "external"):
        raise ValueError(f"`agents` must be 'tasks', 'processes' or 'external', got {agents!r}")
    run = run_id or new_run_id()
    sd = scenario.seed if seed is None else int(seed)
    wbus = await asyncio.to_thread(
        open_bus, mode="router", listen=[listen], connect=world_connect, config_file=zenoh_config
    )
    procs: list[asyncio.subprocess.Process] = []
    try:
        world = World(scenario, wbus, run=run, clock=clock, out=out, seed=sd, agents_mode=agents)
        world.declare()
        endpoint = await asyncio.to_thread(wbus.locators)
        world.endpoint = endpoint
        if callable(on_ready):
            on_ready(world)
        async with asyncio.TaskGroup() as tg:
            wt = tg.create_task(world.run())
            if agents == "tasks":
                for i in range(world.n):
                    tg.create_task(_agent_task(endpoint, run, i, zenoh_config))
            elif agents == "processes":
                for i in range(world.n):
                    args = [
                        sys.executable,
                        "-m",
                        "agents.cli",
                        "agent",
                        "--run",
                        run,
                        "--robot",
                        str(i),
                    ]
                    for ep in endpoint:
                        args += ["--connect", ep]
                    if zenoh_config is not None:
                        args += ["--zenoh-config", str(zenoh_config)]
                    procs.append(
                        await asyncio.create_subprocess_exec(
                            *args, stdin=asyncio.subprocess.DEVNULL, start_new_session=True
                        )
                    )
                world.processes = procs  # type: ignore[attr-defined]
        summary = wt.result()
        for p in procs:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(p.wait(), 10.0)
        return summary, world
    finally:
        for p in procs:
            if p.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(p.wait(), 5.0)
        await asyncio.to_thread(wbus.close)
