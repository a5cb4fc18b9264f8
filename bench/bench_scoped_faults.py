"""Scoped delivery on lossy links against every copy delivered, in the same process.

    python bench/bench_scoped_faults.py                       # the three cases of docs/scaling.md
    python bench/bench_scoped_faults.py --robots 60 --clock lockstep --set faults.loss=0.1

Each case runs the AWS warehouse (a real SLAM map) with robots spread over its floor,
agents as tasks, twice: ``runtime.delivery: scoped`` and the baseline ``all``. It prints
whether the trajectories are byte-identical (they must be: scoped delivery is exact), the
copies told per pose against the copies the channel makes, and both wall times with their
ratio. The machine's load average is printed first, to say how busy it was.
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.launch import run_distributed  # noqa: E402
from dsd import load_scenario  # noqa: E402
from tests.conftest import crowded_warehouse  # noqa: E402

LOSS = ["faults.loss=0.25", "faults.duplicate=0.1"]
CASES = [
    ("lockstep", 40, [*LOSS, "run.max_iterations=25"]),
    (
        "lockstep",
        40,
        [
            *LOSS,
            "run.max_iterations=25",
            "faults.delay={fixed: 1, jitter: uniform, low: 0, high: 2}",
        ],
    ),
    (
        "virtual",
        30,
        [*LOSS, "runtime.max_time=6", "faults.delay={fixed: 0.05, jitter: exponential, mean: 0.2}"],
    ),
]


def one(clock: str, n: int, sets: list[str], tmp: Path) -> None:
    digest, rows = {}, {}
    for delivery in ("scoped", "all"):
        sc = load_scenario(crowded_warehouse(tmp, n), [*sets, f"runtime.delivery={delivery}"])
        t = time.perf_counter()
        summary, world = asyncio.run(run_distributed(sc, out=tmp / delivery, clock=clock))
        wall = time.perf_counter() - t
        m = summary.extra["messages"]
        digest[delivery] = hashlib.sha256(
            (tmp / delivery / "trajectories.csv").read_bytes()
        ).digest()
        rows[delivery] = (m["copies"] / max(m["sent"], 1), wall, world.scoped is not None)
    (cs, ws, on), (ca, wa, _) = rows["scoped"], rows["all"]
    same = "byte-identical" if digest["scoped"] == digest["all"] else "DIFFERENT"
    print(f"{clock}, {n} robots, {' '.join(sets)}")
    print(f"  scoped: {on}; trajectories {same}; copies per pose {cs:.1f} against {ca:.1f}")
    print(f"  wall {ws:.1f} s against {wa:.1f} s (ratio {ws / wa:.2f})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int)
    ap.add_argument("--clock", choices=("lockstep", "virtual"))
    ap.add_argument("--set", action="append", default=[], help="scenario keys, as dsd run --set")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    cases = CASES
    if args.robots or args.clock or args.set:
        cases = [
            (
                args.clock or "lockstep",
                args.robots or 40,
                args.set or [*LOSS, "run.max_iterations=25"],
            )
        ]
    for clock, n, sets in cases:
        with tempfile.TemporaryDirectory() as tmp:
            one(clock, n, sets, Path(tmp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
