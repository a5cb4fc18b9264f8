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

Replays on the same key are harmless: receivers keep only newer sequence numbers and ticks.
The ``state`` stream and the map answered to a query without a robot id are public (for
observers) and carry no tag. Tags are checked on the transport's threads, before anything
is queued, so a flood of forged messages costs CPU but never displaces real ones.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

__all__ = ["TAG_BYTES", "new_secret", "robot_key", "seal", "unseal"]

TAG_BYTES = 16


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
