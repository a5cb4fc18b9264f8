"""Scoped delivery: each robot hears the robots that can change its decision, not everyone.

A decision states how far from the robot it read (:attr:`dsd.decision.Decision.reach`): a
robot farther away could not have changed it. The robot sends that with its command, and
from then on the world delivers it only the poses within its *scope*: that reach plus
:func:`scope_slack`, the motion and growth to come before its next decision, around where
the robot was last. Copies per pose follow the robots' neighbourhoods, not their number.

Exact, not approximate: every deliver says the scope it was cut to (``scope``, ``centre``),
and which robots the robot knew and must now forget because they left it (``gone``). With
perfect links a robot then knows the newest pose of every robot within its scope, which is
what it would know of them hearing everyone; it decides from that (``partial``: no part of
the decision rests on a statement about every robot) and checks that its decision read no
farther than the scope. If it did, it asks for more (``widen``, under the lockstep and
virtual clocks, answered at once from the newest poses) and decides again; so its decision
is the one it makes knowing every robot. Under the realtime clock, where nothing waits, the
decision stands and is counted (``scope_short``).

Robots that stopped sending (crashed, frozen) are known by their last pose, as everyone
knows them hearing everyone: a robot that comes within reach of one's last pose is told it,
with its time, and forgets it when it would have.

**Lossy links** (:func:`lossy_scopable`: a memoryless loss model, delay, duplicates, no
range, partitions or line of sight, no robot faults, the lockstep or virtual clock). A
copy's fate and delay are a pure function of its link and the sender's pose counter
(:meth:`agents.channel.Channel.arrivals`), so the world need not make every copy to know
what each robot would know hearing everyone: for robot ``i`` and a robot ``j`` near it, the
newest (highest ``seq``) of ``j``'s poses whose copy to ``i`` survives and has arrived,
if it is young enough not to have expired at ``i`` (``neighbour_timeout``; the start,
which every robot knows, counts as delivered). That pose, not ``j``'s newest, decides
whether ``j`` is in ``i``'s scope: it lies within the timeout's motion of ``j``'s newest,
which bounds the search. A robot is then told, of the robots whose pose as it would know
it lies within its scope, exactly that pose: what it would know of them hearing everyone,
so its decisions are those of full knowledge under the same losses, as with perfect links.
Each sender's poses are kept for the timeout.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from dsd.clocks import clock_spec
from dsd.loss import LOSS_MODELS
from dsd.scenario import FaultsSpec

from .messages import Pose, PoseCopy

__all__ = ["Fates", "Scoped", "lossy_scopable", "read_from", "scopable", "scope_slack"]


def scope_slack(cell_size: float) -> float:
    """Metres added to a robot's last decision's reach to make its scope: the two robots of a
    pair move a diagonal step each before the next decision, and the next decision may read
    a little farther than the last (8 cells: on the 100-robot floor of
    ``bench/bench_runtime.py``, 1 decision in N asked to widen; see docs/scaling.md)."""
    return 8.0 * cell_size


def read_from(
    reach: float, xy: tuple[float, float], centre: tuple[float, float], cell_size: float
) -> float:
    """Metres from a scope's ``centre`` that a decision taken at ``xy`` read, its
    :attr:`~dsd.decision.Decision.reach` being ``reach``: with how far a robot's cell centre
    (which place queries may use) is from its position. The decision is the one of full
    knowledge if this is less than the scope."""
    return reach + math.dist(xy, centre) + math.sqrt(0.5) * cell_size


def scopable(channel: object) -> bool:
    """Whether a channel's links deliver every copy at once, unchanged, to every robot
    (scoped delivery is exact on them; on lossy ones too where :func:`lossy_scopable`)."""
    f = channel.faults  # type: ignore[attr-defined]
    return bool(
        channel._perfect  # type: ignore[attr-defined]
        and f.range is None
        and not f.partitions
        and not f.line_of_sight
    )


def lossy_scopable(faults: FaultsSpec, clock: str) -> bool:
    """Whether scoped delivery can be exact on links with these faults (module docstring):
    every copy's fate and delay are its own (a memoryless loss model), no robot fault
    changes who hears whom, and the clock waits for a robot that asks for a
    wider scope (lockstep, virtual)."""
    return bool(
        clock_spec(clock).waits
        and LOSS_MODELS[faults.loss.model].memoryless
        and faults.range is None
        and not faults.partitions
        and not faults.line_of_sight
        and not faults.events
    )


@dataclass(frozen=True)
class Fates:
    """What lossy links deliver (module docstring): ``arrivals(srcs, dst, counters,
    sents)`` (when each of those copies first arrives at ``dst``; ``inf``: lost), the
    timeout after which a robot forgets a pose (``window``, in the clock's unit: iterations
    under lockstep, seconds otherwise), and the farthest a robot moves in one unit
    (``motion``, metres)."""

    arrivals: Callable[
        [NDArray[np.int64], int, NDArray[np.int64], NDArray[np.float64]], NDArray[np.float64]
    ]
    window: float
    motion: float
    lockstep: bool
    tick: float = 0.0  # seconds a world tick lasts (the virtual clock)

    def age(self, pose: Pose, k: int) -> float:
        """How old ``pose`` is to a robot at world tick (or iteration) ``k``: under the
        virtual clock a robot ages what it knows from the time of the last tick it was told
        of, ``k`` ticks, not from the moment it decides."""
        return float(k - pose.k) if self.lockstep else k * self.tick - pose.time


class Scoped:
    """The newest pose of every robot, what each robot has been told, and each robot's
    scope (module docstring). ``starts``: each robot's start as every robot knows it before
    it hears anything (cell and centre; None where a robot knows none), ``cell_size``
    metres."""

    def __init__(
        self,
        starts: list[tuple[tuple[int, int], tuple[float, float]] | None],
        cell_size: float,
        fates: Fates | None = None,
    ) -> None:
        n = self.n = len(starts)
        self.fates = fates
        # lossy links: each sender's poses young enough to be known, with their counters
        self.history: dict[int, deque[tuple[int, Pose, float]]] = {}
        # per sender: each copy's arrival once drawn, by (counter, receiver)
        self._drawn: dict[int, dict[tuple[int, int], float]] = {}
        self.slack = scope_slack(cell_size)
        # half a cell's diagonal: how far a robot's cell centre (which a decision's place
        # queries may use) is from its position
        self.off = math.sqrt(0.5) * cell_size
        # the starts, as poses sent at time 0 (seq 0; a robot's own poses count from 2**16):
        # a robot that never sends is known by its start, as everyone knows it hearing
        # everyone
        self.last: dict[int, Pose] = {
            j: Pose(j, 0, 0, 0.0, s[0], s[1]) for j, s in enumerate(starts) if s is not None
        }
        self.start = dict(self.last)
        self._starts = sorted(self.last)
        self.reach = [math.inf] * n
        self.heard: list[dict[int, int]] = [{} for _ in range(n)]
        # the scope and centre each robot was last told (a deliver with nothing new in it
        # need not be sent under the realtime clock while they stay)
        self.told: list[tuple[float | None, tuple[float, float] | None]] = [(None, None)] * n
        self._tree: tuple[cKDTree, list[int]] | None = None
        self._posted: set[int] = set()  # robots whose pose came since the last cut_all
        self._fresh: set[int] = set()  # robots to be cut whole at the next cut_all
        self.copies = 0  # poses sent to a robot (each is one copy)
        self.widened = 0
        self.gone = 0
        for i in range(n):
            self.reset(i)

    def reset(self, i: int) -> None:
        """Robot ``i`` (re)joins: it knows every robot's start (as seq 0), and hears everyone
        until its first decision says how far it reads."""
        self.heard[i] = {j: 0 for j in self._starts if j != i}
        self.reach[i] = math.inf
        self._fresh.add(i)

    def post(self, pose: Pose, sent: float = 0.0, counter: int = 0) -> None:
        """Robot ``pose.robot``'s newest pose, routed at ``sent`` (to whoever it is in scope
        of); ``counter``: the channel's count of it (:meth:`agents.channel.Channel.count`),
        which keys its copies' draws on lossy links."""
        if self.fates is not None:
            j = pose.robot
            kept = self.history.setdefault(j, deque())
            kept.append((counter, pose, sent))
            f = self.fates
            while len(kept) > 1 and f.age(kept[0][1], pose.k) > f.window:
                kept.popleft()  # expired wherever it went, whenever the robots decide
            drawn = self._drawn.get(j)
            if drawn is not None and len(drawn) > 64 * (len(kept) + 4):
                oldest = kept[0][0]  # the copies of poses no robot can know any more go
                self._drawn[j] = {key: v for key, v in drawn.items() if key[0] >= oldest}
        old = self.last.get(pose.robot)
        if old is None or pose.seq > old.seq:
            self.last[pose.robot] = pose
            self._tree = None
            self._posted.add(pose.robot)

    def decided(self, i: int, reach: float | None) -> None:
        """Robot ``i``'s last decision read ``reach`` metres (None: no bound)."""
        self.reach[i] = math.inf if reach is None else float(reach)

    def centre(self, i: int, fallback: tuple[float, float]) -> tuple[float, float]:
        """Where robot ``i``'s scope is centred: its last pose (``fallback`` before one)."""
        p = self.last.get(i)
        return fallback if p is None else p.xy

    def scope(self, i: int) -> float:
        """Robot ``i``'s scope, metres (``inf``: everyone)."""
        return self.reach[i] + self.off + self.slack

    def _senders(self, centre: tuple[float, float], radius: float) -> list[int]:
        if self._tree is None:
            ids = sorted(self.last)
            pts = np.array([self.last[j].xy for j in ids], np.float64).reshape(len(ids), 2)
            self._tree = (cKDTree(pts), ids)
        tree, ids = self._tree
        if not ids:
            return []
        if not math.isfinite(radius):
            return ids
        # a robot exactly at the scope's edge is outside it (the robot tests ``<``)
        return [ids[k] for k in tree.query_ball_point(centre, radius)]

    def _tell(
        self, heard: dict[int, int], inside: set[int], known: dict[int, Pose] | None = None
    ) -> list[PoseCopy]:
        """The newest poses (or those ``known``) of the robots ``inside`` that a robot has
        not heard (``heard``: what it has, updated), in id order."""
        out: list[PoseCopy] = []
        for j in sorted(inside):
            p = self.last[j] if known is None else known[j]
            if heard.get(j) != p.seq:
                heard[j] = p.seq
                out.append((p.robot, p.seq, p.k, p.time, p.cell, p.xy))
        return out

    def _arrivals_to(self, i: int, rows: list[tuple[int, int, Pose, float]]) -> list[float]:
        """When each copy of ``rows`` (sender, counter, pose, sent) reaches robot ``i``
        (``inf``: lost): drawn once per copy, the ones not yet drawn in one call."""
        f = self.fates
        assert f is not None
        out: list[float] = []
        fresh: list[int] = []  # the rows not drawn yet
        for n, (j, counter, _p, _s) in enumerate(rows):
            got = self._drawn.setdefault(j, {}).get((counter, i))
            out.append(math.nan if got is None else got)
            if got is None:
                fresh.append(n)
        if fresh:
            at = f.arrivals(
                np.array([rows[n][0] for n in fresh], np.int64),
                i,
                np.array([rows[n][1] for n in fresh], np.int64),
                np.array([rows[n][3] for n in fresh], np.float64),
            ).tolist()
            for n, a in zip(fresh, at, strict=True):
                j, counter = rows[n][0], rows[n][1]
                self._drawn[j][(counter, i)] = out[n] = a
        return out

    def _inside_lossy(
        self, i: int, centre: tuple[float, float], scope: float, k: int, now: float
    ) -> dict[int, Pose]:
        """Lossy links: the robots whose pose as ``i`` would know it lies within ``scope``
        of ``centre``, with that pose: of each robot near, the newest of its poses not yet
        expired whose copy to ``i`` has arrived (its start if none). A known pose lies
        within the timeout's motion of its robot's newest, so only the robots that near are
        asked; their copies' arrivals are drawn newest first, one round per age, each round
        in one call."""
        f = self.fates
        assert f is not None
        finite = math.isfinite(scope)
        near = [
            j
            for j in self._senders(centre, scope + f.window * f.motion if finite else math.inf)
            if j != i
        ]
        known: dict[int, Pose] = {}
        pending, depth = near, 0
        while pending:
            rows: list[tuple[int, int, Pose, float]] = []
            for j in pending:
                kept = self.history.get(j)
                if kept is None or depth >= len(kept):
                    continue
                counter, pose, sent = kept[-1 - depth]
                if f.age(pose, k) <= f.window:
                    rows.append((j, counter, pose, sent))
            if not rows:
                break
            at = self._arrivals_to(i, rows)
            pending = []
            # the first copy that has arrived, newest first, is the newest the robot has (a
            # sender's seq grows with its counter; the robot keeps the highest it got)
            for (j, _c, pose, _s), a in zip(rows, at, strict=True):
                if a <= now + 1e-12:  # as the channel's queue hands it out
                    known[j] = pose
                else:
                    pending.append(j)
            depth += 1
        out: dict[int, Pose] = {}
        for j in near:
            p = known.get(j)
            if p is None:
                p = self.start.get(j)
                if p is None or f.age(p, k) > f.window:
                    continue
            if not finite or math.dist(p.xy, centre) <= scope:
                out[j] = p
        return out

    def cut(
        self,
        i: int,
        centre: tuple[float, float],
        radius: float | None = None,
        *,
        k: int = 0,
        now: float = 0.0,
    ) -> tuple[tuple[PoseCopy, ...], float | None, tuple[int, ...] | None]:
        """What robot ``i``, centred at ``centre``, is to be told now (iteration ``k``, time
        ``now``: lossy links age poses by them): the poses within its scope (or ``radius``)
        that it lacks, the scope (None: everyone) and the robots it knew that are out of it
        (None: none)."""
        scope = self.scope(i) if radius is None else radius
        heard = self.heard[i]
        if self.fates is None:
            inside = set(self._senders(centre, scope))
            inside.discard(i)
            out = self._tell(heard, inside)
        else:
            known = self._inside_lossy(i, centre, scope, k, now)
            inside = set(known)
            out = self._tell(heard, inside, known)
        gone = [j for j in heard if j not in inside]
        for j in gone:
            del heard[j]
        self.copies += len(out)
        self.gone += len(gone)
        finite = math.isfinite(scope)
        return tuple(out), (scope if finite else None), (tuple(gone) if gone else None)

    def cut_all(
        self, ids: list[int], centres: dict[int, tuple[float, float]]
    ) -> dict[int, tuple[tuple[PoseCopy, ...], float | None, tuple[int, ...] | None]]:
        """:meth:`cut` for every robot of ``ids`` (each centred at ``centres[i]``) at once, as
        the realtime clock delivers at every world tick: a robot whose scope and centre are
        those it was last told need hear only of the robots whose pose came since (in its
        scope: the new pose; out of it, but heard: gone), which one query over those poses
        finds; the others are cut whole. The answers are those of :meth:`cut`."""
        assert self.fates is None, "lossy links are scoped under the waiting clocks only"
        posted = sorted(self._posted)
        self._posted = set()
        skipped = set(range(self.n)).difference(ids)
        self._fresh |= skipped  # (they missed these poses: cut whole when next cut)
        out: dict[int, tuple[tuple[PoseCopy, ...], float | None, tuple[int, ...] | None]] = {}
        rest: list[int] = []
        for i in ids:
            scope = self.scope(i)
            finite = math.isfinite(scope)
            told = (scope if finite else None, centres[i] if finite else None)
            if i in self._fresh or self.told[i] != told:
                self._fresh.discard(i)
                out[i] = self.cut(i, centres[i])
                self.told[i] = told
            elif posted:
                rest.append(i)
            else:
                out[i] = ((), told[0], None)
        if not rest:
            return out
        pts = np.array([self.last[j].xy for j in posted], np.float64).reshape(len(posted), 2)
        at = np.array([centres[i] for i in rest], np.float64).reshape(len(rest), 2)
        radii = np.array([self.scope(i) for i in rest], np.float64)
        radii[~np.isfinite(radii)] = 1e300
        near = cKDTree(pts).query_ball_point(at, radii)
        for i, hits in zip(rest, near, strict=True):
            heard = self.heard[i]
            inside = {posted[k] for k in hits}
            inside.discard(i)
            poses = self._tell(heard, inside)
            gone = [j for j in posted if j not in inside and j in heard]
            for j in gone:
                del heard[j]
            self.copies += len(poses)
            self.gone += len(gone)
            out[i] = (tuple(poses), self.told[i][0], tuple(gone) if gone else None)
        return out
