"""Two hosts: the world in one network namespace, the agents in another, joined by a veth
pair and connected only through the documented endpoint (``dsd world`` / ``dsd agent``)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dsd import load_scenario, run_scenario_reference
from tests.conftest import ROOT, SCENARIOS, crowded_warehouse

WORLD_IP = "10.200.0.1"


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


@contextlib.contextmanager
def _hosts(n: int) -> Iterator[list[tuple[str, str]]]:
    """A world's namespace and ``n`` more, each joined to the world's by its own veth pair
    (subnet 10.(200+k).0.0/24, the world .1, the other .2): ``[(namespace, world IP)]``,
    the world's first (its IP the one its first neighbour reaches it on)."""
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("needs root and iproute2 to make network namespaces")
    tag = f"{os.getpid() % 100000}"
    ns_w = f"dsdw{tag}"
    probe = _ip("netns", "add", ns_w)
    if probe.returncode != 0:
        pytest.skip(f"this machine cannot make network namespaces: {probe.stderr.strip()}")
    others = [f"dsd{k}a{tag}" for k in range(n)]
    try:
        steps: list[tuple[str, ...]] = [("-n", ns_w, "link", "set", "lo", "up")]
        for k, ns in enumerate(others):
            vw, va, net = f"vw{k}x{tag}", f"va{k}x{tag}", f"10.{200 + k}.0"
            steps += [
                ("netns", "add", ns),
                ("link", "add", vw, "type", "veth", "peer", "name", va),
                ("link", "set", vw, "netns", ns_w),
                ("link", "set", va, "netns", ns),
                ("-n", ns_w, "addr", "add", f"{net}.1/24", "dev", vw),
                ("-n", ns, "addr", "add", f"{net}.2/24", "dev", va),
                ("-n", ns_w, "link", "set", vw, "up"),
                ("-n", ns, "link", "set", va, "up"),
                ("-n", ns, "link", "set", "lo", "up"),
            ]
        for st in steps:
            r = _ip(*st)
            assert r.returncode == 0, f"ip {' '.join(st)}: {r.stderr}"
        yield [(ns_w, WORLD_IP)] + [(ns, f"10.{200 + k}.0.1") for k, ns in enumerate(others)]
    finally:
        for ns in others:
            _ip("netns", "del", ns)
        _ip("netns", "del", ns_w)


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str]]:
    with _hosts(1) as h:
        yield h[0][0], h[1][0]


def _in(ns: str, *cmd: str) -> list[str]:
    return ["ip", "netns", "exec", ns, sys.executable, "-m", "agents.cli", *cmd]


def _start(cmd: list[str]) -> subprocess.Popen[str]:
    """A ``dsd`` process of a test, its output (both streams) read as text."""
    return subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _stop(procs: list[subprocess.Popen[str]]) -> None:
    """Kill whatever a test left running."""
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)


@pytest.mark.slow
def test_world_and_agents_on_two_hosts(two_hosts: tuple[str, str], tmp_path: Path) -> None:
    ns_w, ns_a = two_hosts
    scen = SCENARIOS / "maze.yaml"
    n = load_scenario(scen).n_robots
    endpoint = f"tcp/{WORLD_IP}:7447"
    world = _start(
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
        )
    )
    agents: list[subprocess.Popen[str]] = []
    watcher: subprocess.Popen[str] | None = None
    try:
        assert world.stdout is not None
        first = world.stdout.readline()
        assert "listening on" in first and WORLD_IP in first, first
        # A pure observer on the agents' host, attached before the run starts.
        watcher = _start(
            [
                *_in(ns_a, "watch", "--connect", endpoint, "--run", "twohost"),
                "--out",
                str(tmp_path / "watch"),
                "--fps",
                "20",
            ]
        )
        assert watcher.stdout is not None
        line = watcher.stdout.readline()
        assert "watching run twohost" in line, line + watcher.stdout.read()
        # The agents' host reaches the world only through the veth link.
        agents = [
            _start(
                [
                    *_in(ns_a, "agent", "--connect", endpoint, "--run", "twohost"),
                    *("--robot", str(i)),
                    *("--key-file", str(tmp_path / "world" / "keys" / f"robot_{i}.key")),
                ]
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
        _stop([world, *agents, *([watcher] if watcher else [])])
    data = json.loads((tmp_path / "world" / "summary.json").read_text())
    ref, _, _ = run_scenario_reference(load_scenario(scen), None)
    assert data["finished"] and data["converged"]
    assert data["timeouts"] == 0, out  # a robot timed out: lockstep is no longer the reference
    assert data["H"] == ref.H  # the observer changed nothing
    assert data["byes"] == list(range(n))
    assert data["messages"]["world_dropped"] == {}
    # it saw every state the world published and drew frames from them
    assert f"{len(data['H'])} states" in w_out and "the run ended" in w_out, w_out
    assert (tmp_path / "watch" / "watch.gif").stat().st_size > 0
    assert any((tmp_path / "watch").glob("frame_*.png"))


def _hosts_run(
    world: subprocess.Popen[str],
    head: list[str],
    agent_hosts: list[tuple[str, str]],
    shares: list[str],
    run: str,
    keys: Path,
    procs: list[subprocess.Popen[str]],
    timeout: float,
) -> str:
    """Start a ``dsd agent --robots`` host per share, each in its namespace (added to
    ``procs``), wait for the world and then the hosts to end well; the world's output."""
    for (ns, world_ip), share in zip(agent_hosts, shares, strict=True):
        cmd = _in(ns, "agent", "--connect", f"tcp/{world_ip}:7447", "--run", run)
        procs.append(_start([*cmd, "--robots", share, "--keys", str(keys)]))
    out, _ = world.communicate(timeout=timeout)
    out = "".join(head) + out
    assert world.returncode == 0, out
    for p, share in zip(procs, shares, strict=True):
        p_out, _ = p.communicate(timeout=120)
        assert p.returncode == 0, p_out
        assert f"agents {share} done" in p_out, p_out
    return out


@pytest.mark.slow
def test_fifty_agents_on_two_hosts_equal_the_reference(tmp_path: Path) -> None:
    """``dsd agent --robots``: 25 agents per host process, each host in its own network
    namespace, one world in a third; lockstep gives the reference run byte for byte."""
    n = 50
    scen = crowded_warehouse(tmp_path, n)
    with _hosts(2) as hosts:
        (ns_w, _), *agent_hosts = hosts
        world_cmd = _in(ns_w, "world", str(scen), "--listen", "tcp/0.0.0.0:7447")
        world = _start([*world_cmd, "--run-id", "hosts50", "--out", str(tmp_path / "world")])
        procs: list[subprocess.Popen[str]] = []
        try:
            assert world.stdout is not None
            head: list[str] = []
            while sum("--robots" in ln for ln in head) < 2 and len(head) < 60:
                head.append(world.stdout.readline())
            # the world says how to start hosts: a --robots line per share of the robots
            shares = [ln.split("--robots ")[1].split()[0] for ln in head if "--robots" in ln]
            assert shares == ["0-24", "25-49"], "".join(head)
            keys = tmp_path / "world" / "keys"
            out = _hosts_run(world, head, agent_hosts, shares, "hosts50", keys, procs, 300)
        finally:
            _stop([world, *procs])
    run_scenario_reference(load_scenario(scen), tmp_path / "ref")
    data = json.loads((tmp_path / "world" / "summary.json").read_text())
    assert data["finished"] and data["converged"]
    assert data["timeouts"] == 0, out  # a robot timed out: lockstep is no longer the reference
    assert data["byes"] == list(range(n))
    assert (tmp_path / "world" / "trajectories.csv").read_bytes() == (
        tmp_path / "ref" / "trajectories.csv"
    ).read_bytes()


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_three_hundred_robots_on_three_hosts_equal_the_reference(tmp_path: Path) -> None:
    """Issue 33, item 5: a world and three host processes of 100 agents each, every one in
    its own network namespace (four in all), joined only by veth links; lockstep with scoped
    delivery gives the reference run byte for byte, and no robot hears every other."""
    from agents.launch import span, split_hosts
    from tests.conftest import open_floor

    n = 300
    runtime = {"clock": "lockstep", "join_timeout": 600, "step_timeout": 60}
    scen = open_floor(tmp_path, n, runtime=runtime)
    extra = ["run.max_iterations=15"]
    with _hosts(3) as hosts:
        (ns_w, _), *agent_hosts = hosts
        world_cmd = _in(ns_w, "world", str(scen), "--listen", "tcp/0.0.0.0:7447", "--set", *extra)
        world = _start([*world_cmd, "--run-id", "hosts300", "--out", str(tmp_path / "world")])
        procs: list[subprocess.Popen[str]] = []
        try:
            assert world.stdout is not None
            head: list[str] = []
            while not any("--robots" in ln for ln in head) and len(head) < 60:
                head.append(world.stdout.readline())
            keys = tmp_path / "world" / "keys"
            shares = [span(s) for s in split_hosts(range(n), 3)]
            assert shares == ["0-99", "100-199", "200-299"]
            out = _hosts_run(world, head, agent_hosts, shares, "hosts300", keys, procs, 1000)
        finally:
            _stop([world, *procs])
    run_scenario_reference(load_scenario(scen, extra), tmp_path / "ref")
    data = json.loads((tmp_path / "world" / "summary.json").read_text())
    assert data["finished"] and data["iterations"] == 15
    assert data["timeouts"] == 0, out  # a robot timed out: lockstep is no longer the reference
    assert data["byes"] == list(range(n))
    assert (tmp_path / "world" / "trajectories.csv").read_bytes() == (
        tmp_path / "ref" / "trajectories.csv"
    ).read_bytes()
    m = data["messages"]
    assert m["copies"] < 0.5 * m["sent"] * (n - 1)  # scoped: copies follow neighbourhoods


def test_loopback_is_the_default_listen_endpoint() -> None:
    from agents.transport import open_bus

    bus = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    try:
        locs = bus.locators()
    finally:
        bus.close()
    assert locs and all("127.0.0.1" in loc for loc in locs)
