"""Handing samples from the bus's threads to the asyncio loop, bounded.

:meth:`Mailbox.put` is safe to call from any thread and never blocks: it appends to a
deque bounded in items and in bytes (when full, the *oldest* item is dropped and counted —
the freshest pose is the one worth keeping) and wakes the loop with ``call_soon_threadsafe``
only when the box goes from empty to non-empty, so a stalled loop cannot make the loop's own
queue grow. A put
on the loop's own thread (an inline subscription, whose publisher runs there) wakes the
waiting reader directly, without a trip through the loop's selector.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from typing import Generic, TypeVar

__all__ = ["Mailbox"]

T = TypeVar("T")


class Mailbox(Generic[T]):
    """A bounded multi-producer, single-consumer box (consumer: one asyncio task)."""

    def __init__(
        self, loop: asyncio.AbstractEventLoop, maxlen: int = 4096, max_bytes: int = 64 << 20
    ) -> None:
        self._loop = loop
        self._items: deque[T] = deque()
        self._sizes: deque[int] = deque()  # each item's size, as its putter gave it
        self._bytes = 0
        self._maxlen = int(maxlen)
        self._max_bytes = int(max_bytes)
        self._lock = threading.Lock()
        self._thread = threading.get_ident()  # the loop's (a box is made on it)
        self._waiter: asyncio.Future[None] | None = None
        self.dropped = 0
        self.received = 0
        self.high_water = 0

    def put(self, item: T, size: int = 0) -> None:
        """Add ``item`` of ``size`` bytes (any thread). The box holds at most ``maxlen``
        items and ``max_bytes`` bytes: past either, the oldest go."""
        with self._lock:
            self.received += 1
            self._bytes += size
            while self._items and (
                len(self._items) >= self._maxlen or self._bytes > self._max_bytes
            ):
                self._items.popleft()
                self._bytes -= self._sizes.popleft()
                self.dropped += 1
            self._items.append(item)
            self._sizes.append(size)
            self.high_water = max(self.high_water, len(self._items))
            wake = len(self._items) == 1
        if wake:
            if threading.get_ident() == self._thread:
                self._wake()  # put on the loop's own thread (an inline subscription)
                return
            try:
                self._loop.call_soon_threadsafe(self._wake)
            except RuntimeError:
                pass  # the loop is closed: the run is over

    def _wake(self) -> None:  # loop thread
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    def drain(self) -> list[T]:
        """Take everything queued now (loop thread)."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
            self._sizes.clear()
            self._bytes = 0
        return items

    async def get_all(self, timeout: float | None = None) -> list[T]:
        """Wait until something is queued (or ``timeout``), then take it all.

        ``timeout=0`` takes what is there without waiting. (A plain future and a timer,
        not ``wait_for``, which costs a task per call: this is the hot path of a run.)
        """
        items = self.drain()
        if items or (timeout is not None and timeout <= 0):
            return items
        fut: asyncio.Future[None] = self._loop.create_future()
        self._waiter = fut
        timer = None if timeout is None else self._loop.call_later(timeout, self._expire, fut)
        try:
            await fut
        finally:
            self._waiter = None
            if timer is not None:
                timer.cancel()
        return self.drain()

    @staticmethod
    def _expire(fut: asyncio.Future[None]) -> None:
        if not fut.done():
            fut.set_result(None)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
