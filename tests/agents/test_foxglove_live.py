"""``dsd watch --foxglove``: a running deployment served over Foxglove's WebSocket protocol,
checked with a plain WebSocket client as the Foxglove app would connect."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from typing import Any, get_args

import pytest

from agents.launch import run_distributed
from agents.watch import watch
from agents.world import World
from dsd import load_scenario
from dsd.decision import Mode
from dsd.recording import TOPICS
from tests.conftest import SCENARIOS

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")


async def _client(port: int) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Connect, read the advertised channels, subscribe to every one of them, and take the
    first message of each (the JSON ones decoded)."""
    uri = f"ws://127.0.0.1:{port}"
    async with websockets.connect(uri, subprotocols=["foxglove.sdk.v1"]) as ws:
        channels: dict[str, Any] = {}
        while "/metrics" not in channels or "/decisions" not in channels:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if msg.get("op") == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        topic_of = {i: c["topic"] for i, c in enumerate(channels.values())}
        subs = [{"id": i, "channelId": channels[t]["id"]} for i, t in topic_of.items()]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        got: dict[str, bytes] = {}
        while len(got) < len(channels):
            data = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(data, bytes) and data[0] == 1:  # MessageData
                sub_id, _ts = struct.unpack_from("<IQ", data, 1)
                got.setdefault(topic_of[sub_id], data[13:])
        return channels, got


@pytest.mark.slow
@pytest.mark.asyncio
async def test_the_live_view_serves_the_run_to_a_foxglove_client() -> None:
    # 30 s of the run are plenty for a client to subscribe (it needs no run to rest)
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml", ["runtime.max_time=30"])
    ports: list[int] = []
    served = threading.Event()
    result: dict[str, Any] = {}

    def observe(world: World) -> None:
        def run() -> None:
            result.update(
                watch(
                    connect=world.endpoint,
                    run=None,
                    out=None,
                    fps=10.0,
                    foxglove_port=0,
                    on_serving=lambda p: (ports.append(p), served.set()),
                )
            )

        threading.Thread(target=run, daemon=True).start()

    run = asyncio.create_task(
        run_distributed(sc, out=None, clock="realtime", agents="tasks", on_ready=observe)
    )
    assert await asyncio.to_thread(served.wait, 60), "the live view never started serving"
    channels, got = await _client(ports[0])
    summary, _ = await run
    # issue 38, item 3: /gvd and /decisions were advertised and never sent live
    assert set(got) == set(channels) == set(TOPICS)
    assert channels["/robots"]["schemaName"] == "foxglove.SceneUpdate"
    assert channels["/map"]["schemaName"] == "foxglove.Grid"
    assert channels["/gvd"]["schemaName"] == "foxglove.Grid"
    metric = json.loads(got["/metrics"])
    assert metric["H"] in summary.H  # a state the world published, as it recorded it
    modes = json.loads(got["/decisions"])["modes"]
    assert len(modes) == sc.n_robots and set(modes) <= {None, *get_args(Mode)}
    assert len(got["/gvd"]) > 1000  # the GVD raster, at image resolution
    for _ in range(100):  # the view ends with the run
        if result:
            break
        await asyncio.sleep(0.1)
    assert result["ended"] and result["frames"] > 0
