"""The world's authenticated links to its robots (:mod:`agents.auth`): the inbox side and
the outbox side.

- **Up** (robot -> world), on Zenoh's transport thread: the message's tag is checked with the
  robot's key and its link counter against the last one taken, *before* anything is queued,
  so no flood of forged or replayed messages can push real ones out of the mailbox.
- **Down** (world -> robot): every message is sealed with the robot's key and the next
  counter of its link.
- **Bootstrap**: a robot asks for the map with ``<id>/<nonce>`` and gets it sealed with its
  key over the nonce, after where its two link counters stand (so an old answer cannot be
  replayed to it); anyone else gets the public, untagged map. The same query with
  ``/alive`` after the nonce is a robot's check that this world is still there.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from .. import keys
from ..auth import ALIVE, robot_key, seal, seal_counted, unseal_counted
from ..bus import Bus
from ..mailbox import Mailbox
from ..messages import Decide, Deliver, Stop, Tick, encode

__all__ = ["MAX_QUERY_BYTES", "MAX_UP_BYTES", "DropLog", "Links"]

#: the largest message a robot may send up (tag and counter included); larger ones are
#: dropped on the transport thread, unread
MAX_UP_BYTES = 16 << 10
#: the largest payload of a query on the environment key
MAX_QUERY_BYTES = 256

log = logging.getLogger("dsd.world")


class DropLog:
    """Counts dropped messages by reason; logs each reason at most every ``every`` s."""

    def __init__(self, every: float = 5.0) -> None:
        self.every = every
        self.last: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()  # the loop and the transport threads both count

    def __call__(self, what: str, detail: str) -> None:
        now = time.monotonic()
        with self._lock:
            n = self.counts[what] = self.counts.get(what, 0) + 1
            say = now - self.last.get(what, -1e9) >= self.every
            if say:
                self.last[what] = now
        if say:
            log.warning("dropped %s (%d so far): %s", what, n, detail)


class Links:
    """The links of run ``run``'s ``n`` robots over ``bus``; ``secret`` None: no
    authentication (in-memory tests)."""

    def __init__(
        self, bus: Bus, run: str, n: int, secret: bytes | None, drop: DropLog | None = None
    ) -> None:
        self.bus = bus
        self.drop = DropLog() if drop is None else drop
        self.run = run
        self.n = n
        self.keys = None if secret is None else [robot_key(secret, i) for i in range(n)]
        # the last counter sent down to each robot, and the last one taken from each robot
        # (read on the transport threads, written on the loop)
        self.down_ctr = [0] * n
        self.up_last = [-1] * n
        self.unauthenticated = 0  # up messages dropped for a missing or wrong tag
        self.asked: set[int] = set()  # robots that were sent their bootstrap answer
        self.replayed_before_queue = 0
        self.box: Mailbox[tuple[Any, ...]] | None = None
        # each robot's up key, read once (only the n real ones are kept, so that no flood
        # of made-up keys can grow it)
        self._rid: dict[str, int] = {}

    def on_up(self, key: str, payload: bytes) -> None:
        """Transport thread: check the size, then the tag, before anything is queued (see
        agents.auth)."""
        assert self.box is not None
        if len(payload) > MAX_UP_BYTES:
            # no robot sends anything near this (a bye, the largest, is some hundred bytes):
            # refused before its tag is even computed, so that a compromised robot's
            # correctly tagged megabytes cost neither hashing nor memory
            self.drop("oversized", f"{key}: {len(payload)} bytes (at most {MAX_UP_BYTES})")
            return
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
        self.box.put(("up", key, payload, ctr), len(payload))

    def on_query(self, key: str, payload: bytes | None, reply: Callable[[bytes], None]) -> None:
        assert self.box is not None
        if payload is not None and len(payload) > MAX_QUERY_BYTES:
            # a robot's query is ``<id>/<nonce>[/alive]``: this one is not answered
            self.drop("oversized", f"{key}: a query of {len(payload)} bytes")
            return
        self.box.put(("query", reply, payload), len(payload or b""))

    def answer(
        self,
        reply: Callable[[bytes], None],
        payload: bytes | None,
        boot: bytes,
        change: Callable[[int], bytes | None] | None = None,
    ) -> None:
        """Answer a map query (on the loop): sealed for a robot, public for anyone else. A
        robot's ``<id>/<nonce>/alive`` asks only whether this world is still there (its
        world token went, which a stranger can fake): the answer is :data:`ALIVE`, sealed
        over the nonce, so that only this world can give it. ``<id>/<nonce>/epoch/<e>``
        asks for epoch ``e`` of a world that changes (``change(e)``, None if there is no
        such epoch yet: then nothing is answered), sealed over ``epoch/<e>`` too."""
        rid, nonce, ping = None, "", False
        if payload:
            try:
                text = bytes(payload).decode("ascii")
            except UnicodeDecodeError:
                text = ""
            head, _, nonce = text.partition("/")
            nonce, _, what = nonce.partition("/")
            ping = what == "alive"
            rid = keys.parse_robot_id(head)
            if what.startswith("epoch/"):
                self._answer_change(reply, rid, nonce, what, change)
                return
        if ping:
            key = None
            if self.keys is not None and rid is not None and 0 <= rid < self.n:
                key = self.keys[rid]
            reply(seal(key, f"{keys.env(self.run)}/{nonce[:64]}/alive", ALIVE))
        elif rid is not None and 0 <= rid < self.n and (self.keys is None or nonce):
            self.asked.add(rid)  # (for the join timeout's message: it got this far)
            if self.keys is None:
                reply(boot)
                return
            bases = self.down_ctr[rid].to_bytes(8, "big") + (self.up_last[rid] + 1).to_bytes(
                8, "big"
            )
            topic = f"{keys.env(self.run)}/{nonce[:64]}"
            reply(seal(self.keys[rid], topic, bases + boot))
        else:
            reply(boot)

    def _answer_change(
        self,
        reply: Callable[[bytes], None],
        rid: int | None,
        nonce: str,
        what: str,
        change: Callable[[int], bytes | None] | None,
    ) -> None:
        e = what[len("epoch/") :]
        body = change(int(e)) if change is not None and e.isdigit() and len(e) < 10 else None
        if body is None:
            self.drop("unexpected", f"a query for epoch {e[:12]!r}, which this world has not")
            return
        key = None
        if self.keys is not None and rid is not None and 0 <= rid < self.n:
            key = self.keys[rid]
        reply(seal(key, f"{keys.env(self.run)}/{nonce[:64]}/{what}", body))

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
