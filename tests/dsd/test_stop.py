"""The paper's stopping test (issue 35, item 5): ``run.stop.kind: motion`` ends a run once no
robot has moved farther than a threshold for a window, so the paper's restless rule
(``run.deadband: none``), whose robots step to and fro at its optimum for ever, comes to an
end; the default (``rest``: nothing moved) is unchanged."""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
import pytest

from dsd import load_scenario, run_scenario_reference
from dsd.errors import ScenarioError
from dsd.outcome import MotionTest, RestTest, stop_test
from dsd.scenario import StopSpec

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "scenarios" / "paper_simple_room.yaml"


def test_the_restless_rule_ends_under_the_motion_test_where_it_rests() -> None:
    restless, _, _ = run_scenario_reference(
        load_scenario(ROOM, ["run.deadband=none", "run.max_iterations=200"]), None
    )
    assert restless.stop_reason == "max_iterations"  # it never rests: robots step to and fro
    paper, _, _ = run_scenario_reference(
        load_scenario(ROOM, ["run.deadband=none", "run.stop.kind=motion"]), None
    )
    assert paper.stop_reason == "converged" and paper.iterations < restless.iterations
    # the same run up to where the test fired, ended at the restless run's level
    assert paper.H == restless.H[: len(paper.H)]
    tail = statistics.mean(restless.H[-50:])
    assert abs(paper.H_final - tail) <= 0.01 * tail


def test_the_default_end_test_is_unchanged() -> None:
    a, _, _ = run_scenario_reference(load_scenario(ROOM), None)
    b, _, _ = run_scenario_reference(load_scenario(ROOM, ["run.stop.kind=rest"]), None)
    assert a.H == b.H and a.iterations == b.iterations and a.stop_reason == "converged"


def test_motion_within_the_threshold_is_rest_and_beyond_it_starts_again() -> None:
    t = MotionTest(window=3, patience=10, threshold=0.75)
    here, there = np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([[0.5, 0.0], [5.0, 5.0]])
    assert t.update(1, moved=True, held=False, xy=here) is None  # the window begins
    assert t.update(2, moved=True, held=False, xy=there) is None
    assert t.update(3, moved=True, held=False, xy=here) is None
    assert t.update(4, moved=True, held=False, xy=there) == "rest"  # to and fro, 0.5 m
    t = MotionTest(window=3, patience=10, threshold=0.75)
    t.update(1, moved=True, held=False, xy=here)
    t.update(2, moved=True, held=False, xy=there)
    assert t.update(3, moved=True, held=False, xy=here + np.array([1.0, 0.0])) is None  # 1 m: again
    assert t.last_move == 3
    held = MotionTest(window=2, patience=4, threshold=0.75)
    out = [held.update(k, moved=False, held=True, xy=here) for k in range(1, 7)]
    assert out == [None, None, None, None, "deadlock", "deadlock"]


def test_stop_test_picks_the_kind_and_a_threshold_of_one_and_a_half_cells() -> None:
    assert type(stop_test(StopSpec(), 3, 20, 0.5)) is RestTest
    m = stop_test(StopSpec(kind="motion"), 3, 20, 0.5)
    assert isinstance(m, MotionTest) and m.threshold == 0.75 and m.window == 3
    m = stop_test(StopSpec(kind="motion", threshold=0.2, window=7), 3, 20, 0.5)
    assert m.threshold == 0.2 and m.window == 7  # the spec's own, where it gives them


@pytest.mark.parametrize(
    ("override", "key"),
    [("run.stop.kind=still", "run.stop.kind"), ("run.stop.threshold=-1", "run.stop.threshold")],
)
def test_a_bad_stop_key_is_named(override: str, key: str) -> None:
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario(ROOM, [override])


@pytest.mark.asyncio
async def test_lockstep_ends_where_the_reference_does_under_the_motion_test() -> None:
    from agents.launch import run_distributed

    sc = load_scenario(ROOM, ["run.deadband=none", "run.stop.kind=motion"])
    ref, _, _ = run_scenario_reference(sc, None)
    got, _ = await run_distributed(sc, out=None, clock="lockstep")
    assert got.H == ref.H and got.outcome == ref.outcome == "converged"
