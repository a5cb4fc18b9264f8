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
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from dsd.build import build_environment, start_cells, start_warnings
from dsd.decision import STAY_MODES
from dsd.errors import DsdError
from dsd.methods import decision_environment, method_cost
from dsd.outcome import HELD_MODES, RestTest, format_ids, run_outcome
from dsd.record import RunRecorder, Summary, segment_min_distance
from dsd.reference import graph_stats
from dsd.scenario import Scenario

from . import keys
from .auth import robot_key, seal, seal_counted, unseal_counted
from .bus import Bus
from .channel import Channel
from .config import encode_bootstrap, run_config
from .mailbox import Mailbox
from .messages import (
    Beat,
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

__all__ = ["Actuator", "World", "WorldError"]

_ARENA = ("up", "frozen")  # robot states whose disc is in the arena
# seconds without an authenticated message after which a robot is crashed; its agent sends a
# heartbeat when it has sent nothing for BEAT_PERIOD (agents.robot), and its liveliness token
# (1 s lease) remains the fast path when nobody masks it. The lease only runs while the world
# itself runs: after a pause of its own loop (which also holds up agents that are tasks in
# it) every robot gets a fresh lease.
BEAT_LEASE = 0.8
_BEAT_CHECK = 0.1  # seconds between looks at the heartbeats

log = logging.getLogger("dsd.world")


# what the world told a robot at a tick: (cell given, xy given, true xy)
_Told = tuple[tuple[int, int], tuple[float, float], tuple[float, float]]


class WorldError(DsdError):
    """The run cannot proceed (agents did not join, ...)."""


class Actuator(Protocol):
    """The world's hands on agents the launcher owns (scheduled crash, restart, late join)."""

    def start(self, robot: int) -> None:
        """Start robot ``robot``'s agent (it then bootstraps and says hello)."""

    def kill(self, robot: int) -> None:
        """Stop it at once, as a crash would (SIGKILL for a process)."""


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
        actuator: Actuator | None = None,
        secret: bytes | None = None,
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
        self.warnings = start_warnings(self.env, self.starts)
        for w in self.warnings:
            log.warning("%s: %s", scenario.name, w)
        self.n = len(self.starts)
        self.cfg = run_config(
            scenario, self.env, run=run, clock=clock, seed=self.seed, starts=self.starts
        )
        self.method = scenario.method
        # the robots decide on the method's environment; the world measures on the true one
        self.env_m = decision_environment(self.env, self.method)
        self.boot = encode_bootstrap(self.env_m, self.cfg)
        self.radius = scenario.robots.radius
        self.cells: list[tuple[int, int]] = [(int(r), int(c)) for r, c in self.starts]
        self.xy = self.env.centres(self.cells)
        # per-robot keys (agents.auth); None: no authentication (in-memory tests)
        self.keys = None if secret is None else [robot_key(secret, i) for i in range(self.n)]
        # link counters (agents.auth): the last one sent down to each robot, and the last one
        # taken from each robot (read on the transport threads, written on the loop)
        self._down_ctr = [0] * self.n
        self._up_last = [-1] * self.n
        self.replayed_before_queue = 0
        # when each robot was last heard from by an authenticated message (its heartbeat
        # among them): the evidence of life a stranger cannot forge or mask
        self._heard: dict[int, float] = {}
        self._beat_checked = time.monotonic()
        self.unauthenticated = 0  # up messages dropped for a missing or wrong tag
        self._last_seq: dict[int, int] = {}  # newest pose/cmd sequence number per robot
        # what the world told each robot at each recent tick: (cell, xy given, true xy)
        self._told: list[dict[int, _Told]] = [{} for _ in range(self.n)]
        self._told_keep = 4 if clock == "lockstep" else max(64, int(5 * scenario.runtime.world_hz))
        self.faults = scenario.faults
        self.actuator = actuator
        first = {e.robot: e.action for e in reversed(self.faults.events)}
        # up: in the arena and talking; frozen: in the arena, silent; absent: not joined yet
        # (late join); down: crashed.
        self.state = ["absent" if first.get(i) == "join" else "up" for i in range(self.n)]
        self._events = list(self.faults.events)
        self._joining: dict[int, float] = {}  # spawned, waiting for its hello: deadline
        self._respawn: dict[int, float] = {}  # start once the old token is gone: deadline
        self.fault_log: list[dict[str, Any]] = []
        self.crash_snapshots: list[dict[str, Any]] = []
        self.converged_at: float | None = None  # realtime: when the robots came to rest
        self._rt_motion: (
            tuple[list[tuple[int, int]], list[tuple[int, int]], list[tuple[int, int] | None]] | None
        ) = None
        self.loc_rng = np.random.default_rng([self.seed, 0x10CA1])
        self.localization_corrected = 0
        self.hello: set[int] = set()
        self.tokens: set[int] = set()
        self.crashes: list[dict[str, Any]] = []
        self.byes: dict[int, Bye] = {}
        self.channel = Channel(
            scenario.faults,
            lockstep=clock == "lockstep",
            seed=self.seed,
            n=self.n,
            env=self.env,
        )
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
        self.last: dict[int, tuple[str | None, int | None]] = {}  # each robot's last decision
        self.tick_lag: list[float] = []
        self.box: Mailbox[tuple[Any, ...]] | None = None
        self.ready = asyncio.Event()  # set once the world listens (agents may query)
        self.endpoint: list[str] = []
        self.cpus: list[int] | None = None  # the CPUs the run was kept to (agents.placement)
        self._decls: list[Any] = []
        self.summary: Summary | None = None
        self.stopping = False
        self.loop_s = 0.0  # seconds in the clock loop (start-up and shutdown excluded)
        self._last_ckpt = 0.0

    # -- inbound --------------------------------------------------------------------------
    def _on_up(self, key: str, payload: bytes) -> None:
        """Transport thread: check the tag before anything is queued (see agents.auth)."""
        assert self.box is not None
        ctr = -1
        if self.keys is not None:
            rid = keys.robot_of(key, run=self.run_id, kind="up")
            opened = None
            if rid is not None and 0 <= rid < self.n:
                opened = unseal_counted(self.keys[rid], key, payload)
            if opened is None:
                self.unauthenticated += 1
                if self.unauthenticated in (1, 10, 100, 1000, 10_000, 100_000):
                    log.warning(
                        "dropped %d messages on up/* with a missing or wrong tag (last: %s)",
                        self.unauthenticated,
                        key,
                    )
                return
            ctr, payload = opened
            assert rid is not None
            if ctr <= self._up_last[rid]:
                # a replay (or duplicate) of a message already taken: dropped before it is
                # queued, so no flood of them can push real messages out of the mailbox
                self.replayed_before_queue += 1
                return
        self.box.put(("up", key, payload, ctr))

    def _on_query(self, key: str, payload: bytes | None, reply: Callable[[bytes], None]) -> None:
        assert self.box is not None
        self.box.put(("query", reply, payload))

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "query":
            # A robot names itself in the query and gets the map sealed with its key; a
            # query without a robot id (an observer) gets the public, untagged map.
            # A robot asks with "<id>/<nonce>" and gets the map sealed with its key over the
            # nonce, after where its two link counters stand (so an old answer cannot be
            # replayed to it); anyone else gets the public, untagged map.
            rid, nonce = None, ""
            if item[2]:
                try:
                    text = bytes(item[2]).decode("ascii")
                except UnicodeDecodeError:
                    text = ""
                head, _, nonce = text.partition("/")
                rid = keys.parse_robot_id(head)
            if self.keys is not None and rid is not None and 0 <= rid < self.n and nonce:
                bases = self._down_ctr[rid].to_bytes(8, "big") + (self._up_last[rid] + 1).to_bytes(
                    8, "big"
                )
                topic = f"{keys.env(self.run_id)}/{nonce[:64]}"
                item[1](seal(self.keys[rid], topic, bases + self.boot))
            else:
                item[1](self.boot)
            return
        if kind in ("join", "leave"):
            rid = keys.robot_of(item[1], run=self.run_id, kind="alive")
            if rid is None or not 0 <= rid < self.n:
                self.drop("bad_key", f"liveliness token {item[1]!r} is no robot of this run")
                return
            if kind == "join":
                self.tokens.add(rid)
            else:
                self.tokens.discard(rid)
                if self.state[rid] in _ARENA and rid in self.hello and not self.stopping:
                    self._crash(rid, cause="liveliness lost")
            return
        _, key, payload, ctr = item
        rid = keys.robot_of(key, run=self.run_id, kind="up")
        try:
            msg = decode(payload)
        except MessageError as err:
            self.drop("malformed", f"{key}: {err}")
            return
        robot = getattr(msg, "robot", None)
        if rid is None or robot != rid or not 0 <= rid < self.n:
            self.drop("spoofed", f"{key}: message claims robot {robot!r}")
            return
        lie = isinstance(msg, Pose) and not self._plausible(rid, msg)
        if self.keys is not None:
            if ctr <= self._up_last[rid]:
                self.drop("replayed", f"robot {rid}: link counter {ctr} already taken")
                return
            if not lie:
                # a lie is not taken: its counter, however high, does not shut out the
                # robot's real messages
                self._up_last[rid] = ctr
        if not lie and self.state[rid] != "frozen":
            self._heard[rid] = time.monotonic()
        if isinstance(msg, Beat):
            return
        if isinstance(msg, Hello):
            self.hello.add(rid)
        elif isinstance(msg, Bye):
            self.byes[rid] = msg
        elif self.state[rid] == "frozen":
            self.drop("from_frozen", f"robot {rid} is frozen (a scheduled fault)")
        elif self.state[rid] not in _ARENA:
            self.drop("from_dead", f"robot {rid} is not in the run ({self.state[rid]})")
        elif isinstance(msg, Pose | Command) and msg.seq <= self._last_seq.get(rid, -1):
            self.drop("replayed", f"robot {rid}: seq {msg.seq} is not newer than the last")
        elif lie and isinstance(msg, Pose):
            self.drop(
                "misreported",
                f"robot {rid}: pose {msg.cell} {msg.xy} for tick {msg.k} is not what it was told",
            )
        elif isinstance(msg, Pose):
            self._last_seq[rid] = msg.seq
            if self.clock == "realtime":
                self.channel.send(rid, msg, self.now, self._live(), self.xy)
            else:
                self.poses[rid] = msg
        elif isinstance(msg, Command):
            self._last_seq[rid] = msg.seq
            self.cmds[rid] = msg
        else:
            self.drop("unexpected", f"{key}: {type(msg).__name__} is not for the world")

    def _crash(self, rid: int, *, cause: str) -> None:
        self.state[rid] = "down"
        self.hello.discard(rid)
        self.channel.drop_receiver(rid)
        when = {"robot": rid, "iteration": self.k, "time": round(self.now, 3), "cause": cause}
        self.crashes.append(when)
        cells = (
            list(self.cells) if self.clock == "lockstep" else [self.env.cell_of(p) for p in self.xy]
        )
        # where everyone stood when it happened: survivors' reference runs start there
        self.crash_snapshots.append({**when, "cells": cells, "alive": list(self.alive)})
        log.warning("robot %d left the run (%s) at %s", rid, cause, when)

    # -- scheduled robot faults -----------------------------------------------------------
    def _fault(self, rid: int, what: str) -> None:
        self.fault_log.append(
            {"robot": rid, "event": what, "iteration": self.k, "time": round(self.now, 3)}
        )

    def _apply_events(self, t: float) -> None:
        """Carry out every scheduled robot fault due at clock time ``t``."""
        while self._events and self._events[0].at <= t + 1e-12:
            ev = self._events.pop(0)
            i = ev.robot
            if ev.action == "crash" and self.state[i] in ("up", "frozen"):
                assert self.actuator is not None
                self.actuator.kill(i)
                self._crash(i, cause="scheduled crash")
                self._fault(i, "crash")
            elif ev.action == "freeze" and self.state[i] == "up":
                self.state[i] = "frozen"
                self.channel.drop_receiver(i)  # it gets nothing
                self._fault(i, "freeze")
            elif ev.action == "unfreeze" and self.state[i] == "frozen":
                self.state[i] = "up"
                self._heard[i] = time.monotonic()  # nothing got through while it was frozen
                self._fault(i, "unfreeze")
            elif ev.action in ("join", "restart") and self.state[i] in ("absent", "down"):
                self._respawn[i] = time.monotonic() + self.sc.runtime.join_timeout
                self._fault(i, f"{ev.action} requested")
        for i in sorted(self._respawn):
            if i in self.tokens:  # the old incarnation's token is not gone yet
                if time.monotonic() > self._respawn[i]:
                    del self._respawn[i]
                    self._fault(i, "restart failed: the old agent's token never went away")
                continue
            del self._respawn[i]
            assert self.actuator is not None
            self.hello.discard(i)
            self.actuator.start(i)
            self._joining[i] = time.monotonic() + self.sc.runtime.join_timeout
        self._admit()

    def _admit(self) -> None:
        """Let robots that have said hello into the arena, where their disc fits."""
        for i in sorted(self._joining):
            if not (i in self.hello and i in self.tokens):
                if time.monotonic() > self._joining[i]:
                    del self._joining[i]
                    self._fault(i, "join failed: no hello in time")
                    log.warning("robot %d did not (re)join within the join timeout", i)
                continue
            p = self.env.centre(self.cells[i])
            others = [j for j in self._in_arena() if j != i]
            if others:
                gap = self.xy[others] - p
                if float(np.hypot(gap[:, 0], gap[:, 1]).min()) < 2 * self.radius:
                    continue  # its place is taken for now: try again later
            del self._joining[i]
            self.xy[i] = p
            if self._rt_motion is not None:
                at, goal, pending = self._rt_motion
                at[i] = goal[i] = self.cells[i]
                pending[i] = None
            self.state[i] = "up"
            self._heard[i] = time.monotonic()
            self._fault(i, "joined")

    async def _wait_joining(self) -> None:
        """Lockstep: hold the iteration until every robot being (re)started has said hello
        (or its join timeout passed); one whose place is taken is admitted later."""
        while True:
            self._apply_events(self.now)
            if not self._respawn and all(i in self.hello for i in self._joining):
                return
            await self._pump(0.05)

    async def _pump(self, timeout: float | None) -> None:
        assert self.box is not None
        if timeout is not None:
            timeout = min(timeout, _BEAT_CHECK)  # wake to look at the heartbeats
        for item in await self.box.get_all(timeout):
            self._handle(item)
        self._check_heartbeats()

    def _check_heartbeats(self) -> None:
        """A robot talking to the world that has sent nothing authenticated (not even its
        heartbeat) for ``BEAT_LEASE`` is crashed, whatever its liveliness token says: a
        stranger may hold a token with its name, but cannot forge its tag."""
        if self.stopping:
            return
        now = time.monotonic()
        if now - self._beat_checked > 3 * _BEAT_CHECK:
            # the world's own loop was held up: what did not arrive meanwhile says nothing
            for i in self._heard:
                self._heard[i] = max(self._heard[i], now - _BEAT_CHECK)
        self._beat_checked = now
        for i in self._live():
            last = self._heard.get(i)
            if i in self.hello and last is not None and now - last > BEAT_LEASE:
                self._crash(i, cause="heartbeat lost")

    def _live(self) -> list[int]:
        """Robots in the arena and talking (not frozen)."""
        return [i for i in range(self.n) if self.state[i] == "up"]

    def _in_arena(self) -> list[int]:
        """Robots whose disc is in the arena (frozen ones too)."""
        return [i for i, st in enumerate(self.state) if st in _ARENA]

    @property
    def alive(self) -> list[bool]:
        """Per robot, whether its disc is in the arena (running or frozen), from ``state``."""
        return [st in _ARENA for st in self.state]

    def _tick(self, i: int, k: int, now: float) -> Tick:
        """Robot ``i``'s tick: its localisation, remembered to check what it reports."""
        cell, xy = self._localise(i)
        told = self._told[i]
        told[k] = (cell, xy, (float(self.xy[i][0]), float(self.xy[i][1])))
        told.pop(k - self._told_keep, None)
        return Tick(k, now, cell, xy)

    def _plausible(self, rid: int, p: Pose) -> bool:
        """Whether robot ``rid`` reports the pose it was given at tick ``p.k``.

        A robot's position comes only from the world, so a robot that publishes another one
        (a compromised agent holding its own key) is lying to its neighbours, and the world
        does not route it. Without localisation noise the pose must be exactly the one given.
        With noise a robot may report the mean of its fixes (see ``agents.robot``): it must
        lie within 8 sigma of where the robot truly was (one step more under the realtime
        clock, where a robot can still be finishing an edge while it holds), and its cell
        must be the given one or the one of its point. A tick too old to remember does not
        verify."""
        told = self._told[rid].get(p.k)
        if told is None:
            return False
        cell, xy, truth = told
        sigma = self.faults.localization_sigma
        if sigma <= 0:
            return p.cell == cell and p.xy == xy
        slack = 8.0 * sigma
        if self.clock == "realtime":
            slack += math.sqrt(2.0) * self.env.cell_size
        if math.hypot(p.xy[0] - truth[0], p.xy[1] - truth[1]) > slack:
            return False
        return p.cell == cell or p.cell == self.env.cell_of(p.xy)

    def _localise(self, i: int) -> tuple[tuple[int, int], tuple[float, float]]:
        """The pose the world gives robot ``i``: the truth, or a noisy estimate of it.

        The noisy cell is the cell of the noisy point when that cell is free, else the true
        cell (a robot knows it is not inside a wall)."""
        x, y = float(self.xy[i][0]), float(self.xy[i][1])
        sigma = self.faults.localization_sigma
        if sigma <= 0:
            return self.cells[i], (x, y)
        dx, dy = self.loc_rng.normal(0.0, sigma, 2)
        q = (x + float(dx), y + float(dy))
        c = self.env.cell_of(q)  # clipped to the grid
        if self.env.free[c]:
            return c, q
        return self.cells[i], q

    def _resolve(
        self, here: tuple[int, int], target: tuple[int, int], mode: str = "gradient"
    ) -> tuple[int, int] | None:
        """The step the world carries out for a command to ``target`` from ``here``.

        A robot that does not know exactly where it is (localisation noise) may ask for a
        cell that is not a neighbour of its true cell: it then drives one step toward that
        cell's centre. A robot that means to stay (``rest``, ``blocked``, ``stuck``) commands
        no motion and stays, wherever it believes it is: driving it to its believed cell
        would turn noise into motion. Without noise a command to a cell that is neither
        ``here`` nor a neighbour is invalid (None)."""
        if self.faults.localization_sigma > 0 and mode in STAY_MODES:
            return here
        if target == here or target in self.env.neighbours(here):
            return target
        if self.faults.localization_sigma <= 0:
            return None
        R, C = self.env.shape
        if not (0 <= target[0] < R and 0 <= target[1] < C):
            return None
        goal = self.env.centre(target)
        best, dbest = here, float(np.hypot(*(self.env.centre(here) - goal)))
        for nb in self.env.neighbours(here):
            d = float(np.hypot(*(self.env.centre(nb) - goal)))
            if d < dbest - 1e-12:
                best, dbest = nb, d
        self.localization_corrected += 1
        return best

    def _deliver(self, j: int, k: int, now: float, *, always: bool) -> None:
        """Send robot ``j`` every pose copy due by ``now`` (an empty one too if ``always``)."""
        due: list[Pose] = self.channel.due(j, now)  # type: ignore[assignment]
        if due or always:
            self._send(
                j, Deliver(k, now, tuple((p.robot, p.seq, p.k, p.time, p.cell, p.xy) for p in due))
            )

    def _send(self, robot: int, msg: Tick | Deliver | Stop) -> None:
        key = keys.down(self.run_id, robot)
        body = encode(msg)
        if self.keys is None:
            self.bus.publish(key, body)
            return
        self._down_ctr[robot] += 1
        self.bus.publish(key, seal_counted(self.keys[robot], key, self._down_ctr[robot], body))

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

    def initial_robots(self) -> list[int]:
        """Robots whose agents start with the run (not those that join late)."""
        return [i for i in range(self.n) if self.state[i] == "up"]

    async def _wait_join(self) -> None:
        needs_hands = {e.action for e in self.faults.events} & {"crash", "restart", "join"}
        if needs_hands and self.actuator is None:
            raise WorldError(
                f"faults.robots: {', '.join(sorted(needs_hands))} need agents that the launcher "
                "owns (dsd run with --agents tasks or processes), not external agents"
            )
        first = self.initial_robots()
        deadline = time.monotonic() + self.sc.runtime.join_timeout
        while not all(i in self.hello and i in self.tokens for i in first):
            left = deadline - time.monotonic()
            if left <= 0:
                missing = [i for i in first if i not in self.hello]
                raise WorldError(
                    f"only {len(first) - len(missing)} of {len(first)} agents joined within "
                    f"{self.sc.runtime.join_timeout:g} s (missing: {format_ids(missing, 10)})"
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
            self._checkpoint(force=True)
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
            # The end of a run is acknowledged (stop, then every bye) even while this task
            # is being cancelled, more than once if need be: _stop_agents gives up by itself
            # after 5 s, so this cannot hang.
            stopping = asyncio.ensure_future(self._stop_agents(reason))
            while not stopping.done():
                try:
                    await asyncio.shield(stopping)
                except asyncio.CancelledError:
                    continue
                except BaseException:
                    break
            self.summary = self._finish(
                converged, itc, finished, reason, time.perf_counter() - t_start
            )
            for d in reversed(self._decls):
                d.undeclare()
            self._decls = []
        return self.summary

    async def _stop_agents(self, reason: str) -> None:
        self.stopping = True
        live = self._in_arena() + [i for i in self._joining if i in self.hello]
        for i in live:
            self._send(i, Stop(reason[:200]))
        deadline = time.monotonic() + 5.0
        while any(i not in self.byes and self.state[i] in _ARENA for i in live):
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
            "method": self.method,
            "clock": self.clock,
            "agents": self.agents_mode,
            "run_id": self.run_id,
            "messages": {
                **self.channel.stats.as_dict(),
                "agent_sent": sent,
                "agent_copies_received": sum(b.stats.get("copies", 0) for b in self.byes.values()),
                "agent_malformed": agent_malformed,
                "world_dropped": dict(self.drop.counts),
                "world_unauthenticated": self.unauthenticated,
                "world_replayed_before_queue": self.replayed_before_queue,
                "agent_replayed_before_queue": sum(
                    b.stats.get("replayed_link", 0) for b in self.byes.values()
                ),
                "agent_mailbox_dropped": sum(
                    b.stats.get("mailbox_dropped", 0) for b in self.byes.values()
                ),
                "agent_unauthenticated": sum(
                    b.stats.get("unauthenticated", 0) for b in self.byes.values()
                ),
                "world_mailbox_dropped": self.box.dropped if self.box is not None else 0,
                "world_mailbox_high_water": self.box.high_water if self.box is not None else 0,
                "world_received": self.box.received if self.box is not None else 0,
            },
            "interferences": self.interferences,
            "invalid_commands": self.invalid_commands,
            "timeouts": self.timeouts,
            "crashes": self.crashes,
            "faults": self.fault_log,
            "warnings": self.warnings,
            "converged_at_s": self.converged_at,
            "H_t": [round(t, 4) for t in self.recorder.times],
            "localization_corrected": self.localization_corrected,
            "in_flight": self.channel.in_flight(),
            "byes": sorted(self.byes),
            "run_s": run_s,
            "loop_s": self.loop_s,
            "cpus": self.cpus,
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
        oc = run_outcome(
            self.env,
            self.cells,
            [self.last.get(i) for i in range(self.n)],
            converged=converged,
            interrupted=not finished,
            xy=self.xy,
            alive=self.alive,
            roadmap=self.method != "euclidean",
        )
        if oc.name == "max_iterations" and reason == "max_time":
            oc = dataclasses.replace(oc, name="max_time")
        s = self.recorder.finish(
            converged=converged,
            iterations_to_converge=itc,
            finished=finished,
            stop_reason=oc.name if reason == "at rest" else reason,
            outcome=oc,
            extra=extra,
        )
        s.interferences = self.interferences
        return s

    def _checkpoint(self, force: bool = False) -> None:
        """Every 2 s, ``summary.json`` as it stands (``finished: false``): if the world is
        killed, what is on disk is readable and says the run did not finish."""
        now = time.monotonic()
        if not force and now - self._last_ckpt < 2.0:
            return
        self._last_ckpt = now
        self.recorder.checkpoint(
            {
                "clock": self.clock,
                "agents": self.agents_mode,
                "run_id": self.run_id,
                "interferences": self.interferences,
                "crashes": self.crashes,
                "faults": self.fault_log,
            }
        )

    def _publish_state(self, H: float) -> None:
        key = keys.state(self.run_id)
        if not self.bus.heard(key):
            return  # no observer: the state stream is for observers only
        st = State(
            self.k,
            self.now,
            tuple(tuple(c) for c in self.cells),  # type: ignore[misc]
            tuple((float(x), float(y)) for x, y in self.xy),
            tuple(self.alive),
            float(H),
        )
        self.bus.publish(key, encode(st))

    def _H(self) -> float:
        live = self._in_arena()
        if not live:
            return 0.0
        return method_cost(self.env_m, [self.cells[i] for i in live], live, self.method)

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

    def _pending_faults(self) -> bool:
        return bool(self._events or self._joining or self._respawn)

    def _apply_moves(self, targets: dict[int, tuple[int, int]]) -> None:
        """Move robots one cell at once; block any move that would make two discs overlap."""
        old = {i: self.env.centre(self.cells[i]) for i in self._in_arena()}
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
        rest = RestTest(
            rs.convergence_window, rs.convergence_window + math.ceil(self.cfg.neighbour_timeout)
        )
        for k in range(1, rs.max_iterations + 1):
            self.k = k
            self.now = float(k)
            before_faults = len(self.fault_log)
            await self._wait_joining()
            live = self._live()
            if not self._in_arena() and not self._pending_faults():
                return False, None, "no robot left"
            for i in live:
                self._send(i, self._tick(i, k, float(k)))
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
                self.last[i] = (cmd.mode, cmd.by)
                step = self._resolve(self.cells[i], cmd.target, cmd.mode)
                if step is not None:
                    targets[i] = step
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
            self._checkpoint()
            moved = self.cells != before or len(self.fault_log) != before_faults
            if not moved and self._pending_faults():
                rest.reset()  # not at rest while faults are still to come
            elif rest.update(k, moved=moved, held=self._held()) is not None:
                return True, rest.last_move, "at rest"
        return False, None, "max_iterations"

    def _held(self) -> bool:
        """Whether a robot in the arena last decided to stay for another robot's sake."""
        return any(self.last.get(i, (None, None))[0] in HELD_MODES for i in self._in_arena())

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
        self._rt_motion = (at, goal, pending)  # reset by _admit for a robot (re)joining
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
            n_faults = len(self.fault_log)
            self._apply_events(self.now)
            for i in self._live():
                cmd = self.cmds.pop(i, None)
                if cmd is None:
                    continue
                self.last[i] = (cmd.mode, cmd.by)
                ref = goal[i]
                tgt = self._resolve(ref, cmd.target, cmd.mode)
                if tgt is None:
                    self.invalid_commands += 1
                    continue
                if goal[i] == at[i]:
                    goal[i] = tgt
                elif tgt == at[i]:
                    at[i], goal[i] = goal[i], at[i]  # turn back along the same edge
                else:
                    pending[i] = tgt
            moved_any = len(self.fault_log) != n_faults
            live = self._live()
            arena = self._in_arena()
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
            sure = self._clear_of_all(arena, movers, prop)
            for i in movers:
                q, step, dist = prop[i]
                if not sure[i] and self._clashes(i, q, arena):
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
            for i in arena:
                self.cells[i] = goal[i] if goal[i] != at[i] else at[i]
            for j in self._live():
                self._deliver(j, tick, self.now, always=False)
                self._send(j, self._tick(j, tick, self.now))
            if moved_any or any(goal[i] != at[i] for i in self._live()):
                last_activity = self.now
            if self._pending_faults():
                last_activity = self.now  # not at rest while faults are still to come
            if tick % sample_every == 0:
                cells_now = [self.env.cell_of(p) for p in self.xy]
                arena = self._in_arena()
                H = method_cost(self.env_m, [cells_now[i] for i in arena], arena, self.method)
                self.recorder.sample(tick, self.xy, H, t=self.now, alive=self.alive)
                self._publish_state(H)
                self._checkpoint()
            if not self._in_arena() and not self._pending_faults():
                return False, None, "no robot left"
            quiet = self.now - last_activity
            held = self._held()
            if quiet >= rt.settle_time and (
                not held or quiet >= rt.settle_time + self.cfg.neighbour_timeout
            ):
                # at rest; with a robot held back, only once its neighbours' poses expired
                self.converged_at = last_activity
                return True, None, "at rest"
            if self.now >= rt.max_time:
                return False, None, "max_time"
