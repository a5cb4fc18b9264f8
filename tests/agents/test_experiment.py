"""``dsd experiment``: a sweep runs in parallel processes, resumes, and survives Ctrl-C."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.experiment import run_sweep
from dsd import ScenarioError
from dsd.sweep import load_sweep
from tests.conftest import ROOT, SCENARIOS


def read_rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


def write_sweep(tmp: Path, body: str, name: str = "sweep.yaml") -> Path:
    p = tmp / name
    p.write_text(f"base: {SCENARIOS / 'maze.yaml'}\n" + body)
    return p


TINY = """name: tiny
clock: lockstep
repetitions: 2
axes:
  faults.loss: [0.0, 0.3]
"""


@pytest.mark.slow
def test_sweep_writes_tables_and_resumes_without_redoing(tmp_path: Path) -> None:
    sw = load_sweep(write_sweep(tmp_path, TINY))
    out = tmp_path / "out"
    res = run_sweep(sw, out, jobs=2)
    assert res["finished"] == 4 and not res["failed"]
    rows = read_rows(out / "runs.csv")
    assert [r["run_id"] for r in rows] == ["p00-s0", "p00-s1", "p01-s0", "p01-s1"]
    assert {r["axis:faults.loss"] for r in rows} == {"0.0", "0.3"}
    for r in rows:
        assert r["status"] == "finished" and r["converged"] == "True"
        assert r["collisions"] == "0" and r["interferences"] == "0"
        assert float(r["H_ratio"]) > 0
    lossy = [r for r in rows if r["axis:faults.loss"] == "0.3"]
    assert all(int(r["dropped"]) > 0 for r in lossy)
    md = (out / "summary.md").read_text()
    assert "| p00 | 0.0 |" in md and "| p01 | 0.3 |" in md
    assert (out / "sweep_faults_loss.png").stat().st_size > 0
    assert (out / "sweep_H_over_time.png").stat().st_size > 0
    # each run keeps exactly what it ran
    doc = (out / "runs" / "p01-s1" / "scenario.yaml").read_text()
    assert "loss: 0.3" in doc and "seed: 1" in doc
    # resume: nothing finished is run again
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*/summary.json")}
    (out / "runs" / "p01-s0" / "summary.json").unlink()  # as if that run had been cut short
    res = run_sweep(sw, out, jobs=1)
    assert res["finished"] == 4
    for p, t in stamps.items():
        if "p01-s0" not in str(p):
            assert p.stat().st_mtime_ns == t, p
    assert (out / "runs" / "p01-s0" / "summary.json").exists()


def test_a_different_sweep_is_not_mixed_into_a_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps({"name": "other", "digest": "x"}))
    sw = load_sweep(write_sweep(tmp_path, TINY))
    from dsd.errors import DsdError

    with pytest.raises(DsdError, match="different sweep"):
        run_sweep(sw, out)


@pytest.mark.parametrize(
    ("body", "key", "words"),
    [
        ("axes: {faults.los: [0.1]}\n", "axes (p00: faults.los=0.1)", "faults.los"),
        ("clock: sometimes\n", "clock", "lockstep"),
        ("axes: {faults.loss: []}\n", "axes.faults.loss", "non-empty"),
        ("axes: {robots.count: [9]}\n", "axes.robots.count[0]", "[1, 4]"),
        ("repetition: 3\n", "repetition", "did you mean"),
        ("engine: reference\naxes: {faults.loss: [0.2]}\n", "engine", "faults need zenoh"),
    ],
)
def test_sweep_errors_name_file_and_key(tmp_path: Path, body: str, key: str, words: str) -> None:
    with pytest.raises(ScenarioError) as ei:
        load_sweep(write_sweep(tmp_path, body))
    assert ei.value.key == key and words in str(ei.value) and "sweep.yaml" in str(ei.value)


@pytest.mark.slow
def test_ctrl_c_keeps_finished_runs_and_the_rerun_completes(tmp_path: Path) -> None:
    p = write_sweep(
        tmp_path,
        "name: slow\nclock: lockstep\nrepetitions: 6\nbaseline: false\n"
        "axes: {faults.delay: [{fixed: 1}]}\n",
    )
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "agents.cli", "experiment", str(p), "--out", str(out)]
    # Ctrl-C must reach it even where this suite runs with SIGINT ignored (a background job
    # of a script ignores it, and the child would inherit that: the sweep then ran to its end)
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        start_new_session=True,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120

    def finished() -> bool:  # a running world keeps a summary.json that says finished: false
        for f in out.glob("runs/*/summary.json"):
            try:
                if json.loads(f.read_text()).get("finished"):
                    return True
            except ValueError:
                pass
        return False

    while not finished() and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()[-2000:]
    rows = read_rows(out / "runs.csv")
    done = [r for r in rows if r["status"] == "finished"]
    assert 1 <= len(done) < 6  # what had finished is in the table
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    rows = read_rows(out / "runs.csv")
    assert [x["status"] for x in rows] == ["finished"] * 6


@pytest.mark.parametrize(
    "path", sorted((SCENARIOS / "experiments").glob("*.yaml")), ids=lambda p: p.stem
)
def test_shipped_sweeps_load(path: Path) -> None:
    sw = load_sweep(path)
    assert sw.runs and sw.base.is_file()


def test_a_sweep_plot_against_one_axis_says_what_it_pooled_over_the_others() -> None:
    # issue 38, item 4: a sweep's plot against one axis pooled the others silently
    from dsd.sweep_results import axis_series

    one = {"faults.loss": [0.0, 0.2]}
    assert axis_series(one, "faults.loss") == (None, [(None, "median over seeds")], "seeds")
    two = {"faults.loss": [0.0, 0.2], "faults.range": [5.0, 10.0]}
    split, series, over = axis_series(two, "faults.loss")
    assert split == "faults.range" and over == "seeds" and len(series) == 2
    assert series[0][1] == "faults.range: 5.0"
    three = {**two, "seed_of_map": [1, 2]}
    split, series, over = axis_series(three, "faults.loss")
    assert split is None and over == "seeds, pooled over faults.range, seed_of_map"
