"""What a robot agent asks the world, on the map's key (:func:`agents.keys.env`), and what it
keeps of the answers on its host.

- **The bootstrap** (``<id>/<nonce>``): the environment and the run's parameters; with a key,
  sealed over the nonce after where the robot's two link counters stand, so an old answer
  cannot be replayed to a restarted agent. Every reply is read (a stranger's queryable may
  answer too), up to the first whose tag is right.
- **Whether the world is there** (``<id>/<nonce>/alive``), when its liveliness token went
  (which a stranger can fake): only the world can seal the answer.
- **An epoch** of a world that changes (``<id>/<nonce>/epoch/<e>``, :mod:`dsd.timeline`): the
  world stamps every tick with the epoch in force; a robot that does not have it asks, and
  takes only an answer sealed with its key over that nonce and epoch, so a stranger can
  neither make it decide in a world of the stranger's making nor replay an old epoch to it.
  The answer is what differs from the bootstrap's environment
  (:func:`agents.config.encode_change`). Until it has the epoch, a robot decides in the one
  it has, and says so in its stats (``epoch_missed``).

On one host, :class:`BootCache` decodes one bootstrap for all its agents, and
:func:`warm_up` takes the decision path once per process before the clock starts.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import secrets
import threading
import time
import weakref
from collections.abc import Callable

import numpy as np

from dsd.decision import DecisionRule, RobotView, decide
from dsd.environment import Environment
from dsd.errors import DsdError
from dsd.warmup import take_every_path

from . import keys
from .auth import ALIVE, unseal
from .bus import Bus
from .config import RunConfig, decode_bootstrap, decode_change
from .messages import MessageError

__all__ = [
    "ALIVE_TIMEOUT",
    "AgentError",
    "BootCache",
    "Booted",
    "ask_world",
    "bootstrap",
    "fetch_epoch",
    "warm_up",
    "world_answers",
]

log = logging.getLogger("dsd.agent")

# how long an agent waits for the world's answer that it is there
ALIVE_TIMEOUT = 3.0


class AgentError(DsdError):
    """The agent could not join its run."""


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


Booted = tuple[Environment, RunConfig, tuple[int, int] | None]


def ask_world(
    bus: Bus,
    run: str,
    robot: int,
    key: bytes | None,
    what: str = "",
    *,
    timeout: float,
    good: Callable[[bytes], bool] = lambda body: True,
) -> list[bytes | None]:
    """(Blocking.) The answers to robot ``robot``'s query ``<id>/<nonce>[/<what>]`` on the
    map's key, over a fresh nonce: each reply's body if its tag is right over that nonce
    (and ``what``), else None. Every reply is read (a stranger's queryable may answer too:
    issue 34), up to the first right one whose body is ``good``; each is unsealed once (the
    bootstrap's is the whole map: megabytes to hash)."""
    where = keys.env(run)
    nonce = secrets.token_hex(8)
    tail = f"/{what}" if what else ""
    topic = f"{where}/{nonce}{tail}"
    opened: dict[int, bytes | None] = {}

    def body(data: bytes) -> bytes | None:
        if id(data) not in opened:
            opened[id(data)] = unseal(key, topic, data)
        return opened[id(data)]

    def right(data: bytes) -> bool:
        b = body(data)
        return b is not None and good(b)

    replies = bus.query(
        where, timeout=timeout, payload=f"{robot}/{nonce}{tail}".encode(), accept=right
    )
    return [body(data) for data in replies]


async def bootstrap(
    bus: Bus,
    run: str,
    robot: int,
    key: bytes | None,
    *,
    timeout: float,
    boots: BootCache | None = None,
) -> Booted:
    """The run's environment and parameters, asked of the world until it answers (every
    0.2 s, at most ``timeout`` s), and with a key where the link counters stand (the
    down counter taken, the next up counter).

    Raises
    ------
    AgentError
        If no world answered with the right tag within ``timeout``.
    """
    deadline = time.monotonic() + timeout
    while True:
        # a fresh nonce per query: the answer is sealed over it, so it cannot be an old one
        bodies = await asyncio.to_thread(ask_world, bus, run, robot, key, timeout=2.0)
        for body in bodies:
            if body is None:
                log.warning("robot %d: bootstrap reply with a wrong tag, ignored", robot)
                continue
            counters = None
            if key is not None:
                if len(body) < 16:
                    log.warning("robot %d: bootstrap reply too short, ignored", robot)
                    continue
                counters = (int.from_bytes(body[:8], "big"), int.from_bytes(body[8:16], "big"))
                body = body[16:]
            try:
                env, cfg = decode_bootstrap(body) if boots is None else boots.decode(body)
                return env, cfg, counters
            except MessageError as err:
                hint = (
                    " (the world may require a key: --key-file or DSD_AGENT_KEY)"
                    if key is None
                    else ""
                )
                log.warning("robot %d: bad bootstrap reply: %s%s", robot, err, hint)
        if time.monotonic() > deadline:
            raise AgentError(
                f"robot {robot}: no world answered on {keys.env(run)} within {timeout:g} s"
            )
        await asyncio.sleep(0.2)  # retry: the world may not be up yet (not a sync)


def world_answers(bus: Bus, run: str, robot: int, key: bytes | None) -> bool:
    """(Blocking.) Whether the world answers an ``alive`` query with its tag, over a fresh
    nonce: the proof that it is there, which its liveliness token is not."""
    bodies = ask_world(
        bus, run, robot, key, "alive", timeout=ALIVE_TIMEOUT, good=lambda b: b == ALIVE
    )
    return ALIVE in bodies


def fetch_epoch(
    bus: Bus,
    run: str,
    robot: int,
    key: bytes | None,
    env: Environment,
    epoch: int,
    *,
    timeout: float = 2.0,
) -> Environment | None:
    """(Blocking.) ``env`` (the bootstrap's environment) as the world's epoch ``epoch``
    makes it, asked of the world; None if no genuine answer came within ``timeout`` s."""
    for body in ask_world(bus, run, robot, key, f"epoch/{int(epoch)}", timeout=timeout):
        if body is None:
            log.warning("robot %d: an answer for epoch %d with a wrong tag, ignored", robot, epoch)
            continue
        try:
            return decode_change(body, env, epoch)
        except MessageError as err:
            log.warning("robot %d: a bad answer for epoch %d: %s", robot, epoch, err)
    return None
