"""The baselines run through the Zenoh runtime too, and lockstep reproduces the reference."""

from __future__ import annotations

import dataclasses

import pytest

from agents.launch import run_distributed
from dsd import load_scenario, run_scenario_reference
from tests.conftest import SCENARIOS, shipped_reference


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("method", ["geodesic", "euclidean"])
async def test_lockstep_baseline_reproduces_the_reference(method: str) -> None:
    sc = dataclasses.replace(load_scenario(SCENARIOS / "maze.yaml"), method=method)
    ref, run, env = run_scenario_reference(sc, None)
    s, world = await run_distributed(sc, out=None, clock="lockstep")
    assert s.H == ref.H
    assert [[env.cell_of(p) for p in pts] for pts in world.recorder.positions] == run.cells


@pytest.mark.slow
@pytest.mark.asyncio
async def test_lockstep_with_the_gradient_of_eq12_reproduces_the_reference() -> None:
    # the simple room is one where the two gradients give different runs
    scen = SCENARIOS / "paper_simple_room.yaml"
    sc = load_scenario(scen, ["run.gradient=eq12"])
    ref, run, env = run_scenario_reference(sc, None)
    line17, _, _ = shipped_reference("paper_simple_room")
    assert ref.H != line17.H
    s, world = await run_distributed(sc, out=None, clock="lockstep")
    assert s.H == ref.H
    assert [[env.cell_of(p) for p in pts] for pts in world.recorder.positions] == run.cells
