"""``dsd experiment --cluster``: a sweep on a Dask cluster of worker processes gives the
tables ``--jobs`` gives, and a worker killed mid-run loses only that run, which is redone."""

from __future__ import annotations

import csv
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from agents.experiment import local_cluster, run_sweep
from dsd.sweep import load_sweep
from tests.agents.test_experiment import TINY, write_sweep

distributed = pytest.importorskip("distributed")

# what measures the machine, not the run
MACHINE = {"wall_s"}


def _table(out: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    return [{k: v for k, v in r.items() if k not in MACHINE} for r in rows]


@pytest.mark.slow
def test_a_sweep_on_two_cluster_workers_equals_jobs_two(tmp_path: Path) -> None:
    sweep = load_sweep(write_sweep(tmp_path, TINY))
    run_sweep(sweep, tmp_path / "jobs", jobs=2)
    res = run_sweep(sweep, tmp_path / "cluster", cluster="local:2")
    assert res["finished"] == len(sweep.runs) and not res["failed"]
    assert _table(tmp_path / "cluster") == _table(tmp_path / "jobs")
    # every run's files came back from the workers, and the figures were drawn from them
    for run in sweep.runs:
        for name in ("summary.json", "trajectories.csv", "scenario.yaml"):
            a = tmp_path / "cluster" / "runs" / run.run_id / name
            b = tmp_path / "jobs" / "runs" / run.run_id / name
            assert a.read_bytes() == b.read_bytes() or name == "summary.json"
    assert list((tmp_path / "cluster").glob("sweep_*.png"))
    # a resumed cluster sweep redoes nothing
    again = run_sweep(sweep, tmp_path / "cluster", cluster="local:2")
    assert again["finished"] == len(sweep.runs)


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_only_that_run(tmp_path: Path) -> None:
    sweep = load_sweep(write_sweep(tmp_path, TINY))
    run_sweep(sweep, tmp_path / "jobs", jobs=2)
    killed: list[int] = []
    with local_cluster(2) as cluster, distributed.Client(cluster) as client:

        def kill_one() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                busy = [w for w, tasks in client.processing().items() if tasks]
                if busy:
                    time.sleep(1.0)  # well into the run
                    pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
                time.sleep(0.05)

        killer = threading.Thread(target=kill_one)
        killer.start()
        res = run_sweep(sweep, tmp_path / "cluster", cluster=cluster.scheduler_address)
        killer.join()
    assert killed, "no worker was busy to be killed"
    assert res["finished"] == len(sweep.runs) and not res["failed"]
    assert _table(tmp_path / "cluster") == _table(tmp_path / "jobs")


@pytest.mark.slow
def test_a_sweep_on_a_local_cluster_prints_dsds_lines_not_dasks(tmp_path: Path) -> None:
    # issue 38, item 5: 37 of the 45 lines of `--cluster local:2` were Dask's INFO logging
    import subprocess
    import sys

    from tests.conftest import ROOT

    sweep = write_sweep(tmp_path, TINY.replace("repetitions: 2", "repetitions: 1"))
    got = subprocess.run(
        [sys.executable, "-m", "agents.cli", "experiment", str(sweep), "--out",
         str(tmp_path / "out"), "--cluster", "local:2"],
        cwd=ROOT, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert got.returncode == 0, got.stderr
    said = (got.stdout + got.stderr).splitlines()
    assert not [line for line in said if "distributed." in line], said
    assert len(said) <= 6, said  # the plan, a progress line per run, the end
