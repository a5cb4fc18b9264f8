"""Draw the maps shipped under scenarios/maps/ (deterministic; run from the repo root).

    python tools/make_maps.py

Black (0) is occupied, white (255) free. Every map's outer wall touches the image border,
which is the case a component-labelling GVD gets wrong.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

OUT = Path(__file__).resolve().parent.parent / "scenarios" / "maps"


def _canvas(w: int, h: int, wall: int) -> tuple[Image.Image, ImageDraw.ImageDraw]:
    img = Image.new("L", (w, h), 0)
    d = ImageDraw.Draw(img)
    d.rectangle([wall, wall, w - 1 - wall, h - 1 - wall], fill=255)
    return img, d


def simple_room() -> Image.Image:
    """The paper's simple room: 728 x 582 px, a few obstacles."""
    img, d = _canvas(728, 582, 8)
    d.rectangle([150, 120, 250, 200], fill=0)  # a table
    d.ellipse([420, 330, 500, 410], fill=0)  # a round pillar
    d.rectangle([330, 60, 350, 250], fill=0)  # a partition from the top half
    d.polygon([(560, 120), (640, 160), (600, 230), (530, 190)], fill=0)  # a tilted crate
    d.rectangle([110, 380, 230, 440], fill=0)  # a bench
    return img


def office() -> Image.Image:
    """An office-like floor, 40 x 60 m at 0.05 m/px: rooms, corridors and doors."""
    w, h, wall = 800, 1200, 6
    img, d = _canvas(w, h, wall)

    # Vertical corridor between x = 340 and 460 px (6 m wide), rooms on both sides.
    def room_walls(x0: int, x1: int, ys: list[int], door_side: str) -> None:
        for y in ys:
            d.rectangle([x0, y - 3, x1, y + 3], fill=0)
        xw = x1 if door_side == "right" else x0
        d.rectangle([xw - 3, wall, xw + 3, h - wall], fill=0)
        for a, b in itertools.pairwise(ys):
            mid = (a + b) // 2
            d.rectangle([xw - 3, mid - 20, xw + 3, mid + 20], fill=255)  # 2 m door

    left_ys = [wall, 260, 520, 760, 1000, h - wall]
    right_ys = [wall, 330, 640, 900, h - wall]
    room_walls(wall, 340, left_ys, "right")
    room_walls(460, w - wall, right_ys, "left")
    # A cross corridor at the bottom: open the wall between two left rooms wide.
    d.rectangle([wall + 1, 1000 - 3, 300, 1000 + 3], fill=0)
    d.rectangle([120, 997, 200, 1003], fill=255)
    # Furniture.
    for x, y in [
        (90, 120),
        (200, 380),
        (90, 640),
        (220, 860),
        (560, 150),
        (650, 480),
        (580, 760),
        (680, 1050),
    ]:
        d.rectangle([x, y, x + 60, y + 40], fill=0)
    d.ellipse([380, 560, 420, 600], fill=0)  # a column in the corridor
    return img


def maze(seed: int = 7, n: int = 9, cell: int = 60, wall: int = 8) -> Image.Image:
    """A perfect maze of n x n corridors, each ``cell`` px wide (recursive backtracker)."""
    rng = np.random.default_rng(seed)
    size = n * cell + wall
    img = Image.new("L", (size, size), 0)
    d = ImageDraw.Draw(img)
    seen = np.zeros((n, n), bool)
    stack = [(0, 0)]
    seen[0, 0] = True

    def open_cell(i: int, j: int) -> None:
        d.rectangle(
            [j * cell + wall, i * cell + wall, (j + 1) * cell - 1, (i + 1) * cell - 1], fill=255
        )

    open_cell(0, 0)
    while stack:
        i, j = stack[-1]
        nbrs = [
            (i + di, j + dj)
            for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0))
            if 0 <= i + di < n and 0 <= j + dj < n and not seen[i + di, j + dj]
        ]
        if not nbrs:
            stack.pop()
            continue
        a, b = nbrs[int(rng.integers(len(nbrs)))]
        seen[a, b] = True
        open_cell(a, b)
        # knock the wall between (i, j) and (a, b)
        top, left = min(i, a), min(j, b)
        if a != i:
            d.rectangle(
                [
                    left * cell + wall,
                    (top + 1) * cell,
                    (left + 1) * cell - 1,
                    (top + 1) * cell + wall - 1,
                ],
                fill=255,
            )
        else:
            d.rectangle(
                [
                    (left + 1) * cell,
                    top * cell + wall,
                    (left + 1) * cell + wall - 1,
                    (top + 1) * cell - 1,
                ],
                fill=255,
            )
        stack.append((a, b))
    return img


def narrow_corridor() -> Image.Image:
    """Two rooms joined by a corridor narrower than two robots (0.05 m/px, r = 0.2 m):
    the corridor is 0.75 m wide, so robots pass it only in single file. Its centre line is
    pixel row 152, the centre row of a 5-pixel cell."""
    img, d = _canvas(600, 300, 6)
    d.rectangle([240, 6, 360, 293], fill=0)  # the block between the rooms
    d.rectangle([240, 145, 360, 159], fill=255)  # 15 px = 0.75 m corridor
    return img


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, fn in [
        ("simple_room", simple_room),
        ("office", office),
        ("maze", maze),
        ("narrow_corridor", narrow_corridor),
    ]:
        fn().save(OUT / f"{name}.png", optimize=True)
        print(f"wrote {OUT / name}.png")


if __name__ == "__main__":
    main()
