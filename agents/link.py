"""A robot agent's authenticated link to the world (:mod:`agents.auth`), and its heartbeat.

- **Up**: every message is sealed with the robot's key and the next counter of its link, under
  one lock (the heartbeat thread sends too), so counters leave in the order they were taken.
- **Down**: the tag and the counter of what the world sends are checked on the transport's
  thread, before anything is queued: a forged, replayed or duplicated message never reaches
  the agent's mailbox.
- **Heartbeat**: one thread per process sends each of its agents' authenticated heartbeat
  after :data:`BEAT_PERIOD` with nothing sent: the world's evidence that the agent lives,
  which (unlike its liveliness token) nobody else can produce.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from . import keys
from .auth import LinkGuard, seal_counted, unseal_counted
from .bus import Bus
from .mailbox import Mailbox
from .messages import Beat, Bye, Command, Decided, Hello, Pose, Widen, encode

__all__ = ["BEAT_PERIOD", "Link"]

log = logging.getLogger("dsd.agent")

# an agent that has sent nothing for BEAT_PERIOD sends a heartbeat (agents.world.BEAT_LEASE:
# 0.8 s, so a robot may miss seven in a row before it is taken for dead)
BEAT_PERIOD = 0.1


class Link:
    """Robot ``robot``'s link in run ``run`` over ``bus`` (``key`` None: no
    authentication); it counts into ``stats``."""

    def __init__(
        self, bus: Bus, run: str, robot: int, key: bytes | None, stats: dict[str, int]
    ) -> None:
        self.bus = bus
        self.robot = robot
        self.key = key
        self.stats = stats
        self.up_key = keys.up(run, robot)
        self.down_key = keys.down(run, robot)
        # link counters (agents.auth), set from the bootstrap answer
        self.down_guard = LinkGuard()
        self.up_ctr = -1
        self._last_up = 0.0  # when this agent last sent anything (for its heartbeat)
        self._up_lock = threading.Lock()
        self._beating = True  # until the heartbeat thread lets go of this agent

    def counters(self, down_base: int, up_next: int) -> None:
        """Where the two link counters stand (the bootstrap answer): take only newer downs,
        and count ups on from where the world is."""
        self.down_guard = LinkGuard(down_base)
        self.up_ctr = up_next - 1

    def up(
        self, msg: Hello | Beat | Pose | Command | Decided | Widen | Bye, *, beat: bool = False
    ) -> None:
        body = encode(msg)
        with self._up_lock:
            if beat and (not self._beating or time.monotonic() - self._last_up < BEAT_PERIOD):
                return  # a heartbeat only while beating, and only after a silence
            self._last_up = time.monotonic()
            if self.key is None:
                self.bus.publish(self.up_key, body)
            else:
                self.up_ctr += 1
                self.bus.publish(
                    self.up_key, seal_counted(self.key, self.up_key, self.up_ctr, body)
                )
        self.stats["sent"] += 1 if isinstance(msg, Pose | Decided) else 0  # poses sent

    def beat_if_idle(self) -> None:
        """(Heartbeat thread.) An authenticated heartbeat if nothing was sent for
        BEAT_PERIOD. Every message counts as one."""
        self.up(Beat(self.robot), beat=True)

    def stop_beating(self) -> None:
        """No heartbeat from now on (one under way ends first: then the session may close)."""
        with self._up_lock:
            self._beating = False

    def on_down(self, box: Mailbox[bytes]) -> Callable[[str, bytes], None]:
        """The callback that puts what the world sends into ``box``, once its tag and counter
        are checked (on the transport's thread)."""
        guard, down = self.down_guard, self.down_key

        def take(k: str, payload: bytes) -> None:
            if self.key is None:
                body: bytes | None = payload
            else:
                opened = unseal_counted(self.key, down, payload)
                body = None if opened is None else opened[1]
                if opened is not None and not guard.take(opened[0]):
                    self.stats["replayed_link"] += 1  # a replay: never queued
                    return
            if body is None:
                self.stats["unauthenticated"] += 1
                if self.stats["unauthenticated"] in (1, 10, 100, 1000, 10_000, 100_000):
                    log.warning(
                        "robot %d: dropped %d messages on %s with a missing or wrong tag",
                        self.robot,
                        self.stats["unauthenticated"],
                        down,
                    )
                return
            box.put(body, len(body))

        return take


class _Heart:
    """One thread per process sends the heartbeat of every link in it that has sent
    nothing for BEAT_PERIOD. A thread, not a task: an agent's event loop may be busy for a
    while (its first decision builds its plans; a lockstep decision runs on the loop), and
    that must not look like death. It dies with the process, which is what it testifies."""

    def __init__(self) -> None:
        self._links: set[Link] = set()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def add(self, link: Link) -> None:
        with self._lock:
            self._links.add(link)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="dsd-heart", daemon=True)
                self._thread.start()

    def remove(self, link: Link) -> None:
        with self._lock:
            self._links.discard(link)
        link.stop_beating()

    def _run(self) -> None:
        while True:
            time.sleep(BEAT_PERIOD / 2)  # a period, not a synchronisation
            with self._lock:
                links = list(self._links)
            for a in links:
                try:
                    a.beat_if_idle()
                except Exception:  # one agent's closing session must not stop the others'
                    log.debug("robot %d: heartbeat not sent", a.robot, exc_info=True)


HEART = _Heart()
