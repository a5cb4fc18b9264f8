"""agents: the distributed runtime of dsd (robot agents and the world process over Zenoh).

Only :mod:`agents.transport` imports zenoh, and only :mod:`agents.keys` builds key
expressions. Everything else talks to the :class:`agents.bus.Bus` interface, which an
in-memory bus also satisfies for tests.
"""

from __future__ import annotations

__all__: list[str] = []
