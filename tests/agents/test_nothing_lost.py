"""Nothing lost: a killed world leaves readable results that say so, and no orphan agents."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.launch import private_folder
from tests.conftest import ROOT, SCENARIOS


def _agents_of(run_id: str) -> list[int]:
    """Live agent processes of a run, read from /proc (no pgrep needed)."""
    want = f"agents.cli agent --run {run_id}"
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if want in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def _gone(run_id: str, within: float = 15.0) -> bool:
    """Whether every agent process of the run has exited, polling for up to ``within`` s
    (an agent that said bye may take a moment to close its session and exit)."""
    deadline = time.monotonic() + within
    while _agents_of(run_id):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def _start(
    tmp: Path, run_id: str, *, agents: str = "processes", sigint_ignored: bool = False
) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "agents.cli", "run", str(SCENARIOS / "paper_office.yaml")]
    cmd += ["--clock", "realtime", "--agents", agents, "--run-id", run_id]
    cmd += ["--out", str(tmp / "run")]

    def ignore_sigint() -> None:  # as a shell does for `cmd &` in a script
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    (tmp / "tmp").mkdir(exist_ok=True)  # the run's private socket folder goes here
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        env={**os.environ, "TMPDIR": str(tmp / "tmp")},
        start_new_session=True,
        stderr=subprocess.PIPE,
        preexec_fn=ignore_sigint if sigint_ignored else None,
    )


def _wait_running(tmp: Path, proc: subprocess.Popen[bytes]) -> dict:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        try:
            data = json.loads((tmp / "run" / "summary.json").read_text())
            if len(data["H"]) >= 20:  # two seconds of samples at 10 Hz
                return data
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    raise AssertionError("the run never got going")


@pytest.mark.slow
def test_sigkill_of_the_world_leaves_readable_results_and_no_orphans(tmp_path: Path) -> None:
    proc = _start(tmp_path, "killworld")
    _wait_running(tmp_path, proc)
    assert len(_agents_of("killworld")) == 6
    os.kill(proc.pid, signal.SIGKILL)  # the world only; its agents are in their own groups
    proc.communicate(timeout=30)
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["finished"] is False and data["stop_reason"] == "running"
    assert len(data["H"]) >= 20 and data["run_id"] == "killworld"
    rows = (tmp_path / "run" / "trajectories.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,") and len(rows) > 20 * 6
    deadline = time.monotonic() + 15  # the agents see the world's token go (1 s lease)
    while _agents_of("killworld") and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _agents_of("killworld")
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, "agents outlived their world"
    # issue 16, item 6: the private socket folder outlives a SIGKILLed world, and the next
    # run on this machine removes it (its owner is gone)
    (orphan,) = (tmp_path / "tmp").glob("dsd-*")
    assert (orphan / "world.sock").exists()
    mine = private_folder(tmp_path / "tmp")
    assert not orphan.exists() and list((tmp_path / "tmp").glob("dsd-*")) == [mine]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("agents", "sigint_ignored"), [("processes", False), ("tasks", True), ("processes", True)]
)
def test_sigterm_stops_a_run_like_ctrl_c(tmp_path: Path, agents: str, sigint_ignored: bool) -> None:
    # With SIGINT ignored, as for a background job of a shell script, SIGTERM used to do
    # nothing (it was forwarded as SIGINT only): `dsd run ... & kill $!` kept running.
    run_id = f"term{agents}{int(sigint_ignored)}"
    proc = _start(tmp_path, run_id, agents=agents, sigint_ignored=sigint_ignored)
    _wait_running(tmp_path, proc)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "Traceback" not in err.decode()
    data = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert data["finished"] is False and data["stop_reason"] == "interrupted"
    if agents == "processes":  # every agent process said bye: flushed, then closed
        assert sorted(data["byes"]) == list(range(6))
    assert _gone(run_id)
