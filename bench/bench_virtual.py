"""Virtual clock against realtime: the same faulty run, how much faster, and the same results?

    python bench/bench_virtual.py                 # the office, 3 seeds (about 9 minutes)
    python bench/bench_virtual.py --seeds 5 --scenario maze --repeats 5

The paper's office under 30 % loss and a delay of 0.5 +- 0.2 s (the shipped sweep's worst
cell), agents as tasks, simulated to rest by the virtual clock and run to rest by the
realtime clock, seed by seed. The baseline is the realtime run of the same seed in the same
process: the figure is the ratio of wall times (the world's clock loop, start-up and
shutdown excluded), target at most 1/20 (issue 13). Then, per clock, the distributions over
the seeds of H_final, the time to rest (``converged_at_s``, simulated seconds), the safety
figures (collisions, interferences, the closest two robots came) and the decisions taken.
The realtime clock is not reproducible: its figures move from run to run even at one seed.

A virtual run is the same computation every time (its results are checked to be), so its
wall time moves only with the machine: on a shared VM the same run has read anywhere from
3.7 to 9.6 s. Each seed's virtual run is therefore made ``--repeats`` times and the ratio
uses the median, every repeat printed; the realtime run's wall time is its simulated time
plus a little and hardly moves with the machine, so it is made once. Each run also prints
the share of the machine's CPU time the hypervisor gave to others meanwhile (steal, from
``/proc/stat``) and the load average, to say how busy the machine was.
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


def _cpu_jiffies() -> tuple[int, int] | None:
    """The machine's (steal, total) CPU time so far in jiffies, or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return v[7] if len(v) > 7 else 0, sum(v[:8])


def one(scenario: str, clock: str, seed: int) -> dict[str, Any]:
    sc = load_scenario(ROOT / "scenarios" / f"{scenario}.yaml", FAULTS)
    before = _cpu_jiffies()
    s, _ = asyncio.run(run_distributed(sc, out=None, clock=clock, seed=seed))
    after = _cpu_jiffies()
    steal = None
    if before is not None and after is not None and after[1] > before[1]:
        steal = round(100.0 * (after[0] - before[0]) / (after[1] - before[1]), 1)
    return {
        "loop_s": s.extra["loop_s"],
        "steal_pct": steal,
        "load": round(os.getloadavg()[0], 2),
        "outcome": s.outcome,
        "H_final": s.H_final,
        "rest_s": s.extra.get("converged_at_s"),
        "collisions": s.collisions,
        "interferences": s.interferences,
        "min_pair_m": s.min_pair_distance_m,
        "decisions": s.extra["messages"]["agent_sent"],
        "lost": s.extra["messages"]["lost"],
    }


def _results(r: dict[str, Any]) -> dict[str, Any]:
    """What a run computed, without its timings."""
    return {k: v for k, v in r.items() if k not in ("loop_s", "steal_pct", "load")}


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
    ap.add_argument(
        "--repeats", type=int, default=3, help="virtual runs per seed (the median is used)"
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "virtual.json"))
    args = ap.parse_args()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows: dict[str, list[dict[str, Any]]] = {"realtime": [], "virtual": []}
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    for seed in range(args.seeds):
        r = one(args.scenario, "realtime", seed)
        rows["realtime"].append(r)
        print(f"seed {seed} realtime: {json.dumps(r)}", flush=True)
        reps = []
        for k in range(args.repeats):
            v = one(args.scenario, "virtual", seed)
            print(f"seed {seed} virtual {k + 1}/{args.repeats}: {json.dumps(v)}", flush=True)
            if reps and _results(v) != _results(reps[0]):
                print(f"seed {seed}: virtual repeats differ: {_results(v)}, {_results(reps[0])}")
                return 1
            reps.append(v)
        walls = [v["loop_s"] for v in reps]
        rows["virtual"].append({**reps[0], "loop_s": statistics.median(walls), "repeats_s": walls})
        ratio = rows["virtual"][-1]["loop_s"] / r["loop_s"]
        print(
            f"seed {seed}: virtual (median of {len(walls)}: {', '.join(f'{w:.2f}' for w in walls)}"
            f" s) / realtime {r['loop_s']:.1f} s = {ratio:.3f} (1/{1 / ratio:.1f}; target "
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
