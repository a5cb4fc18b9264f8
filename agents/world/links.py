"""The world's authenticated links to its robots (:mod:`agents.auth`): the inbox side and
the outbox side.

- **Up** (robot -> world), on Zenoh's transport thread: the message's tag is checked with the
  robot's key and its link counter against the last one taken, *before* anything is queued,
  so no flood of forged or replayed messages can push real ones out of the mailbox.
- **Down** (world -> robot): every message is sealed with the robot's key and the next
  counter of its link.
- **Bootstrap**: a robot asks for the map with ``<id>/<nonce>`` and gets it sealed with its
  key over the nonce, after where its two link counters stand (so an old answer cannot be
  replayed to it); anyone else gets the public, untagged map.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from .. import keys
from ..auth import robot_key, seal, seal_counted, unseal_counted
from ..bus import Bus
from ..mailbox import Mailbox
from ..messages import Decide, Deliver, Stop, Tick, encode

__all__ = ["DropLog", "Links"]

log = logging.getLogger("dsd.world")


class DropLog:
    """Counts dropped messages by reason; logs each reason at most every ``every`` s."""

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


class Links:
    """The links of run ``run``'s ``n`` robots over ``bus``; ``secret`` None: no
    authentication (in-memory tests)."""

    def __init__(self, bus: Bus, run: str, n: int, secret: bytes | None) -> None:
        self.bus = bus
        self.run = run
        self.n = n
        self.keys = None if secret is None else [robot_key(secret, i) for i in range(n)]
        # the last counter sent down to each robot, and the last one taken from each robot
        # (read on the transport threads, written on the loop)
        self.down_ctr = [0] * n
        self.up_last = [-1] * n
        self.unauthenticated = 0  # up messages dropped for a missing or wrong tag
        self.replayed_before_queue = 0
        self.box: Mailbox[tuple[Any, ...]] | None = None
        # each robot's up key, read once (only the n real ones are kept, so that no flood
        # of made-up keys can grow it)
        self._rid: dict[str, int] = {}

    def on_up(self, key: str, payload: bytes) -> None:
        """Transport thread: check the tag before anything is queued (see agents.auth)."""
        assert self.box is not None
        ctr = -1
        if self.keys is not None:
            rid = self._rid.get(key)
            if rid is None:
                rid = keys.robot_of(key, run=self.run, kind="up")
                if rid is not None and 0 <= rid < self.n:
                    self._rid[key] = rid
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
            if ctr <= self.up_last[rid]:
                # a replay (or duplicate) of a message already taken: dropped before it is
                # queued, so no flood of them can push real messages out of the mailbox
                self.replayed_before_queue += 1
                return
        self.box.put(("up", key, payload, ctr))

    def on_query(self, key: str, payload: bytes | None, reply: Callable[[bytes], None]) -> None:
        assert self.box is not None
        self.box.put(("query", reply, payload))

    def answer(self, reply: Callable[[bytes], None], payload: bytes | None, boot: bytes) -> None:
        """Answer a map query (on the loop): sealed for a robot, public for anyone else."""
        rid, nonce = None, ""
        if payload:
            try:
                text = bytes(payload).decode("ascii")
            except UnicodeDecodeError:
                text = ""
            head, _, nonce = text.partition("/")
            rid = keys.parse_robot_id(head)
        if self.keys is not None and rid is not None and 0 <= rid < self.n and nonce:
            bases = self.down_ctr[rid].to_bytes(8, "big") + (self.up_last[rid] + 1).to_bytes(
                8, "big"
            )
            topic = f"{keys.env(self.run)}/{nonce[:64]}"
            reply(seal(self.keys[rid], topic, bases + boot))
        else:
            reply(boot)

    def take(self, rid: int, ctr: int) -> bool:
        """Whether counter ``ctr`` of robot ``rid`` is newer than the last one taken (the
        loop's check: two copies may both have passed the transport thread's)."""
        return self.keys is None or ctr > self.up_last[rid]

    def taken(self, rid: int, ctr: int) -> None:
        """Robot ``rid``'s message with counter ``ctr`` passed every check."""
        if self.keys is not None:
            self.up_last[rid] = ctr

    def send(self, robot: int, msg: Tick | Deliver | Decide | Stop) -> None:
        key = keys.down(self.run, robot)
        body = encode(msg)
        if self.keys is None:
            self.bus.publish(key, body)
            return
        self.down_ctr[robot] += 1
        self.bus.publish(key, seal_counted(self.keys[robot], key, self.down_ctr[robot], body))
