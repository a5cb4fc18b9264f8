"""A robot's side of a world that changes (:mod:`dsd.timeline`, issue 36).

The world stamps every tick (and, under the virtual clock, every ``decide``) with the epoch
in force. A robot that does not have that epoch asks the world for it on the map's key,
``<id>/<nonce>/epoch/<e>``, and takes only an answer sealed with its key over that nonce and
epoch (:mod:`agents.auth`): a stranger can neither make it decide in a world of the
stranger's making nor replay an old epoch to it. The answer is what differs from the
bootstrap's environment (:func:`agents.config.encode_change`). Until it has the epoch, a
robot decides in the one it has, and says so in its stats (``epoch_missed``).
"""

from __future__ import annotations

import logging
import secrets

from dsd.environment import Environment

from . import keys
from .auth import unseal
from .bus import Bus
from .config import decode_change
from .messages import MessageError

__all__ = ["fetch_epoch"]

log = logging.getLogger("dsd.agent")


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
    """(Blocking.) ``env`` as the world's epoch ``epoch`` makes it, asked of the world; None
    if no genuine answer came within ``timeout`` s."""
    what = f"epoch/{int(epoch)}"
    nonce = secrets.token_hex(8)
    topic = f"{keys.env(run)}/{nonce}/{what}"
    opened: dict[int, bytes | None] = {}

    def genuine(data: bytes) -> bool:
        if id(data) not in opened:
            opened[id(data)] = unseal(key, topic, data)
        return opened[id(data)] is not None

    replies = bus.query(
        keys.env(run), timeout=timeout, payload=f"{robot}/{nonce}/{what}".encode(), accept=genuine
    )
    for data in replies:
        body = opened[id(data)] if id(data) in opened else unseal(key, topic, data)
        if body is None:
            log.warning("robot %d: an answer for epoch %d with a wrong tag, ignored", robot, epoch)
            continue
        try:
            return decode_change(body, env, epoch)
        except MessageError as err:
            log.warning("robot %d: a bad answer for epoch %d: %s", robot, epoch, err)
    return None
