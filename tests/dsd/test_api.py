"""The Python API: ``dsd.run`` in a script or a notebook."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dsd
from tests.conftest import ROOT, SCENARIOS


@pytest.mark.slow
def test_run_returns_the_summary_and_the_samples_as_arrays() -> None:
    res = dsd.run(SCENARIOS / "maze.yaml", **{"run.max_iterations": 5})
    assert res.summary.outcome == "max_iterations" and res.summary.iterations == 5
    assert res.positions.shape == (6, 4, 2) and res.alive.all()
    assert res.H.tolist() == res.summary.H
    full = dsd.run(SCENARIOS / "maze.yaml")
    assert np.array_equal(full.positions[:6], res.positions)  # the override only cut it short
    fig = res.plot()
    assert len(fig.axes) == 2


def test_run_takes_a_document_and_underscored_overrides() -> None:
    import yaml

    doc = yaml.safe_load((SCENARIOS / "maze.yaml").read_text())
    doc["map"]["image"] = str(SCENARIOS / doc["map"]["image"])
    before = repr(doc)
    res = dsd.run(doc, run__max_iterations=3, metric__w1=20)
    assert res.summary.iterations == 3 and res.env.w1 == 20
    assert repr(doc) == before  # the caller's document is not changed
    with pytest.raises(dsd.ScenarioError, match=r"faults\.los"):
        dsd.run(doc, faults__los=0.1)
    with pytest.raises(dsd.DsdError, match="engine must be one of"):
        dsd.run(doc, engine="warp")


@pytest.mark.slow
def test_the_zenoh_engine_equals_the_reference() -> None:
    ref = dsd.run(SCENARIOS / "maze.yaml")
    res = dsd.run(SCENARIOS / "maze.yaml", engine="zenoh", clock="lockstep")
    assert res.H.tolist() == ref.H.tolist()
    assert np.array_equal(res.positions, ref.positions)


def test_the_dataframe_when_pandas_is_there() -> None:
    pd = pytest.importorskip("pandas")
    df = dsd.run(SCENARIOS / "maze.yaml", run__max_iterations=2).dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == 3 * 4
    assert list(df.columns) == ["sample", "t", "robot", "x", "y", "alive", "H"]


def test_importing_the_library_imports_neither_asyncio_nor_zenoh() -> None:
    code = (
        "import sys, dsd, dsd.api, dsd.recording, dsd.overrides, dsd.sweep_results; "
        "print([m for m in ('asyncio', 'zenoh', 'agents') if m in sys.modules])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.slow
def test_the_notebook_walkthrough_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    # issue 15, item 5: docs/notebook.md is run, block by block, as a reader would
    import re

    pytest.importorskip("pandas")
    text = (ROOT / "docs" / "notebook.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(ROOT)
    scope: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "docs/notebook.md", "exec"), scope)


@pytest.mark.slow
def test_faults_are_refused_by_the_engine_that_cannot_inject_them_and_run_on_the_one_that_can(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 38, item 2: the reference engine ran the README's lossy example fault-free, with
    # an empty warnings list
    with pytest.raises(dsd.ScenarioError, match=r"key 'faults\.loss'.*engine=\"zenoh\""):
        dsd.run(SCENARIOS / "maze.yaml", **{"faults.loss": 0.2})
    from agents.cli import main

    maze = str(SCENARIOS / "maze.yaml")
    code = main(
        ["run", maze, "--engine", "reference", "--set", "faults.range=5", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert code == 2 and "faults.range" in err and "Traceback" not in err, err
    assert not (tmp_path / "summary.json").exists()
    res = dsd.run(SCENARIOS / "maze.yaml", engine="zenoh", **{"faults.loss": 0.2})
    assert res.summary.extra["messages"]["lost"] > 0  # the README's example, faults working
