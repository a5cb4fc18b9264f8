"""Shared fixtures: repository paths and small map writers."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
SHARED_MAPS = ROOT.parent / "shared" / "maps"


def write_png(path: Path, free: np.ndarray) -> Path:
    """Write a boolean free mask as a black/white PNG (white = free)."""
    Image.fromarray(np.where(free, 255, 0).astype(np.uint8)).save(path)
    return path


@pytest.fixture
def png(tmp_path: Path):  # type: ignore[no-untyped-def]
    def make(free: np.ndarray, name: str = "map.png") -> Path:
        return write_png(tmp_path / name, free)

    return make


@functools.cache
def shipped_reference(name: str, *overrides: str) -> tuple[Any, Any, Any]:
    """``(summary, run, env)`` of the reference engine on ``scenarios/<name>.yaml`` with
    ``--set`` ``overrides``, computed once per test session: it is deterministic, and many
    tests compare against the same run. Read it, do not change it."""
    from dsd import load_scenario, run_scenario_reference

    return run_scenario_reference(load_scenario(SCENARIOS / f"{name}.yaml", list(overrides)), None)


def crowded_warehouse(tmp: Path, n: int) -> Path:
    """The AWS warehouse (a real SLAM map) with ``n`` robots spread over its open floor."""
    import yaml

    from dsd import load_scenario
    from dsd.build import build_environment

    src = SCENARIOS / "aws_small_warehouse.yaml"
    doc = yaml.safe_load(src.read_text())
    env = build_environment(load_scenario(src))
    spots: list[tuple[int, int]] = []
    for r, c in np.argwhere(env.free & (env.clearance >= 0.45))[::7]:
        if all(max(abs(r - a), abs(c - b)) >= 4 for a, b in spots):
            spots.append((int(r), int(c)))
    pick = sorted(np.random.default_rng(0).choice(len(spots), n, replace=False))
    doc["name"] = f"warehouse_{n}"
    doc["map"]["ros"] = str((src.parent / doc["map"]["ros"]).resolve())
    doc["robots"] = {"radius": 0.2, "cells": [list(spots[i]) for i in pick]}
    out = tmp / f"warehouse_{n}.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def open_floor(
    tmp: Path,
    n: int,
    seed: int = 0,
    *,
    runtime: dict[str, Any] | None = None,
    faults: dict[str, Any] | None = None,
    name: str | None = None,
    stem: str | None = None,
) -> Path:
    """A scenario (``tmp/<stem or name>.yaml``) of ``n`` robots on a 200 x 200-cell open
    floor with 60 pillars (0.05 m/px, 5 px cells), the robots on a lattice snapped to free
    cells, a gaussian density off the centre: the floor of ``bench/bench_runtime.py``'s
    scale runs."""
    import yaml
    from scipy import ndimage as ndi

    from dsd import build_environment, parse_scenario

    rng = np.random.default_rng(seed)
    px = 1000  # 5 px per cell
    free = np.ones((px, px), bool)
    free[:4, :] = free[-4:, :] = free[:, :4] = free[:, -4:] = False
    for _ in range(60):
        r, c = rng.integers(20, px - 40, 2)
        free[r : r + rng.integers(10, 30), c : c + rng.integers(10, 30)] = False
    write_png(tmp / "floor.png", free)
    side = int(np.ceil(np.sqrt(n)))
    xs = np.linspace(8, 192, side)
    pts = [[float(x), float(y)] for y in xs for x in xs][:n]
    doc0 = {
        "units": "cells",
        "map": {"image": str(tmp / "floor.png"), "resolution": 0.05},
        "grid": {"cell_px": 5},
        "density": {"kind": "uniform"},
        "robots": {"radius": 0.08, "positions": [[100.0, 100.0]]},
    }
    env = build_environment(parse_scenario(doc0))
    # snap every lattice point to the nearest free cell (robots must start in free cells)
    _, (ir, ic) = ndi.distance_transform_edt(~env.free, return_indices=True)
    R = env.shape[0]
    cells = []
    for x, y in pts:
        r, c = R - 1 - int(y), int(x)
        cells.append([int(ir[r, c]), int(ic[r, c])])
    doc: dict[str, Any] = {
        "name": name or f"floor_{n}",
        "units": "cells",
        "map": {"image": str(tmp / "floor.png"), "resolution": 0.05},
        "grid": {"cell_px": 5},
        "density": {"kind": "gaussian", "amplitude": 5, "center": [140, 60], "sigma": 50},
        "robots": {"radius": 0.08, "cells": cells},
    }
    if runtime:
        doc["runtime"] = runtime
    if faults:
        doc["faults"] = faults
    p = tmp / f"{stem or doc['name']}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p
