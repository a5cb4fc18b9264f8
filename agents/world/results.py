"""What a run leaves behind: the summary, its checkpoints while running, the state stream.

``summary.json`` is written every 2 s while the run goes (``finished: false``), so a world
that is killed leaves a readable file that says it did not finish; at the end, the full
summary with the outcome, the message counters of the world and of every agent (from their
``bye``), the faults and crashes. ``state`` is published after every iteration (lockstep)
or every tenth of a second (realtime), and only while someone listens.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from dsd.methods import METHODS, method_cost
from dsd.outcome import run_outcome
from dsd.record import Summary
from dsd.reference import graph_stats

from .. import keys
from ..messages import State, encode

if TYPE_CHECKING:
    from .core import World

__all__ = ["checkpoint_fields", "publish_state", "summarise", "true_cost"]


def _agent_sum(world: World, field: str) -> int:
    return sum(b.stats.get(field, 0) for b in world.roster.byes.values())


def summarise(
    world: World, converged: bool, itc: int | None, finished: bool, reason: str, run_s: float
) -> Summary:
    """The run's summary (also written to ``summary.json`` when the run has a folder)."""
    w = world
    box = w.links.box
    lags = np.array(w.tick_lag) if w.tick_lag else np.zeros(0)
    extra: dict[str, Any] = {
        "method": w.method,
        "clock": w.clock,
        "agents": w.agents_mode,
        "run_id": w.run_id,
        "messages": {
            **w.channel.stats.as_dict(),
            "agent_sent": _agent_sum(w, "sent"),
            "agent_copies_received": _agent_sum(w, "copies"),
            "agent_malformed": _agent_sum(w, "malformed"),
            "world_dropped": dict(w.drop.counts),
            "world_unauthenticated": w.links.unauthenticated,
            "world_replayed_before_queue": w.links.replayed_before_queue,
            "agent_replayed_before_queue": _agent_sum(w, "replayed_link"),
            "agent_mailbox_dropped": _agent_sum(w, "mailbox_dropped"),
            "agent_unauthenticated": _agent_sum(w, "unauthenticated"),
            "world_mailbox_dropped": box.dropped if box is not None else 0,
            "world_mailbox_high_water": box.high_water if box is not None else 0,
            "world_received": box.received if box is not None else 0,
        },
        "interferences": w.arena.interferences,
        "invalid_commands": w.invalid_commands,
        "timeouts": w.timeouts,
        "crashes": w.roster.crashes,
        "faults": w.roster.fault_log,
        "warnings": w.warnings,
        "converged_at_s": w.converged_at,
        "H_t": [round(t, 4) for t in w.recorder.times],
        "localization_corrected": w.localiser.corrected,
        "in_flight": w.channel.in_flight(),
        "byes": sorted(w.roster.byes),
        "run_s": run_s,
        "loop_s": w.loop_s,
        "cpus": w.cpus,
        "graph": graph_stats(w.env),
    }
    sc = w.scoped
    if sc is not None:  # scoped delivery (issue 33): what it saved and what it cost
        extra["scoped"] = {
            "copies": sc.copies,
            "gone": sc.gone,
            "widened": sc.widened,
            "agent_widened": _agent_sum(w, "widened"),
            "agent_scope_short": _agent_sum(w, "scope_short"),
            "agent_left_scope": _agent_sum(w, "left_scope"),
        }
    if w.world.changes:  # issue 36: what changed, up to where the run got
        extra["world_changes"] = w.world_m.world_changes()
        for c in extra["world_changes"]:
            c["clients_asked"] = w.change_asks.get(c["epoch"], 0)
    if lags.size:
        extra["tick_lag_s"] = {
            "p50": float(np.percentile(lags, 50)),
            "p99": float(np.percentile(lags, 99)),
            "max": float(lags.max()),
            "ticks": int(lags.size),
            "period": 1.0 / w.sc.runtime.world_hz,
        }
    oc = run_outcome(
        w.env,
        w.arena.cells,
        [w.last.get(i) for i in range(w.n)],
        converged=converged,
        interrupted=not finished,
        xy=w.arena.xy,
        alive=w.roster.alive,
        roadmap=METHODS[w.method].roadmap,
    )
    if oc.name == "max_iterations" and reason == "max_time":
        oc = dataclasses.replace(oc, name="max_time")
    s = w.recorder.finish(
        converged=converged,
        iterations_to_converge=itc,
        finished=finished,
        stop_reason=oc.name if reason == "at rest" else reason,
        outcome=oc,
        extra=extra,
    )
    s.interferences = w.arena.interferences
    return s


def true_cost(world: World) -> float:
    """The true H* of the robots in the arena (at their cells), under the run's method."""
    live = world.roster.in_arena()
    if not live:
        return 0.0
    cells = [world.arena.cells[i] for i in live]
    return method_cost(world.env_m, cells, live, world.method)


def checkpoint_fields(world: World) -> dict[str, Any]:
    """What a checkpoint of ``summary.json`` adds to the recorder's own fields."""
    return {
        "clock": world.clock,
        "agents": world.agents_mode,
        "run_id": world.run_id,
        "interferences": world.arena.interferences,
        "crashes": world.roster.crashes,
        "faults": world.roster.fault_log,
    }


def publish_state(world: World, H: float) -> None:
    """The true state, for observers (skipped when nobody listens)."""
    key = keys.state(world.run_id)
    if not world.bus.heard(key):
        return
    st = State(
        world.k,
        world.now,
        tuple(tuple(c) for c in world.arena.cells),  # type: ignore[misc]
        tuple((float(x), float(y)) for x, y in world.arena.xy),
        tuple(world.roster.alive),
        float(H),
        tuple(m or "" for m in world.modes()),
    )
    world.bus.publish(key, encode(st))
