"""Runtime benchmarks: the cost of the Zenoh runtime against the reference engine, and scale.

    python bench/bench_runtime.py                 # both parts
    python bench/bench_runtime.py --only lockstep
    python bench/bench_runtime.py --only scale [--agents 100] [--hz 10] [--seconds 20]
                                  [--faults loss=0.1,delay=0.05]

lockstep: ``paper_simple_room`` in the reference engine and in the Zenoh runtime (lockstep,
agents as tasks), same iterations; start-up and shutdown excluded (the world's clock loop
only), as run by default (one CPU, :mod:`agents.placement`) and with ``--cpus all``.
Target: ratio <= 2.

scale: N agents, realtime at ``--hz`` (10; world at 20 Hz) on a 200 x 200-cell map, no faults
(or ``--faults``), for a fixed time: as tasks of the world's process with scoped delivery
(issue 33) and, the baseline in the same process, with every copy delivered
(``runtime.delivery: all``); then as tasks of host processes (``--agents hosts``, one per
CPU but one): world tick lag p50/p99 (target p99 < one tick), share of pose copies
delivered (target >= 99 %), copies per pose, decisions per agent per second (target >= 0.9
of ``--hz``), messages per second, queue high-water marks, CPU seconds. Then 20 agents as
*processes* on the same map must converge.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.launch import run_distributed  # noqa: E402
from dsd import load_scenario, run_scenario_reference  # noqa: E402
from dsd.scenario import Scenario  # noqa: E402
from tests.conftest import open_floor  # noqa: E402


def lockstep(repeat: int) -> dict:
    """Each repetition: a reference run, then a runtime run; the ratio of the two is taken
    pair by pair (the machine's speed drifts between repetitions far more than within a
    pair), for the default placement (``--cpus auto``: one CPU) and for ``--cpus all``."""
    sc = load_scenario(ROOT / "scenarios" / "paper_simple_room.yaml")
    run_scenario_reference(sc, None)  # warm-up (compilation)
    asyncio.run(run_distributed(sc, out=None, clock="lockstep"))  # warm-up (Zenoh's runtime)
    ref: list[float] = []
    zen: dict[str, list[float]] = {"auto": [], "all": []}
    ratio: dict[str, list[float]] = {"auto": [], "all": []}
    iters = 0
    for _ in range(repeat):
        for cpus in ("auto", "all"):
            s, _run, _ = run_scenario_reference(sc, None)
            z, _w = asyncio.run(
                run_distributed(sc, out=None, clock="lockstep", cpus=cpus)  # type: ignore[arg-type]
            )
            assert z.H == s.H, "lockstep run differs from the reference"
            ref.append(s.wall_s)
            zen[cpus].append(z.extra["loop_s"])
            ratio[cpus].append(z.extra["loop_s"] / s.wall_s)
            iters = s.iterations
    r = statistics.median(ref)
    print(f"\nlockstep paper_simple_room, {iters} iterations, {repeat} pairs of runs per line")
    print(f"  reference engine (loop)                  {r:7.3f} s   1.00")
    out: dict = {"reference_s": r, "iterations": iters}
    for cpus, label in (
        ("auto", "default placement (one CPU)"),
        ("all", "--cpus all (OS placement)"),
    ):
        zz = statistics.median(zen[cpus])
        q = statistics.quantiles(ratio[cpus], n=4)
        m = statistics.median(ratio[cpus])
        verdict = f"target <= 2 {'ok' if m <= 2 else 'MISSED'}" if cpus == "auto" else "(compare)"
        print(
            f"  zenoh runtime, {label:30s} {zz:7.3f} s   {m:.2f} (quartiles {q[0]:.2f}-{q[2]:.2f})"
            f"   {verdict}"
        )
        print(
            f"      per iteration: reference {1000 * r / iters:.2f} ms, "
            f"zenoh {1000 * zz / iters:.2f} ms"
        )
        out[cpus] = {"zenoh_s": zz, "ratio": m, "quartiles": [q[0], q[2]]}
    out["ratio"] = out["auto"]["ratio"]
    return out


def scale_scenario(
    tmp: Path,
    n: int,
    seconds: float,
    seed: int = 0,
    *,
    hz: float = 10.0,
    delivery: str = "scoped",
    faults: dict | None = None,
) -> Path:
    """A 200 x 200-cell open floor with pillars, n robots on a jittered lattice
    (:func:`tests.conftest.open_floor`), on the realtime clock for ``seconds``."""
    runtime = {
        "clock": "realtime",
        "world_hz": 20,
        "agent_hz": hz,
        "max_time": seconds,
        "settle_time": 5.0,
        "join_timeout": 300,
        "delivery": delivery,
    }
    return open_floor(
        tmp, n, seed, runtime=runtime, faults=faults, name=f"scale_{n}", stem=f"scale_{delivery}"
    )


def _scale_run(sc: Scenario, n: int, agents: str) -> dict:
    """One realtime run of the scale scenario with its agents placed as ``agents``."""
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    s, _w = asyncio.run(run_distributed(sc, out=None, clock="realtime", agents=agents))
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    msgs = s.extra["messages"]
    lag = s.extra["tick_lag_s"]
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    cpu_children = (ch1.ru_utime - ch0.ru_utime) + (ch1.ru_stime - ch0.ru_stime)
    loop_s = s.extra["loop_s"]
    # share of the copies that should have arrived by the end: not lost (no faults are
    # configured), not addressed to a robot that died, not still in flight at the stop
    due = msgs["copies"] - msgs["dead_receiver"]
    delivered = msgs["delivered"] / max(due, 1)
    # up: what the world received; down: one tick and at most one deliver per robot per tick
    n_msgs = msgs["world_received"] + 2 * lag["ticks"] * n
    rate = msgs["agent_sent"] / n / loop_s
    where = (
        "as tasks of the world's process"
        if agents == "tasks"
        else f"as tasks of {len(_w.processes)} host processes"  # type: ignore[attr-defined]
    )
    unscoped = sc.runtime.delivery == "scoped" and "scoped" not in s.extra
    print(
        f"\nrealtime, {n} agents {where}, delivery {sc.runtime.delivery}"
        f"{' (links with faults: not scoped)' if unscoped else ''}"
        f", 200 x 200 cells, {loop_s:.1f} s of world time"
    )
    print(
        f"  world tick lag p50 {1000 * lag['p50']:.2f} ms, p99 {1000 * lag['p99']:.2f} ms, "
        f"max {1000 * lag['max']:.1f} ms (one tick = {1000 * lag['period']:.0f} ms): "
        f"{'ok' if lag['p99'] < lag['period'] else 'MISSED'}"
    )
    print(
        f"  pose copies delivered {100 * delivered:.2f} % of {msgs['copies']} "
        f"({'ok' if delivered >= 0.99 else 'MISSED'} >= 99 %)"
    )
    print(
        f"  messages/s through the world, at most {n_msgs / loop_s:.0f} (poses from agents "
        f"{msgs['agent_sent']}, pose copies routed {msgs['copies']}); "
        f"world mailbox high-water {msgs['world_mailbox_high_water']}, dropped "
        f"{msgs['world_mailbox_dropped']}"
    )
    # the data plane's fan-out (issue 33): copies the world made per pose it received
    fanout = msgs["copies"] / max(msgs["sent"], 1)
    print(
        f"  copies per pose {fanout:.1f} ({msgs['copies']} copies of {msgs['sent']} poses; "
        f"issue 33's target: O(neighbours), <= 30 at 1000 agents)"
    )
    if "scoped" in s.extra:
        sd = s.extra["scoped"]
        print(
            f"  scoped: {sd['gone']} robots left a scope, {sd['agent_scope_short']} decisions "
            f"read beyond theirs (realtime does not widen)"
        )
    hz = sc.runtime.agent_hz
    print(
        f"  decisions per agent per second {rate:.2f} (asked: {hz:g}, target >= {0.9 * hz:g}: "
        f"{'ok' if rate >= 0.9 * hz else 'MISSED'}; one decision thread per process)"
    )
    print(
        f"  CPU {cpu:.1f} s (world process) + {cpu_children:.1f} s (agent hosts) over "
        f"{wall:.1f} s wall = {(cpu + cpu_children) / n:.3f} s per agent; peak RSS of the "
        f"world's process {ru1.ru_maxrss / 1024:.0f} MiB"
    )
    print(
        f"  collisions {s.collisions}, interferences {s.interferences}, converged "
        f"{s.converged} ({s.stop_reason}), H* {s.H[0]:.4g} -> {s.H_final:.4g}"
    )
    return {
        "agents": n,
        "placement": agents,
        "lag": lag,
        "delivered": delivered,
        "delivery": sc.runtime.delivery,
        "decisions_per_agent_s": rate,
        "copies_per_pose": fanout,
        "cpu_s": cpu,
        "cpu_children_s": cpu_children,
        "rss_mib": ru1.ru_maxrss / 1024,
        "collisions": s.collisions,
        "interferences": s.interferences,
        "converged": s.converged,
        "H_final": s.H_final,
    }


def scale(
    n: int, seconds: float, n_proc: int, hz: float = 10.0, faults: dict | None = None
) -> dict:
    out: dict = {}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        sc = load_scenario(scale_scenario(tmp, n, seconds, hz=hz, faults=faults))
        out["tasks"] = _scale_run(sc, n, "tasks")
        base = load_scenario(scale_scenario(tmp, n, seconds, hz=hz, delivery="all", faults=faults))
        out["tasks_all"] = _scale_run(base, n, "tasks")
        a, b = out["tasks"], out["tasks_all"]
        copies = a["copies_per_pose"] / max(b["copies_per_pose"], 1e-9)
        rate = a["decisions_per_agent_s"] / max(b["decisions_per_agent_s"], 1e-9)
        print(
            f"\n  scoped against every copy delivered (same process): copies per pose "
            f"{copies:.2f} x, decisions per agent per second {rate:.2f} x"
        )
        out["hosts"] = _scale_run(sc, n, "hosts")
        if n_proc:
            scp = load_scenario(scale_scenario(tmp, n_proc, 600.0))
            t0 = time.perf_counter()
            sp, _ = asyncio.run(
                run_distributed(scp, out=None, clock="realtime", agents="processes")
            )
            print(
                f"\nrealtime, {n_proc} agents as processes: converged {sp.converged} "
                f"({sp.stop_reason}) after {sp.extra['loop_s']:.1f} s, H* {sp.H[0]:.4g} -> "
                f"{sp.H_final:.4g}, collisions {sp.collisions}, interferences "
                f"{sp.interferences}, wall {time.perf_counter() - t0:.1f} s"
            )
            out["processes"] = {
                "agents": n_proc,
                "converged": sp.converged,
                "seconds": sp.extra["loop_s"],
                "collisions": sp.collisions,
            }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=["lockstep", "scale"])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--agents", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--hz", type=float, default=10.0, help="scale: each agent's decision rate")
    ap.add_argument(
        "--faults",
        default="",
        help="scale: link faults, e.g. loss=0.1,delay=0.05 (Bernoulli loss; fixed delay, s)",
    )
    ap.add_argument("--processes", type=int, default=20)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "runtime.json"))
    args = ap.parse_args()
    res: dict = {}
    if args.only in (None, "lockstep"):
        res["lockstep"] = lockstep(args.repeat)
    if args.only in (None, "scale"):
        faults: dict = {}
        for part in filter(None, args.faults.split(",")):
            k, _, v = part.partition("=")
            if k == "loss":
                faults["loss"] = float(v)
            elif k == "delay":
                faults["delay"] = {"fixed": float(v)}
            else:
                ap.error(f"--faults: {k!r} is not loss or delay")
        res["scale"] = scale(args.agents, args.seconds, args.processes, args.hz, faults or None)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
