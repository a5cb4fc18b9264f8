"""The channel model: what happens to a pose between two robots (owned by the world).

Every pose a robot sends goes up to the world; for each other live robot (each directed
link) the world decides, with its own seeded generator, whether the copy is lost, out of
range, and how long it takes. Reordering follows from jitter and is allowed to happen.

Units follow the clock: iterations under lockstep (a drawn delay is rounded to the nearest
whole iteration; 0 means "before this iteration's decisions"), seconds under realtime.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dsd.scenario import FaultsSpec

__all__ = ["Channel", "ChannelStats"]


@dataclass
class ChannelStats:
    """Counts over all directed links."""

    sent: int = 0  # poses received from robots
    copies: int = 0  # link copies considered (sent x live receivers)
    delivered: int = 0
    lost: int = 0
    out_of_range: int = 0
    delayed: int = 0  # copies delivered later than the same iteration / instant
    dead_receiver: int = 0  # copies whose receiver died before delivery
    delays: list[float] = field(default_factory=list, repr=False)

    def as_dict(self) -> dict[str, int]:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, int)}


class Channel:
    """Per-directed-link delay, loss and range, applied by the world.

    Parameters
    ----------
    faults
        The scenario's ``faults:`` section.
    lockstep
        True under the lockstep clock (integer delays).
    seed
        Seed of the channel's generator (distinct stream from everything else).
    """

    def __init__(self, faults: FaultsSpec, *, lockstep: bool, seed: int) -> None:
        self.faults = faults
        self.lockstep = lockstep
        self.rng = np.random.default_rng([int(seed), 0xC0FFEE])
        self.stats = ChannelStats()
        # per receiver: heap of (deliver_at, order, payload)
        self._queues: dict[int, list[tuple[float, int, object]]] = {}
        self._order = 0

    def _delays(self, n: int) -> NDArray[np.float64]:
        d = self.faults.delay
        base = np.full(n, float(d.fixed))
        if d.jitter == "uniform":
            base += self.rng.uniform(d.low, d.high, n)
        elif d.jitter == "exponential":
            base += self.rng.exponential(d.mean, n)
        elif d.jitter == "lognormal":
            base += self.rng.lognormal(d.mu, d.sigma, n)
        if self.lockstep:
            base = np.floor(base + 0.5)
        return base

    def send(
        self,
        src: int,
        payload: object,
        now: float,
        receivers: list[int],
        positions: NDArray[np.float64],
    ) -> None:
        """Route one pose from ``src`` to every robot in ``receivers`` (sorted ids)."""
        self.stats.sent += 1
        rec = [r for r in receivers if r != src]
        if not rec:
            return
        n = len(rec)
        self.stats.copies += n
        lost = self.rng.random(n) < self.faults.loss
        delays = self._delays(n)
        for i, dst in enumerate(rec):
            if self.faults.range is not None:
                gap = positions[dst] - positions[src]
                if float(np.hypot(gap[0], gap[1])) > self.faults.range:
                    self.stats.out_of_range += 1
                    continue
            if lost[i]:
                self.stats.lost += 1
                continue
            at = now + float(delays[i])
            self._order += 1
            heapq.heappush(self._queues.setdefault(dst, []), (at, self._order, payload))
            if delays[i] > 0:
                self.stats.delayed += 1
            self.stats.delays.append(float(delays[i]))

    def due(self, dst: int, now: float) -> list[object]:
        """Pop every copy for ``dst`` due at or before ``now``, in delivery order."""
        q = self._queues.get(dst)
        out: list[object] = []
        while q and q[0][0] <= now + 1e-12:
            out.append(heapq.heappop(q)[2])
        self.stats.delivered += len(out)
        return out

    def drop_receiver(self, dst: int) -> None:
        """A dead robot receives nothing more."""
        q = self._queues.pop(dst, None)
        if q:
            self.stats.dead_receiver += len(q)
