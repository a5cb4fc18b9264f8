"""With ``dsd secure``'s configurations the network itself keeps strangers and impostors out:
a peer without credentials cannot connect, and an agent with credentials cannot publish as
another robot or as the world (the world's router drops it before anyone sees it)."""

from __future__ import annotations

import asyncio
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
