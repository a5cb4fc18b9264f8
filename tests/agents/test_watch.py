"""What an observer gets: the map as the figures draw it (pixels and GVD), and its frames."""

from __future__ import annotations

import asyncio
import threading
import zlib
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from PIL import Image

from agents.config import decode_bootstrap, encode_bootstrap, run_config
from agents.launch import run_distributed
from agents.messages import MessageError
from agents.watch import watch
from agents.world import World
from dsd import load_scenario
from dsd.build import build_environment, start_cells
from tests.conftest import SCENARIOS


def _boot(name: str) -> tuple[Any, bytes, bytes]:
    sc = load_scenario(SCENARIOS / name)
    env = build_environment(sc)
    cfg = run_config(sc, env, run="r1", clock="lockstep", seed=0, starts=start_cells(sc, env))
    return env, encode_bootstrap(env, cfg), encode_bootstrap(env, cfg, view=env)


def test_an_observer_gets_the_maps_pixels_and_gvd_and_a_robot_does_not() -> None:
    # issue 38, items 3 and 4: the observer's map held neither the GVD nor the pixels, so
    # `dsd watch` frames showed no GVD and Foxglove's /gvd was never sent live
    env, plain, view = _boot("aws_small_warehouse.yaml")
    seen, _ = decode_bootstrap(view)
    assert seen.occupancy is not None and seen.gvd is not None and seen.cell_px == env.cell_px
    assert np.array_equal(seen.gvd.mask, env.gvd.mask)
    assert np.array_equal(seen.occupancy.free, env.occupancy.free)
    assert seen.occupancy.resolution == env.occupancy.resolution
    robot, _ = decode_bootstrap(plain)
    assert robot.gvd is None and robot.occupancy is None  # the robots' bootstrap as it was
    assert len(view) < len(plain) + 64_000  # the warehouse's 640 x 384 px, compressed


def test_a_view_that_does_not_fit_its_cells_or_inflates_beyond_its_shape_is_refused() -> None:
    _env, _plain, view = _boot("paper_simple_room.yaml")
    d = msgpack.unpackb(view, raw=False)
    bad = dict(d, view=dict(d["view"], cell_px=d["view"]["cell_px"] + 1))
    with pytest.raises(MessageError, match="does not match the cells"):
        decode_bootstrap(msgpack.packb(bad, use_bin_type=True))
    H, W = d["view"]["gvd"]["shape"]
    bomb = zlib.compress(bytes(64 * H * W), 9)  # 64 times what the shape holds
    gvd = dict(d["view"]["gvd"], data=bomb)
    bad = dict(d, view=dict(d["view"], gvd=gvd))
    with pytest.raises(MessageError, match=r"view\.gvd"):
        decode_bootstrap(msgpack.packb(bad, use_bin_type=True))


@pytest.mark.slow
@pytest.mark.asyncio
async def test_watch_frames_show_the_gvd(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIOS / "paper_simple_room.yaml", ["runtime.max_time=8"])
    result: dict[str, Any] = {}

    def observe(world: World) -> None:
        def run() -> None:
            result.update(watch(connect=world.endpoint, run=None, out=tmp_path, fps=2.0, gif=False))

        threading.Thread(target=run, daemon=True).start()

    await run_distributed(sc, out=None, clock="realtime", agents="tasks", on_ready=observe)
    for _ in range(200):
        if result:
            break
        await asyncio.sleep(0.1)
    frames = sorted(tmp_path.glob("frame_*.png"))
    assert result["frames"] > 0 and frames
    rgb = np.asarray(Image.open(frames[-1]).convert("RGB")).astype(int)
    red = (abs(rgb[..., 0] - 217) < 30) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)
    assert red.sum() > 500, red.sum()  # the GVD's red, drawn above the cells
