"""The messaging interface the runtime talks to, and an in-memory implementation.

Callbacks given to a :class:`Bus` run on the bus's own threads (Zenoh's, for the real one):
they must not block and must not call the bus. The runtime only ever passes
:meth:`agents.mailbox.Mailbox.put`, which hands the bytes to the asyncio loop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Protocol

__all__ = ["Bus", "Handle", "MemoryBus", "MemoryNetwork", "QueryHandler"]

#: ``on_query(key, payload, reply)``: call ``reply(bytes)`` (from any thread) to answer.
QueryHandler = Callable[[str, bytes | None, Callable[[bytes], None]], None]


class Handle(Protocol):
    """Something declared on a bus; ``undeclare()`` removes it."""

    def undeclare(self) -> None: ...


class Bus(Protocol):
    """Publish/subscribe, queries and liveliness, keyed by key expressions."""

    def publish(self, key: str, payload: bytes) -> None: ...

    def heard(self, key: str) -> bool:
        """Whether any subscriber matches ``key`` now (a publication nobody hears can be
        skipped)."""
        ...

    def subscribe(
        self, key: str, on_sample: Callable[[str, bytes], None], *, inline: bool = False
    ) -> Handle:
        """Call ``on_sample(key, payload)`` for every publication matching ``key``, on a
        thread of the bus's; ``inline``: on the publishing thread when the publisher is in
        this process (then the caller's own thread may run it: it must not block)."""
        ...

    def serve(self, key: str, on_query: QueryHandler) -> Handle: ...

    def query(
        self,
        key: str,
        *,
        timeout: float,
        payload: bytes | None = None,
        accept: Callable[[bytes], bool] | None = None,
    ) -> list[bytes]:
        """Every reply of every queryable matching ``key`` within ``timeout`` s, in the order
        they arrive, none consolidated away (a stranger's reply must not hide the genuine
        one); with ``accept``, the replies up to the first one it accepts."""
        ...

    def token(self, key: str) -> Handle: ...

    def tokens(self, key: str, *, timeout: float) -> list[str]:
        """Key expressions of the liveliness tokens matching ``key`` now."""
        ...

    def watch_tokens(
        self, key: str, on_join: Callable[[str], None], on_leave: Callable[[str], None]
    ) -> Handle: ...

    def close(self) -> None: ...


def _matches(pattern: str, key: str) -> bool:
    """Key-expression match for the subset the runtime uses: ``*`` (one chunk), ``**``."""
    p = pattern.split("/")
    k = key.split("/")

    def rec(i: int, j: int) -> bool:
        if i == len(p):
            return j == len(k)
        if p[i] == "**":
            return any(rec(i + 1, jj) for jj in range(j, len(k) + 1))
        if j == len(k):
            return False
        return (p[i] == "*" or p[i] == k[j]) and rec(i + 1, j + 1)

    return rec(0, 0)


class _MemHandle:
    def __init__(self, remove: Callable[[], None]) -> None:
        self._remove = remove

    def undeclare(self) -> None:
        self._remove()


class MemoryNetwork:
    """A shared in-process network that :class:`MemoryBus` instances join."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.subs: list[tuple[str, Callable[[str, bytes], None]]] = []
        self.queryables: list[tuple[str, QueryHandler]] = []
        self.tokens: dict[str, int] = {}
        self.watchers: list[tuple[str, Callable[[str], None], Callable[[str], None]]] = []

    def bus(self) -> MemoryBus:
        return MemoryBus(self)


class MemoryBus:
    """A :class:`Bus` over a :class:`MemoryNetwork`: delivery is synchronous, in order."""

    def __init__(self, net: MemoryNetwork) -> None:
        self.net = net
        self._mine: list[_MemHandle] = []
        self.closed = False

    def _keep(self, h: _MemHandle) -> _MemHandle:
        self._mine.append(h)
        return h

    def publish(self, key: str, payload: bytes) -> None:
        with self.net.lock:
            subs = [cb for pat, cb in self.net.subs if _matches(pat, key)]
        for cb in subs:
            cb(key, bytes(payload))

    def heard(self, key: str) -> bool:
        with self.net.lock:
            return any(_matches(pat, key) for pat, _cb in self.net.subs)

    def subscribe(
        self, key: str, on_sample: Callable[[str, bytes], None], *, inline: bool = False
    ) -> Handle:
        entry = (key, on_sample)
        with self.net.lock:
            self.net.subs.append(entry)
        return self._keep(_MemHandle(lambda: self._drop(self.net.subs, entry)))

    def serve(self, key: str, on_query: QueryHandler) -> Handle:
        entry = (key, on_query)
        with self.net.lock:
            self.net.queryables.append(entry)
        return self._keep(_MemHandle(lambda: self._drop(self.net.queryables, entry)))

    def query(
        self,
        key: str,
        *,
        timeout: float,
        payload: bytes | None = None,
        accept: Callable[[bytes], bool] | None = None,
    ) -> list[bytes]:
        with self.net.lock:
            qs = [cb for pat, cb in self.net.queryables if _matches(pat, key)]
        out: list[bytes] = []
        cond = threading.Condition()

        def reply(b: bytes) -> None:
            with cond:
                out.append(bytes(b))
                cond.notify_all()

        def over() -> bool:  # every queryable answered, or one answer was accepted
            return len(out) >= len(qs) or (accept is not None and any(map(accept, out)))

        for cb in qs:
            cb(key, payload, reply)
        with cond:
            cond.wait_for(over, timeout)
            return list(out)

    def token(self, key: str) -> Handle:
        with self.net.lock:
            self.net.tokens[key] = self.net.tokens.get(key, 0) + 1
            joins = [j for pat, j, _ in self.net.watchers if _matches(pat, key)]
        for j in joins:
            j(key)

        def remove() -> None:
            with self.net.lock:
                n = self.net.tokens.get(key, 0) - 1
                if n <= 0:
                    self.net.tokens.pop(key, None)
                else:
                    self.net.tokens[key] = n
                leaves = [lv for pat, _, lv in self.net.watchers if _matches(pat, key)]
            for lv in leaves:
                lv(key)

        return self._keep(_MemHandle(remove))

    def tokens(self, key: str, *, timeout: float) -> list[str]:
        with self.net.lock:
            return [k for k in self.net.tokens if _matches(key, k)]

    def watch_tokens(
        self, key: str, on_join: Callable[[str], None], on_leave: Callable[[str], None]
    ) -> Handle:
        entry = (key, on_join, on_leave)
        with self.net.lock:
            self.net.watchers.append(entry)
            present = [k for k in self.net.tokens if _matches(key, k)]
        for k in present:
            on_join(k)
        return self._keep(_MemHandle(lambda: self._drop(self.net.watchers, entry)))

    def _drop(self, lst: list, entry: object) -> None:
        with self.net.lock:
            if entry in lst:
                lst.remove(entry)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for h in reversed(self._mine):
            h.undeclare()
        self._mine.clear()
