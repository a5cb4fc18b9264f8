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

**Virtual.** The realtime clock's world on a clock of its own: an event queue of world ticks
(every ``1 / world_hz`` s) and robot decisions (each robot at its own ``agent_hz``, with
``agent_jitter``, its phase and jitter drawn from the run's seed and its id as a realtime
agent draws them), taken in time order, a tick before the decisions at the same time and
decisions in robot order. At a robot's decision time the world sends it one ``decide``: its
localisation of the last tick and every pose copy due by then (delays from the channel, in
virtual seconds), and waits for its command before anything else
happens: the robot decides from exactly what has arrived, however long it takes. Its pose
is routed at once, sent at that time; its command is carried out from the next tick, as
under the realtime clock. Nothing depends on the wall clock, so a run replays bit for bit
from its seed, and runs as fast as the messages and decisions go. What it does not model:
the time a decision takes (zero here) and the Zenoh links' own latency (likewise).

A clock is ``async def loop(world) -> (converged, iterations_to_converge, reason)``; to add
one, write it against :class:`~agents.world.core.World`'s parts and register it here.
"""

from __future__ import annotations

import asyncio
import heapq
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from dsd.methods import method_cost
from dsd.outcome import motion_threshold, stop_test

from ..messages import Decide

if TYPE_CHECKING:
    from .arena import Cell
    from .core import World

__all__ = ["CLOCKS", "MISSED_STEPS", "Clock", "lockstep", "realtime", "virtual"]

log = logging.getLogger("dsd.world")

#: lockstep and virtual: a robot that misses the step timeout this many times in a row is
#: crashed (``cause: unresponsive``), and the run goes on without it
MISSED_STEPS = 3

#: what a clock's loop returns: (converged, iterations to converge or None, reason)
Outcome = tuple[bool, int | None, str]
Clock = Callable[["World"], Awaitable[Outcome]]


async def _wait_joining(w: World) -> None:
    """Lockstep: hold the iteration until every robot being (re)started has said hello and
    its liveliness token is seen, as :meth:`Roster.admit` asks (or its join timeout
    passed); one whose place is taken is admitted later. (The hello and the token arrive
    by different paths: with agents as tasks the hello comes inline and can overtake the
    token, and waiting for the hello alone admitted such a robot one iteration late.)"""
    roster = w.roster
    while True:
        w.apply_events()
        if not roster.respawn and all(
            i in roster.hello and i in roster.tokens for i in roster.joining
        ):
            return
        await w.pump(0.05)


async def _wait_for(w: World, waiting: Callable[[], list[int]], when: str) -> None:
    """Wait until ``waiting()`` names no robot, or the step timeout passed (each robot still
    waited for is counted in ``timeouts``). A robot that misses :data:`MISSED_STEPS` waits
    in a row is crashed (``cause: unresponsive``): one that says hello and beats but never
    sends a pose or a command would otherwise hold every iteration for the step timeout."""
    asked = set(waiting())
    deadline = time.monotonic() + w.sc.runtime.step_timeout
    while late := waiting():
        left = deadline - time.monotonic()
        if left <= 0:
            w.timeouts += len(late)
            log.warning(
                "%s: no message from robots %s within %.1f s",
                when,
                late,
                w.sc.runtime.step_timeout,
            )
            for i in late:
                w.missed[i] = w.missed.get(i, 0) + 1
                if w.missed[i] >= MISSED_STEPS:
                    w.crash(i, cause="unresponsive")
            asked -= set(late)
            break
        await w.pump(left)
    for i in asked:
        w.missed.pop(i, None)  # answered in time: its count starts again


async def _collect(w: World, store: dict[int, Any], k: int) -> None:
    """Lockstep: wait until every live robot's message of iteration ``k`` is in ``store``
    (or the step timeout passed, which is counted)."""
    await _wait_for(
        w,
        lambda: [i for i in w.roster.live() if not (i in store and store[i].k == k)],
        f"iteration {k}",
    )


async def lockstep(w: World) -> Outcome:
    rs = w.sc.run
    rest = stop_test(
        rs.stop,
        rs.convergence_window,
        rs.convergence_window + math.ceil(w.cfg.neighbour_timeout),
        w.env.cell_size,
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
        w.enter(k)
        for i in live:
            w.links.send(i, w.tick_for(i, k, float(k)))
        await _collect(w, w.poses, k)
        live = roster.live()
        for i in live:
            p = w.poses.get(i)
            if p is not None and p.k == k:
                w.route(i, p, float(k))
        for j in live:
            w.deliver(j, k, float(k), always=True)
        await _collect(w, w.cmds, k)
        targets: dict[int, Cell] = {}
        for i in roster.live():
            cmd = w.cmds.get(i)
            if cmd is None or cmd.k != k:
                continue
            w.decided(i, cmd)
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
        if not w.world.settled(k):
            rest.changed(k)  # no rest before the world's last change (dsd.timeline)
        elif not moved and roster.pending_faults():
            rest.reset()  # not at rest while faults are still to come
        elif rest.update(k, moved=moved, held=w.held(), xy=arena.xy) is not None:
            return True, rest.last_move, "at rest"
    return False, None, "max_iterations"


class _Floor:
    """What the realtime and virtual clocks share: one kinematics step of the world at its
    ``world_hz`` (commands taken, discs moved, H* sampled, rest tested), in clock seconds."""

    def __init__(self, w: World) -> None:
        self.w = w
        self.dt = 1.0 / w.sc.runtime.world_hz
        self.sample_every = max(1, round(w.sc.runtime.world_hz / 10.0))
        self.last_activity = 0.0
        self.tick = 0
        self._H_key: tuple[object, ...] | None = None
        self._H = 0.0
        # ``run.stop.kind: motion`` (the paper's test): activity is a robot farther than the
        # threshold from where it was when the quiet began, not any motion
        stop = w.sc.run.stop
        self.settle = w.sc.runtime.settle_time if stop.window is None else stop.window
        self.threshold = motion_threshold(stop, w.env.cell_size)
        self._anchor: Any = None
        w.arena.start_realtime()

    def step(self, *, downs: bool) -> Outcome | None:
        """World tick ``self.tick`` (already advanced, ``w.now`` set): the run's outcome if
        it ends here, else None. ``downs``: also send every robot its localisation and the
        pose copies due (the realtime clock; the virtual one sends them when a robot
        decides)."""
        w, rt, tick = self.w, self.w.sc.runtime, self.tick
        roster, arena = w.roster, w.arena
        n_faults = len(roster.fault_log)
        w.apply_events()
        rnd = w.round_of(w.now)
        w.enter(rnd)
        for i in roster.live():
            cmd = w.cmds.pop(i, None)
            if cmd is None:
                continue
            w.decided(i, cmd)
            tgt = w.localiser.resolve(arena.goal[i], cmd.target, cmd.mode)
            if tgt is None:
                w.invalid_commands += 1
                continue
            arena.command(i, tgt)
        moved_any = len(roster.fault_log) != n_faults
        moved_any = (
            arena.integrate(roster.live(), roster.in_arena(), w.cfg.speed * self.dt) or moved_any
        )
        if downs:
            w.deliver_all(tick, w.now, roster.live())
        if self.threshold is None:
            if moved_any or arena.moving(roster.live()):
                self.last_activity = w.now
        else:
            xy = np.asarray(arena.xy, dtype=np.float64)
            a = self._anchor
            if a is None or float(np.hypot(*(xy - a).T).max(initial=0.0)) > self.threshold:
                self._anchor = xy.copy()
                self.last_activity = w.now
        if roster.pending_faults() or not w.world.settled(rnd):
            # not at rest while faults, or changes of the world, are still to come
            self.last_activity = w.now
        if tick % self.sample_every == 0:
            cells_now = arena.cells_now(lockstep=False)
            ids = roster.in_arena()
            key = (tuple(ids), tuple(cells_now[i] for i in ids), w.epoch)
            if key != self._H_key:  # H* depends on the cells (and the world) only
                self._H_key = key
                self._H = method_cost(w.env_m, list(key[1]), ids, w.method)
            H = self._H
            w.recorder.sample(tick, arena.xy, H, t=w.now, alive=roster.alive, modes=w.modes())
            w.publish_state(H)
            w.checkpoint()
        if not roster.in_arena() and not roster.pending_faults():
            return False, None, "no robot left"
        quiet = w.now - self.last_activity
        held = w.held()
        # not at rest while a live robot has yet to decide anything: on a machine too busy
        # for its first decision within the settle time, the robots stood still only because
        # none had decided (300 agents as tasks ended "stuck" after 6.5 s of world time)
        undecided = any(i not in w.last for i in roster.live())
        if (
            quiet >= self.settle
            and not undecided
            and (not held or quiet >= self.settle + w.cfg.neighbour_timeout)
        ):
            # at rest; with a robot held back, only once its neighbours' poses expired
            w.converged_at = self.last_activity
            return True, None, "at rest"
        if w.now >= rt.max_time:
            return False, None, "max_time"
        return None


async def realtime(w: World) -> Outcome:
    loop = asyncio.get_running_loop()
    floor = _Floor(w)
    t0 = loop.time()
    while True:
        floor.tick += 1
        deadline = t0 + floor.tick * floor.dt
        while (left := deadline - loop.time()) > 0:
            await w.pump(left)
        w.tick_lag.append(loop.time() - deadline)
        w.k = floor.tick
        w.now = floor.tick * floor.dt
        await w.pump(0)  # anything that arrived at the deadline
        out = floor.step(downs=True)
        if out is not None:
            return out


async def virtual(w: World) -> Outcome:
    """The world's kinematics at ``world_hz`` and every robot's decisions at its own
    jittered ``agent_hz``, on one virtual clock that moves only when the world is done with
    the present: see the module docstring."""
    rt = w.sc.runtime
    roster = w.roster
    floor = _Floor(w)
    period = 1.0 / rt.agent_hz
    # No message arrives sooner than this after it is sent: robots deciding within it of
    # each other cannot hear each other's poses, and may decide together.
    window = w.faults.delay.low
    rngs: dict[int, np.random.Generator] = {}
    due: dict[int, float] = {}  # each live robot's next decision time
    queue: list[tuple[float, int]] = []  # (time, robot), earliest first; stale entries skipped
    while True:
        t_next = (floor.tick + 1) * floor.dt
        live = roster.live()
        for i in [i for i in due if i not in live]:
            del due[i]
        for i in live:
            if i not in due:  # (re)joined: a phase of its own, as a realtime agent draws it
                rng = rngs[i] = np.random.default_rng([w.seed, i, 0xA6E7])
                due[i] = w.now + period * float(rng.uniform(0, 1))
                heapq.heappush(queue, (due[i], i))
        # every decision before the next world tick, in time order (robot id on ties), in
        # batches of robots that cannot hear each other meanwhile
        while True:
            batch: list[tuple[float, int]] = []
            while queue and queue[0][0] < t_next:
                t, i = queue[0]
                if due.get(i) != t:
                    heapq.heappop(queue)  # it left, or its time moved: a stale entry
                    continue
                if batch and not (t == batch[0][0] or t < batch[0][0] + window):
                    break
                batch.append(heapq.heappop(queue))
            if not batch:
                break
            await _decide(w, batch, floor.tick, floor.tick * floor.dt)
            for t, i in batch:
                jitter = rt.agent_jitter * float(rngs[i].uniform(-1, 1))
                due[i] = t + period * (1.0 + jitter)
                if i in roster.live():
                    heapq.heappush(queue, (due[i], i))
                else:  # it crashed meanwhile (its heartbeat, say)
                    del due[i]
        floor.tick += 1
        w.k = floor.tick
        w.now = floor.tick * floor.dt
        await w.pump(0)
        out = floor.step(downs=False)
        if out is not None:
            return out


async def _decide(w: World, batch: list[tuple[float, int]], tick: int, t_tick: float) -> None:
    """Virtual clock: each robot ``i`` of ``batch`` decides at its time ``t``. It is told where
    it was at the last world tick (as a realtime agent last heard), gets every pose copy due
    by ``t``, and is asked to decide; the world waits for every command of the batch (as
    lockstep does), then routes the robots' poses in time order, each sent at its ``t``."""
    before: dict[int, int] = {}
    for t, i in batch:
        w.now = t
        w.asked_at[i] = t
        d = w.copies_due(i, t)
        before[i] = w._last_seq.get(i, -1)
        w.decisions += 1
        loc = w.localiser.tick(i, tick, t_tick)
        epoch = w.epoch if w.world.changes else None
        w.links.send(
            i, Decide(tick, t, w.decisions, loc, d.poses, d.scope, d.centre, d.gone, epoch)
        )
    await _wait_for(
        w,
        lambda: [
            i
            for _, i in batch
            if i in w.roster.live() and not (i in w.cmds and w.cmds[i].seq > before[i])
        ],
        f"time {w.now:.2f}",
    )
    live = w.roster.live()
    for t, i in batch:
        p = w.poses.pop(i, None)
        if p is not None and i in live and p.seq > before[i]:
            w.route(i, p, t)


#: every clock by name (``runtime.clock``)
CLOCKS: dict[str, Clock] = {"lockstep": lockstep, "realtime": realtime, "virtual": virtual}
