"""Draw the figures of a world that changes (issue 36): ``docs/figures/moving_density_frames.png``
(the office's robots following the density, four moments side by side) and
``docs/figures/moving_density.gif`` (the whole run, 48 frames).

    python tools/make_world_figures.py

From the reference engine on ``scenarios/moving_density.yaml``; every frame draws the density
in force at its iteration (:mod:`dsd.timeline`). Takes about half a minute.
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


def main() -> None:
    sc = load_scenario(ROOT / "scenarios" / "moving_density.yaml")
    summary, run, env = run_scenario_reference(sc, None)
    world = run.world
    assert world is not None
    pos = np.asarray([env.centres(c) for c in run.cells])
    last = len(pos) - 1
    picks = [0, 150, 400, last]
    r = FrameRenderer(env, pos.shape[1], sc.robots.radius)
    try:
        frames = []
        for k in picks:
            r.set_density(world.at(k))
            frames.append(
                r.frame(pos[k], pos[: k + 1], None, f"iteration {k}, H* {summary.H[k]:.3g}")
            )
    finally:
        r.close()
    from PIL import Image

    w, h = frames[0].size
    strip = Image.new("RGB", (w * len(frames), h), "white")
    for i, f in enumerate(frames):
        strip.paste(f, (i * w, 0))
    strip = strip.resize((strip.width // 2, strip.height // 2), Image.LANCZOS)
    strip.save(OUT / "moving_density_frames.png", optimize=True)
    write_gif(
        env,
        OUT / "moving_density.gif",
        list(pos),
        sc.robots.radius,
        H=summary.H,
        name=sc.name,
        max_frames=48,
        world=world.at,
    )
    print(f"wrote {OUT / 'moving_density_frames.png'} and {OUT / 'moving_density.gif'}")


if __name__ == "__main__":
    main()
