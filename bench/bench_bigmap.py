"""Big-map benchmark: the map pipeline for a 4000 x 4000 px map at 0.02 m/px, 0.1 m cells.

    python bench/bench_bigmap.py                  # 16 x 16 rooms of 5 m: 4010 x 4010 px
    python bench/bench_bigmap.py --rooms 8        # a quarter of it (the baseline row)

The map is the building of :mod:`bench_scale` drawn at 0.02 m/px (5 m rooms, 0.2 m walls,
1 m doors, a 0.5 m pillar in each room), cut into 0.1 m cells (5 px), uniform density. Each
stage of ``build_environment`` is timed on its own, with the peak of the memory allocated
during it (``tracemalloc``, which numpy reports to) and the process's peak resident memory
after it. Then the bootstrap answer the world serves to every agent (the environment and the
run parameters, :func:`agents.config.encode_bootstrap`) is encoded, fetched over a real
Zenoh query between two sessions on TCP loopback, and decoded, as an agent does. The
density (two hot spots on a floor) is there so that the answer does not compress to nothing.
A small map runs first to compile the kernels.

The baseline is the same pipeline on a map of a quarter of the area (``--rooms 8`` for the
default 16), run first in the same process: the ratios say how the stages grow with the
map. Issue 12's target: seconds and peak memory reported, and the bootstrap answer within
Zenoh's limits and under a second.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_scale import rooms_image
from PIL import Image

import dsd.build as build
from agents.config import decode_bootstrap, encode_bootstrap, run_config
from agents.transport import open_bus
from dsd import parse_scenario

ROOT = Path(__file__).resolve().parents[1]
RES = 0.02  # m/px
CELL_PX = 5  # 0.1 m


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _timed(stages: dict[str, dict[str, float]], name: str, fn: Callable[..., Any]) -> Any:
    """``fn`` wrapped to record its seconds and allocation peak under ``name``."""

    def run(*a: Any, **kw: Any) -> Any:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        t = time.perf_counter()
        out = fn(*a, **kw)
        dt = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1] - base
        stages[name] = {"s": dt, "peak_mib": peak / 2**20, "rss_mib": _rss_mib()}
        return out

    return run


def pipeline(rooms: int, tmp: Path) -> dict[str, Any]:
    free = rooms_image(rooms, room=250, wall=10, door=50, pillar=25, shift=17)
    side = free.shape[0] * RES  # metres
    img = tmp / f"rooms_{rooms}.png"
    Image.fromarray(np.where(free, 255, 0).astype(np.uint8)).save(img)
    doc = {
        "name": f"bigmap_{rooms}",
        "units": "m",
        "map": {"image": str(img), "resolution": RES},
        "grid": {"cell_px": CELL_PX},
        # two hot spots and a floor: a density that does not compress to nothing
        "density": {
            "kind": "mixture",
            "components": [
                {"kind": "gaussian", "amplitude": 5, "center": [0.3 * side, 0.6 * side],
                 "sigma": 0.2 * side},
                {"kind": "gaussian", "amplitude": 3, "center": [0.8 * side, 0.2 * side],
                 "sigma": 0.1 * side},
                {"kind": "uniform", "value": 0.1},
            ],
        },
        "robots": {"radius": 0.15, "positions": [[2.6, 2.6]]},
    }  # fmt: skip
    sc = parse_scenario(doc)
    stages: dict[str, dict[str, float]] = {}
    tracemalloc.start()
    try:
        # the whole first, then its stages (a stage's measurement resets the peak)
        env = _timed(stages, "build_environment", build.build_environment)(sc)
        names = ("load_occupancy", "compute_gvd", "discretise", "density_grid")
        saved = {n: getattr(build, n) for n in names}
        try:
            for n in names:
                setattr(build, n, _timed(stages, n, saved[n]))
            build.build_environment(sc)
        finally:
            for n, f in saved.items():
                setattr(build, n, f)
    finally:
        tracemalloc.stop()
    cfg = run_config(sc, env, run="rbench", clock="lockstep", seed=0)
    t = time.perf_counter()
    boot = encode_bootstrap(env, cfg)
    encode_s = time.perf_counter() - t
    router = open_bus(mode="router", listen=["tcp/127.0.0.1:0"])
    client = None
    try:
        router.serve("dsd/rbench/world/env", lambda k, p, reply: reply(boot))
        client = open_bus(mode="client", connect=router.locators())
        client.wait_linked(10.0)
        fetch = []
        for _ in range(3):
            t = time.perf_counter()
            got = client.query("dsd/rbench/world/env", timeout=30.0)
            fetch.append(time.perf_counter() - t)
            assert got and got[0] == boot, "the answer did not arrive whole"
    finally:
        if client is not None:
            client.close()
        router.close()
    t = time.perf_counter()
    env2, _ = decode_bootstrap(boot)
    decode_s = time.perf_counter() - t
    assert np.array_equal(env2.free, env.free) and np.array_equal(env2.edges, env.edges)
    return {
        "px": list(free.shape),
        "cells": list(env.shape),
        "free_cells": int(env.free.sum()),
        "vgvd_cells": int(env.vgvd.sum()),
        "stages": stages,
        "bootstrap": {
            "bytes": len(boot),
            "encode_s": encode_s,
            "fetch_s": min(fetch),
            "fetch_all_s": fetch,
            "decode_s": decode_s,
        },
        "rss_mib": _rss_mib(),
    }


def _show(label: str, r: dict[str, Any], base: dict[str, Any] | None) -> None:
    px, cells = r["px"], r["cells"]
    print(
        f"\n{label}: {px[0]} x {px[1]} px at {RES} m/px -> {cells[0]} x {cells[1]} cells of "
        f"{RES * CELL_PX:g} m ({r['free_cells']} free, {r['vgvd_cells']} on the VGVD)"
    )
    for name, st in r["stages"].items():
        ratio = ""
        if base is not None:
            ratio = f"  ({st['s'] / max(base['stages'][name]['s'], 1e-9):.1f}x the baseline)"
        print(
            f"  {name:18s} {st['s']:7.2f} s   allocated peak {st['peak_mib']:7.0f} MiB   "
            f"process peak RSS {st['rss_mib']:6.0f} MiB{ratio}"
        )
    b = r["bootstrap"]
    print(
        f"  bootstrap answer {b['bytes'] / 2**20:.2f} MiB (zlib-compressed arrays): encode "
        f"{b['encode_s']:.2f} s, fetched over a Zenoh query in {b['fetch_s']:.3f} s (best of "
        f"3), decode {b['decode_s']:.2f} s: {'ok' if b['fetch_s'] < 1.0 else 'MISSED'} (< 1 s)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rooms", type=int, default=16, help="rooms per side (16: 4010 px)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "bigmap.json"))
    args = ap.parse_args()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as td:
        pipeline(2, Path(td))  # compiles the kernels: not part of any figure
        base = pipeline(max(args.rooms // 2, 1), Path(td))
        _show(f"baseline, {max(args.rooms // 2, 1)} x {max(args.rooms // 2, 1)} rooms", base, None)
        big = pipeline(args.rooms, Path(td))
        _show(f"{args.rooms} x {args.rooms} rooms", big, base)
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"baseline": base, "big": big}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
