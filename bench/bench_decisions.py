"""Agent decisions without the runtime: record one virtual run's decisions, replay them bare.

    python bench/bench_decisions.py                       # the faulty office, seed 0 (1 minute)
    python bench/bench_decisions.py --scenario maze --replays 5

Runs the scenario once under the virtual clock, agents as tasks, with the faults of
``bench_virtual.py`` (30 % loss, delay 0.5 +- 0.2 s), and records every decision an agent
takes: its own view, the neighbour views it decided from, the round and the command it sent.
Then it replays them ``--replays`` times through :func:`dsd.decide` alone (no Zenoh, no
world, a fresh plan cache per robot and no kept distance fields, in the recorded order) and
checks every replayed command against the recorded one. It prints the time per decision,
best of the replays, against the run's own decision time (both in this process): the replay
is what an exact change to the decision path can be timed and checked on, without the
messages' noise. Exits 1 if any replayed command differs.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import time
from pathlib import Path
from typing import Any

import agents.mind as mind_mod
from agents.launch import run_distributed
from dsd import cost, fields, load_scenario
from dsd.decision import PlanCache, decide

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from bench_virtual import FAULTS  # noqa: E402


def record(scenario: str, seed: int) -> tuple[list[tuple[Any, ...]], float, float]:
    """Every agent decision of one virtual run, with the run's loop and decision seconds."""
    log: list[tuple[Any, ...]] = []
    spent = [0.0]
    original = mind_mod.Mind.decide

    def recording(self: mind_mod.Mind, **kw: Any) -> Any:
        me, nbs = self.views()
        rnd = self.round()
        t = time.perf_counter()
        cmd = original(self, **kw)
        spent[0] += time.perf_counter() - t
        if isinstance(cmd, mind_mod.Command):  # (not a request for a wider scope)
            log.append((self.env, self.rule, me, nbs, rnd, (cmd.target, cmd.mode, cmd.by)))
        return cmd

    sc = load_scenario(ROOT / "scenarios" / f"{scenario}.yaml", FAULTS)
    mind_mod.Mind.decide = recording  # type: ignore[method-assign]
    try:
        s, _ = asyncio.run(run_distributed(sc, out=None, clock="virtual", seed=seed))
    finally:
        mind_mod.Mind.decide = original  # type: ignore[method-assign]
    return log, float(s.extra["loop_s"]), spent[0]


def replay(log: list[tuple[Any, ...]]) -> tuple[float, int]:
    """Seconds to take every recorded decision again, and how many came out different."""
    caches: dict[int, PlanCache] = {}
    wrong = 0
    # every replay starts with no kept fields nor region costs, as the run did
    fields.forget()
    cost.forget()
    t = time.perf_counter()
    for env, rule, me, nbs, rnd, want in log:
        d = decide(env, me, nbs, rule, caches.setdefault(me.id, PlanCache()), round=rnd)
        wrong += (d.target, d.mode, d.blocked_by) != want
    return time.perf_counter() - t, wrong


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper_office")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--replays", type=int, default=3)
    args = ap.parse_args()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    log, loop_s, in_run = record(args.scenario, args.seed)
    n = len(log)
    print(
        f"{args.scenario}, seed {args.seed}, virtual clock: {n} decisions; clock loop "
        f"{loop_s:.2f} s, of which decisions {in_run:.2f} s ({1e3 * in_run / n:.3f} ms each)"
    )
    runs = [replay(log) for _ in range(max(1, args.replays))]
    best, wrong = min(t for t, _ in runs), max(w for _, w in runs)
    print(
        f"replayed bare, best of {args.replays}: {best:.2f} s ({1e3 * best / n:.3f} ms per "
        f"decision, {best / in_run:.2f} x the run's); commands that differ: {wrong}"
    )
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main())
