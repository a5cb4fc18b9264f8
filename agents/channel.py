"""The channel model: what happens to a pose between two robots (owned by the world).

Every pose a robot sends goes up to the world; for each other live robot (each directed
link) the world decides, with its own seeded generator, whether the copy gets through and
when. In order, a copy is dropped when:

1. a scheduled partition separates the two robots (``partitioned``);
2. they are farther apart than the communication range (``out_of_range``);
3. a wall stands between their cells, with ``line_of_sight`` on (``no_line_of_sight``);
4. the loss model loses it (``lost``): Bernoulli, or a Gilbert-Elliott chain per directed
   link stepped once per copy on that link.

A copy that gets through is delayed by ``fixed`` plus a jitter draw, and with probability
``duplicate`` arrives a second time with its own delay (``duplicated``). Reordering follows
from jitter and is allowed to happen; receivers keep the newest pose per source.

Units follow the clock: iterations under lockstep (a drawn delay is rounded to the nearest
whole iteration; 0 means "before this iteration's decisions"), seconds under realtime.

Every draw is counter-based (:mod:`dsd.draws`): a hash of the run's seed, the sender, the
receiver, the sender's message counter (the how-many-th pose of it the world routes) and
the draw's purpose, each purpose its own range of streams (:data:`STREAMS`). A copy's fate
is therefore the same whichever other copies are made, and nothing is kept per pair of
robots but a loss model's own state (Gilbert-Elliott's "bad" links, kept only while bad).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from skimage.draw import line as draw_line

from dsd.draws import LinkDraws, link_key
from dsd.environment import Environment
from dsd.loss import LOSS_MODELS
from dsd.scenario import FaultsSpec

__all__ = ["STREAMS", "Channel", "ChannelStats", "LinkFlags"]

#: the first stream of each draw of a copy (a loss or jitter model may take up to 8)
STREAMS = {"loss": 0, "delay": 8, "duplicate": 16, "duplicate_delay": 24}

_KEEP_DELAYS = 100_000  # delays kept for the tests and the summary; the rest only counted


@dataclass
class ChannelStats:
    """Counts over all directed links."""

    sent: int = 0  # poses received from robots
    copies: int = 0  # link copies considered (sent x live receivers)
    delivered: int = 0  # copies handed to a receiver (duplicates included)
    lost: int = 0
    partitioned: int = 0
    out_of_range: int = 0
    no_line_of_sight: int = 0
    duplicated: int = 0  # extra copies created by duplication
    delayed: int = 0  # copies delivered later than the same iteration / instant
    dead_receiver: int = 0  # copies whose receiver died before delivery
    delays: list[float] = field(default_factory=list, repr=False)

    def as_dict(self) -> dict[str, int]:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, int)}


class LinkFlags:
    """A flag per directed link, stored only for the links where it is set: a loss model's
    state (``state[src, receivers]`` reads one bool per receiver, ``state[src, receivers] =
    flags`` sets them), in place of an (n, n) array."""

    def __init__(self) -> None:
        self._on: set[tuple[int, int]] = set()

    def __getitem__(self, key: tuple[int, Any]) -> NDArray[np.bool_]:
        src, rec = key
        on = self._on
        return np.array([(src, int(r)) in on for r in np.asarray(rec).reshape(-1)], dtype=bool)

    def __setitem__(self, key: tuple[int, Any], value: Any) -> None:
        src, rec = key
        rec = np.asarray(rec).reshape(-1)
        for r, v in zip(rec.tolist(), np.broadcast_to(value, rec.shape).tolist(), strict=True):
            if v:
                self._on.add((src, r))
            else:
                self._on.discard((src, r))

    def __len__(self) -> int:
        return len(self._on)


class Channel:
    """Per-directed-link partitions, range, line of sight, loss, delay and duplication.

    Parameters
    ----------
    faults
        The scenario's ``faults:`` section.
    lockstep
        True under the lockstep clock (integer delays).
    seed
        The run's seed: the channel's draws are keyed by it (distinct from every other
        stream of the run).
    n
        Number of robots (unused: the per-link loss state grows with the links it holds).
    env
        The environment; needed for ``line_of_sight``.
    """

    def __init__(
        self,
        faults: FaultsSpec,
        *,
        lockstep: bool,
        seed: int,
        n: int = 0,
        env: Environment | None = None,
    ) -> None:
        self.faults = faults
        self.lockstep = lockstep
        self.key = link_key(int(seed))
        self.stats = ChannelStats()
        self._sent: dict[int, int] = {}  # per sender: poses routed (its message counter)
        # per receiver: heap of (deliver_at, order, payload)
        self._queues: dict[int, list[tuple[float, int, object]]] = {}
        self._order = 0
        self._bad = LinkFlags()  # the loss model's per-link state (Gilbert-Elliott: bad)
        if faults.line_of_sight and env is None:
            raise ValueError("line_of_sight needs the environment")
        self._env = env
        self._opaque: NDArray[np.bool_] | None = None
        if env is not None:
            self.on_map(env)
        # A perfect link (no loss, delay or duplication): every copy is due at once, and
        # nothing is drawn.
        d = faults.delay
        self._perfect = (
            faults.loss.perfect and d.fixed == 0 and d.jitter == "none" and faults.duplicate == 0
        )
        self._los: dict[tuple[tuple[int, int], tuple[int, int]], bool] = {}

    def on_map(self, env: Environment) -> None:
        """The map in force is ``env``'s from now on (a world that changes: a closed door
        blocks the line of sight too)."""
        self._env = env
        if self.faults.line_of_sight:
            cl = env.clearance
            self._opaque = (cl <= 0.0) if np.isfinite(cl).all() else ~env.free
            self._los = {}

    # -- draws ----------------------------------------------------------------------------
    def _delays(self, draws: LinkDraws) -> NDArray[np.float64]:
        d = self.faults.delay
        n = len(draws.receivers)
        base = np.full(n, float(d.fixed))
        if d.jitter != "none":
            base += d.draw(draws, n)
        if self.lockstep:
            base = np.floor(base + 0.5)
        return base

    def _losses(self, draws: LinkDraws) -> NDArray[np.bool_]:
        ls = self.faults.loss
        lost: NDArray[np.bool_] = LOSS_MODELS[ls.model].draw(
            draws, ls.param, self._bad, draws.src, draws.receivers
        )
        return lost

    def arrivals(
        self,
        srcs: NDArray[np.int64],
        dst: int,
        counters: NDArray[np.int64],
        sents: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """When each copy ``srcs[i]``'s pose ``counters[i]`` (its how-many-th routed, from
        0), sent at ``sents[i]``, first reaches ``dst`` as :meth:`send` draws it (its
        duplicate's delay too; ``inf``: lost). Only for a memoryless loss model
        (:attr:`dsd.loss.LossModel.memoryless`): a copy's fate is then the same whenever,
        however often and beside whichever others it is asked (scoped delivery asks)."""
        ls, f = self.faults.loss, self.faults
        model = LOSS_MODELS[ls.model]
        if not model.memoryless:
            raise ValueError(
                f"loss model {ls.model!r} keeps state: its copies' fates are drawn in turn"
            )
        n = len(srcs)
        rec = np.full(n, dst, dtype=np.int64)

        def draws(purpose: str) -> LinkDraws:
            return LinkDraws(self.key, srcs, counters, rec, first=STREAMS[purpose])

        at = sents + self._delays(draws("delay"))
        if f.duplicate > 0:
            twice = draws("duplicate").random(n) < f.duplicate
            if twice.any():
                at = np.where(
                    twice, np.minimum(at, sents + self._delays(draws("duplicate_delay"))), at
                )
        if not model.perfect(ls.param):
            lost = np.asarray(model.draw(draws("loss"), ls.param, LinkFlags(), -1, rec), dtype=bool)
            at = np.where(lost, np.inf, at)
        return at

    def count(self, src: int) -> int:
        """A pose of ``src`` is routed: count it (``stats.sent``) and return its counter,
        the how-many-th of ``src``'s poses it is, from 0, which keys its copies' draws."""
        self.stats.sent += 1
        counter = self._sent.get(src, 0)
        self._sent[src] = counter + 1
        return counter

    def line_of_sight(self, a: tuple[int, int], b: tuple[int, int]) -> bool:
        """Whether no opaque cell lies on the digital line between cells ``a`` and ``b``."""
        assert self._opaque is not None
        key = (a, b) if a <= b else (b, a)
        hit = self._los.get(key)
        if hit is None:
            rr, cc = draw_line(key[0][0], key[0][1], key[1][0], key[1][1])
            hit = not bool(self._opaque[rr, cc].any())
            if len(self._los) > 1_000_000:
                self._los.clear()
            self._los[key] = hit
        return hit

    def _separated(self, src: int, dst: int, now: float) -> bool:
        for part in self.faults.partitions:
            if not part.active(now):
                continue
            gs = gd = -1
            for g, grp in enumerate(part.groups):
                if src in grp:
                    gs = g
                if dst in grp:
                    gd = g
            if gs >= 0 and gd >= 0 and gs != gd:
                return True
        return False

    # -- routing --------------------------------------------------------------------------
    def send(
        self,
        src: int,
        payload: object,
        now: float,
        receivers: list[int],
        positions: NDArray[np.float64],
    ) -> None:
        """Route one pose from ``src`` to every robot in ``receivers`` (sorted ids)."""
        f = self.faults
        counter = self.count(src)
        rec = [r for r in receivers if r != src]
        if not rec:
            return
        self.stats.copies += len(rec)
        if f.partitions:
            keep = [r for r in rec if not self._separated(src, r, now)]
            self.stats.partitioned += len(rec) - len(keep)
            rec = keep
        if f.range is not None and rec:
            gap = positions[rec] - positions[src]
            near = np.hypot(gap[:, 0], gap[:, 1]) <= f.range
            self.stats.out_of_range += int((~near).sum())
            rec = [r for r, ok in zip(rec, near, strict=True) if ok]
        if self._opaque is not None and rec:
            assert self._env is not None
            here = self._env.cell_of(positions[src])
            keep = [r for r in rec if self.line_of_sight(here, self._env.cell_of(positions[r]))]
            self.stats.no_line_of_sight += len(rec) - len(keep)
            rec = keep
        if not rec:
            return
        if self._perfect:
            for dst in rec:
                self._push(dst, now, payload, 0.0)
            return

        def draws(purpose: str, to: list[int]) -> LinkDraws:
            return LinkDraws(self.key, src, counter, to, first=STREAMS[purpose])

        lost = self._losses(draws("loss", rec))
        delays = self._delays(draws("delay", rec))
        dup = draws("duplicate", rec).random(len(rec)) < f.duplicate if f.duplicate > 0 else None
        for i, dst in enumerate(rec):
            if lost[i]:
                self.stats.lost += 1
                continue
            self._push(dst, now + float(delays[i]), payload, float(delays[i]))
            if dup is not None and dup[i]:
                self.stats.duplicated += 1
                d2 = float(self._delays(draws("duplicate_delay", [dst]))[0])
                self._push(dst, now + d2, payload, d2)

    def _push(self, dst: int, at: float, payload: object, delay: float) -> None:
        self._order += 1
        heapq.heappush(self._queues.setdefault(dst, []), (at, self._order, payload))
        if delay > 0:
            self.stats.delayed += 1
        if len(self.stats.delays) < _KEEP_DELAYS:
            self.stats.delays.append(delay)

    def due(self, dst: int, now: float) -> list[object]:
        """Pop every copy for ``dst`` due at or before ``now``, in delivery order."""
        q = self._queues.get(dst)
        out: list[object] = []
        while q and q[0][0] <= now + 1e-12:
            out.append(heapq.heappop(q)[2])
        self.stats.delivered += len(out)
        return out

    def in_flight(self) -> int:
        """Copies queued and not yet due."""
        return sum(len(q) for q in self._queues.values())

    def drop_receiver(self, dst: int) -> None:
        """A dead robot receives nothing more."""
        q = self._queues.pop(dst, None)
        if q:
            self.stats.dead_receiver += len(q)
