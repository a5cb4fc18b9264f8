"""``dsd new NAME [--map FILE]``: a commented scenario that runs as it is.

Without a map it draws one (``NAME_map.png``: a 12 x 8 m room with a dividing wall, two
doors and a pillar). With ``--map`` it takes a ROS map (``.yaml``) or an image (then the
resolution is asked for, ``--resolution``). Robots start spread over the largest part of the
map a robot fits in (farthest-point picks, from the free cell nearest the map's centre), so
the scenario runs as written, and the density's peak lies in that same part; every key is
there with its default and a comment.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import DsdError

__all__ = ["write_new"]

_TEMPLATE = """\
# {name}: written by `dsd new`; every key below is commented. Run it with
#   dsd run {file} --engine reference      (or --engine zenoh, the default)
name: {name}
description: {description}
seed: 0
units: m                  # positions in metres (cells: [row, col] grid cells)
method: gvd               # gvd (the paper) | geodesic | euclidean
map:
{map_block}
  # changes:              # the map while the robots run: a rectangle [x0, y0, x1, y1] (units)
  #   - {{at: 100, occupy: [1.0, 2.0, 1.2, 3.0]}}    #   becomes occupied (a door closes),
  #   - {{at: 300, restore: [1.0, 2.0, 1.2, 3.0]}}   #   as loaded again; or clear: free
grid:
  cell_px: {cell_px}              # image pixels per grid cell
gvd:
  min_separation_px: null  # obstacles closer than this merge (default: the robot diameter)
  prune_length: null       # metres of GVD spur to prune (default: 4 cells)
  roadmap: null            # an image of your own roadmap on the map's pixels, instead of the GVD
metric:
  w1: 10                  # cost per metre off the VGVD (W1 >> W2)
  w2: 1                   # cost per metre on the VGVD
density:                  # where coverage matters: uniform | gaussian | mixture | image
  kind: gaussian
  amplitude: 1.0
  center: [{cx:.2f}, {cy:.2f}]     # metres (units)
  sigma: {sigma:.2f}               # metres; or variance, or [sx, sy]
  # moves:                # the centre walks a path while the robots run (gaussian only):
  #   path: [[x, y], ...] #   from center through these points (units)
  #   speed: 0.05         #   units per iteration; start: 0, every: null (a cell's travel)
  # schedule:             # or: densities that take over, each from its iteration on
  #   - {{at: 200, density: {{kind: uniform}}}}
robots:
  radius: {radius}             # metres
  margin: null            # m beyond 2 r in the collision rule (default: 2 sqrt(2) cells)
  positions:              # one [x, y] per robot (units)
{positions}
run:
  max_iterations: 500
  convergence_window: 3   # iterations without a move = at rest
  deadband: repartition   # repartition (rest) | descent (own cell only) | none (the paper)
  gradient: line17        # line17 (Algorithm 2 as written) | eq12 (the paper's eq. 12)
  stop: {{kind: rest}}      # rest (nothing moved) | motion: the paper's test, add threshold, window
runtime:                  # the distributed runtime (dsd run --engine zenoh)
  clock: lockstep         # lockstep (exact) | virtual (asynchronous, replays) | realtime
  delivery: auto          # auto (scoped on links without faults) | scoped (lossy links too) | all
faults: {{}}                # loss, delay, duplicate, range, partitions, robots, localization
"""


def _draw_room(path: Path) -> tuple[float, int]:
    """A 12 x 8 m room at 0.05 m/px with a wall, two doors and a pillar; (resolution, px)."""
    from PIL import Image

    res, W, H = 0.05, 240, 160
    img = np.full((H, W), 255, np.uint8)
    img[:4], img[-4:], img[:, :4], img[:, -4:] = 0, 0, 0, 0
    img[:, 118:122] = 0  # the dividing wall
    img[30:50, 118:122] = 255  # its two doors
    img[110:130, 118:122] = 255
    img[70:90, 50:70] = 0  # a pillar
    Image.fromarray(img).save(path)
    return res, 5


def write_new(
    name: str,
    folder: Path,
    *,
    map_file: Path | None = None,
    resolution: float | None = None,
    robots: int = 4,
    radius: float = 0.2,
) -> Path:
    """Write ``folder/NAME.yaml`` (and ``NAME_map.png`` without a map); returns its path."""
    from .build import build_environment
    from .scenario import parse_scenario

    if not name or any(c in name for c in "/\\\0") or name.startswith("."):
        raise DsdError(f"NAME must be a plain file name, got {name!r}")
    if not 1 <= robots <= 200:
        raise DsdError(f"--robots must be from 1 to 200, got {robots}")
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{name}.yaml"
    if out.exists():
        raise DsdError(f"{out}: exists; choose another NAME or remove it")
    cell_px = 10
    if map_file is None:
        img = folder / f"{name}_map.png"
        res, cell_px = _draw_room(img)
        map_doc = {"image": img.name, "resolution": res}
        map_block = f"  image: {img.name}\n  resolution: {res}           # metres per pixel"
        description = "a drawn room (dsd new)"
    else:
        map_file = map_file.resolve()
        rel = os.path.relpath(map_file, folder.resolve())
        if map_file.suffix.lower() == ".yaml":
            map_doc = {"ros": rel}
            map_block = f"  ros: {rel}    # a ROS map_server YAML (resolution and origin in it)"
        else:
            if resolution is None:
                raise DsdError(f"--resolution: required for an image map ({map_file.name})")
            map_doc = {"image": rel, "resolution": resolution}
            map_block = f"  image: {rel}\n  resolution: {resolution}     # metres per pixel"
        description = f"on {map_file.name} (dsd new)"
    # place the robots: a provisional scenario with one start, its environment, then picks
    doc = {
        "name": name,
        "units": "m",
        "map": map_doc,
        "grid": {"cell_px": cell_px},
        "density": {"kind": "uniform"},
        "robots": {"radius": radius, "cells": [[0, 0]]},
    }
    sc = parse_scenario(doc, out)
    env = build_environment(sc)
    from scipy import ndimage

    safe = env.free & (env.clearance >= radius + 0.05)
    lab, k = ndimage.label(safe, structure=np.ones((3, 3)))
    if k == 0:
        raise DsdError(f"{map_file}: no place on this map holds a robot of radius {radius} m")
    biggest = 1 + int(np.argmax(ndimage.sum(safe, lab, range(1, k + 1))))
    cells = np.argwhere(lab == biggest)
    if len(cells) < robots:
        raise DsdError(f"the map's largest free part holds fewer than {robots} robots")
    pts = env.centres([tuple(c) for c in cells])
    centre = pts.mean(axis=0)
    chosen = [int(np.argmin(np.hypot(*(pts - centre).T)))]
    d = np.hypot(*(pts - pts[chosen[0]]).T)
    for _ in range(robots - 1):  # farthest-point picks: spread out, never too close
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.hypot(*(pts - pts[j]).T))
    starts = pts[chosen]
    # the density's peak on a free cell of that same part, a quarter in from its left and
    # top: on a map whose frame is mostly unknown, or with parts no robot reaches, a point
    # of the frame would put the coverage where no robot can go
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    aim = lo + (hi - lo) * np.array([0.25, 0.75])
    cx, cy = pts[int(np.argmin(np.hypot(*(pts - aim).T)))]
    span = float(max(hi - lo)) + env.cell_size
    text = _TEMPLATE.format(
        name=name,
        file=out.name,
        description=description,
        map_block=map_block,
        cell_px=cell_px,
        cx=cx,
        cy=cy,
        sigma=span / 6,
        radius=radius,
        positions="\n".join(f"    - [{x:.2f}, {y:.2f}]" for x, y in starts),
    )
    out.write_text(text, encoding="utf-8")
    from .scenario import load_scenario

    load_scenario(out)  # it loads as written (else this is a bug here, not the user's)
    return out
