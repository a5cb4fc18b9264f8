"""The world's clocks: how a run advances. One registry, :data:`CLOCKS`, maps a clock's name
(``runtime.clock``, ``--clock``) to its loop.

**Lockstep.** Iteration ``k``: (1) ``tick`` to every live robot with its pose; (2) every live
robot sends its ``pose``; (3) the channel routes them and every live robot gets one
``deliver`` with the copies due at ``k``; (4) every live robot decides and sends its ``cmd``;
(5) the world moves every robot one cell (or blocks it), computes the true H*, records and
publishes ``state``. Without faults every robot decides from the same snapshot as in the
reference simulator, so the run reproduces it exactly.

**Realtime.** The world integrates at ``world_hz``: robots are discs moving toward their
commanded cell at ``speed``; poses are routed when they arrive and delivered when due; every
tick each robot gets its localisation. Agents run free at their own jittered rate.

A clock is ``async def loop(world) -> (converged, iterations_to_converge, reason)``; to add
one, write it against :class:`~agents.world.core.World`'s parts and register it here.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from dsd.methods import method_cost
from dsd.outcome import RestTest

if TYPE_CHECKING:
    from .arena import Cell
    from .core import World

__all__ = ["CLOCKS", "Clock", "lockstep", "realtime"]

log = logging.getLogger("dsd.world")

#: what a clock's loop returns: (converged, iterations to converge or None, reason)
Outcome = tuple[bool, int | None, str]
Clock = Callable[["World"], Awaitable[Outcome]]


async def _wait_joining(w: World) -> None:
    """Lockstep: hold the iteration until every robot being (re)started has said hello
    (or its join timeout passed); one whose place is taken is admitted later."""
    roster = w.roster
    while True:
        w.apply_events()
        if not roster.respawn and all(i in roster.hello for i in roster.joining):
            return
        await w.pump(0.05)


async def _collect(w: World, store: dict[int, Any], k: int) -> None:
    """Lockstep: wait until every live robot's message of iteration ``k`` is in ``store``
    (or the step timeout passed, which is counted)."""
    deadline = time.monotonic() + w.sc.runtime.step_timeout
    while True:
        waiting = [i for i in w.roster.live() if not (i in store and store[i].k == k)]
        if not waiting:
            return
        left = deadline - time.monotonic()
        if left <= 0:
            w.timeouts += len(waiting)
            log.warning(
                "iteration %d: no message from robots %s within %.1f s",
                k,
                waiting,
                w.sc.runtime.step_timeout,
            )
            return
        await w.pump(left)


async def lockstep(w: World) -> Outcome:
    rs = w.sc.run
    rest = RestTest(
        rs.convergence_window, rs.convergence_window + math.ceil(w.cfg.neighbour_timeout)
    )
    roster, arena = w.roster, w.arena
    for k in range(1, rs.max_iterations + 1):
        w.k = k
        w.now = float(k)
        before_faults = len(roster.fault_log)
        await _wait_joining(w)
        live = roster.live()
        if not roster.in_arena() and not roster.pending_faults():
            return False, None, "no robot left"
        for i in live:
            w.links.send(i, w.localiser.tick(i, k, float(k)))
        await _collect(w, w.poses, k)
        live = roster.live()
        for i in live:
            p = w.poses.get(i)
            if p is not None and p.k == k:
                w.channel.send(i, p, float(k), live, arena.xy)
        for j in live:
            w.deliver(j, k, float(k), always=True)
        await _collect(w, w.cmds, k)
        targets: dict[int, Cell] = {}
        for i in roster.live():
            cmd = w.cmds.get(i)
            if cmd is None or cmd.k != k:
                continue
            w.last[i] = (cmd.mode, cmd.by)
            step = w.localiser.resolve(arena.cells[i], cmd.target, cmd.mode)
            if step is not None:
                targets[i] = step
            else:
                w.invalid_commands += 1
                w.drop("invalid_command", f"robot {i} asked for {cmd.target} from {arena.cells[i]}")
        before = list(arena.cells)
        arena.apply_moves(targets, roster.in_arena())
        H = w.H()
        w.recorder.sample(k, arena.xy, H, alive=roster.alive, modes=w.modes())
        w.publish_state(H)
        w.checkpoint()
        moved = arena.cells != before or len(roster.fault_log) != before_faults
        if not moved and roster.pending_faults():
            rest.reset()  # not at rest while faults are still to come
        elif rest.update(k, moved=moved, held=w.held()) is not None:
            return True, rest.last_move, "at rest"
    return False, None, "max_iterations"


async def realtime(w: World) -> Outcome:
    rt = w.sc.runtime
    roster, arena = w.roster, w.arena
    loop = asyncio.get_running_loop()
    dt = 1.0 / rt.world_hz
    arena.start_realtime()
    t0 = loop.time()
    last_activity = 0.0
    tick = 0
    sample_every = max(1, round(rt.world_hz / 10.0))
    while True:
        tick += 1
        deadline = t0 + tick * dt
        while (left := deadline - loop.time()) > 0:
            await w.pump(left)
        w.tick_lag.append(loop.time() - deadline)
        w.k = tick
        w.now = tick * dt
        await w.pump(0)  # anything that arrived at the deadline
        n_faults = len(roster.fault_log)
        w.apply_events()
        for i in roster.live():
            cmd = w.cmds.pop(i, None)
            if cmd is None:
                continue
            w.last[i] = (cmd.mode, cmd.by)
            tgt = w.localiser.resolve(arena.goal[i], cmd.target, cmd.mode)
            if tgt is None:
                w.invalid_commands += 1
                continue
            arena.command(i, tgt)
        moved_any = len(roster.fault_log) != n_faults
        moved_any = arena.integrate(roster.live(), roster.in_arena(), w.cfg.speed * dt) or moved_any
        for j in roster.live():
            w.deliver(j, tick, w.now, always=False)
            w.links.send(j, w.localiser.tick(j, tick, w.now))
        if moved_any or arena.moving(roster.live()):
            last_activity = w.now
        if roster.pending_faults():
            last_activity = w.now  # not at rest while faults are still to come
        if tick % sample_every == 0:
            cells_now = arena.cells_now(lockstep=False)
            ids = roster.in_arena()
            H = method_cost(w.env_m, [cells_now[i] for i in ids], ids, w.method)
            w.recorder.sample(tick, arena.xy, H, t=w.now, alive=roster.alive, modes=w.modes())
            w.publish_state(H)
            w.checkpoint()
        if not roster.in_arena() and not roster.pending_faults():
            return False, None, "no robot left"
        quiet = w.now - last_activity
        held = w.held()
        if quiet >= rt.settle_time and (
            not held or quiet >= rt.settle_time + w.cfg.neighbour_timeout
        ):
            # at rest; with a robot held back, only once its neighbours' poses expired
            w.converged_at = last_activity
            return True, None, "at rest"
        if w.now >= rt.max_time:
            return False, None, "max_time"


#: every clock by name (``runtime.clock``)
CLOCKS: dict[str, Clock] = {"lockstep": lockstep, "realtime": realtime}
