"""The arena: where every robot truly is, and how it moves (the world's kinematics).

Robots are discs of one radius. The world never lets two overlap: a move that would is not
made and is counted as an *interference* (the robots' own rule should have prevented it).

- **Lockstep** (:meth:`Arena.apply_moves`): every robot moves one cell at once; a move whose
  swept disc would touch another's is blocked, and so on until nothing changes.
- **Realtime** (:meth:`Arena.command`, :meth:`Arena.integrate`): each robot drives toward its
  commanded cell at ``speed``, one world tick at a time, along the graph's edges; a robot may
  turn back along the edge it is on, and a command given mid-edge waits for the edge's end.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dsd.environment import Environment
from dsd.record import segment_min_distance

__all__ = ["Arena"]

Cell = tuple[int, int]

#: movers x robots up to which the clear-of-all test loops in Python (numpy's calls on a
#: few points cost more than the arithmetic)
_FEW_PAIRS = 256


class Arena:
    """True cells and positions of ``n`` robots of ``radius`` on ``env``, from ``starts``."""

    def __init__(self, env: Environment, starts: list[Cell], radius: float) -> None:
        self.env = env
        self.radius = radius
        self.cells: list[Cell] = [(int(r), int(c)) for r, c in starts]
        self.xy = env.centres(self.cells)
        self.interferences = 0
        # realtime motion, set by start_realtime: the cell each robot last reached, the cell
        # it drives to, and the command that waits for the end of its edge
        self.at: list[Cell] = []
        self.goal: list[Cell] = []
        self.pending: list[Cell | None] = []
        self._was_blocked: list[bool] = []

    # -- lockstep -------------------------------------------------------------------------
    def apply_moves(self, targets: dict[int, Cell], in_arena: list[int]) -> None:
        """Move robots one cell at once; block any move that would make two discs overlap."""
        old = {i: self.env.centre(self.cells[i]) for i in in_arena}
        new = {i: (self.env.centre(targets[i]) if i in targets else old[i]) for i in old}
        moving = {i for i in targets if targets[i] != self.cells[i]}
        blocked: set[int] = set()
        changed = True
        ids = sorted(old)
        while changed:
            changed = False
            for a_i, a in enumerate(ids):
                for b in ids[a_i + 1 :]:
                    if not ({a, b} & (moving - blocked)):
                        continue
                    d = segment_min_distance(old[a], new[a], old[b], new[b])
                    if d < 2 * self.radius - 1e-9:
                        for r in (a, b):
                            if r in moving and r not in blocked:
                                blocked.add(r)
                                new[r] = old[r]
                                changed = True
        self.interferences += len(blocked)
        for i in moving - blocked:
            self.cells[i] = targets[i]
            self.xy[i] = new[i]

    # -- joining --------------------------------------------------------------------------
    def place(self, i: int, others: list[int]) -> bool:
        """Put robot ``i`` (back) on its cell's centre if its disc fits among ``others``."""
        p = self.env.centre(self.cells[i])
        if others:
            gap = self.xy[others] - p
            if float(np.hypot(gap[:, 0], gap[:, 1]).min()) < 2 * self.radius:
                return False  # its place is taken for now
        self.xy[i] = p
        if self.at:
            self.at[i] = self.goal[i] = self.cells[i]
            self.pending[i] = None
        return True

    def cells_now(self, lockstep: bool) -> list[Cell]:
        """Every robot's cell: the one it stands on (lockstep) or the one of its point."""
        if lockstep:
            return list(self.cells)
        return self.env.cells_of(self.xy)

    # -- realtime -------------------------------------------------------------------------
    def start_realtime(self) -> None:
        self.at = list(self.cells)
        self.goal = list(self.cells)
        self.pending = [None] * len(self.cells)
        self._was_blocked = [False] * len(self.cells)

    def command(self, i: int, target: Cell) -> None:
        """Robot ``i`` is told to drive to ``target`` (a neighbour of its goal, or its goal)."""
        if self.goal[i] == self.at[i]:
            self.goal[i] = target
        elif target == self.at[i]:
            self.at[i], self.goal[i] = self.goal[i], self.at[i]  # turn back along the edge
        else:
            self.pending[i] = target

    def moving(self, ids: list[int]) -> bool:
        return any(self.goal[i] != self.at[i] for i in ids)

    def integrate(self, live: list[int], in_arena: list[int], step_len: float) -> bool:
        """One world tick: every live robot not at its goal drives ``step_len`` toward it.
        Returns whether any robot moved."""
        movers = [i for i in live if self.goal[i] != self.at[i]]
        prop: dict[int, tuple[NDArray[np.float64], float, float]] = {}
        for i in movers:
            g = self.env.centre(self.goal[i])
            d = g - self.xy[i]
            dist = float(math.hypot(d[0], d[1]))
            step = min(step_len, dist)
            prop[i] = (self.xy[i] + (d / dist * step if dist > 0 else 0.0), step, dist)
        # Robots move in id order, each checked against the others where they stand at that
        # moment. A mover clear of every other robot's old *and* new position is clear
        # whatever the order; only the rest need the sequential check.
        sure = self._clear_of_all(in_arena, movers, prop)
        moved = False
        for i in movers:
            q, step, dist = prop[i]
            if not sure[i] and self._clashes(i, q, in_arena):
                if not self._was_blocked[i]:
                    self.interferences += 1
                self._was_blocked[i] = True
                continue
            self._was_blocked[i] = False
            self.xy[i] = q
            moved = True
            if step >= dist - 1e-12:
                self.xy[i] = self.env.centre(self.goal[i])
                self.at[i] = self.goal[i]
                nxt = self.pending[i]
                self.pending[i] = None
                if nxt is not None and (
                    nxt == self.at[i] or nxt in self.env.neighbours(self.at[i])
                ):
                    self.goal[i] = nxt
        for i in in_arena:
            self.cells[i] = self.goal[i] if self.goal[i] != self.at[i] else self.at[i]
        return moved

    def _clear_of_all(
        self,
        live: list[int],
        movers: list[int],
        prop: dict[int, tuple[NDArray[np.float64], float, float]],
    ) -> dict[int, bool]:
        """Movers whose proposed position is clear of every other robot's old and new one."""
        if not movers:
            return {}
        lim = 2 * self.radius - 1e-9
        if len(movers) * len(live) <= _FEW_PAIRS:
            # a few robots: the distances in Python, as :meth:`_clashes` computes them (a
            # mover found clear here is clear there whatever the order)
            xy = self.xy.tolist()
            to = {i: prop[i][0].tolist() for i in movers}
            hypot = math.hypot
            out: dict[int, bool] = {}
            for i in movers:
                qx, qy = to[i]
                out[i] = not any(
                    j != i
                    and (
                        hypot(qx - xy[j][0], qy - xy[j][1]) < lim
                        or (j in to and hypot(qx - to[j][0], qy - to[j][1]) < lim)
                    )
                    for j in live
                )
            return out
        old = self.xy[live]
        new = old.copy()
        pos = {r: k for k, r in enumerate(live)}
        for i in movers:
            new[pos[i]] = prop[i][0]
        q = new[[pos[i] for i in movers]]
        d_old = np.hypot(q[:, None, 0] - old[None, :, 0], q[:, None, 1] - old[None, :, 1])
        d_new = np.hypot(q[:, None, 0] - new[None, :, 0], q[:, None, 1] - new[None, :, 1])
        near: NDArray[np.bool_] = (d_old < lim) | (d_new < lim)
        for m, i in enumerate(movers):
            near[m, pos[i]] = False  # not against itself
        ok = np.logical_not(near.any(axis=1)).reshape(-1)
        return {i: bool(ok[m]) for m, i in enumerate(movers)}

    def _clashes(self, i: int, q: NDArray[np.float64], live: list[int]) -> bool:
        for j in live:
            if j != i:
                e = q - self.xy[j]
                if math.hypot(e[0], e[1]) < 2 * self.radius - 1e-9:
                    return True
        return False
