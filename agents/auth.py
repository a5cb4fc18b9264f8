"""Message authentication between the world and its agents (per-robot keys, keyed BLAKE2b).

Every run has a secret that only the world holds. Robot ``i``'s key is derived from it, and
only robot ``i``'s agent gets that key. Every message on ``up/<i>`` and ``down/<i>``, and
the world's answer to robot ``i``'s bootstrap query, carries a tag appended to the payload:
``BLAKE2b(key_expression || 0x00 || payload, key=key_i, digest_size=16)`` — BLAKE2b's own
keyed mode (RFC 7693), a MAC in one call. (Truncated HMAC-SHA256, which it replaced, cost
three times as much per message on the hot path; keys are still derived with HMAC-SHA256,
once per robot.) So:

- a peer without keys cannot inject anything a robot or the world accepts — not even by
  publishing directly on ``down/<i>``, where the robot listens: the channel cannot be
  bypassed;
- an agent cannot speak as another robot, nor as the world to another robot;
- a tag binds the key expression, so a message cannot be replayed on another key.

**Replays.** Every message on ``up/<i>`` and ``down/<i>`` starts with a link counter (8
bytes, big-endian) inside the tagged part, and each receiver keeps, per link, the highest
counter it has taken: a message whose counter is not higher (a replay, or a duplicate) is
dropped on the transport thread, before it is queued, like a forged one. So a flood of
captured genuine messages costs CPU but can never push real ones out of a mailbox. A robot
learns where both of its counters stand from its bootstrap answer, which is sealed over a
nonce of its own query, so an old answer cannot be replayed to a restarted agent either.

**Liveliness is a hint.** A token that goes (the world's, or a robot's) is confirmed over the
authenticated link before anyone acts on it: a robot asks the world ``alive`` (the answer,
:data:`ALIVE`, sealed over a fresh nonce), the world waits for the robot's next
authenticated message (:mod:`agents.world.roster`).

The ``state`` stream and the map answered to a query without a robot id are public (for
observers) and carry no tag.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import threading
from pathlib import Path

__all__ = [
    "ALIVE",
    "COUNTER_BYTES",
    "TAG_BYTES",
    "LinkGuard",
    "new_secret",
    "robot_key",
    "seal",
    "seal_counted",
    "unseal",
    "unseal_counted",
    "write_private",
]

TAG_BYTES = 16
COUNTER_BYTES = 8
#: the world's answer to a robot's ``<id>/<nonce>/alive`` query on its environment key,
#: sealed with the robot's key over the nonce: proof that the world is still there, which a
#: liveliness token (anyone may declare and withdraw one of its name) is not
ALIVE = b"dsd-world-alive"


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` readable by this user only (mode 0600), also when the file
    already exists with a wider mode (``os.open``'s mode applies only to a new file)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(text)
    return path


def new_secret() -> bytes:
    return secrets.token_bytes(32)


def robot_key(secret: bytes, robot: int) -> bytes:
    return hmac.new(secret, b"dsd-robot-%d" % int(robot), hashlib.sha256).digest()


def _tag(key: bytes, topic: str, body: bytes) -> bytes:
    data = topic.encode() + b"\0" + body
    return hashlib.blake2b(data, key=key, digest_size=TAG_BYTES).digest()


def seal(key: bytes | None, topic: str, body: bytes) -> bytes:
    """``body`` with its tag appended (``body`` unchanged without a key)."""
    return body if key is None else body + _tag(key, topic, body)


def unseal(key: bytes | None, topic: str, payload: bytes) -> bytes | None:
    """The body if the tag is right (``payload`` itself without a key), else None."""
    if key is None:
        return payload
    if len(payload) < TAG_BYTES:
        return None
    body, tag = payload[:-TAG_BYTES], payload[-TAG_BYTES:]
    return body if hmac.compare_digest(tag, _tag(key, topic, body)) else None


def seal_counted(key: bytes, topic: str, counter: int, body: bytes) -> bytes:
    """``counter || body`` with its tag appended (the counter is tagged too)."""
    return seal(key, topic, counter.to_bytes(COUNTER_BYTES, "big") + body)


def unseal_counted(key: bytes, topic: str, payload: bytes) -> tuple[int, bytes] | None:
    """``(counter, body)`` if the tag is right, else None."""
    inner = unseal(key, topic, payload)
    if inner is None or len(inner) < COUNTER_BYTES:
        return None
    return int.from_bytes(inner[:COUNTER_BYTES], "big"), inner[COUNTER_BYTES:]


class LinkGuard:
    """The highest counter taken on one link; thread-safe (Zenoh's threads call it).

    ``take(counter)`` is True, and remembers it, only for a counter above every one taken
    before: replays and duplicates are refused in O(1) state per link."""

    def __init__(self, last: int = -1) -> None:
        self.last = last
        self._lock = threading.Lock()

    def take(self, counter: int) -> bool:
        with self._lock:
            if counter <= self.last:
                return False
            self.last = counter
            return True
