"""Draw the figures of a world that changes (issue 36): for ``scenarios/moving_density.yaml``
(the office's robots following the density) and ``scenarios/door_closes.yaml`` (a door that
closes and opens again), four moments side by side (``docs/figures/<name>_frames.png``) and
the whole run (``docs/figures/<name>.gif``, 48 frames).

    python tools/make_world_figures.py

From the reference engine; every frame draws the map and the density in force at its
iteration (:mod:`dsd.timeline`). Takes about a minute.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsd import load_scenario, run_scenario_reference  # noqa: E402
from dsd.animate import FrameRenderer, write_gif  # noqa: E402

OUT = ROOT / "docs" / "figures"


def figures(name: str, picks: list[int], crop: float = 1.0) -> None:
    """``docs/figures/<name>_frames.png`` (the frames at ``picks``, -1 the last; the top
    ``crop`` of each) and ``docs/figures/<name>.gif`` (48 frames) of the reference run."""
    sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    summary, run, env = run_scenario_reference(sc, None)
    world = run.world
    assert world is not None
    pos = np.asarray([env.centres(c) for c in run.cells])
    picks = [len(pos) - 1 if k < 0 else k for k in picks]
    frames = []
    r = FrameRenderer(env, pos.shape[1], sc.robots.radius)
    try:
        for k in picks:
            r = r.in_world(world.at(k))
            title = f"iteration {k}, H* {summary.H[k]:.3g}"
            frames.append(r.frame(pos[k], pos[: k + 1], None, title))
    finally:
        r.close()
    from PIL import Image

    w, h = frames[0].size
    h = int(h * crop)
    strip = Image.new("RGB", (w * len(frames), h), "white")
    for i, f in enumerate(frames):
        strip.paste(f.crop((0, 0, w, h)), (i * w, 0))
    strip = strip.resize((strip.width // 2, strip.height // 2), Image.LANCZOS)
    strip.save(OUT / f"{name}_frames.png", optimize=True)
    write_gif(
        env,
        OUT / f"{name}.gif",
        list(pos),
        sc.robots.radius,
        H=summary.H,
        name=sc.name,
        max_frames=48,
        world=world.at,
    )
    print(f"wrote {OUT / f'{name}_frames.png'} and {OUT / f'{name}.gif'}")


def main() -> None:
    figures("moving_density", [0, 150, 400, -1])
    figures("door_closes", [0, 29, 120, -1])


if __name__ == "__main__":
    main()
