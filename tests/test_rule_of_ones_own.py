"""A rule of one's own (issue 37, item 2): the example rule ``examples/rules/densest.py`` is
one file whose last line registers it; with ``DSD_RULES`` naming it and ``method: densest``
it runs in the reference engine, in lockstep (agents as tasks and as processes, which
inherit the variable) equal to the reference byte for byte, under the virtual and realtime
clocks, in a sweep and in the stress battery; a broken rule file or a rule that returns a
cell it may not step to fails in one line naming it."""

from __future__ import annotations

import asyncio
import hashlib
from pathlib import Path

import pytest

from dsd import load_scenario, run_scenario_reference
from dsd.errors import DsdError, GraphError
from dsd.methods import METHODS, load_rules

ROOT = Path(__file__).resolve().parents[1]
RULE = ROOT / "examples" / "rules" / "densest.py"
ROOM = ROOT / "scenarios" / "paper_simple_room.yaml"
OFFICE = ROOT / "scenarios" / "paper_office.yaml"


@pytest.fixture
def densest(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DSD_RULES", str(RULE))
    load_rules()
    assert "densest" in METHODS


def _digest(folder: Path) -> str:
    return hashlib.sha256((folder / "trajectories.csv").read_bytes()).hexdigest()


def test_the_example_is_one_file_with_one_registration() -> None:
    text = RULE.read_text()
    assert text.count("register_rule(") == 1
    assert text.rstrip().splitlines()[-1].startswith("register_rule(")


@pytest.mark.usefixtures("densest")
def test_reference_and_lockstep_tasks_agree(tmp_path: Path) -> None:
    from agents.launch import run_distributed

    sc = load_scenario(OFFICE, ["method=densest"])
    ref, run, _ = run_scenario_reference(sc, tmp_path / "ref")
    assert ref.outcome == "converged" and ref.collisions == 0
    assert run.cells[-1] != run.cells[0]  # the robots did climb
    asyncio.run(run_distributed(sc, out=tmp_path / "z", clock="lockstep"))
    assert _digest(tmp_path / "z") == _digest(tmp_path / "ref")


@pytest.mark.slow
@pytest.mark.usefixtures("densest")
def test_agents_as_processes_inherit_the_rule(tmp_path: Path) -> None:
    from agents.launch import run_distributed

    sc = load_scenario(ROOM, ["method=densest"])
    run_scenario_reference(sc, tmp_path / "ref")
    _, world = asyncio.run(
        run_distributed(sc, out=tmp_path / "p", clock="lockstep", agents="processes")
    )
    assert _digest(tmp_path / "p") == _digest(tmp_path / "ref")
    assert all(p.returncode == 0 for p in world.processes)  # type: ignore[attr-defined]


@pytest.mark.slow
@pytest.mark.usefixtures("densest")
@pytest.mark.parametrize("clock", ["virtual", "realtime"])
def test_timed_clocks_run_the_rule_safely(clock: str) -> None:
    from agents.launch import run_distributed

    sc = load_scenario(ROOM, ["method=densest", "runtime.max_time=20"])
    got, _ = asyncio.run(run_distributed(sc, out=None, clock=clock))
    assert got.collisions == 0 and got.interferences == 0  # safe, whatever the rule asks
    assert got.H_final != got.H[0]  # and it did ask


@pytest.mark.usefixtures("densest")
def test_the_stress_battery_takes_the_rule_by_name() -> None:
    from dsd.stress import run_battery

    sc = load_scenario(ROOM, ["method=densest"])
    runs = run_battery(sc, range(2), jobs=2)  # worker processes: they load DSD_RULES too
    assert len(runs) == 4 and all(r.collisions == 0 for r in runs)
    assert all(r.outcome.name in ("converged", "deadlocked") for r in runs)


@pytest.mark.slow
@pytest.mark.usefixtures("densest")
def test_a_sweep_takes_the_rule_as_an_axis(tmp_path: Path) -> None:
    from agents.experiment import run_sweep
    from dsd.sweep import load_sweep

    spec = tmp_path / "rules.yaml"
    spec.write_text(
        f"name: rules\nbase: {ROOM}\nclock: lockstep\nrepetitions: 1\nseed: 0\n"
        "axes:\n  method: [gvd, densest]\n"
    )
    counts = run_sweep(load_sweep(spec), tmp_path / "out", jobs=2)
    assert counts["finished"] == 2 and not counts["failed"], counts
    rows = (tmp_path / "out" / "runs.csv").read_text()
    assert "densest" in rows


def test_a_broken_rule_file_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bad = tmp_path / "broken_rule.py"
    bad.write_text("raise RuntimeError('oops')\n")
    monkeypatch.setenv("DSD_RULES", str(bad))
    with pytest.raises(DsdError, match=r"DSD_RULES: .*broken_rule\.py: RuntimeError: oops"):
        load_rules()
    monkeypatch.setenv("DSD_RULES", str(tmp_path / "missing.py"))
    with pytest.raises(DsdError, match="no such file"):
        load_rules()


def test_a_rule_that_jumps_is_stopped_naming_it(tmp_path: Path) -> None:
    from dsd.decision import STEPS
    from dsd.rules import register_rule

    register_rule("jumper", lambda view: (0, 0), summary="test: steps anywhere")
    try:
        sc = load_scenario(ROOM, ["method=jumper"])
        with pytest.raises(
            GraphError, match=r"rule 'jumper' asked robot \d+ to step from \(\d+, \d+\) to \(0, 0\)"
        ):
            run_scenario_reference(sc, None)
    finally:  # (the registry is the process's: leave it as it was)
        METHODS.pop("jumper", None)
        STEPS.pop("jumper", None)
