"""What a robot knows of the other robots: the newest pose it has received of each, and how
far each may have moved since.

A robot hears of its neighbours only through the world's ``deliver`` messages. It keeps the
newest pose of each (a duplicate or an older one is counted and dropped), forgets a
neighbour not heard from for ``neighbour_timeout`` (iterations or seconds), and hands the
decision rule each one's disc inflated by how far it may have moved since its pose was sent
(old information is used conservatively).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dsd.clocks import clock_spec
from dsd.decision import RobotView
from dsd.environment import Environment

from .config import RunConfig
from .messages import Deliver

__all__ = ["Known", "Neighbours"]


@dataclass
class Known:
    """The newest pose received of one neighbour."""

    cell: tuple[int, int]
    xy: tuple[float, float]
    seq: int
    k_sent: int
    time_sent: float


class Neighbours:
    """Robot ``robot``'s knowledge of the others in a run of ``cfg`` on ``env``; drops are
    counted in ``stats`` (the agent's counters)."""

    def __init__(self, robot: int, env: Environment, cfg: RunConfig, stats: dict[str, int]):
        self.robot = robot
        self.env = env
        self.cfg = cfg
        self.stats = stats
        self.known: dict[int, Known] = {}
        #: scoped delivery (:mod:`agents.scope`): the last deliver's (scope, centre),
        #: within which this robot knows every robot; None: it hears every robot
        self.scope: tuple[float, tuple[float, float]] | None = None
        self._know_starts()

    def _know_starts(self) -> None:
        """Before it hears from anyone, a robot knows where every robot started (from the
        bootstrap), as poses sent at time 0 that age like any other: under delay it does
        not move blind through its neighbours in the first iterations. Any pose it hears
        replaces them; without faults that is in the first iteration, so nothing changes."""
        R, C = self.env.shape
        for src, (r, c) in enumerate(self.cfg.starts):
            if src != self.robot and 0 <= r < R and 0 <= c < C and self.env.free[r, c]:
                x, y = (float(v) for v in self.env.centre((r, c)))
                self.known.setdefault(src, Known((r, c), (x, y), -1, 0, 0.0))

    def learn(self, msg: Deliver) -> None:
        R, C = self.env.shape
        self.stats["copies"] += len(msg.poses)
        for src in msg.gone or ():
            if self.known.pop(src, None) is not None:
                self.stats["left_scope"] = self.stats.get("left_scope", 0) + 1
        self.scope = None if msg.scope is None or msg.centre is None else (msg.scope, msg.centre)
        for src, seq, k_sent, t_sent, cell, xy in msg.poses:
            if src == self.robot or not (0 <= cell[0] < R and 0 <= cell[1] < C):
                continue
            old = self.known.get(src)
            if old is not None and old.seq >= seq:
                # the same pose twice (duplication), or an older one than we have (reordering)
                self.stats["duplicate" if old.seq == seq else "stale"] += 1
                continue
            self.known[src] = Known(cell, xy, seq, k_sent, t_sent)

    def expire(self, now_k: int, now_t: float) -> None:
        lim = self.cfg.neighbour_timeout
        lockstep = clock_spec(self.cfg.clock).stepped
        for src in list(self.known):
            kn = self.known[src]
            age = (now_k - kn.k_sent) if lockstep else (now_t - kn.time_sent)
            if age > lim:
                del self.known[src]
                self.stats["expired"] += 1

    def uncertainty(self, kn: Known, now_k: int, now_t: float) -> float:
        """How far a neighbour may have moved since its pose was sent (metres).

        Lockstep: at most one cell step (``sqrt(2) s``) per iteration of age. Realtime: at
        most the world's speed limit times the age. The collision rule inflates its disc by
        this much, so old information is used conservatively."""
        if clock_spec(self.cfg.clock).stepped:
            return max(now_k - kn.k_sent, 0) * math.sqrt(2.0) * self.env.cell_size
        return max(now_t - kn.time_sent, 0.0) * self.cfg.speed

    def views(self, now_k: int, now_t: float, *, extra: float = 0.0) -> list[RobotView]:
        """The neighbours as the decision rule sees them, in id order, each with ``extra``
        metres of uncertainty on top of its age (the localisation noise)."""
        return [
            RobotView(
                src, kn.cell, position=kn.xy, uncertainty=self.uncertainty(kn, now_k, now_t) + extra
            )
            for src, kn in sorted(self.known.items())
            if self.env.free[kn.cell]
        ]
