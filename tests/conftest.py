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
