"""Virtual clock against realtime: the same faulty run, how much faster, and the same results?

    python bench/bench_virtual.py                 # the office, 3 seeds (about 8 minutes)
    python bench/bench_virtual.py --seeds 5 --scenario maze

The paper's office under 30 % loss and a delay of 0.5 +- 0.2 s (the shipped sweep's worst
cell), agents as tasks, simulated to rest by the virtual clock and run to rest by the
realtime clock, seed by seed. The baseline is the realtime run of the same seed in the same
process: the figure is the ratio of wall times (the world's clock loop, start-up and
shutdown excluded), target at most 1/20 (issue 13). Then, per clock, the distributions over
the seeds of H_final, the time to rest (``converged_at_s``, simulated seconds), the safety
figures (collisions, interferences, the closest two robots came) and the decisions taken.
The realtime clock is not reproducible: its figures move from run to run even at one seed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import sys
from pathlib import Path
from typing import Any

from agents.launch import run_distributed
from dsd import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FAULTS = [
    "faults.loss=0.3",
    "faults.delay={fixed: 0.3, jitter: uniform, low: 0.0, high: 0.4}",
    "runtime.max_time=600",
    "runtime.settle_time=3.0",
]


def one(scenario: str, clock: str, seed: int) -> dict[str, Any]:
    sc = load_scenario(ROOT / "scenarios" / f"{scenario}.yaml", FAULTS)
    s, _ = asyncio.run(run_distributed(sc, out=None, clock=clock, seed=seed))
    return {
        "loop_s": s.extra["loop_s"],
        "outcome": s.outcome,
        "H_final": s.H_final,
        "rest_s": s.extra.get("converged_at_s"),
        "collisions": s.collisions,
        "interferences": s.interferences,
        "min_pair_m": s.min_pair_distance_m,
        "decisions": s.extra["messages"]["agent_sent"],
        "lost": s.extra["messages"]["lost"],
    }


def _spread(xs: list[float]) -> str:
    if not xs:
        return "-"
    if len(xs) == 1:
        return f"{xs[0]:.4g}"
    mean, sd = statistics.mean(xs), statistics.stdev(xs)
    return f"{mean:.4g} +- {sd:.2g} (min {min(xs):.4g}, max {max(xs):.4g})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper_office")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "virtual.json"))
    args = ap.parse_args()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows: dict[str, list[dict[str, Any]]] = {"realtime": [], "virtual": []}
    for seed in range(args.seeds):
        for clock in ("realtime", "virtual"):
            r = one(args.scenario, clock, seed)
            rows[clock].append(r)
            print(f"seed {seed} {clock:8s}: {json.dumps(r)}", flush=True)
        ratio = rows["virtual"][-1]["loop_s"] / rows["realtime"][-1]["loop_s"]
        print(
            f"seed {seed}: virtual / realtime wall time {ratio:.3f} (1/{1 / ratio:.1f}; target "
            f"<= 1/20: {'ok' if ratio <= 0.05 else 'MISSED'})",
            flush=True,
        )
    print(f"\n{args.scenario}, 30 % loss, delay 0.5 +- 0.2 s, {args.seeds} seeds:")
    for key in ("loop_s", "H_final", "rest_s", "collisions", "interferences", "min_pair_m"):
        for clock in ("realtime", "virtual"):
            xs = [float(r[key]) for r in rows[clock] if r[key] is not None]
            print(f"  {key:14s} {clock:8s} {_spread(xs)}")
    outcomes = {c: [r["outcome"] for r in rows[c]] for c in rows}
    print(f"  outcomes: {outcomes}")
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
