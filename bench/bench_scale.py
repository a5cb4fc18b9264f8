"""Scale benchmark: does one robot's decision cost the same with 1000 robots as with 20?

    python bench/bench_scale.py                   # 20, 100, 400, 1000 robots
    python bench/bench_scale.py --robots 20 400   # a subset
    python bench/bench_scale.py --full 1000       # also one whole deployment to rest, timed

The map is a square building of 5 m rooms (0.2 m walls, a 1 m door in every inner wall, a
0.5 m pillar in each room) drawn at 0.05 m/px and cut into 0.25 m cells, with the room count
grown with the robots so that the density of robots stays the same (about one robot per
room): 5 x 5 rooms for 20 robots up to 32 x 32 for 1000. Robots start on random free cells,
uniform density. The reference engine (``decide_all``, one process) runs ``--iterations``
iterations from the start; the figure is the mean seconds per iteration and per robot
decision, and the ratio of the per-robot cost to the 20-robot one, measured in this process.

Targets (issue 12): per-robot cost at 1000 robots within 1.5x of the 20-robot cost, and at
most 1 ms per robot. Compile time is excluded (one warm-up run first).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from dsd import build_environment, load_scenario, parse_scenario
from dsd.build import decision_rule, start_cells
from dsd.decision import PlanCache
from dsd.methods import method_cost
from dsd.reference import decide_all, run_scenario_reference

RES = 0.05  # m/px
ROOM_PX = 100  # 5 m
WALL_PX = 4  # 0.2 m
DOOR_PX = 20  # 1 m
PILLAR_PX = 10  # 0.5 m
CELL_PX = 5  # 0.25 m
RADIUS = 0.15  # m
ROOMS = {20: 5, 100: 10, 400: 20, 1000: 32}


def rooms_image(
    n: int,
    room: int = ROOM_PX,
    wall: int = WALL_PX,
    door: int = DOOR_PX,
    pillar: int = PILLAR_PX,
    shift: int = 7,
) -> np.ndarray:
    """Free mask of an ``n`` x ``n`` building of rooms (True = free); sizes in pixels,
    ``shift`` the pillars' offset from the room centres."""
    side = n * room + wall
    free = np.ones((side, side), bool)
    for k in range(n + 1):  # walls
        a = k * room
        free[a : a + wall, :] = False
        free[:, a : a + wall] = False
    mid = room // 2 + wall // 2
    for i in range(n):
        for k in range(1, n):  # a door in every inner wall
            a, b = k * room, i * room + mid
            free[a : a + wall, b - door // 2 : b + door // 2] = True
            free[b - door // 2 : b + door // 2, a : a + wall] = True
        for j in range(n):  # a pillar in each room, off centre so the GVD differs per room
            r = i * room + mid + (shift if (i + j) % 2 else -shift)
            c = j * room + mid + (-shift if (i * j) % 3 else shift)
            free[r - pillar // 2 : r + pillar // 2, c - pillar // 2 : c + pillar // 2] = False
    return free


def scenario_file(tmp: Path, robots: int, seed: int, deadband: str = "repartition") -> Path:
    """Write the rooms map and a scenario with ``robots`` random starts; return its path."""
    n = ROOMS.get(robots) or max(2, round(math.sqrt(robots)))
    img = tmp / f"rooms_{n}.png"
    Image.fromarray(np.where(rooms_image(n), 255, 0).astype(np.uint8)).save(img)
    doc = {
        "name": f"rooms_{robots}",
        "seed": seed,
        "units": "cells",
        "map": {"image": str(img), "resolution": RES},
        "grid": {"cell_px": CELL_PX},
        "density": {"kind": "uniform"},
        "robots": {"radius": RADIUS, "cells": [[1, 1]]},
        "run": {"max_iterations": 3000, "deadband": deadband},
    }
    env = build_environment(parse_scenario(doc))
    rng = np.random.default_rng(seed)
    free = np.argwhere(env.free)
    cells: list[list[int]] = []
    taken: set[tuple[int, int]] = set()
    for k in rng.permutation(len(free)):
        r, c = (int(v) for v in free[k])
        if any((r + dr, c + dc) in taken for dr in (-2, -1, 0, 1, 2) for dc in (-2, -1, 0, 1, 2)):
            continue  # keep starts two cells apart (legal for any radius up to a cell)
        taken.add((r, c))
        cells.append([r, c])
        if len(cells) == robots:
            break
    doc["robots"] = {"radius": RADIUS, "cells": cells}
    path = tmp / f"rooms_{robots}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def measure(path: Path, iterations: int) -> dict:
    """Mean seconds per ``decide_all`` over the first ``iterations`` iterations."""
    sc = load_scenario(path)
    t0 = time.perf_counter()
    env = build_environment(sc)
    build_s = time.perf_counter() - t0
    rule = decision_rule(sc, env)
    cells = start_cells(sc, env)
    ids = list(range(len(cells)))
    caches = [PlanCache() for _ in ids]
    spent = 0.0
    for it in range(1, iterations + 1):
        t = time.perf_counter()
        ds = decide_all(env, cells, ids, rule, caches, round=it)  # type: ignore[arg-type]
        spent += time.perf_counter() - t
        cells = [d.target for d in ds]
    n = len(cells)
    return {
        "robots": n,
        "cells": list(env.shape),
        "free_cells": int(env.free.sum()),
        "build_s": build_s,
        "iteration_s": spent / iterations,
        "robot_ms": 1000 * spent / iterations / n,
        "H_end": method_cost(env, cells, ids, rule.method),  # type: ignore[arg-type]
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[20, 100, 400, 1000])
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--full", type=int, metavar="N", help="also run N robots to rest, timed")
    ap.add_argument(
        "--deadband",
        default="repartition",
        choices=("repartition", "descent", "none"),
        help="the rest rule (run.deadband); descent is the cheaper one it replaced",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "scale.json"))
    args = ap.parse_args()
    robots = sorted(set(args.robots) | {20})
    load = os.getloadavg()[0]
    print(f"load average at start {load:.2f} on {os.cpu_count()} CPUs; deadband {args.deadband}")
    out: dict = {"load_start": load, "deadband": args.deadband, "rows": []}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        measure(scenario_file(tmp, 20, args.seed, args.deadband), 3)  # warm-up: compilation
        base = None
        print(f"{'robots':>7} {'cells':>11} {'s/iteration':>12} {'ms/robot':>9} {'ratio':>6}")
        for n in robots:
            row = measure(scenario_file(tmp, n, args.seed, args.deadband), args.iterations)
            base = row["robot_ms"] if base is None else base
            row["ratio"] = row["robot_ms"] / base
            out["rows"].append(row)
            R, C = row["cells"]
            print(
                f"{n:>7} {f'{R}x{C}':>11} {row['iteration_s']:>12.3f} {row['robot_ms']:>9.3f} "
                f"{row['ratio']:>6.2f}",
                flush=True,
            )
        last = out["rows"][-1]
        ok = last["ratio"] <= 1.5 and last["robot_ms"] <= 1.0
        print(
            f"target at {last['robots']} robots: ratio <= 1.5 and <= 1 ms/robot: "
            f"{'met' if ok else 'MISSED'}"
        )
        if args.full:
            sc = load_scenario(scenario_file(tmp, args.full, args.seed, args.deadband))
            summary, _run, _env = run_scenario_reference(sc, None)
            out["full"] = {
                "robots": args.full,
                "outcome": summary.outcome,
                "iterations": summary.iterations,
                "wall_s": summary.wall_s,
                "H_start": summary.H[0],
                "H_end": summary.H[-1],
                "collisions": summary.collisions,
                "min_clearance_m": summary.min_clearance_m,
                "min_pair_distance_m": summary.min_pair_distance_m,
            }
            print(
                f"full deployment of {args.full} robots: {summary.outcome} after "
                f"{summary.iterations} iterations in {summary.wall_s:.1f} s; H* "
                f"{summary.H[0]:.4g} -> {summary.H[-1]:.4g}, collisions {summary.collisions}, "
                f"min clearance {summary.min_clearance_m:.3f} m, closest pair "
                f"{summary.min_pair_distance_m:.3f} m"
            )
    out["load_end"] = os.getloadavg()[0]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"load average at end {out['load_end']:.2f}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
