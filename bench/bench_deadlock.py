"""The deadlock battery: many seeded random start placements on every shipped scenario's map.

    python bench/bench_deadlock.py                 # 12 seeds x {uniform, packed} per scenario
    python bench/bench_deadlock.py --seeds 40      # more
    python bench/bench_deadlock.py --only playpen --kinds packed
    python bench/bench_deadlock.py --jobs 2        # the same runs, on two CPUs
    python bench/bench_deadlock.py --only aws_small_warehouse --robots 30 \
        --set grid.cell_px=6 --seeds 20 --jobs 2  # denser: 30 robots on 0.3 m cells

For each scenario under ``scenarios/`` (its map, density, robot count and rule) it runs the
reference engine from ``--seeds`` uniform and ``--seeds`` packed start placements (see
:mod:`dsd.stress`) and counts the outcomes: ``converged`` (every robot at rest on the VGVD, none
held back), ``deadlocked``, ``stuck``, ``max_iterations``, and collisions. It writes every run
to ``bench/results/deadlock.json`` and exits 1 if any run did not converge or collided.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

from dsd import load_scenario
from dsd.stress import run_battery

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12, help="placements per kind (default 12)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--kinds", nargs="+", default=["uniform", "packed"])
    ap.add_argument("--only", nargs="+", default=None, help="scenario names")
    ap.add_argument("--jobs", type=int, default=1, help="processes sharing the runs")
    ap.add_argument(
        "--robots", type=int, default=None, help="robots per run (default: the scenario's)"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override, as for `dsd run --set` (repeatable)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "deadlock.json")
    args = ap.parse_args(argv)
    files = sorted((ROOT / "scenarios").glob("*.yaml"))
    rows = []
    totals: collections.Counter[str] = collections.Counter()
    collisions = 0
    t_all = time.perf_counter()
    for f in files:
        if args.only and f.stem not in args.only:
            continue
        sc = load_scenario(f, args.set)
        t = time.perf_counter()
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        runs = run_battery(sc, seeds, args.kinds, n_robots=args.robots, jobs=args.jobs)
        per: collections.Counter[str] = collections.Counter(r.outcome.name for r in runs)
        col = sum(r.collisions for r in runs)
        collisions += col
        totals.update(per)
        bad = [r for r in runs if r.outcome.name != "converged"]
        print(
            f"{sc.name:22s} {len(runs):4d} runs  "
            + "  ".join(f"{k} {v}" for k, v in sorted(per.items()))
            + f"  collisions {col}  ({time.perf_counter() - t:.1f} s)",
            flush=True,
        )
        for r in bad[:5]:
            print(f"    {r.kind} seed {r.seed}: {r.outcome.line()}")
        for r in runs:
            rows.append(
                {
                    "scenario": r.scenario,
                    "kind": r.kind,
                    "seed": r.seed,
                    "outcome": r.outcome.name,
                    "iterations": r.iterations,
                    "collisions": r.collisions,
                    "starts": [list(c) for c in r.starts],
                    "robots": [rec.as_dict() for rec in r.outcome.robots],
                }
            )
    n = sum(totals.values())
    print(
        f"all: {n} runs, converged {totals['converged']}, deadlocked {totals['deadlocked']}, "
        f"stuck {totals['stuck']}, max_iterations {totals['max_iterations']}, "
        f"collisions {collisions} ({time.perf_counter() - t_all:.0f} s)"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0 if totals["converged"] == n and collisions == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
