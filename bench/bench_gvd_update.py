"""A change of the map, GVD updated against GVD computed anew, on a 4000 x 4000 px map.

    python bench/bench_gvd_update.py               # 16 x 16 rooms of 5 m: 4010 x 4010 px
    python bench/bench_gvd_update.py --changes 4   # fewer doors

The map is the building of :mod:`bench_bigmap` (0.02 m/px, 5 m rooms, 1 m doors). Each
change closes one door (a rectangle of wall) picked at random from the seed, on the map the
changes before it left, as a run's changes pile up. For each one both ways run in this
process, one after the other: the baseline, :func:`dsd.gvd.compute_gvd` on the new map (its
distance and feature transforms computed anew), and the update,
:func:`dsd.distance.updated_distance` from the map before, then ``compute_gvd`` from those
transforms. Both give the same GVD, checked every time; the ratio is baseline over update,
for the transforms alone and for the whole GVD. The stages after the transforms (thinning,
the repair of the GVD's components, empty cycles, spurs) are global and run in full either
way: they bound the whole ratio.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from bench_scale import rooms_image

from dsd.distance import Distance, updated_distance
from dsd.gvd import compute_gvd

ROOT = Path(__file__).resolve().parents[1]
ROOM, WALL, DOOR = 250, 10, 50  # px, as bench_bigmap's building
KW = {"robot_radius_px": 7.5, "min_separation_px": 15.0, "prune_px": 20.0}


def _doors(n: int) -> list[tuple[slice, slice]]:
    """Every door of an ``n`` x ``n`` building, as the pixel block that closes it."""
    mid = ROOM // 2 + WALL // 2
    out = []
    for i in range(n):
        for k in range(1, n):
            a, b = k * ROOM, i * ROOM + mid
            out.append((slice(a, a + WALL), slice(b - DOOR // 2, b + DOOR // 2)))
            out.append((slice(b - DOOR // 2, b + DOOR // 2), slice(a, a + WALL)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rooms", type=int, default=16)
    ap.add_argument("--changes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"load average at the start: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    compute_gvd(rooms_image(2, ROOM, WALL, DOOR, 25, 17), **KW)  # compile the kernels first
    free = rooms_image(args.rooms, ROOM, WALL, DOOR, 25, 17)
    print(f"map: {free.shape[1]} x {free.shape[0]} px, {args.changes} doors closed one by one")
    rng = np.random.default_rng(args.seed)
    doors = _doors(args.rooms)
    d = Distance.of(free)
    rows = []
    for n in range(args.changes):
        new = free.copy()
        new[doors[int(rng.integers(len(doors)))]] = False
        t0 = time.perf_counter()
        full_d = Distance.of(new)
        t1 = time.perf_counter()
        full = compute_gvd(new, **KW, distance=full_d)
        t2 = time.perf_counter()
        inc_d = updated_distance(d, new)
        t3 = time.perf_counter()
        inc = compute_gvd(new, **KW, distance=inc_d)
        t4 = time.perf_counter()
        if not (np.array_equal(full.mask, inc.mask) and np.array_equal(full.edt, inc.edt)):
            print(
                f"change {n}: the updated GVD differs from the one computed anew", file=sys.stderr
            )
            return 1
        rows.append((t1 - t0, t2 - t0, t3 - t2, t4 - t2))
        print(
            f"change {n}: anew {t2 - t0:.3f} s (transforms {t1 - t0:.3f}), "
            f"updated {t4 - t2:.3f} s (transforms {t3 - t2:.3f}); equal"
        )
        d, free = inc_d, new
    a = np.median(np.array(rows), axis=0)
    print(
        f"median over {len(rows)} changes: transforms {a[0]:.3f} s anew, {a[2]:.3f} s updated "
        f"({a[0] / a[2]:.1f} x); whole GVD {a[1]:.3f} s anew, {a[3]:.3f} s updated "
        f"({a[1] / a[3]:.2f} x)"
    )
    print(f"load average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
