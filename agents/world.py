"""The world process: map, VGVD, true kinematics, the channel, metrics and results.

Robots never talk to each other directly. Each sends its pose up to the world, which applies
the channel model (:mod:`agents.channel`) per directed link and delivers the surviving copies
down to each neighbour; the world also tells each robot where it truly is (its localisation).

**Lockstep clock.** Iteration ``k``: (1) ``tick`` to every live robot with its true pose;
(2) every live robot sends its ``pose``; (3) the channel routes them and every live robot gets
one ``deliver`` with the copies due at ``k``; (4) every live robot decides and sends its
``cmd``; (5) the world moves every robot one cell (or blocks it), computes the true H*, records
and publishes ``state``. Without faults every robot decides from the same snapshot as in the
reference simulator, so the run reproduces it exactly.

**Realtime clock.** The world integrates at ``world_hz``: robots are discs moving toward their
commanded cell at ``speed``; poses are routed when they arrive and delivered when due; every
tick each robot gets its localisation. Agents run free at their own jittered rate.

**Safety.** The world never lets two discs overlap (nor a disc leave the graph's disc-safe
edges): a move that would is not made, and counted as an *interference* — the robots' own rule
should have prevented it.

**Crashes.** A robot whose liveliness token disappears is marked crashed and taken out of the
arena (its disc no longer blocks anyone); survivors forget it when its last pose expires.

**End of run.** The world sends ``stop`` and waits for every live robot's ``bye`` before the
results are final ("closed" is not "flushed").
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsd.build import build_environment, start_cells
from dsd.cost import tessellate
from dsd.errors import DsdError
from dsd.record import RunRecorder, Summary, segment_min_distance
from dsd.reference import graph_stats
from dsd.scenario import Scenario

from . import keys
from .bus import Bus
from .channel import Channel
from .config import encode_bootstrap, run_config
from .mailbox import Mailbox
from .messages import (
    Bye,
    Command,
    Deliver,
    Hello,
    MessageError,
    Pose,
    State,
    Stop,
    Tick,
    decode,
    encode,
)

__all__ = ["World", "WorldError"]

log = logging.getLogger("dsd.world")


class WorldError(DsdError):
    """The run cannot proceed (agents did not join, ...)."""


class _RateLimitedLog:
    def __init__(self, every: float = 5.0) -> None:
        self.every = every
        self.last: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def __call__(self, what: str, detail: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1
        now = time.monotonic()
        if now - self.last.get(what, -1e9) >= self.every:
            self.last[what] = now
            log.warning("dropped %s (%d so far): %s", what, self.counts[what], detail)


class World:
    """One run's world. Create, then ``await run()``; it returns the summary.

    Parameters
    ----------
    scenario
        The scenario (map, robots, runtime, faults).
    bus
        The world's bus (a router-mode Zenoh session in production).
    run
        Run id; every key is namespaced by it.
    clock
        ``"lockstep"`` or ``"realtime"``.
    out
        Results folder, or None.
    seed
        Seed of the channel (and of anything stochastic the world does).
    """

    def __init__(
        self,
        scenario: Scenario,
        bus: Bus,
        *,
        run: str,
        clock: str,
        out: Path | None,
        seed: int,
        agents_mode: str = "tasks",
    ) -> None:
        self.sc = scenario
        self.bus = bus
        self.run_id = keys.check_run_id(run)
        self.clock = clock
        self.out = out
        self.seed = int(seed)
        self.agents_mode = agents_mode
        self.env = build_environment(scenario)
        self.starts = start_cells(scenario, self.env)
        self.n = len(self.starts)
        self.cfg = run_config(scenario, self.env, run=run, clock=clock, seed=self.seed)
        self.boot = encode_bootstrap(self.env, self.cfg)
        self.radius = scenario.robots.radius
        self.cells: list[tuple[int, int]] = [(int(r), int(c)) for r, c in self.starts]
        self.xy = self.env.centres(self.cells)
        self.alive = [True] * self.n
        self.hello: set[int] = set()
        self.tokens: set[int] = set()
        self.crashes: list[dict[str, Any]] = []
        self.byes: dict[int, Bye] = {}
        self.channel = Channel(scenario.faults, lockstep=clock == "lockstep", seed=self.seed)
        self.recorder = RunRecorder(
            self.env,
            scenario_name=scenario.name,
            engine=f"zenoh-{clock}",
            radius=self.radius,
            ids=list(range(self.n)),
            out=out,
            seed=self.seed,
        )
        self.drop = _RateLimitedLog()
        self.interferences = 0
        self.invalid_commands = 0
        self.timeouts = 0
        self.k = 0
        self.now = 0.0
        self.poses: dict[int, Pose] = {}
        self.cmds: dict[int, Command] = {}
        self.tick_lag: list[float] = []
        self.box: Mailbox[tuple[Any, ...]] | None = None
        self.ready = asyncio.Event()  # set once the world listens (agents may query)
        self.endpoint: list[str] = []
        self._decls: list[Any] = []
        self.summary: Summary | None = None
        self.stopping = False
        self.loop_s = 0.0  # seconds in the clock loop (start-up and shutdown excluded)

    # -- inbound --------------------------------------------------------------------------
    def _on_up(self, key: str, payload: bytes) -> None:
        assert self.box is not None
        self.box.put(("up", key, payload))

    def _on_query(self, key: str, payload: bytes | None, reply: Callable[[bytes], None]) -> None:
        assert self.box is not None
        self.box.put(("query", reply))

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "query":
            item[1](self.boot)
            return
        if kind in ("join", "leave"):
            rid = keys.robot_of(item[1])
            if rid is None or not 0 <= rid < self.n:
                return
            if kind == "join":
                self.tokens.add(rid)
            else:
                self.tokens.discard(rid)
                if self.alive[rid] and rid in self.hello and not self.stopping:
                    self._crash(rid)
            return
        _, key, payload = item
        rid = keys.robot_of(key)
        try:
            msg = decode(payload)
        except MessageError as err:
            self.drop("malformed", f"{key}: {err}")
            return
        robot = getattr(msg, "robot", None)
        if rid is None or robot != rid or not 0 <= rid < self.n:
            self.drop("spoofed", f"{key}: message claims robot {robot!r}")
            return
        if isinstance(msg, Hello):
            self.hello.add(rid)
        elif isinstance(msg, Bye):
            self.byes[rid] = msg
        elif not self.alive[rid]:
            self.drop("from_dead", f"robot {rid} was marked crashed")
        elif isinstance(msg, Pose):
            if self.clock == "realtime":
                self.channel.send(rid, msg, self.now, self._live(), self.xy)
            else:
                self.poses[rid] = msg
        elif isinstance(msg, Command):
            self.cmds[rid] = msg
        else:
            self.drop("unexpected", f"{key}: {type(msg).__name__} is not for the world")

    def _crash(self, rid: int) -> None:
        self.alive[rid] = False
        self.channel.drop_receiver(rid)
        when = {"robot": rid, "iteration": self.k, "time": round(self.now, 3)}
        self.crashes.append(when)
        log.warning("robot %d left the run (liveliness lost) at %s", rid, when)

    async def _pump(self, timeout: float | None) -> None:
        assert self.box is not None
        for item in await self.box.get_all(timeout):
            self._handle(item)

    def _live(self) -> list[int]:
        return [i for i in range(self.n) if self.alive[i]]

    def _deliver(self, j: int, k: int, now: float, *, always: bool) -> None:
        """Send robot ``j`` every pose copy due by ``now`` (an empty one too if ``always``)."""
        due: list[Pose] = self.channel.due(j, now)  # type: ignore[assignment]
        if due or always:
            self._send(
                j, Deliver(k, now, tuple((p.robot, p.seq, p.k, p.time, p.cell, p.xy) for p in due))
            )

    def _send(self, robot: int, msg: Tick | Deliver | Stop) -> None:
        self.bus.publish(keys.down(self.run_id, robot), encode(msg))

    # -- lifecycle ------------------------------------------------------------------------
    def declare(self) -> None:
        """Declare queryable, subscriptions and token (call from the running loop)."""
        loop = asyncio.get_running_loop()
        self.box = Mailbox(loop, maxlen=1 << 18)
        box = self.box
        self._decls = [
            self.bus.serve(keys.env(self.run_id), self._on_query),
            self.bus.subscribe(keys.up_all(self.run_id), self._on_up),
            self.bus.watch_tokens(
                keys.alive_all(self.run_id),
                lambda k: box.put(("join", k)),
                lambda k: box.put(("leave", k)),
            ),
            self.bus.token(keys.world_alive(self.run_id)),
        ]
        self.ready.set()

    async def _wait_join(self) -> None:
        deadline = time.monotonic() + self.sc.runtime.join_timeout
        while not all(i in self.hello and i in self.tokens for i in range(self.n)):
            left = deadline - time.monotonic()
            if left <= 0:
                missing = [i for i in range(self.n) if i not in self.hello]
                raise WorldError(
                    f"only {self.n - len(missing)} of {self.n} agents joined within "
                    f"{self.sc.runtime.join_timeout:g} s (missing: {missing})"
                )
            await self._pump(min(left, 0.5))

    async def run(self) -> Summary:
        """Wait for the agents, run the clock, stop the agents, write the results."""
        if self.box is None:
            self.declare()
        t_start = time.perf_counter()
        finished = False
        reason = "interrupted"
        converged = False
        itc: int | None = None
        try:
            await self._wait_join()
            H0 = self._H()
            self.recorder.sample(0, self.xy, H0)
            self._publish_state(H0)
            t_start = time.perf_counter()
            if self.clock == "lockstep":
                converged, itc, reason = await self._lockstep()
            else:
                converged, itc, reason = await self._realtime()
            self.loop_s = time.perf_counter() - t_start
            finished = True
        except WorldError as err:
            reason = f"error: {err}"
            raise
        finally:
            try:
                await asyncio.shield(self._stop_agents(reason))
            except BaseException:
                pass
            self.summary = self._finish(
                converged, itc, finished, reason, time.perf_counter() - t_start
            )
            for d in reversed(self._decls):
                d.undeclare()
            self._decls = []
        return self.summary

    async def _stop_agents(self, reason: str) -> None:
        self.stopping = True
        live = self._live()
        for i in live:
            self._send(i, Stop(reason[:200]))
        deadline = time.monotonic() + 5.0
        while any(i not in self.byes and self.alive[i] for i in live):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            await self._pump(min(left, 0.2))

    def _finish(
        self, converged: bool, itc: int | None, finished: bool, reason: str, run_s: float
    ) -> Summary:
        sent = sum(b.stats.get("sent", 0) for b in self.byes.values())
        agent_malformed = sum(b.stats.get("malformed", 0) for b in self.byes.values())
        lags = np.array(self.tick_lag) if self.tick_lag else np.zeros(0)
        extra: dict[str, Any] = {
            "clock": self.clock,
            "agents": self.agents_mode,
            "run_id": self.run_id,
            "messages": {
                **self.channel.stats.as_dict(),
                "agent_sent": sent,
                "agent_malformed": agent_malformed,
                "world_dropped": dict(self.drop.counts),
                "world_mailbox_dropped": self.box.dropped if self.box is not None else 0,
                "world_mailbox_high_water": self.box.high_water if self.box is not None else 0,
                "world_received": self.box.received if self.box is not None else 0,
            },
            "interferences": self.interferences,
            "invalid_commands": self.invalid_commands,
            "timeouts": self.timeouts,
            "crashes": self.crashes,
            "byes": sorted(self.byes),
            "run_s": run_s,
            "loop_s": self.loop_s,
            "graph": graph_stats(self.env),
        }
        if lags.size:
            extra["tick_lag_s"] = {
                "p50": float(np.percentile(lags, 50)),
                "p99": float(np.percentile(lags, 99)),
                "max": float(lags.max()),
                "ticks": int(lags.size),
                "period": 1.0 / self.sc.runtime.world_hz,
            }
        s = self.recorder.finish(
            converged=converged,
            iterations_to_converge=itc,
            finished=finished,
            stop_reason=reason,
            extra=extra,
        )
        s.interferences = self.interferences
        return s

    def _publish_state(self, H: float) -> None:
        st = State(
            self.k,
            self.now,
            tuple(tuple(c) for c in self.cells),  # type: ignore[misc]
            tuple((float(x), float(y)) for x, y in self.xy),
            tuple(self.alive),
            float(H),
        )
        self.bus.publish(keys.state(self.run_id), encode(st))

    def _H(self) -> float:
        live = self._live()
        if not live:
            return 0.0
        return tessellate(self.env, [self.cells[i] for i in live], live).cost

    # -- lockstep -------------------------------------------------------------------------
    async def _collect(self, store: dict[int, Any], k: int) -> None:
        deadline = time.monotonic() + self.sc.runtime.step_timeout
        while True:
            waiting = [i for i in self._live() if not (i in store and store[i].k == k)]
            if not waiting:
                return
            left = deadline - time.monotonic()
            if left <= 0:
                self.timeouts += len(waiting)
                log.warning(
                    "iteration %d: no message from robots %s within %.1f s",
                    k,
                    waiting,
                    self.sc.runtime.step_timeout,
                )
                return
            await self._pump(left)

    def _valid_step(self, i: int, target: tuple[int, int]) -> bool:
        if target == self.cells[i]:
            return True
        r, c = target
        R, C = self.env.shape
        return 0 <= r < R and 0 <= c < C and target in self.env.neighbours(self.cells[i])

    def _apply_moves(self, targets: dict[int, tuple[int, int]]) -> None:
        """Move robots one cell at once; block any move that would make two discs overlap."""
        old = {i: self.env.centre(self.cells[i]) for i in self._live()}
        new = {i: (self.env.centre(targets[i]) if i in targets else old[i]) for i in old}
        moving = {i for i in targets if targets[i] != self.cells[i]}
        blocked: set[int] = set()
        changed = True
        ids = sorted(old)
        while changed:
            changed = False
            for a_i, a in enumerate(ids):
                for b in ids[a_i + 1 :]:
                    if not ({a, b} & (moving - blocked)):
                        continue
                    d = segment_min_distance(old[a], new[a], old[b], new[b])
                    if d < 2 * self.radius - 1e-9:
                        for r in (a, b):
                            if r in moving and r not in blocked:
                                blocked.add(r)
                                new[r] = old[r]
                                changed = True
        self.interferences += len(blocked)
        for i in moving - blocked:
            self.cells[i] = targets[i]
            self.xy[i] = new[i]

    async def _lockstep(self) -> tuple[bool, int | None, str]:
        rs = self.sc.run
        still = 0
        last_move = 0
        for k in range(1, rs.max_iterations + 1):
            self.k = k
            self.now = float(k)
            live = self._live()
            if not live:
                return False, None, "no robot left"
            for i in live:
                self._send(
                    i,
                    Tick(k, float(k), self.cells[i], (float(self.xy[i][0]), float(self.xy[i][1]))),
                )
            await self._collect(self.poses, k)
            live = self._live()
            for i in live:
                p = self.poses.get(i)
                if p is not None and p.k == k:
                    self.channel.send(i, p, float(k), live, self.xy)
            for j in live:
                self._deliver(j, k, float(k), always=True)
            await self._collect(self.cmds, k)
            targets: dict[int, tuple[int, int]] = {}
            for i in self._live():
                cmd = self.cmds.get(i)
                if cmd is None or cmd.k != k:
                    continue
                if self._valid_step(i, cmd.target):
                    targets[i] = cmd.target
                else:
                    self.invalid_commands += 1
                    self.drop(
                        "invalid_command", f"robot {i} asked for {cmd.target} from {self.cells[i]}"
                    )
            before = list(self.cells)
            self._apply_moves(targets)
            H = self._H()
            self.recorder.sample(k, self.xy, H, alive=self.alive)
            self._publish_state(H)
            if self.cells != before:
                still = 0
                last_move = k
            else:
                still += 1
                if still >= rs.convergence_window:
                    return True, last_move, "converged"
        return False, None, "max_iterations"

    # -- realtime -------------------------------------------------------------------------
    def _clear_of_all(
        self,
        live: list[int],
        movers: list[int],
        prop: dict[int, tuple[NDArray[np.float64], float, float]],
    ) -> dict[int, bool]:
        """Movers whose proposed position is clear of every other robot's old and new one."""
        if not movers:
            return {}
        lim = 2 * self.radius - 1e-9
        old = self.xy[live]
        new = old.copy()
        pos = {r: k for k, r in enumerate(live)}
        for i in movers:
            new[pos[i]] = prop[i][0]
        q = new[[pos[i] for i in movers]]
        d_old = np.hypot(q[:, None, 0] - old[None, :, 0], q[:, None, 1] - old[None, :, 1])
        d_new = np.hypot(q[:, None, 0] - new[None, :, 0], q[:, None, 1] - new[None, :, 1])
        near: NDArray[np.bool_] = (d_old < lim) | (d_new < lim)
        for m, i in enumerate(movers):
            near[m, pos[i]] = False  # not against itself
        ok = np.logical_not(near.any(axis=1)).reshape(-1)
        return {i: bool(ok[m]) for m, i in enumerate(movers)}

    def _clashes(self, i: int, q: NDArray[np.float64], live: list[int]) -> bool:
        for j in live:
            if j != i:
                e = q - self.xy[j]
                if math.hypot(e[0], e[1]) < 2 * self.radius - 1e-9:
                    return True
        return False

    async def _realtime(self) -> tuple[bool, int | None, str]:
        rt = self.sc.runtime
        loop = asyncio.get_running_loop()
        dt = 1.0 / rt.world_hz
        speed = self.cfg.speed
        at: list[tuple[int, int]] = list(self.cells)
        goal: list[tuple[int, int]] = list(self.cells)
        pending: list[tuple[int, int] | None] = [None] * self.n
        was_blocked = [False] * self.n
        t0 = loop.time()
        last_activity = 0.0
        tick = 0
        sample_every = max(1, round(rt.world_hz / 10.0))
        while True:
            tick += 1
            deadline = t0 + tick * dt
            while (left := deadline - loop.time()) > 0:
                await self._pump(left)
            self.tick_lag.append(loop.time() - deadline)
            self.k = tick
            self.now = tick * dt
            await self._pump(0)  # anything that arrived at the deadline
            for i in self._live():
                cmd = self.cmds.pop(i, None)
                if cmd is None:
                    continue
                ref = goal[i]
                ok = cmd.target == ref or cmd.target in self.env.neighbours(ref)
                if not ok:
                    self.invalid_commands += 1
                    continue
                if goal[i] == at[i]:
                    goal[i] = cmd.target
                elif cmd.target == at[i]:
                    at[i], goal[i] = goal[i], at[i]  # turn back along the same edge
                else:
                    pending[i] = cmd.target
            moved_any = False
            live = self._live()
            movers = [i for i in live if goal[i] != at[i]]
            prop: dict[int, tuple[NDArray[np.float64], float, float]] = {}
            for i in movers:
                g = self.env.centre(goal[i])
                d = g - self.xy[i]
                dist = float(math.hypot(d[0], d[1]))
                step = min(speed * dt, dist)
                prop[i] = (self.xy[i] + (d / dist * step if dist > 0 else 0.0), step, dist)
            # Robots move in id order, each checked against the others where they stand
            # at that moment. A mover clear of every other robot's old *and* new position
            # is clear whatever the order; only the rest need the sequential check.
            sure = self._clear_of_all(live, movers, prop)
            for i in movers:
                q, step, dist = prop[i]
                if not sure[i] and self._clashes(i, q, live):
                    if not was_blocked[i]:
                        self.interferences += 1
                    was_blocked[i] = True
                    continue
                was_blocked[i] = False
                self.xy[i] = q
                moved_any = True
                if step >= dist - 1e-12:
                    self.xy[i] = self.env.centre(goal[i])
                    at[i] = goal[i]
                    nxt = pending[i]
                    pending[i] = None
                    if nxt is not None and (nxt == at[i] or nxt in self.env.neighbours(at[i])):
                        goal[i] = nxt
            for i in self._live():
                self.cells[i] = goal[i] if goal[i] != at[i] else at[i]
            for j in self._live():
                self._deliver(j, tick, self.now, always=False)
                self._send(
                    j,
                    Tick(
                        tick, self.now, self.cells[j], (float(self.xy[j][0]), float(self.xy[j][1]))
                    ),
                )
            if moved_any or any(goal[i] != at[i] for i in self._live()):
                last_activity = self.now
            if tick % sample_every == 0:
                cells_now = [self.env.cell_of(p) for p in self.xy]
                live = self._live()
                H = tessellate(self.env, [cells_now[i] for i in live], live).cost if live else 0.0
                self.recorder.sample(tick, self.xy, H, t=self.now, alive=self.alive)
                self._publish_state(H)
            if not self._live():
                return False, None, "no robot left"
            if self.now - last_activity >= rt.settle_time:
                return True, None, "converged"
            if self.now >= rt.max_time:
                return False, None, "max_time"
