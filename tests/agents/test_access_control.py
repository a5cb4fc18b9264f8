"""With ``dsd secure``'s configurations the network itself keeps strangers and impostors out:
a peer without credentials cannot connect, and an agent with credentials cannot publish as
another robot or as the world (the world's router drops it before anyone sees it)."""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from agents import keys
from agents.auth import new_secret, robot_key
from agents.launch import agent_main, run_distributed
from agents.messages import Pose, Stop, encode
from agents.secure import write_secure_configs
from agents.transport import TransportError, open_bus
from agents.world import World
from dsd import load_scenario, run_scenario_reference
from tests.conftest import SCENARIOS


@pytest.mark.slow
@pytest.mark.asyncio
async def test_credentials_and_access_control(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "maze.yaml")
    ref, _, _ = run_scenario_reference(sc, None)
    files = write_secure_configs(tmp_path / "secure", sc.n_robots)
    secret = new_secret()
    ready: asyncio.Queue[World] = asyncio.Queue()
    run = asyncio.create_task(
        run_distributed(
            sc,
            out=None,
            clock="lockstep",
            agents="external",
            zenoh_config=files["world"],
            secret=secret,
            on_ready=ready.put_nowait,
        )
    )
    world = await asyncio.wait_for(ready.get(), 60)
    ep = world.endpoint
    # a peer without credentials (or with a wrong password) cannot even connect
    bad = tmp_path / "bad.json5"
    bad.write_text('{transport: {auth: {usrpwd: {user: "robot1", password: "guess"}}}}')
    for cfg in (None, bad):
        with pytest.raises(TransportError):
            await asyncio.to_thread(
                open_bus, mode="client", connect=ep, config_file=cfg, connect_timeout_ms=1500
            )
    # robot 1's credentials, used to speak as robot 2 and as the world
    impostor = await asyncio.to_thread(
        open_bus, mode="client", connect=ep, config_file=files["robot_1"]
    )
    try:
        forged = encode(Pose(2, 2**40, 1, 1.0, (5, 5), (2.0, 2.0)))
        for _ in range(50):
            impostor.publish(keys.up(world.run_id, 2), forged)
            impostor.publish(keys.down(world.run_id, 2), encode(Stop("impostor")))
            impostor.publish(keys.down(world.run_id, 1), encode(Stop("impostor")))
            impostor.publish(keys.state(world.run_id), forged)
        agents = [
            agent_main(
                connect=ep,
                run=world.run_id,
                robot=i,
                zenoh_config=files[f"robot_{i}"],
                key=robot_key(secret, i),
            )
            for i in range(sc.n_robots)
        ]
        # issue 16, item 6: the world's admin space (its sessions, its peers' addresses) is
        # open to anyone on an open network; here the access-control list denies it
        wzid = world.bus.zid()  # type: ignore[attr-defined]
        for who in ("robot_1", "observer"):
            peer = impostor if who == "robot_1" else None
            if peer is None:
                peer = await asyncio.to_thread(
                    open_bus, mode="client", connect=ep, config_file=files[who]
                )
            try:
                got = await asyncio.to_thread(peer.query, f"@/{wzid}/**", timeout=2.0)
            finally:
                if peer is not impostor:
                    await asyncio.to_thread(peer.close)
            assert got == [], who
        await asyncio.gather(*agents)
        summary, _ = await asyncio.wait_for(run, 120)
    finally:
        await asyncio.to_thread(impostor.close)
    assert summary.H == ref.H
    m = summary.extra["messages"]
    # nothing forged reached the world or a robot: the router dropped it (had it arrived,
    # the message tags would have caught it and these counters would not be zero)
    assert m["world_unauthenticated"] == 0 and m["agent_unauthenticated"] == 0
    assert m["world_dropped"] == {}


@pytest.mark.slow
@pytest.mark.parametrize("agents", ["tasks", "processes"])
def test_dsd_run_with_the_secure_world_config_gives_local_agents_their_own(
    tmp_path: Path, agents: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 16, item 5: the agents got the world's user and were denied everything (60 s,
    # then tracebacks); they now take the robot_<i>.json5 beside world.json5
    from agents.cli import main

    sc = load_scenario(SCENARIOS / "maze.yaml")
    ref, _, _ = run_scenario_reference(sc, None)
    files = write_secure_configs(tmp_path / "secure", sc.n_robots)
    out = tmp_path / "out"
    code = main(
        [
            *("run", str(SCENARIOS / "maze.yaml"), "--agents", agents),
            *("--zenoh-config", str(files["world"]), "--out", str(out)),
        ]
    )
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["H"] == ref.H and summary["outcome"] == "converged"
    # the world's file alone: one line, exit 2, nothing written
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(files["world"], lone / "world.json5")
    code = main(
        [
            *("run", str(SCENARIOS / "maze.yaml"), "--zenoh-config", str(lone / "world.json5")),
            *("--out", str(tmp_path / "none")),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "robot_0.json5 is not beside it" in err and "Traceback" not in err
    assert not (tmp_path / "none").exists()


def test_rewritten_key_and_credential_files_are_private(tmp_path: Path) -> None:
    # issue 16, item 6: a file that existed with mode 0644 kept it when rewritten
    from agents.launch import write_agent_keys

    (tmp_path / "sec").mkdir()
    (tmp_path / "keys").mkdir()
    for f in ("sec/credentials.txt", "sec/world.json5", "sec/robot_0.json5", "keys/robot_0.key"):
        (tmp_path / f).write_text("old")
        (tmp_path / f).chmod(0o644)
    files = write_secure_configs(tmp_path / "sec", 2)
    keys_ = write_agent_keys(tmp_path / "keys", new_secret(), 2)
    for p in [*files.values(), *keys_]:
        assert p.stat().st_mode & 0o777 == 0o600, p
        assert p.read_text() != "old"


def _make_certs(d: Path) -> None:
    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=dsd-test-ca",
    )
    (d / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "srv.key",
        "-out",
        "srv.csr",
        "-subj",
        "/CN=localhost",
    )
    run(
        "x509",
        "-req",
        "-in",
        "srv.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "srv.pem",
        "-days",
        "2",
        "-extfile",
        "ext.cnf",
    )


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_run_over_tls(tmp_path: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command to make test certificates")
    await asyncio.to_thread(_make_certs, tmp_path)
    cfg = tmp_path / "tls.json5"
    cfg.write_text(
        "{transport: {link: {tls: {"
        f'listen_private_key: "{tmp_path / "srv.key"}", '
        f'listen_certificate: "{tmp_path / "srv.pem"}", '
        f'root_ca_certificate: "{tmp_path / "ca.pem"}"'
        "}}}}"
    )
    sc = load_scenario(SCENARIOS / "maze.yaml")
    ref, _, _ = run_scenario_reference(sc, None)
    summary, world = await run_distributed(
        sc,
        out=None,
        clock="lockstep",
        agents="processes",
        listen="tls/localhost:0",
        zenoh_config=cfg,
    )
    assert world.endpoint and all(ep.startswith("tls/") for ep in world.endpoint)
    assert summary.H == ref.H
    # a plain TCP client cannot talk to a TLS endpoint
    port = world.endpoint[0].rsplit(":", 1)[1]
    with pytest.raises(TransportError):
        open_bus(mode="client", connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_ms=1500)
