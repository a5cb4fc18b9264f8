"""A robot agent: one independent decision maker that knows only what it has received.

Lifecycle: ``bootstrap`` (query the world for the environment and run parameters — it reads
no file), ``ready`` (subscribed to its own down key, liveliness token declared, ``hello``
sent), ``run`` (react to ticks and deliveries, decide), ``stop`` (on the world's ``stop``:
answer ``bye`` with its counters).

The agent is its seams put together: its :class:`~agents.mind.Mind` (what it knows and
decides, with no I/O), its :class:`~agents.link.Link` (the authenticated link and the
heartbeat), what it asks the world (:mod:`agents.boot`: the bootstrap, whether the world is
there, an epoch of a world that changes), and here the loops that drive the mind from the
link, one per way a clock makes an agent decide (:attr:`dsd.clocks.ClockSpec.decides_on`).
"""

from __future__ import annotations

import asyncio
import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from dsd.clocks import CLOCK_SPECS

from . import keys
from .boot import AgentError, BootCache, bootstrap, fetch_epoch, warm_up, world_answers
from .bus import Bus
from .link import HEART, Link
from .mailbox import Mailbox
from .messages import (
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
)
from .mind import Mind

__all__ = ["AgentError", "BootCache", "RobotAgent", "warm_up"]

log = logging.getLogger("dsd.agent")

# put in the mailbox (never sent): the world's token went (a hint), and the world then did not
# answer its authenticated ``alive`` query (proof)
_WORLD_TOKEN_GONE = b"\x00world-token-gone"
_WORLD_GONE = b"\x00world-gone"
# how often an agent asks the world whether it is there, after its token went, before it
# takes the world for gone (a world whose queryable is gone answers nothing at once)
ALIVE_TRIES = 3

_DECIDER: ThreadPoolExecutor | None = None
_DECIDER_LOCK = threading.Lock()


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
        self.link = Link(bus, self.run_id, self.robot, key, self.stats)
        #: what it knows and decides (set by the bootstrap)
        self.mind: Mind | None = None
        self._decided_k = -1  # lockstep: the tick last decided (a widened one decides once)
        self._pending: Pose | None = None  # virtual: the pose of a decision being widened
        self.ready = asyncio.Event()
        self.stop_reason: str | None = None
        self._asking: asyncio.Task[None] | None = None  # is the world there? (its token went)

    def _mind(self) -> Mind:
        assert self.mind is not None, "bootstrap first"
        return self.mind

    # -- plumbing -------------------------------------------------------------------------
    def _up(self, msg: Any) -> None:
        self.link.up(msg)

    def _command(self, cmd: Command, pose: Pose | None = None) -> None:
        """Send a decision (loop thread: the fix filter is not shared with the decider),
        with the pose sent just before it in the same message if ``pose`` is given."""
        m = self._mind()
        if m.belief is not None:
            m.belief.command(cmd)
        self._up(cmd if pose is None else Decided.of(pose, cmd))

    async def bootstrap(self) -> None:
        env, cfg, counters = await bootstrap(
            self.bus,
            self.run_id,
            self.robot,
            self.key,
            timeout=self.bootstrap_timeout,
            boots=self.boots,
        )
        if counters is not None:
            self.link.counters(*counters)
        if not 0 <= self.robot < cfg.n_robots:
            raise AgentError(
                f"robot {self.robot} is not in run {self.run_id} ({cfg.n_robots} robots)"
            )
        if cfg.clock not in CLOCK_SPECS:  # it ran the realtime loop for a name it did not know
            raise AgentError(
                f"robot {self.robot}: the world runs the clock {cfg.clock!r}, which this "
                f"agent does not know ({', '.join(CLOCK_SPECS)}): is dsd on this host older?"
            )
        self.mind = Mind(self.robot, env, cfg, self.stats)

    async def run(self) -> dict[str, int]:
        await self.bootstrap()
        m = self._mind()
        cfg, spec = m.cfg, m.spec
        loops = {"deliver": self._lockstep, "decide": self._virtual, "timer": self._realtime}
        clock_loop = loops[spec.decides_on]
        box: Mailbox[bytes] = Mailbox(asyncio.get_running_loop(), maxlen=4096)
        self.box = box
        sub = self.bus.subscribe(self.link.down_key, self.link.on_down(box), inline=self.inline)
        # An agent must not outlive its world (SIGKILLed, say): when the world's liveliness
        # token goes, the agent ends.
        world_tok = self.bus.watch_tokens(
            keys.world_alive(self.run_id), lambda k: None, lambda k: box.put(_WORLD_TOKEN_GONE)
        )
        n = cfg.n_robots
        await asyncio.to_thread(warm_up, m.env, m.rule, (n, n + 1))
        tok = self.bus.token(keys.alive(self.run_id, self.robot))
        try:
            self._up(Hello(self.robot))
            HEART.add(self.link)
            self.ready.set()
            await clock_loop(box)
            self.stats["plan_reused"] = m.plans.hits
            self._up(Bye(self.robot, {**self.stats, "mailbox_dropped": box.dropped}))
        finally:
            if self._asking is not None:
                self._asking.cancel()
            HEART.remove(self.link)
            world_tok.undeclare()
            sub.undeclare()
            tok.undeclare()
        return self.stats

    def world_answers(self) -> bool:
        """(Any thread.) Whether the world answers an ``alive`` query with its tag."""
        return world_answers(self.bus, self.run_id, self.robot, self.key)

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

    def _decide(self, *, widen: bool = False) -> Command | Widen:
        """The mind's decision (:meth:`agents.mind.Mind.decide`)."""
        return self._mind().decide(widen=widen)

    async def _enter(self, epoch: int | None) -> None:
        """Before deciding: take the world's epoch ``epoch`` (from a tick), asking the world
        for it if it is not the one this robot has (:mod:`agents.boot`)."""
        m = self._mind()
        if epoch is None or epoch == m.epoch:
            return
        env = await asyncio.to_thread(
            fetch_epoch, self.bus, self.run_id, self.robot, self.key, m.base, epoch
        )
        if env is None:
            self.stats["epoch_missed"] = self.stats.get("epoch_missed", 0) + 1
            log.warning("robot %d: no answer for the world's epoch %d", self.robot, epoch)
            return
        m.enter(env, epoch)

    # -- clocks ---------------------------------------------------------------------------
    async def _lockstep(self, box: Mailbox[bytes]) -> None:
        """Decide on the world's ``deliver`` of each iteration, after sending the pose of its
        tick (a stepped clock that waits: :mod:`dsd.clocks`)."""
        m = self._mind()
        while True:
            for data in await box.get_all():
                msg = self._take(data)
                if isinstance(msg, Tick):
                    if not m.on_tick(msg):
                        continue
                    self._up(m.pose())
                    await self._enter(msg.epoch)
                elif isinstance(msg, Deliver):
                    m.neighbours.learn(msg)
                    if msg.k == m.k and m.cell is not None and self._decided_k != m.k:
                        m.neighbours.expire(m.k, m.now)
                        out = self._decide(widen=True)
                        if isinstance(out, Widen):
                            self._up(out)  # the world's answer is a deliver of this tick
                        else:
                            self._decided_k = m.k
                            self._command(out)
                elif isinstance(msg, Stop):
                    self.stop_reason = msg.reason
                    return

    async def _virtual(self, box: Mailbox[bytes]) -> None:
        """Decide when the world asks (``decide``), from what has arrived before the request:
        the world's messages to a robot arrive in the order they were sent."""
        m = self._mind()
        while True:
            for data in await box.get_all():
                msg = self._take(data)
                if isinstance(msg, Tick):
                    m.on_tick(msg)
                elif isinstance(msg, Deliver):
                    m.neighbours.learn(msg)
                    if self._pending is not None and msg.k == m.k:
                        self._virtual_decide()  # a widened scope
                elif isinstance(msg, Decide):
                    m.on_tick(msg.tick)
                    m.neighbours.learn(msg.deliver())
                    await self._enter(msg.epoch)
                    if m.cell is None or m.xy is None:
                        continue  # an old tick: nothing to decide from
                    self._pending = m.pose()
                    m.neighbours.expire(m.k, m.now)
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
        """Decide on the agent's own jittered timer (the wall clock: :mod:`dsd.clocks`), from
        whatever has arrived."""
        m = self._mind()
        cfg = m.cfg
        loop = asyncio.get_running_loop()
        rng = np.random.default_rng([cfg.seed, self.robot, 0xA6E7])
        period = 1.0 / cfg.agent_hz
        nxt = loop.time() + period * float(rng.uniform(0, 1))
        while True:
            # Always read what has arrived, even when running late (a decision took longer
            # than a period): deciding from an undrained mailbox would use stale poses.
            while True:
                left = nxt - loop.time()
                for data in await box.get_all(max(left, 0.0)):
                    msg = self._take(data)
                    if isinstance(msg, Tick):
                        if m.on_tick(msg):
                            await self._enter(msg.epoch)
                    elif isinstance(msg, Deliver):
                        m.neighbours.learn(msg)
                    elif isinstance(msg, Stop):
                        self.stop_reason = msg.reason
                        return
                if left <= 0:
                    break
            # A late agent does not try to catch up with decisions it missed.
            nxt = max(nxt, loop.time())
            nxt += period * (1.0 + cfg.agent_jitter * float(rng.uniform(-1, 1)))
            if m.cell is None or m.xy is None:
                continue
            self._up(m.pose())
            m.neighbours.expire(m.k, m.now)
            cmd = await loop.run_in_executor(_decider(), self._decide)
            assert isinstance(cmd, Command)  # (realtime does not widen)
            self._command(cmd)
