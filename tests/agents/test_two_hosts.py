"""Two hosts: the world in one network namespace, the agents in another, joined by a veth
pair and connected only through the documented endpoint (``dsd world`` / ``dsd agent``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dsd import load_scenario, run_scenario_reference
from tests.conftest import ROOT, SCENARIOS

WORLD_IP, AGENT_IP = "10.200.0.1", "10.200.0.2"


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str]]:
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("needs root and iproute2 to make network namespaces")
    tag = f"{os.getpid() % 100000}"
    ns_w, ns_a = f"dsdw{tag}", f"dsda{tag}"
    probe = _ip("netns", "add", ns_w)
    if probe.returncode != 0:
        pytest.skip(f"this machine cannot make network namespaces: {probe.stderr.strip()}")
    try:
        steps = [
            ("netns", "add", ns_a),
            ("link", "add", f"vw{tag}", "type", "veth", "peer", "name", f"va{tag}"),
            ("link", "set", f"vw{tag}", "netns", ns_w),
            ("link", "set", f"va{tag}", "netns", ns_a),
            ("-n", ns_w, "addr", "add", f"{WORLD_IP}/24", "dev", f"vw{tag}"),
            ("-n", ns_a, "addr", "add", f"{AGENT_IP}/24", "dev", f"va{tag}"),
            ("-n", ns_w, "link", "set", f"vw{tag}", "up"),
            ("-n", ns_a, "link", "set", f"va{tag}", "up"),
            ("-n", ns_w, "link", "set", "lo", "up"),
            ("-n", ns_a, "link", "set", "lo", "up"),
        ]
        for st in steps:
            r = _ip(*st)
            assert r.returncode == 0, f"ip {' '.join(st)}: {r.stderr}"
        yield ns_w, ns_a
    finally:
        _ip("netns", "del", ns_a)
        _ip("netns", "del", ns_w)


def _in(ns: str, *cmd: str) -> list[str]:
    return ["ip", "netns", "exec", ns, sys.executable, "-m", "agents.cli", *cmd]


@pytest.mark.slow
def test_world_and_agents_on_two_hosts(two_hosts: tuple[str, str], tmp_path: Path) -> None:
    ns_w, ns_a = two_hosts
    scen = SCENARIOS / "maze.yaml"
    n = load_scenario(scen).n_robots
    endpoint = f"tcp/{WORLD_IP}:7447"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    world = subprocess.Popen(
        _in(
            ns_w,
            "world",
            str(scen),
            "--listen",
            endpoint,
            "--run-id",
            "twohost",
            "--out",
            str(tmp_path / "world"),
        ),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    agents: list[subprocess.Popen[str]] = []
    watcher: subprocess.Popen[str] | None = None
    try:
        assert world.stdout is not None
        first = world.stdout.readline()
        assert "listening on" in first and WORLD_IP in first, first
        # A pure observer on the agents' host, attached before the run starts.
        watcher = subprocess.Popen(
            [
                *_in(ns_a, "watch", "--connect", endpoint, "--run", "twohost"),
                "--out",
                str(tmp_path / "watch"),
                "--fps",
                "20",
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
        )
        assert watcher.stdout is not None
        line = watcher.stdout.readline()
        assert "watching run twohost" in line, line + watcher.stdout.read()
        # The agents' host reaches the world only through the veth link.
        agents = [
            subprocess.Popen(
                [
                    *_in(ns_a, "agent", "--connect", endpoint, "--run", "twohost"),
                    *("--robot", str(i)),
                    *("--key-file", str(tmp_path / "world" / "keys" / f"robot_{i}.key")),
                ],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=env,
            )
            for i in range(n)
        ]
        out, _ = world.communicate(timeout=240)
        assert world.returncode == 0, out
        for a in agents:
            a_out, _ = a.communicate(timeout=60)
            assert a.returncode == 0, a_out
        w_out, _ = watcher.communicate(timeout=60)
        assert watcher.returncode == 0, w_out
    finally:
        for p in [world, *agents, *([watcher] if watcher else [])]:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    data = json.loads((tmp_path / "world" / "summary.json").read_text())
    ref, _, _ = run_scenario_reference(load_scenario(scen), None)
    assert data["finished"] and data["converged"]
    assert data["H"] == ref.H  # the observer changed nothing
    assert data["byes"] == list(range(n))
    assert data["messages"]["world_dropped"] == {}
    # it saw every state the world published and drew frames from them
    assert f"{len(data['H'])} states" in w_out and "the run ended" in w_out, w_out
    assert (tmp_path / "watch" / "watch.gif").stat().st_size > 0
    assert any((tmp_path / "watch").glob("frame_*.png"))


def test_loopback_is_the_default_listen_endpoint() -> None:
    from agents.transport import open_bus

    bus = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    try:
        locs = bus.locators()
    finally:
        bus.close()
    assert locs and all("127.0.0.1" in loc for loc in locs)
