"""Scoped delivery in the runtime (issue 33): with 40 robots on a real warehouse map each robot
hears about half the others, and lockstep still equals the reference engine byte for byte
(agents as tasks and as the tasks of host processes); the virtual clock gives the same run
scoped as with every copy delivered, and so do both clocks under loss and duplication."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from agents.launch import run_distributed
from dsd import load_scenario, run_scenario_reference

from ..conftest import crowded_warehouse

N = 40


def _digest(folder: Path) -> str:
    return hashlib.sha256((folder / "trajectories.csv").read_bytes()).hexdigest()


def _scenario(tmp: Path, *overrides: str):  # type: ignore[no-untyped-def]
    return load_scenario(crowded_warehouse(tmp, N), ["run.max_iterations=25", *overrides])


def _cut(summary) -> float:  # type: ignore[no-untyped-def]
    """Copies per pose, as a share of the robots that would hear it unscoped."""
    m = summary.extra["messages"]
    return m["copies"] / (m["sent"] * (N - 1))


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("agents", ["tasks", "hosts"])
async def test_scoped_lockstep_equals_the_reference(agents: str, tmp_path: Path) -> None:
    sc = _scenario(tmp_path)
    ref, _run, _env = run_scenario_reference(sc, tmp_path / "ref")
    summary, world = await run_distributed(
        sc, out=tmp_path / "run", clock="lockstep", agents=agents
    )
    assert world.scoped is not None
    assert _digest(tmp_path / "run") == _digest(tmp_path / "ref")
    assert summary.H == ref.H
    scoped = summary.extra["scoped"]
    assert scoped["agent_scope_short"] == 0  # every decision read within what it knew
    assert scoped["widened"] > 0 and scoped["gone"] > 0  # both paths were taken
    assert _cut(summary) < 0.75  # and robots did not hear everyone
    assert summary.extra["messages"]["delivered"] == summary.extra["messages"]["copies"]


@pytest.mark.slow
@pytest.mark.asyncio
async def test_scoped_virtual_equals_every_copy_delivered(tmp_path: Path) -> None:
    runs = {}
    for delivery in ("scoped", "all"):
        sc = _scenario(tmp_path, "runtime.max_time=6", f"runtime.delivery={delivery}")
        summary, _ = await run_distributed(sc, out=tmp_path / delivery, clock="virtual")
        runs[delivery] = summary
    assert _digest(tmp_path / "scoped") == _digest(tmp_path / "all")
    assert runs["scoped"].H == runs["all"].H
    assert _cut(runs["all"]) == 1.0
    assert _cut(runs["scoped"]) < 0.75
    assert runs["scoped"].extra["scoped"]["agent_scope_short"] == 0


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("clock", ["lockstep", "virtual"])
async def test_scoped_under_loss_equals_every_copy_delivered(clock: str, tmp_path: Path) -> None:
    """Issue 33, items 1 and 4: with counter-based draws a copy's fate and delay are its
    own, so the world tells each robot, of the robots near it, the pose it would know
    hearing everyone under the same losses and delays (agents.scope, lossy links)."""
    runs = {}
    faults = ["faults.loss=0.25", "faults.duplicate=0.1"]
    if clock == "virtual":  # with a delay that reorders, robots deciding in batches
        faults += [
            "runtime.max_time=6",
            "faults.delay={fixed: 0.05, jitter: exponential, mean: 0.2}",
        ]
    else:
        faults.append("faults.delay={fixed: 1, jitter: uniform, low: 0, high: 2}")
    for delivery in ("scoped", "all"):
        sc = _scenario(tmp_path, *faults, f"runtime.delivery={delivery}")
        summary, world = await run_distributed(sc, out=tmp_path / delivery, clock=clock)
        assert (world.scoped is not None) == (delivery == "scoped")
        runs[delivery] = summary
    assert _digest(tmp_path / "scoped") == _digest(tmp_path / "all")
    assert runs["scoped"].H == runs["all"].H
    messages = runs["all"].extra["messages"]
    assert messages["lost"] > 0.2 * messages["copies"]  # the links were lossy
    scoped = runs["scoped"].extra["scoped"]
    assert scoped["agent_scope_short"] == 0 and scoped["widened"] > 0 and scoped["gone"] > 0
    assert _cut(runs["scoped"]) < 0.6  # copies told per pose, against every copy made


@pytest.mark.asyncio
@pytest.mark.parametrize(
    "fault",
    [
        (
            "faults.loss={model: gilbert_elliott, p_good_bad: 0.1, p_bad_good: 0.5}",
            "lockstep",
            "scoped",
        ),
        ("faults.range=3.0", "lockstep", "scoped"),
        ("faults.loss=0.1", "realtime", "scoped"),
        ("faults.loss=0.1", "lockstep", "auto"),  # lossy links are scoped only when asked
    ],
)
async def test_links_whose_copies_are_not_their_own_are_not_scoped(
    fault: tuple[str, str, str], tmp_path: Path
) -> None:
    """A Gilbert-Elliott chain steps with every copy its link carries, a range depends on
    where both robots were, and the realtime clock cannot wait for a robot to ask for a
    wider scope: the world makes every copy on such links; and by default on lossy ones."""
    what, clock, delivery = fault
    more = ["run.max_iterations=3", "runtime.max_time=2", what, f"runtime.delivery={delivery}"]
    sc = load_scenario(crowded_warehouse(tmp_path, 6), more)
    summary, world = await run_distributed(sc, out=None, clock=clock)
    assert world.scoped is None and "scoped" not in summary.extra
    m = summary.extra["messages"]
    assert m["copies"] == m["sent"] * 5
