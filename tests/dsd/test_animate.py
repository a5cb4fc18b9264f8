"""``--animate`` writes a GIF of the run: one frame per sampled iteration, after the run."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from agents.cli import main
from tests.conftest import SCENARIOS


@pytest.mark.slow
def test_run_animate_writes_a_gif(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "run",
            str(SCENARIOS / "maze.yaml"),
            "--engine",
            "reference",
            "--out",
            str(out),
            "--animate",
            "--set",
            "run.max_iterations=60",  # a frame costs a full redraw: 60 are plenty to check
        ]
    )
    assert code == 0
    with Image.open(out / "deployment.gif") as im:
        assert im.n_frames >= 60  # one per iteration (at most 160) + a held last frame
        first = im.convert("RGB").copy()
        im.seek(im.n_frames - 1)
        assert first.tobytes() != im.convert("RGB").tobytes()  # the robots moved
