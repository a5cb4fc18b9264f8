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
