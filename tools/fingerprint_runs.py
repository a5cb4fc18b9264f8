"""Fingerprints of every shipped scenario's results, to show that a refactor keeps behaviour.

    python tools/fingerprint_runs.py OUT.json [--clocks lockstep,realtime] [--only NAME]

Runs each scenario under ``scenarios/`` with the reference engine and over Zenoh with the
lockstep clock (agents as tasks and, with ``--processes``, as processes), and writes, per run,
the SHA-256 of ``trajectories.csv`` and of ``summary.json`` with its timing fields removed
(wall and loop seconds, tick lags, mailbox high-water marks, CPUs). Two files written before
and after a change are compared with ``--compare BEFORE.json AFTER.json``.

The virtual clock replays from its seed like lockstep (``--clocks lockstep,virtual``). The
realtime clock is not reproducible (it follows the wall clock), so with ``--clocks
...,realtime`` it records the outcome, collisions and interferences, and H_final to three
significant digits instead of hashes.
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.launch import run_distributed  # noqa: E402
from dsd import load_scenario, run_scenario_reference  # noqa: E402

# summary fields that measure time or machine load, not behaviour
# (world_received counts heartbeats too, which an agent sends after 0.1 s of silence)
_TIMING = {
    *("wall_s", "run_s", "loop_s", "tick_lag_s", "cpus", "run_id"),
    *("world_mailbox_high_water", "world_received"),
    *("update_s", "gvd_update_s"),  # world_changes: seconds an epoch, a map took to make
}


def _strip(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in _TIMING}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _digest(folder: Path) -> dict[str, str]:
    summary = _strip(json.loads((folder / "summary.json").read_text()))
    return {
        "trajectories": hashlib.sha256((folder / "trajectories.csv").read_bytes()).hexdigest(),
        "summary": hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest(),
    }


def fingerprint(names: list[str], clocks: list[str], processes: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
            d = Path(tmp) / name / "reference"
            run_scenario_reference(sc, d)
            out[f"{name}/reference"] = _digest(d)
            placements = ["tasks", "processes"] if processes else ["tasks"]
            for clock in clocks:
                exact = clock in ("lockstep", "virtual")  # both replay from the seed
                for agents in placements if exact else ["tasks"]:
                    d = Path(tmp) / name / f"{clock}-{agents}"
                    summary, _world = asyncio.run(
                        run_distributed(sc, out=d, clock=clock, agents=agents, run_id="fp")
                    )
                    if exact:
                        out[f"{name}/{clock}-{agents}"] = _digest(d)
                    else:
                        out[f"{name}/{clock}-{agents}"] = {
                            "outcome": summary.outcome,
                            "collisions": summary.collisions,
                            "interferences": summary.interferences,
                            "H_final": float(f"{summary.H_final:.3g}"),
                        }
                    print(f"{name} {clock} {agents}: {out[f'{name}/{clock}-{agents}']}", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", type=Path)
    ap.add_argument("--clocks", default="lockstep")
    ap.add_argument("--processes", action="store_true", help="also agents as processes")
    ap.add_argument("--only", default=None, help="one scenario")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        both = a.keys() & b.keys()
        diff = sorted(k for k in both if a[k] != b[k])
        new, gone = sorted(b.keys() - a.keys()), sorted(a.keys() - b.keys())
        for k in diff:
            print(f"differs: {k}: {a[k]} -> {b[k]}")
        for k in new:
            print(f"new: {k}")
        for k in gone:
            print(f"gone: {k}")
        print(
            f"{len(both) - len(diff)} equal, {len(diff)} different"
            + (f", {len(new)} new" if new else "")
            + (f", {len(gone)} gone" if gone else "")
        )
        return 1 if diff or gone else 0
    if args.out is None:
        ap.error("give OUT.json or --compare BEFORE AFTER")
    shipped = sorted(p.stem for p in (ROOT / "scenarios").glob("*.yaml"))
    names = [args.only] if args.only else shipped
    res = fingerprint(names, args.clocks.split(","), args.processes)
    args.out.write_text(json.dumps(res, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
