"""Counter-based random draws for a channel's links: each a pure function of its link.

A channel decides the fate of every copy of a pose (lost, delayed, duplicated) with random
draws. Drawn in turn from one generator, the draw a copy gets depends on every copy drawn
before it: route one copy fewer (a robot out of another's scope) and every later fate
changes, and a world split across machines would have to share one stream. Here every
value is instead a hash of ``(key, sender, receiver, counter, stream)``: the run's key
(from its seed), the sending robot, the receiving robot, the sender's message counter (the
how-many-th pose of that sender the world routes) and which draw of that copy it is (the
loss, the delay, the duplicate, ...). So a copy's fate is the same wherever and in whatever
order it is evaluated, nothing is kept per pair of robots, and a run replays byte for byte
from its seed.

The hash is SplitMix64's finaliser (Steele, Lea and Flood, 2014; the mixer of Java's
``SplittableRandom``), applied to the five inputs folded in turn; its top 53 bits are the
uniform. :class:`LinkDraws` gives the draws of one pose's copies behind the part of
``numpy.random.Generator`` that loss and jitter models call (``random``, ``uniform``,
``exponential``, ``lognormal``, ``normal``, ``integers``), one value per receiver per call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtri

__all__ = ["LinkDraws", "link_key", "uniform_one", "uniforms"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
_UNIT = 2.0**-53


def _mix(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64's output function of ``x + golden``, elementwise (wrapping arithmetic)."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    out: NDArray[np.uint64] = z ^ (z >> _S31)
    return out


_MASK = (1 << 64) - 1
_GOLDEN_INT, _M1_INT, _M2_INT = int(_GOLDEN), int(_M1), int(_M2)


def _mix_int(x: int) -> int:
    """:func:`_mix` of one value, in Python integers (a one-copy draw: numpy's per-call cost
    is most of it there); the same bits."""
    z = (x + _GOLDEN_INT) & _MASK
    z = ((z ^ (z >> 30)) * _M1_INT) & _MASK
    z = ((z ^ (z >> 27)) * _M2_INT) & _MASK
    return z ^ (z >> 31)


def uniform_one(
    key: int, src: int, dst: int, counter: int, stream: int, *, open_low: bool = False
) -> float:
    """:func:`uniforms` for one receiver, bit for bit."""
    h = _mix_int((key & _MASK) ^ (src & _MASK))
    h = _mix_int(h ^ (dst & _MASK))
    h = _mix_int(h ^ (counter & _MASK))
    h = _mix_int(h ^ (stream & _MASK))
    top = float(h >> 11)
    return (top + 0.5) * _UNIT if open_low else top * _UNIT


def link_key(seed: int, salt: int = 0xC0FFEE) -> int:
    """A channel's 64-bit key, from the run's seed (a stream of its own: ``salt``)."""
    return int(np.random.SeedSequence([int(seed), int(salt)]).generate_state(1, np.uint64)[0])


def uniforms(
    key: int,
    src: int | ArrayLike,
    dst: ArrayLike,
    counter: int | ArrayLike,
    stream: int,
    *,
    open_low: bool = False,
) -> NDArray[np.float64]:
    """One uniform in [0, 1) per receiver of ``dst`` (in (0, 1) with ``open_low``): the draw
    ``stream`` of the copy of ``src``'s message ``counter`` to that receiver (``src`` and
    ``counter`` may be arrays beside ``dst``: a copy each)."""
    with np.errstate(over="ignore"):
        d = np.asarray(dst, dtype=np.int64).astype(np.uint64)
        s = np.asarray(src, dtype=np.int64).astype(np.uint64)
        c = np.asarray(counter, dtype=np.int64).astype(np.uint64)
        h = _mix(np.full(d.shape, key, dtype=np.uint64) ^ s)
        h = _mix(h ^ d)
        h = _mix(h ^ c)
        h = _mix(h ^ np.uint64(stream & 0xFFFFFFFFFFFFFFFF))
    top = (h >> _S11).astype(np.float64)
    return (top + 0.5) * _UNIT if open_low else top * _UNIT


class LinkDraws:
    """The draws of one message's copies: ``src``'s message ``counter`` to each of
    ``receivers``, behind the part of :class:`numpy.random.Generator` that loss and jitter
    models call. Every call takes the next stream (from ``first``) and returns one value
    per receiver, in the receivers' order; ``size`` must be their number. ``src`` and
    ``counter`` may also be arrays beside ``receivers`` (copies of several messages, for a
    memoryless model only: its ``src`` argument is then meaningless)."""

    def __init__(
        self,
        key: int,
        src: int | ArrayLike,
        counter: int | ArrayLike,
        receivers: ArrayLike,
        *,
        first: int = 0,
    ) -> None:
        self.key = int(key)
        self.receivers = np.asarray(receivers, dtype=np.int64).reshape(-1)
        self._many = np.ndim(src) > 0 or np.ndim(counter) > 0
        if self._many:
            n = len(self.receivers)
            self.srcs = np.broadcast_to(np.asarray(src, dtype=np.int64), (n,))
            self.counters = np.broadcast_to(np.asarray(counter, dtype=np.int64), (n,))
            self.src, self.counter = -1, -1
        else:
            self.src, self.counter = int(src), int(counter)  # type: ignore[arg-type]
        self.stream = int(first)

    def _next(self, size: int | None, *, open_low: bool = False) -> NDArray[np.float64]:
        n = len(self.receivers)
        if size is not None and int(size) != n:
            raise ValueError(f"a link draw gives one value per receiver ({n}), not {size}")
        s = self.stream
        self.stream += 1
        if self._many:
            return uniforms(
                self.key, self.srcs, self.receivers, self.counters, s, open_low=open_low
            )
        if n == 1:
            dst = int(self.receivers[0])
            u = uniform_one(self.key, self.src, dst, self.counter, s, open_low=open_low)
            return np.array([u])
        return uniforms(self.key, self.src, self.receivers, self.counter, s, open_low=open_low)

    def random(self, size: int | None = None) -> NDArray[np.float64]:
        return self._next(size)

    def uniform(
        self, low: float = 0.0, high: float = 1.0, size: int | None = None
    ) -> NDArray[np.float64]:
        return low + (high - low) * self._next(size)

    def exponential(self, scale: float = 1.0, size: int | None = None) -> NDArray[np.float64]:
        out: NDArray[np.float64] = -scale * np.log1p(-self._next(size))
        return out

    def normal(
        self, loc: float = 0.0, scale: float = 1.0, size: int | None = None
    ) -> NDArray[np.float64]:
        out: NDArray[np.float64] = loc + scale * ndtri(self._next(size, open_low=True))
        return out

    def lognormal(
        self, mean: float = 0.0, sigma: float = 1.0, size: int | None = None
    ) -> NDArray[np.float64]:
        return np.exp(self.normal(mean, sigma, size))

    def integers(
        self, low: int, high: int | None = None, size: int | None = None
    ) -> NDArray[np.int64]:
        lo, hi = (0, low) if high is None else (low, high)
        return lo + np.floor(self._next(size) * (hi - lo)).astype(np.int64)
