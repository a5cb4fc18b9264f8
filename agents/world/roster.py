"""The roster: which robots are in the run, and the evidence that their agents live.

Each robot is in one state: ``up`` (in the arena and talking), ``frozen`` (in the arena,
silent: a scheduled fault), ``absent`` (not joined yet: a late join) or ``down`` (crashed).
A robot is crashed when its liveliness token goes and its agent says nothing authenticated
for a moment after (``LEAVE_CONFIRM``: a stranger can make a token seem to go), when its agent
has sent nothing authenticated for ``BEAT_LEASE`` (a stranger may hold a token with its name,
but cannot forge its tag), or by a scheduled crash. Scheduled faults (``faults.robots``)
freeze, unfreeze, crash, restart and late-join robots; robots the launcher owns are started
and killed through an :class:`Actuator`.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Protocol

from dsd.scenario import LIFECYCLE, FaultsSpec

from .arena import Arena

__all__ = ["BEAT_LEASE", "LEAVE_CONFIRM", "WAITED_BEAT_LEASE", "Actuator", "Roster"]

# seconds without an authenticated message after which a robot is crashed; its agent sends a
# heartbeat when it has sent nothing for BEAT_PERIOD (agents.robot), and its liveliness token
# (1 s lease) remains the fast path when nobody masks it. The lease only runs while the world
# itself runs: after a pause of its own loop (which also holds up agents that are tasks in
# it) every robot gets a fresh lease.
BEAT_LEASE = 0.8
# Under the lockstep and virtual clocks the world waits for every robot anyway, and a robot
# lost for a slow process changes the run: an agent process starved of CPU on a loaded
# machine (20 processes on 2 cores did it) must not be taken for dead after 0.8 s. A
# masked crash (a stranger holding the token) is still found well before a 10 s step
# timeout.
WAITED_BEAT_LEASE = 3.0
BEAT_CHECK = 0.1  # seconds between looks at the heartbeats
# A robot's liveliness token going is a hint, never proof (issue 34): a stranger who declares
# and withdraws a token of that name makes Zenoh deliver the withdrawal to sessions in the
# world's process although the agent's own token is still there. So a token that goes only
# shortens the robot's lease: it is crashed if nothing authenticated arrives from it within
# this share of its heartbeat lease after the token went (0.4 s realtime, 1.5 s lockstep and
# virtual), where a live agent sends something every 0.1-0.15 s.
LEAVE_CONFIRM = 0.5
ARENA = ("up", "frozen")  # robot states whose disc is in the arena

log = logging.getLogger("dsd.world")


class Actuator(Protocol):
    """The world's hands on agents the launcher owns (scheduled crash, restart, late join)."""

    def start(self, robot: int) -> None:
        """Start robot ``robot``'s agent (it then bootstraps and says hello)."""

    def kill(self, robot: int) -> None:
        """Stop it at once, as a crash would (SIGKILL for a process)."""


class Roster:
    """States of ``n`` robots under ``faults``; ``channel`` forgets a robot that leaves."""

    def __init__(
        self,
        n: int,
        faults: FaultsSpec,
        *,
        join_timeout: float,
        actuator: Actuator | None,
        channel: Any,
        beat_lease: float = BEAT_LEASE,
    ) -> None:
        self.beat_lease = beat_lease
        self.n = n
        self.join_timeout = join_timeout
        self.actuator = actuator
        self.channel = channel
        first = {e.robot: e.action for e in reversed(faults.events)}
        self.state = ["absent" if first.get(i) == "join" else "up" for i in range(n)]
        self.events = list(faults.events)
        self.hello: set[int] = set()
        self.tokens: set[int] = set()
        self.byes: dict[int, Any] = {}
        self.crashes: list[dict[str, Any]] = []
        self.crash_snapshots: list[dict[str, Any]] = []
        self.fault_log: list[dict[str, Any]] = []
        self.joining: dict[int, float] = {}  # spawned, waiting for its hello: deadline
        self.respawn: dict[int, float] = {}  # start once the old token is gone: deadline
        # when each robot was last heard from by an authenticated message (its heartbeat
        # among them): the evidence of life a stranger cannot forge or mask
        self.heard: dict[int, float] = {}
        # robots whose token went, and when: crashed unless they speak again (LEAVE_CONFIRM);
        # and when each last spoke, frozen or not (a frozen robot's agent still beats)
        self.left: dict[int, float] = {}
        self.said: dict[int, float] = {}
        self.token_hints = 0  # tokens that went of robots that were not gone
        self._beat_checked = time.monotonic()

    # -- who is where ---------------------------------------------------------------------
    def live(self) -> list[int]:
        """Robots in the arena and talking (not frozen)."""
        return [i for i in range(self.n) if self.state[i] == "up"]

    def in_arena(self) -> list[int]:
        """Robots whose disc is in the arena (frozen ones too)."""
        return [i for i, st in enumerate(self.state) if st in ARENA]

    @property
    def alive(self) -> list[bool]:
        """Per robot, whether its disc is in the arena (running or frozen)."""
        return [st in ARENA for st in self.state]

    def initial(self) -> list[int]:
        """Robots whose agents start with the run (not those that join late)."""
        return [i for i in range(self.n) if self.state[i] == "up"]

    def pending_faults(self) -> bool:
        return bool(self.events or self.joining or self.respawn)

    # -- evidence of life -----------------------------------------------------------------
    def heard_from(self, rid: int) -> None:
        """An authenticated message of robot ``rid`` was taken."""
        self.said[rid] = now = time.monotonic()
        if self.state[rid] != "frozen":
            self.heard[rid] = now

    def token_gone(self, rid: int) -> None:
        """Robot ``rid``'s liveliness token went: a hint, to be confirmed by its silence."""
        self.left[rid] = time.monotonic()

    def lost_tokens(self) -> list[int]:
        """Robots in the arena whose token went and that have sent nothing authenticated
        since, for ``LEAVE_CONFIRM`` of their lease (one that spoke since is no longer
        suspect)."""
        now = time.monotonic()
        out = []
        for i, t in list(self.left.items()):
            if self.state[i] not in ARENA or i not in self.hello or self.said.get(i, -1.0) > t:
                del self.left[i]  # spoke after its token went, or is not talking anyway
                self.token_hints += 1
            elif now - t > LEAVE_CONFIRM * self.beat_lease:
                del self.left[i]
                out.append(i)
        return out

    def lost_heartbeats(self) -> list[int]:
        """Talking robots that have sent nothing authenticated for ``beat_lease`` s."""
        now = time.monotonic()
        if now - self._beat_checked > 3 * BEAT_CHECK:
            # the world's own loop was held up: what did not arrive meanwhile says nothing
            for i in self.heard:
                self.heard[i] = max(self.heard[i], now - BEAT_CHECK)
            for i in self.left:
                self.left[i] = max(self.left[i], now - BEAT_CHECK)
        self._beat_checked = now
        return [
            i
            for i in self.live()
            if i in self.hello
            and (last := self.heard.get(i)) is not None
            and now - last > self.beat_lease
        ]

    def crash(self, rid: int, *, cause: str, k: int, now: float, cells: list) -> None:
        """Robot ``rid`` is out; ``cells`` is where everyone stood (survivors' reference
        runs start there)."""
        self.state[rid] = "down"
        self.hello.discard(rid)
        self.channel.drop_receiver(rid)
        when = {"robot": rid, "iteration": k, "time": round(now, 3), "cause": cause}
        self.crashes.append(when)
        self.crash_snapshots.append({**when, "cells": cells, "alive": list(self.alive)})
        log.warning("robot %d left the run (%s) at %s", rid, cause, when)

    # -- scheduled faults -----------------------------------------------------------------
    def fault(self, rid: int, what: str, k: int, now: float) -> None:
        self.fault_log.append({"robot": rid, "event": what, "iteration": k, "time": round(now, 3)})

    def apply_events(self, t: float, arena: Arena, k: int, crash: Any) -> None:
        """Carry out every scheduled robot fault due at clock time ``t``; ``crash(i, cause)``
        takes a robot out."""
        while self.events and self.events[0].at <= t + 1e-12:
            ev = self.events.pop(0)
            i = ev.robot
            # the scenario's table (checked by the loader); a robot whose join or restart
            # failed is still absent or down, and starting it again is the same act
            allowed = LIFECYCLE[ev.action][0]
            if ev.action in ("join", "restart"):
                allowed = ("absent", "down")
            if self.state[i] not in allowed:
                continue  # not in a state for it now (it crashed by itself, say)
            if ev.action == "crash":
                assert self.actuator is not None
                self.actuator.kill(i)
                crash(i, cause="scheduled crash")
                self.fault(i, "crash", k, t)
            elif ev.action == "freeze":
                self.state[i] = "frozen"
                self.channel.drop_receiver(i)  # it gets nothing
                self.fault(i, "freeze", k, t)
            elif ev.action == "unfreeze":
                self.state[i] = "up"
                self.heard[i] = time.monotonic()  # nothing got through while it was frozen
                self.fault(i, "unfreeze", k, t)
            else:  # join, restart: started now, in the arena once it says hello
                self.respawn[i] = time.monotonic() + self.join_timeout
                self.fault(i, f"{ev.action} requested", k, t)
        for i in sorted(self.respawn):
            if i in self.tokens:  # the old incarnation's token is not gone yet
                if time.monotonic() > self.respawn[i]:
                    del self.respawn[i]
                    self.fault(i, "restart failed: the old agent's token never went away", k, t)
                continue
            del self.respawn[i]
            assert self.actuator is not None
            self.hello.discard(i)
            self.actuator.start(i)
            self.joining[i] = time.monotonic() + self.join_timeout
        self.admit(arena, k, t)

    def admit(self, arena: Arena, k: int, now: float) -> None:
        """Let robots that have said hello into the arena, where their disc fits."""
        for i in sorted(self.joining):
            if not (i in self.hello and i in self.tokens):
                if time.monotonic() > self.joining[i]:
                    del self.joining[i]
                    self.fault(i, "join failed: no hello in time", k, now)
                    log.warning("robot %d did not (re)join within the join timeout", i)
                continue
            if not arena.place(i, [j for j in self.in_arena() if j != i]):
                continue  # its place is taken for now: try again later
            del self.joining[i]
            self.state[i] = "up"
            self.heard[i] = time.monotonic()
            self.fault(i, "joined", k, now)
