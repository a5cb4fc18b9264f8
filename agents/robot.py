"""A robot agent: one independent decision maker that knows only what it has received.

Lifecycle: ``bootstrap`` (query the world for the environment and run parameters — it reads
no file), ``ready`` (subscribed to its own down key, liveliness token declared, ``hello``
sent), ``run`` (react to ticks and deliveries, decide with :func:`dsd.decide`), ``stop``
(on the world's ``stop``: answer ``bye`` with its counters).

It learns its own true position only from the world's ``tick`` (its localisation) and its
neighbours' positions only from ``deliver`` messages; a neighbour not heard from for
``neighbour_timeout`` (iterations or seconds) is forgotten.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
import secrets
import threading
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from dsd.clocks import CLOCK_SPECS, clock_spec
from dsd.decision import Deadband, DecisionRule, PlanCache, RobotView, decide
from dsd.environment import Environment
from dsd.errors import DsdError
from dsd.warmup import take_every_path

from . import keys
from .auth import ALIVE, LinkGuard, seal_counted, unseal, unseal_counted
from .belief import Fix, Track
from .bus import Bus
from .changes import fetch_epoch
from .config import RunConfig, decode_bootstrap
from .mailbox import Mailbox
from .messages import (
    Beat,
    Bye,
    Command,
    Decide,
    Decided,
    Deliver,
    Hello,
    MessageError,
    Pose,
    Stop,
    Tick,
    Widen,
    decode,
    encode,
)
from .neighbours import Neighbours
from .scope import read_from

__all__ = ["AgentError", "BootCache", "RobotAgent"]

log = logging.getLogger("dsd.agent")


class AgentError(DsdError):
    """The agent could not join its run."""


# an agent that has sent nothing for BEAT_PERIOD sends a heartbeat (agents.world.BEAT_LEASE:
# 0.8 s, so a robot may miss seven in a row before it is taken for dead)
BEAT_PERIOD = 0.1
# put in the mailbox (never sent): the world's token went (a hint), and the world then did not
# answer its authenticated ``alive`` query (proof)
_WORLD_TOKEN_GONE = b"\x00world-token-gone"
_WORLD_GONE = b"\x00world-gone"
# how often an agent asks the world whether it is there, after its token went, before it
# takes the world for gone (a world whose queryable is gone answers nothing at once)
ALIVE_TRIES = 3
ALIVE_TIMEOUT = 3.0
# scoped delivery: wider scopes a robot asks for before it takes a decision from the one it has
MAX_WIDENS = 4


_DECIDER: ThreadPoolExecutor | None = None
_DECIDER_LOCK = threading.Lock()


class _Heart:
    """One thread per process sends the heartbeat of every agent in it that has sent
    nothing for BEAT_PERIOD. A thread, not a task: an agent's event loop may be busy for a
    while (its first decision builds its plans; a lockstep decision runs on the loop), and
    that must not look like death. It dies with the process, which is what it testifies."""

    def __init__(self) -> None:
        self._agents: set[RobotAgent] = set()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def add(self, agent: RobotAgent) -> None:
        with self._lock:
            self._agents.add(agent)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="dsd-heart", daemon=True)
                self._thread.start()

    def remove(self, agent: RobotAgent) -> None:
        with self._lock:
            self._agents.discard(agent)
        with agent._up_lock:  # a beat under way ends before the agent closes its session
            agent._beating = False

    def _run(self) -> None:
        while True:
            time.sleep(BEAT_PERIOD / 2)  # a period, not a synchronisation
            with self._lock:
                agents = list(self._agents)
            for a in agents:
                try:
                    a.beat_if_idle()
                except Exception:  # one agent's closing session must not stop the others'
                    log.debug("robot %d: heartbeat not sent", a.robot, exc_info=True)


_HEART = _Heart()


def _decider() -> ThreadPoolExecutor:
    """One thread per process runs every agent's decisions, off the event loop.

    The search kernels release the GIL, so a decision overlaps the loop's messaging (and
    the world's clock when agents are tasks of the world's process); one thread, not a
    pool, keeps decisions from contending with the loop for the GIL.
    """
    global _DECIDER
    with _DECIDER_LOCK:
        if _DECIDER is None:
            _DECIDER = ThreadPoolExecutor(1, thread_name_prefix="dsd-decide")
        return _DECIDER


_WARM: weakref.WeakSet[Environment] = weakref.WeakSet()  # maps this process decided on
_WARM_LOCK = threading.Lock()


def warm_up(env: Environment, rule: DecisionRule, ids: tuple[int, int]) -> None:
    """Take every compiled path of a decision once (:func:`dsd.warmup.take_every_path`,
    once per process and kind of rule), then the decision path on ``env`` (once per
    process), from a cell off the VGVD and from one on it with a neighbour, and throw the
    decisions away.

    A process's first decisions load the compiled kernels from numba's cache (or compile
    them) and build the map's own caches: about a second of CPU, mostly holding the GIL,
    and up to tens of seconds where the cache lacks a kernel. Taken before the agent says
    hello, that falls before the world's clock starts. Taken in the first realtime period,
    it starved the heartbeat threads: 20 agent processes on 2 CPUs were all taken for dead
    within 5 s; taken in the first lockstep iteration (a kernel only a crowd of more than
    32 calls), it outlasted the world's step timeout. The caches it fills are exact (what
    is computed is the same with or without them), so a run does not change; ``ids`` are
    two ids no robot of the run has."""
    take_every_path(rule)
    with _WARM_LOCK:
        if env in _WARM:
            return
        _WARM.add(env)
    on = np.argwhere(env.vgvd)
    off = np.argwhere(env.free & ~env.vgvd)
    if len(on) < 2:
        return
    nb = RobotView(ids[1], (int(on[len(on) // 2][0]), int(on[len(on) // 2][1])))
    starts = [(int(on[0][0]), int(on[0][1]))]
    if len(off):
        starts.append((int(off[0][0]), int(off[0][1])))
    for cell in starts:
        if cell != nb.cell:
            decide(env, RobotView(ids[0], cell), [nb], rule)


class BootCache:
    """The bootstrap answers the agents of one host have decoded, by content: agents of
    one run get the same environment (the answer differs only in each robot's link
    counters, which come before it), and one decoded copy serves them all, read-only. It
    saves each further agent the decoding and the memory of a map (and its decision
    scratch, which is per map and thread)."""

    def __init__(self) -> None:
        self._seen: dict[bytes, tuple[Environment, RunConfig]] = {}
        self._lock = threading.Lock()

    def decode(self, body: bytes) -> tuple[Environment, RunConfig]:
        digest = hashlib.blake2b(body, digest_size=16).digest()
        with self._lock:
            hit = self._seen.get(digest)
        if hit is None:
            hit = decode_bootstrap(body)  # MessageError: nothing kept
            with self._lock:
                hit = self._seen.setdefault(digest, hit)
        return hit


class RobotAgent:
    """Robot ``robot`` of run ``run`` on ``bus``. ``await run()`` returns its counters."""

    def __init__(
        self,
        bus: Bus,
        *,
        run: str,
        robot: int,
        bootstrap_timeout: float = 60.0,
        key: bytes | None = None,
        boots: BootCache | None = None,
        inline: bool = False,
    ) -> None:
        self.bus = bus
        #: whether what this agent hears is published in this process on its session (the
        #: world's, shared by agents as tasks): then it is taken on the publisher's thread
        self.inline = inline
        self.boots = boots  # shared by the agents of one host: one environment for all
        self.key = key  # this robot's key (agents.auth); None: no authentication
        self.run_id = keys.check_run_id(run)
        self.robot = int(robot)
        self.bootstrap_timeout = bootstrap_timeout
        self.env: Environment | None = None
        self.epoch = 0  # the world's epoch self.env is of (dsd.timeline)
        self.cfg: RunConfig | None = None
        self.neighbours: Neighbours | None = None  # what it knows of the others (bootstrap)
        self.stats = {
            "sent": 0,
            "received": 0,
            "malformed": 0,
            "decisions": 0,
            "moves": 0,
            "expired": 0,
            "stale": 0,
            "duplicate": 0,
            "copies": 0,  # pose copies received in deliveries
            "unauthenticated": 0,  # down messages dropped for a missing or wrong tag
            "replayed": 0,  # ticks older than the newest one
            "replayed_link": 0,  # down messages dropped before queueing: counter not newer
            "world_token_hints": 0,  # the world's token went, but the world answered
        }
        self._decided_k = -1  # lockstep: the tick last decided (a widened one decides once)
        self._pending: Pose | None = None  # virtual: the pose of a decision being widened
        self._widens = 0  # widen requests for the decision under way
        self.k = 0
        self.now = 0.0
        self.cell: tuple[int, int] | None = None
        self.xy: tuple[float, float] | None = None
        self.seq = 0
        self.ready = asyncio.Event()
        self.stop_reason: str | None = None
        self.plans = PlanCache()
        self.rule: DecisionRule | None = None
        # link counters (agents.auth), set from the bootstrap answer
        self._down_guard = LinkGuard()
        self._up_ctr = -1
        self._last_up = 0.0  # when this agent last sent anything (for its heartbeat)
        self._up_lock = threading.Lock()
        self._beating = True  # until the heartbeat thread lets go of this agent
        # under localisation noise: Fix (lockstep) or Track (realtime), set at bootstrap
        self.belief: Fix | Track | None = None
        self._asking: asyncio.Task[None] | None = None  # is the world there? (its token went)

    # -- plumbing -------------------------------------------------------------------------
    def _up(
        self, msg: Hello | Beat | Pose | Command | Decided | Widen | Bye, *, beat: bool = False
    ) -> None:
        key = keys.up(self.run_id, self.robot)
        body = encode(msg)
        # the heartbeat thread sends too: a counter is taken and published under one lock, so
        # counters leave in the order they were taken
        with self._up_lock:
            if beat and (not self._beating or time.monotonic() - self._last_up < BEAT_PERIOD):
                return  # a heartbeat only while beating, and only after a silence
            self._last_up = time.monotonic()
            if self.key is None:
                self.bus.publish(key, body)
            else:
                self._up_ctr += 1
                self.bus.publish(key, seal_counted(self.key, key, self._up_ctr, body))
        self.stats["sent"] += 1 if isinstance(msg, Pose | Decided) else 0  # poses sent

    def beat_if_idle(self) -> None:
        """(Heartbeat thread.) An authenticated heartbeat if nothing was sent for
        BEAT_PERIOD: the world's evidence that this agent lives, which (unlike its liveliness
        token) nobody else can produce. Every message counts as one."""
        self._up(Beat(self.robot), beat=True)

    def _command(self, cmd: Command, pose: Pose | None = None) -> None:
        """Send a decision (loop thread: the fix filter is not shared with the decider),
        with the pose sent just before it in the same message if ``pose`` is given."""
        if self.belief is not None:
            self.belief.command(cmd)
        self._up(cmd if pose is None else Decided.of(pose, cmd))

    async def bootstrap(self) -> None:
        deadline = time.monotonic() + self.bootstrap_timeout
        key = keys.env(self.run_id)
        while True:
            # a fresh nonce per query: the answer is sealed over it, so it cannot be an old one
            nonce = secrets.token_hex(8)
            topic = f"{key}/{nonce}"
            # every reply is read (a stranger's queryable may answer too: issue 34), up to
            # the first whose tag is right; each is unsealed once, there (the genuine one is
            # the whole map: megabytes to hash)
            opened: dict[int, bytes | None] = {}

            def tagged(data: bytes, topic: str = topic, opened: dict = opened) -> bool:
                if id(data) not in opened:
                    opened[id(data)] = unseal(self.key, topic, data)
                return opened[id(data)] is not None

            replies = await asyncio.to_thread(
                self.bus.query,
                key,
                timeout=2.0,
                payload=f"{self.robot}/{nonce}".encode(),
                accept=tagged,
            )
            for data in replies:
                body = opened[id(data)] if id(data) in opened else unseal(self.key, topic, data)
                if body is None:
                    log.warning("robot %d: bootstrap reply with a wrong tag, ignored", self.robot)
                    continue
                if self.key is not None:
                    if len(body) < 16:
                        log.warning("robot %d: bootstrap reply too short, ignored", self.robot)
                        continue
                    # where the link counters stand (agents.auth): take only newer downs,
                    # and count ups on from where the world is
                    self._down_guard = LinkGuard(int.from_bytes(body[:8], "big"))
                    self._up_ctr = int.from_bytes(body[8:16], "big") - 1
                    body = body[16:]
                try:
                    self.env, self.cfg = (
                        decode_bootstrap(body) if self.boots is None else self.boots.decode(body)
                    )
                    self.neighbours = Neighbours(self.robot, self.env, self.cfg, self.stats)
                    sigma = self.cfg.localization_sigma
                    if sigma > 0:
                        self.belief = (
                            Fix(self.env)
                            if clock_spec(self.cfg.clock).stepped
                            else Track(self.env, sigma, self.cfg.speed)
                        )
                    return
                except MessageError as err:
                    hint = (
                        " (the world may require a key: --key-file or DSD_AGENT_KEY)"
                        if self.key is None
                        else ""
                    )
                    log.warning("robot %d: bad bootstrap reply: %s%s", self.robot, err, hint)
            if time.monotonic() > deadline:
                raise AgentError(
                    f"robot {self.robot}: no world answered on {key} within "
                    f"{self.bootstrap_timeout:g} s"
                )
            await asyncio.sleep(0.2)  # retry: the world may not be up yet (not a sync)

    async def run(self) -> dict[str, int]:
        await self.bootstrap()
        assert self.cfg is not None
        if not 0 <= self.robot < self.cfg.n_robots:
            raise AgentError(
                f"robot {self.robot} is not in run {self.run_id} ({self.cfg.n_robots} robots)"
            )
        spec = CLOCK_SPECS.get(self.cfg.clock)
        if spec is None:  # it used to run the realtime loop for any name it did not know
            raise AgentError(
                f"robot {self.robot}: the world runs the clock {self.cfg.clock!r}, which this "
                f"agent does not know ({', '.join(CLOCK_SPECS)}): is dsd on this host older?"
            )
        loops = {"deliver": self._lockstep, "decide": self._virtual, "timer": self._realtime}
        clock_loop = loops[spec.decides_on]
        loop = asyncio.get_running_loop()
        box: Mailbox[bytes] = Mailbox(loop, maxlen=4096)
        self.box = box
        down = keys.down(self.run_id, self.robot)

        guard = self._down_guard

        def on_down(k: str, payload: bytes) -> None:  # transport thread: check before queueing
            if self.key is None:
                body: bytes | None = payload
            else:
                opened = unseal_counted(self.key, down, payload)
                body = None if opened is None else opened[1]
                if opened is not None and not guard.take(opened[0]):
                    self.stats["replayed_link"] += 1  # a replay: never queued
                    return
            if body is None:
                self.stats["unauthenticated"] += 1
                if self.stats["unauthenticated"] in (1, 10, 100, 1000, 10_000, 100_000):
                    log.warning(
                        "robot %d: dropped %d messages on %s with a missing or wrong tag",
                        self.robot,
                        self.stats["unauthenticated"],
                        down,
                    )
                return
            box.put(body, len(body))

        sub = self.bus.subscribe(down, on_down, inline=self.inline)
        # An agent must not outlive its world (SIGKILLed, say): when the world's liveliness
        # token goes, the agent ends.
        world_tok = self.bus.watch_tokens(
            keys.world_alive(self.run_id), lambda k: None, lambda k: box.put(_WORLD_TOKEN_GONE)
        )
        assert self.env is not None
        self.rule = self._rule()  # once: the run's parameters do not change
        n = self.cfg.n_robots
        await asyncio.to_thread(warm_up, self.env, self.rule, (n, n + 1))
        tok = self.bus.token(keys.alive(self.run_id, self.robot))
        try:
            self._up(Hello(self.robot))
            _HEART.add(self)
            self.ready.set()
            await clock_loop(box)
            self.stats["plan_reused"] = self.plans.hits
            self._up(Bye(self.robot, {**self.stats, "mailbox_dropped": box.dropped}))
        finally:
            if self._asking is not None:
                self._asking.cancel()
            _HEART.remove(self)
            world_tok.undeclare()
            sub.undeclare()
            tok.undeclare()
        return self.stats

    def _rule(self) -> DecisionRule:
        assert self.cfg is not None
        deadband: Deadband = "repartition"
        if self.cfg.deadband in ("descent", "none"):
            deadband = "none" if self.cfg.deadband == "none" else "descent"
        method = self.cfg.method
        return DecisionRule(
            radius=self.cfg.radius,
            margin=self.cfg.margin,
            deadband=deadband,
            method=method,
            gradient="eq12" if self.cfg.gradient == "eq12" else "line17",
        )

    def world_answers(self) -> bool:
        """(Any thread.) Whether the world answers an ``alive`` query with its tag, over a
        fresh nonce: the proof that it is there, which its liveliness token is not."""
        key = keys.env(self.run_id)
        nonce = secrets.token_hex(8)
        topic = f"{key}/{nonce}/alive"

        def genuine(data: bytes) -> bool:
            return unseal(self.key, topic, data) == ALIVE

        replies = self.bus.query(
            key,
            timeout=ALIVE_TIMEOUT,
            payload=f"{self.robot}/{nonce}/alive".encode(),
            accept=genuine,
        )
        return any(map(genuine, replies))

    async def _ask_world(self, box: Mailbox[bytes]) -> None:
        """The world's token went: take the world for gone only if it does not answer."""
        for attempt in range(ALIVE_TRIES):
            if await asyncio.to_thread(self.world_answers):
                self.stats["world_token_hints"] += 1
                log.info("robot %d: the world's token went, but the world answers", self.robot)
                return
            if attempt + 1 < ALIVE_TRIES:
                await asyncio.sleep(0.2)  # between tries, not a synchronisation
        box.put(_WORLD_GONE)

    def _take(self, data: bytes) -> Any:
        if data is _WORLD_TOKEN_GONE:
            if self._asking is None or self._asking.done():
                self._asking = asyncio.get_running_loop().create_task(self._ask_world(self.box))
            return None
        if data is _WORLD_GONE:
            self.stop_reason = "the world is gone"
            log.warning("robot %d: the world's liveliness token is gone; stopping", self.robot)
            return Stop(self.stop_reason)
        self.stats["received"] += 1
        try:
            return decode(data)
        except MessageError as err:
            self.stats["malformed"] += 1
            if self.stats["malformed"] in (1, 10, 100, 1000):
                log.warning("robot %d: dropped malformed message: %s", self.robot, err)
            return None

    def _views(self) -> tuple[RobotView, list[RobotView]]:
        """This robot and its neighbours as the decision rule sees them. Under localisation
        noise every position, this robot's own and each neighbour's (what it believes), may
        be off by the noise: each gets ``sigma`` of uncertainty on top of its age, which also
        turns off the right-of-way rule that needs exact positions (:mod:`dsd.decision`).
        (``2 sigma`` each measured safe too, but kept half-a-cell noise from coming to rest
        in the simple room: slack of four sigma is wider than a robot there.)"""
        assert self.cell is not None and self.xy is not None and self.env is not None
        assert self.cfg is not None
        loc = self.cfg.localization_sigma
        me = RobotView(self.robot, self.cell, position=self.xy, uncertainty=loc)
        assert self.neighbours is not None
        return me, self.neighbours.views(self.k, self.now, extra=loc)

    def _nb(self) -> Neighbours:
        assert self.neighbours is not None
        return self.neighbours

    def _decide(self, *, widen: bool = False) -> Command | Widen:
        """This robot's decision from what it knows. With scoped delivery, a decision that
        read farther than the scope it knows every robot in is not taken where ``widen``
        (lockstep, virtual): the request for a wider scope is returned instead, and the
        robot decides again once it is answered (:mod:`agents.scope`)."""
        assert self.env is not None
        me, nbs = self._views()
        assert self.rule is not None
        scope = self._nb().scope
        d = decide(
            self.env, me, nbs, self.rule, self.plans, round=self._round(), partial=scope is not None
        )
        if scope is not None:
            radius, centre = scope
            assert self.xy is not None
            far = read_from(d.reach, self.xy, centre, self.env.cell_size)
            if not far < radius:
                if widen and self._widens < MAX_WIDENS:
                    self._widens += 1
                    self.stats["widened"] = self.stats.get("widened", 0) + 1
                    ask = far * (1 + 1e-6) + self.env.cell_size
                    return Widen(self.robot, self.k, ask if math.isfinite(ask) else 1e12)
                self.stats["scope_short"] = self.stats.get("scope_short", 0) + 1
        self._widens = 0
        self.stats["decisions"] += 1
        self.stats["moves"] += int(d.moves)
        self.seq += 1
        reach = d.reach if math.isfinite(d.reach) else None
        return Command(self.robot, self.seq, self.k, d.target, d.mode, d.blocked_by, reach)

    def _round(self) -> int:
        """The round that decides the right of way (:func:`dsd.decision.has_way`): the
        iteration under lockstep; under the realtime clock, the time one step takes at the
        speed limit, counted from the start (every robot counts it alike from world time)."""
        assert self.cfg is not None and self.env is not None
        spec = clock_spec(self.cfg.clock)
        return (
            self.k if spec.stepped else spec.round_of(self.now, self.cfg.speed, self.env.cell_size)
        )

    def _on_tick(self, msg: Tick) -> bool:
        """Take the world's pose for us; False for an old tick (a replay), which is ignored."""
        if msg.k < self.k:
            self.stats["replayed"] += 1  # our position has moved on since
            return False
        # Sequence numbers grow with the world's clock, so a restarted agent's poses are
        # newer than anything its earlier incarnation sent (at most 2**16 per world tick).
        self.seq = max(self.seq, msg.k << 16)
        self.k = msg.k
        self.now = msg.time
        self.cell, self.xy = (
            (msg.cell, msg.xy)
            if self.belief is None
            else self.belief.update(msg.cell, msg.xy, msg.time)
        )
        return True

    async def _enter(self, epoch: int | None) -> None:
        """Before deciding: take the world's epoch ``epoch`` (from a tick), asking the world
        for it if it is not the one this robot has (:mod:`agents.changes`)."""
        if epoch is None or epoch == self.epoch or self.env is None:
            return
        env = await asyncio.to_thread(
            fetch_epoch, self.bus, self.run_id, self.robot, self.key, self.env, epoch
        )
        if env is None:
            self.stats["epoch_missed"] = self.stats.get("epoch_missed", 0) + 1
            log.warning("robot %d: no answer for the world's epoch %d", self.robot, epoch)
            return
        self.env, self.epoch = env, epoch
        self.plans = PlanCache()  # a plan is exact in the world it was made in
        self.stats["epochs"] = self.stats.get("epochs", 0) + 1

    # -- clocks ---------------------------------------------------------------------------
    async def _lockstep(self, box: Mailbox[bytes]) -> None:
        while True:
            for data in await box.get_all():
                msg = self._take(data)
                if isinstance(msg, Tick):
                    if not self._on_tick(msg):
                        continue
                    self.seq += 1
                    assert self.cell is not None and self.xy is not None
                    self._up(Pose(self.robot, self.seq, msg.k, msg.time, self.cell, self.xy))
                    await self._enter(msg.epoch)
                elif isinstance(msg, Deliver):
                    self._nb().learn(msg)
                    if msg.k == self.k and self.cell is not None and self._decided_k != self.k:
                        self._nb().expire(self.k, self.now)
                        out = self._decide(widen=True)
                        if isinstance(out, Widen):
                            self._up(out)  # the world's answer is a deliver of this tick
                        else:
                            self._decided_k = self.k
                            self._command(out)
                elif isinstance(msg, Stop):
                    self.stop_reason = msg.reason
                    return

    async def _virtual(self, box: Mailbox[bytes]) -> None:
        """Decide when the world asks (``decide``), from what has arrived before the request:
        the world's messages to a robot arrive in the order they were sent."""
        while True:
            for data in await box.get_all():
                msg = self._take(data)
                if isinstance(msg, Tick):
                    self._on_tick(msg)
                elif isinstance(msg, Deliver):
                    self._nb().learn(msg)
                    if self._pending is not None and msg.k == self.k:
                        self._virtual_decide()  # a widened scope
                elif isinstance(msg, Decide):
                    self._on_tick(msg.tick)
                    self._nb().learn(msg.deliver())
                    await self._enter(msg.epoch)
                    if self.cell is None or self.xy is None:
                        continue  # an old tick: nothing to decide from
                    self.seq += 1
                    self._pending = Pose(self.robot, self.seq, self.k, self.now, self.cell, self.xy)
                    self._nb().expire(self.k, self.now)
                    self._virtual_decide()
                elif isinstance(msg, Stop):
                    self.stop_reason = msg.reason
                    return

    def _virtual_decide(self) -> None:
        """Decide for the pending ``decide``: send the pose and command in one message
        (nothing comes between), or ask for a wider scope first."""
        out = self._decide(widen=True)
        if isinstance(out, Widen):
            self._up(out)
            return
        assert self._pending is not None
        pose, self._pending = self._pending, None
        self._command(out, pose)

    async def _realtime(self, box: Mailbox[bytes]) -> None:
        assert self.cfg is not None
        loop = asyncio.get_running_loop()
        rng = np.random.default_rng([self.cfg.seed, self.robot, 0xA6E7])
        period = 1.0 / self.cfg.agent_hz
        nxt = loop.time() + period * float(rng.uniform(0, 1))
        while True:
            # Always read what has arrived, even when running late (a decision took longer
            # than a period): deciding from an undrained mailbox would use stale poses.
            while True:
                left = nxt - loop.time()
                for data in await box.get_all(max(left, 0.0)):
                    msg = self._take(data)
                    if isinstance(msg, Tick):
                        if self._on_tick(msg):
                            await self._enter(msg.epoch)
                    elif isinstance(msg, Deliver):
                        self._nb().learn(msg)
                    elif isinstance(msg, Stop):
                        self.stop_reason = msg.reason
                        return
                if left <= 0:
                    break
            # A late agent does not try to catch up with decisions it missed.
            nxt = max(nxt, loop.time())
            nxt += period * (1.0 + self.cfg.agent_jitter * float(rng.uniform(-1, 1)))
            if self.cell is None or self.xy is None:
                continue
            self.seq += 1
            self._up(Pose(self.robot, self.seq, self.k, self.now, self.cell, self.xy))
            self._nb().expire(self.k, self.now)
            cmd = await loop.run_in_executor(_decider(), self._decide)
            assert isinstance(cmd, Command)  # (realtime does not widen)
            self._command(cmd)
