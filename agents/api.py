"""The distributed runtime as an engine of :func:`dsd.run` (``engine="zenoh"``): importing
this module registers it in :data:`dsd.api.ENGINES`."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np

from dsd.api import ENGINES, Result
from dsd.errors import DsdError
from dsd.scenario import Scenario

from .world.clocks import CLOCKS

__all__: list[str] = []


def _zenoh(sc: Scenario, out: Path | None, options: dict[str, Any]) -> Result:
    from .launch import run_distributed

    clock = options.pop("clock", None) or sc.runtime.clock
    agents = options.pop("agents", "tasks")
    seed = options.pop("seed", None)
    if clock not in CLOCKS:
        raise DsdError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")

    def go() -> Any:
        return asyncio.run(run_distributed(sc, out=out, clock=clock, agents=agents, seed=seed))

    try:
        asyncio.get_running_loop()
    except RuntimeError:
        summary, world = go()
    else:  # inside a running loop (a notebook): the run gets a thread and a loop of its own
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(1, thread_name_prefix="dsd-run") as pool:
            summary, world = pool.submit(go).result()
    rec = world.recorder
    return Result(
        sc,
        summary,
        world.env,
        np.stack(rec.positions),
        np.asarray(rec.times, dtype=np.float64),
        np.stack(rec.alive),
    )


ENGINES["zenoh"] = _zenoh
