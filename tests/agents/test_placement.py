"""Where a run's threads run (agents.placement), with the OS's real affinity calls."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from agents.launch import run_distributed
from agents.placement import choose_cpus, confined, parse_cpus
from dsd import load_scenario, run_scenario_reference
from dsd.errors import DsdError
from tests.conftest import SCENARIOS

needs_affinity = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity"), reason="this OS has no sched_setaffinity"
)


def _masks() -> dict[int, set[int]]:
    out = {}
    for t in os.listdir("/proc/self/task"):
        try:
            out[int(t)] = os.sched_getaffinity(int(t))
        except OSError:
            pass
    return out


def test_parse_cpus() -> None:
    assert parse_cpus("auto") == "auto"
    assert parse_cpus(" ALL ") == "all"
    assert parse_cpus("0") == [0]
    assert parse_cpus("3,0-2") == [0, 1, 2, 3]
    for bad in ("", "x", "1-0", "-1", "0,,1", "2-"):
        with pytest.raises(DsdError, match="--cpus must be"):
            parse_cpus(bad)


@needs_affinity
def test_auto_confines_only_a_lockstep_run_of_tasks() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    one = choose_cpus("auto", clock="lockstep", agents="tasks")
    assert one is not None and len(one) == 1 and one <= set(allowed)
    assert choose_cpus("auto", clock="realtime", agents="tasks") is None
    assert choose_cpus("auto", clock="lockstep", agents="processes") is None
    assert choose_cpus("all", clock="lockstep", agents="tasks") is None
    # sweep workers: the k-th worker gets the k-th allowed CPU, wrapping around
    slots = [choose_cpus("auto", clock="lockstep", agents="tasks", slot=k) for k in range(4)]
    assert slots == [frozenset({allowed[k % len(allowed)]}) for k in range(4)]
    assert choose_cpus([allowed[-1]], clock="realtime", agents="tasks") == {allowed[-1]}


@needs_affinity
def test_cpus_outside_the_allowed_set_are_an_error_that_names_the_option() -> None:
    bad = max(os.sched_getaffinity(0)) + 1
    with pytest.raises(DsdError, match=f"--cpus {bad}: this process may use CPUs"):
        choose_cpus([bad], clock="lockstep", agents="tasks")


@needs_affinity
def test_confined_covers_every_thread_and_gives_each_its_own_set_back() -> None:
    before = _masks()
    cpu = min(os.sched_getaffinity(0))
    started = threading.Event()
    stop = threading.Event()
    seen: dict[str, set[int]] = {}

    def inside() -> None:  # a thread started while confined inherits the set
        seen["inside"] = os.sched_getaffinity(0)
        started.set()
        stop.wait(10)

    with confined(frozenset({cpu})):
        assert all(m == {cpu} for m in _masks().values())
        t = threading.Thread(target=inside)
        t.start()
        assert started.wait(10)
    try:
        assert seen["inside"] == {cpu}
        after = _masks()
        for tid, mask in before.items():
            if tid in after:
                assert after[tid] == mask
        # the thread started inside gets the process's original set back
        assert after[t.native_id] == before[threading.get_native_id()]  # type: ignore[index]
    finally:
        stop.set()
        t.join()


@pytest.mark.slow
@needs_affinity
@pytest.mark.asyncio
async def test_a_lockstep_run_is_kept_to_one_cpu_and_gives_it_back(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml")
    before = os.sched_getaffinity(0)
    summary, world = await run_distributed(sc, out=None, clock="lockstep")
    assert summary.extra["cpus"] is not None and len(summary.extra["cpus"]) == 1
    assert os.sched_getaffinity(0) == before
    assert all(m == before for m in _masks().values())
    # left to the OS, the run is the same run
    spread, _ = await run_distributed(sc, out=None, clock="lockstep", cpus="all")
    assert spread.extra["cpus"] is None
    ref, _run, _env = run_scenario_reference(sc, None)
    assert summary.H == spread.H == ref.H
    # the run opened a private Unix socket for agents started here, removed after
    local = [ep for ep in world.endpoint if ep.startswith("unixsock-stream/")]
    assert local and any(ep.startswith("tcp/127.0.0.1:") for ep in world.endpoint)
    folder = Path(local[0].split("/", 1)[1]).parent
    assert not folder.exists()
