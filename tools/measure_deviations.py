"""Measure two of the method's deviations from the paper on every shipped scenario.

    python tools/measure_deviations.py [--only NAME] [--packed SEEDS] [FILE.yaml ...]

Both are stated in ``docs/method.md`` (the deviation table); this is the command behind
their figures. Each shipped scenario runs on the reference engine (deterministic), then:

1. **H\\* over every robot, or over the robots on the roadmap.** The summaries' H\\* (and
   the cell figures) count every robot where it stands; a robot's own computation leaves out
   the robots not yet on the VGVD (Algorithm 2 partitions among robots on the roadmap). Per
   iteration with a robot off the VGVD: ``H_on``, H\\* of the robots on it alone, against the
   reported H\\*; the relative difference's median and maximum, and in how many iterations.
2. **Yield steps that leave the roadmap.** A robot that yields (steps aside for a robot that
   has the right of way) may step off the VGVD for a moment: how many yields there are, how
   many of them take a robot from a VGVD cell to a cell off it, and how many iterations it
   then takes to be back on the VGVD.

The shipped starts are spread out, and their robots hardly ever yield; ``--packed SEEDS``
runs each scenario also from that many packed random starts (``dsd.stress``: its robots,
at the closest spacing, in one clump), where they do, and sums them per scenario.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsd.cost import tessellation_cost  # noqa: E402
from dsd.methods import decision_environment  # noqa: E402
from dsd.reference import run_scenario_reference  # noqa: E402
from dsd.scenario import Scenario, load_scenario  # noqa: E402
from dsd.stress import random_starts, with_starts  # noqa: E402


def measure(sc: Scenario) -> dict[str, Any]:
    _summary, run, env = run_scenario_reference(sc, None)
    env_m = decision_environment(env, sc.method)
    ids = list(range(sc.n_robots))
    gaps: list[float] = []
    for cells, H in zip(run.cells[1:], run.H[1:], strict=True):
        on = [i for i, c in enumerate(cells) if env_m.vgvd[c]]
        if len(on) == len(cells) or not on or H <= 0:
            continue
        h_on = tessellation_cost(env_m, [cells[i] for i in on], [ids[i] for i in on])
        gaps.append(abs(h_on - H) / H)
    yields = leave = 0
    back: list[int] = []
    for k, decisions in enumerate(run.decisions):
        before, after = run.cells[k], run.cells[k + 1]
        for i, d in enumerate(decisions):
            if d.mode != "yield":
                continue
            yields += 1
            if env_m.vgvd[before[i]] and not env_m.vgvd[after[i]]:
                leave += 1
                later = [j for j in range(k + 1, len(run.cells)) if env_m.vgvd[run.cells[j][i]]]
                back.append(later[0] - (k + 1) if later else len(run.cells) - (k + 1))
    return {
        "iterations": run.iterations,
        "gaps": gaps,
        "decisions": sum(len(d) for d in run.decisions),
        "yields": yields,
        "yields_off": leave,
        "back_max": max(back) if back else 0,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="one scenario by name")
    ap.add_argument("--packed", type=int, default=0, help="packed random starts per scenario")
    ap.add_argument("files", nargs="*", type=Path, help="scenarios of your own instead")
    args = ap.parse_args(argv)
    files = args.files or sorted((ROOT / "scenarios").glob("*.yaml"))
    if args.only:
        files = [f for f in files if f.stem == args.only]
    print(
        "scenario                     iterations  off-VGVD it.  H_on vs H* median / max   "
        "decisions  yields  off the VGVD  back within"
    )
    for f in files:
        sc = load_scenario(f)
        runs = [("", [sc])]
        if args.packed:
            from dsd.build import build_environment

            env = build_environment(sc)
            packed = [
                with_starts(
                    sc,
                    random_starts(
                        env,
                        sc.n_robots,
                        radius=sc.robots.radius,
                        kind="packed",
                        rng=np.random.default_rng(seed),
                    ),
                )
                for seed in range(args.packed)
            ]
            runs.append((f" packed x{args.packed}", packed))
        for label, scs in runs:
            ms = [measure(s) for s in scs]
            gaps = [g for m in ms for g in m["gaps"]]
            print(
                f"{f.stem + label:28s} {sum(m['iterations'] for m in ms):10d}  {len(gaps):12d}  "
                f"{statistics.median(gaps) if gaps else 0:9.2%} / {max(gaps, default=0):7.2%}   "
                f"{sum(m['decisions'] for m in ms):9d}  {sum(m['yields'] for m in ms):6d}  "
                f"{sum(m['yields_off'] for m in ms):12d}  {max(m['back_max'] for m in ms):4d} it."
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
