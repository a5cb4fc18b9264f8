from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dsd import load_scenario, run_scenario_reference
from dsd.results import RUN_FIGURES
from tests.conftest import ROOT, SCENARIOS, shipped_reference

SUMMARY_KEYS = {
    "scenario",
    "robots",
    "iterations",
    "converged",
    "iterations_to_converge",
    "H",
    "H_final",
    "collisions",
    "min_pair_distance_m",
    "min_clearance_m",
    "on_vgvd_fraction",
    "wall_s",
}


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_converges_safely(path: Path) -> None:
    sc = load_scenario(path)
    summary, run, env = shipped_reference(path.stem)
    assert summary.converged, f"{path.stem} not at rest after {summary.iterations}"
    assert summary.outcome == summary.stop_reason == "converged"
    final = summary.extra["final"]
    assert [r["robot"] for r in final] == list(range(sc.n_robots))
    assert all(r["on_vgvd"] and r["blocked_by"] is None and r["mode"] == "rest" for r in final)
    assert [tuple(r["cell"]) for r in final] == run.cells[-1]
    # the GVD is clean: one piece per usable safe component, no cycle round free space
    # only, no dead end shorter than the pruning length
    q = summary.extra["graph"]["gvd_quality"]
    assert q["components_without_one_gvd"] == 0 and q["empty_cycles"] == 0
    prune = sc.gvd.prune_length if sc.gvd.prune_length is not None else 4 * env.cell_size
    assert q["shortest_spur_m"] is None or q["shortest_spur_m"] >= prune
    assert summary.extra["graph"]["clearance_measured_on"] == "the map as loaded"
    assert summary.collisions == 0
    assert summary.min_pair_distance_m >= 2 * sc.robots.radius
    assert summary.min_clearance_m >= sc.robots.radius
    # every robot ends on the VGVD (of the map in force at the end, where the world changes)
    world = run.world
    assert world is not None
    assert all(world.at(run.iterations).vgvd[c] for c in run.cells[-1])
    assert summary.H_final < summary.H[0]
    # once every robot is on the VGVD nobody gives way and H* never increases (the
    # dead-band; dsd.decision, items 3, 6 and 7), within each epoch of a world that changes
    # (a change of the density or the map changes H* itself: dsd.timeline)
    for k in range(1, len(run.H)):
        here = world.at(k)
        if world.epoch_at(k) != world.epoch_at(k - 1):
            continue
        if not all(here.vgvd[c] for c in run.cells[k - 1]):
            continue
        assert not any(d.mode == "yield" for d in run.decisions[k - 1]), k
        assert run.H[k] <= run.H[k - 1] * (1 + 1e-9), k


def test_results_folder(tmp_path: Path) -> None:
    out = tmp_path / "run"
    sc = load_scenario(SCENARIOS / "maze.yaml")
    _summary, run, _ = run_scenario_reference(sc, out)
    data = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(data)
    assert data["finished"] is True and data["converged"] is True
    assert len(data["H"]) == data["iterations"] + 1 == len(run.cells)
    assert data["H_final"] == data["H"][-1]
    with open(out / "trajectories.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == (data["iterations"] + 1) * sc.n_robots
    last = [r for r in rows if int(r["iteration"]) == data["iterations"]]
    assert {int(r["robot"]) for r in last} == set(range(sc.n_robots))
    assert all(math.isfinite(float(r["x"])) for r in rows)


def _dsd(*args: str, cwd: Path = ROOT, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dsd.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )  # type: ignore[call-overload]


@pytest.mark.slow
def test_cli_run_writes_every_figure_and_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "room"
    p = _dsd(
        "run", str(SCENARIOS / "paper_simple_room.yaml"), "--engine", "reference", "--out", str(out)
    )
    assert p.returncode == 0, p.stderr
    for name in (*RUN_FIGURES, "summary.json", "trajectories.csv"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "cost.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = _dsd("run", str(SCENARIOS / "paper_simple_room.yaml"), "--out", str(out))
    assert again.returncode == 2 and "previous run" in again.stderr


@pytest.mark.slow
def test_cli_inspect(tmp_path: Path) -> None:
    p = _dsd("inspect", str(SCENARIOS / "depot.yaml"), "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    stats = json.loads(p.stdout[: p.stdout.rindex("}") + 1])
    assert stats["rows"] == 62 and stats["cols"] == 121 and stats["vgvd_cells"] > 0
    assert (tmp_path / "inspect.png").exists()


def test_cli_bad_scenario_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    text = (SCENARIOS / "maze.yaml").read_text().replace("radius:", "raduis:")
    bad.write_text(text.replace("maps/maze.png", str(SCENARIOS / "maps" / "maze.png")))
    p = _dsd("run", str(bad), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert "bad.yaml" in p.stderr and "raduis" in p.stderr and "did you mean 'radius'" in p.stderr


def test_cli_unwritable_output(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    p = _dsd("run", str(SCENARIOS / "maze.yaml"), "--out", str(f))
    assert p.returncode == 2 and "not a folder" in p.stderr


@pytest.mark.slow
def test_ctrl_c_flushes_results(tmp_path: Path) -> None:
    out = tmp_path / "office"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dsd.cli",
            "run",
            str(SCENARIOS / "paper_office.yaml"),
            "--out",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    csv_path = out / "trajectories.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if csv_path.exists() and csv_path.read_text().count("\n") > 6 * 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    data = json.loads((out / "summary.json").read_text())
    assert data["finished"] is False and data["stop_reason"] == "interrupted"
    assert len(data["H"]) >= 5
    assert os.path.getsize(csv_path) > 0
