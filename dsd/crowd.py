"""The robots a robot knows, indexed by place, so that a decision looks only at those near it.

A :class:`Crowd` holds one :class:`~dsd.decision.RobotView` per robot as arrays (ids, cells,
cell centres, positions, uncertainties, on the VGVD or not) and answers "which robots stand
within this distance of this point" from a list sorted by x: a binary search for the strip
``|x - x0| < radius``, then an exact test on the strip. A decision asks only about the
distances that can change it (the collision rule's reach, the region of the map its search
reached), so its cost follows its neighbourhood, not the number of robots known.

The reference engine builds one crowd per iteration and every robot queries it, leaving
itself out; an agent builds one from its own knowledge.

A *shared* crowd is one that every robot deciding from it knows entirely (the reference
engine's perfect information). Then a robot's own GGVD* cell, computed from itself and the
robots on the VGVD it knows, is its cell in the one tessellation of all the crowd's robots
on the VGVD (the neighbour filter of :mod:`dsd.neighbours` is exact, and labels are
canonical), so :meth:`Crowd.own_cells` computes that tessellation once for every robot.
Sums run in flat order per robot in both, so the gradients and cell costs are bit-equal.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .dijkstra import Gradient, cell_sums, line_25, search, source_ranks
from .environment import Environment
from .errors import GraphError

if TYPE_CHECKING:
    from .decision import RobotView

__all__ = ["Crowd", "OwnCell", "OwnCells", "StepCell"]


#: crowds of at most this many robots answer place queries by testing every robot
_SMALL = 32


class Crowd:
    """Robot views on ``env`` with place queries (see the module docstring).

    Raises
    ------
    GraphError
        If a view's cell is not a ``(row, col)`` pair inside the grid, or two views share
        an id.
    """

    # what depends on the robots' ids and cells only (:meth:`_place`, :meth:`_same_cells`)
    ids: NDArray[np.int64]
    rc: NDArray[np.int64]
    flat: NDArray[np.int64]
    centres: NDArray[np.float64]
    on_vgvd: NDArray[np.bool_]
    count_on_vgvd: int
    all_on_vgvd: bool
    index: dict[int, int]

    def __init__(
        self,
        env: Environment,
        views: Sequence[RobotView],
        *,
        shared: bool = False,
        partial: bool = False,
        like: Crowd | None = None,
    ) -> None:
        n = len(views)
        self.env = env
        self.shared = shared
        #: the robot deciding from it may not know every robot (only those near it): then no
        #: answer may rest on a statement about every robot (see :meth:`watch`)
        self.partial = partial
        # what the decisions under way read: (x, y, metres) per :meth:`watch`, innermost last
        self._watch: list[list[float]] = []
        self._quiet = 0
        self._cells: OwnCells | None = None
        #: answers that depend only on this snapshot, kept for the robots deciding from it
        self.memo: dict[object, object] = {}
        self.views = list(views)
        ids = [v.id for v in views]
        cells = [v.cell for v in views]
        self._ids_cells = (ids, cells)
        if like is not None and like.env is env and like._ids_cells == self._ids_cells:
            self._same_cells(like)
        else:
            self._rows: list[tuple[int, int, int]] | None = None
            self._on_list: list[bool] | None = None
            self._dist: dict[tuple[float, float, bool], list[float]] = {}
            self._place(ids, cells)
        pos = [v.position for v in views]
        if None in pos:
            self.xy = self.centres.copy()
            for k, p in enumerate(pos):
                if p is not None:
                    self.xy[k] = p
        else:
            self.xy = np.array(pos, dtype=np.float64).reshape(n, 2)
        unc = [float(v.uncertainty) for v in views]
        self.uncertainty = np.array(unc, np.float64).reshape(n)
        self.max_uncertainty = max(unc) if n else 0.0
        self._strip: tuple[NDArray[np.int64], NDArray[np.float64], float] | None = None
        self._cols: dict[bool, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}

    def _same_cells(self, like: Crowd) -> None:
        """What depends on the robots' ids and cells only, from a crowd of the same robots
        in the same cells (an agent's last decision's: its neighbours moved within their
        cells, or not at all): the arrays (read-only, shared), the index, and the answers
        to place queries about cell centres."""
        self.ids, self.rc, self.flat, self.centres = like.ids, like.rc, like.flat, like.centres
        self.on_vgvd, self.count_on_vgvd = like.on_vgvd, like.count_on_vgvd
        self.all_on_vgvd, self.index = like.all_on_vgvd, like.index
        self._rows, self._on_list = like._rows, like._on_list
        self._dist = {at: d for at, d in like._dist.items() if not at[2]}

    def _place(self, ids: list[int], cells: Sequence[object]) -> None:
        """The ids, cells (validated), flat vertices, centres and VGVD flags as arrays."""
        env, n = self.env, len(ids)
        self.ids = np.array(ids, np.int64).reshape(n)
        R, C = env.shape
        if all(
            type(c) is tuple and len(c) == 2 and type(c[0]) is int and type(c[1]) is int
            and 0 <= c[0] < R and 0 <= c[1] < C
            for c in cells
        ):  # fmt: skip
            self.rc = np.array(cells, np.int64).reshape(n, 2)
        else:  # anything but a pair of ints in the grid: as exact integers in the grid?
            try:
                exact = np.array(cells, dtype=np.float64).reshape(n, 2)
            except (TypeError, ValueError):
                for v in self.views:
                    env.check_cell(v.cell, f"robot {v.id} cell")  # raises, naming the robot
                raise
            self.rc = exact.astype(np.int64)
            r, c = self.rc[:, 0], self.rc[:, 1]
            if n and not (
                (self.rc == exact).all() and r.min() >= 0 and c.min() >= 0
                and r.max() < R and c.max() < C
            ):  # fmt: skip
                for v in self.views:
                    env.check_cell(v.cell, f"robot {v.id} cell")  # raises, naming the first
        rows, cols = self.rc[:, 0], self.rc[:, 1]
        self.flat = rows * C + cols
        self.centres = env.centres(self.rc)
        self.on_vgvd = env.vgvd[rows, cols]
        self.count_on_vgvd = int(np.count_nonzero(self.on_vgvd))
        self.all_on_vgvd = self.count_on_vgvd == n
        self.index = {int(i): k for k, i in enumerate(ids)}
        if len(self.index) != n:
            dup = sorted({int(i) for i in self.ids if (self.ids == i).sum() > 1})
            raise GraphError(f"robot ids must be distinct, got {dup} more than once")
        for a in (self.ids, self.rc, self.flat, self.centres, self.on_vgvd):
            a.flags.writeable = False  # a later crowd of the same cells shares them

    def _by_x(self) -> tuple[NDArray[np.int64], NDArray[np.float64], float]:
        """The robots in order of x, their x, and how far a position may be from its cell
        centre (localisation noise, motion): the strip of a large crowd's place queries."""
        if self._strip is None:
            by_x = np.argsort(self.centres[:, 0], kind="stable")
            off = self.xy - self.centres
            offset = float(np.sqrt((off * off).sum(axis=1)).max()) if len(self.views) else 0.0
            self._strip = (by_x, self.centres[by_x, 0], offset)
        return self._strip

    def __len__(self) -> int:
        return len(self.views)

    # -- what a decision read -----------------------------------------------------------
    def watch(self, point: NDArray[np.float64]) -> None:
        """Start measuring how far from ``point`` what is computed reads: every place query
        (and every :meth:`note`) widens the measure to the farthest point its disc reaches;
        an answer about every robot (:meth:`others`, :meth:`own_cells`) makes it infinite.
        A robot farther than the measure from ``point`` cannot change what was computed
        (the answers that read it are exact bounds), which is what lets a robot hear only
        the robots near it (:attr:`dsd.decision.Decision.reach`). Nested: :meth:`unwatch`
        ends the innermost and adds what it read to the one around it."""
        self._watch.append([float(point[0]), float(point[1]), 0.0])

    def unwatch(self) -> float:
        """End the innermost :meth:`watch`: metres from its point that were read."""
        x, y, far = self._watch.pop()
        if self._watch and not self._quiet:
            self.note(np.array((x, y)), far)
        return far

    def note(self, point: NDArray[np.float64], radius: float) -> None:
        """Count as read every robot closer than ``radius`` to ``point`` (an answer computed
        from the robots it found there: a kept plan's reach, say)."""
        if not self._watch or self._quiet:
            return
        top = self._watch[-1]
        far = math.hypot(float(point[0]) - top[0], float(point[1]) - top[1]) + float(radius)
        if far > top[2]:
            top[2] = far

    def quiet(self, on: bool) -> None:
        """Stop (``on``) or resume counting reads: the queries of a computation whose answer
        states its own reach, which the caller notes instead (a plan's, say)."""
        self._quiet += 1 if on else -1

    def near(
        self,
        point: NDArray[np.float64],
        radius: float,
        *,
        exclude: Iterable[int] = (),
        by: str = "cell",
        on_vgvd: bool = False,
    ) -> NDArray[np.int64]:
        """Indices, in crowd order, of the robots whose cell centre (``by="cell"``) or
        position (``by="position"``) is closer than ``radius`` to ``point``, but the ids in
        ``exclude``; only those on the VGVD with ``on_vgvd``."""
        if self._watch and not self._quiet:
            self.note(point, radius)
        x0, y0 = float(point[0]), float(point[1])
        if len(self.views) <= _SMALL:  # the strip would save less than it costs
            # every robot's distance from the point, kept: a decision asks about a few points
            # (its cell centre, its position) at several radii; a few robots are tested in
            # Python faster than numpy's calls are made
            at = (x0, y0, by == "position")
            dist = self._dist.get(at)
            if dist is None:
                pts = self.xy if by == "position" else self.centres
                dist = self._dist[at] = np.hypot(pts[:, 0] - x0, pts[:, 1] - y0).tolist()
            skip = {self.index.get(int(i)) for i in exclude}
            if on_vgvd:
                on = self._on_list
                if on is None:
                    on = self._on_list = self.on_vgvd.tolist()
                out = [j for j, d in enumerate(dist) if d < radius and on[j] and j not in skip]
            else:
                out = [j for j, d in enumerate(dist) if d < radius and j not in skip]
            return np.array(out, np.int64).reshape(len(out))
        by_x, xs, offset = self._by_x()
        wide = radius + (offset if by == "position" else 0.0)
        px, py = self._xs_ys(by == "position")
        drop = [j for j in (self.index.get(int(i)) for i in exclude) if j is not None]
        return K.near_in_strip(
            by_x, xs, px, py, self.on_vgvd, x0, y0, float(radius), wide, on_vgvd,
            np.array(drop, np.int64),
        )  # fmt: skip

    def _xs_ys(self, position: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The x and y of the robots' positions (``position``) or cell centres, contiguous."""
        got = self._cols.get(position)
        if got is None:
            pts = self.xy if position else self.centres
            got = self._cols[position] = (
                np.ascontiguousarray(pts[:, 0]),
                np.ascontiguousarray(pts[:, 1]),
            )
        return got

    def all_near(
        self, point: NDArray[np.float64], radius: float, *, by: str = "cell", exact: bool = False
    ) -> bool:
        """Whether every robot closer than ``radius`` to ``point`` (as :meth:`near`) stands on
        the VGVD and, with ``exact``, is known exactly (no position uncertainty)."""
        idx = self.near(point, radius, by=by)
        if not bool(self.on_vgvd[idx].all()):
            return False
        return not exact or not bool(self.uncertainty[idx].any())

    def others(self, exclude: Iterable[int], *, on_vgvd: bool = False) -> NDArray[np.int64]:
        """Indices, in crowd order, of every robot but the ids in ``exclude``; only those on
        the VGVD with ``on_vgvd``."""
        self.note(np.zeros(2), math.inf)
        keep = self.on_vgvd.copy() if on_vgvd else np.ones(len(self.views), bool)
        for i in exclude:
            j = self.index.get(int(i))
            if j is not None:
                keep[j] = False
        return np.flatnonzero(keep)

    def own_cells(self, gradient: Gradient = "line17") -> OwnCells:
        """The GGVD* cells of the crowd's robots on the VGVD, from one search (shared crowds;
        see the module docstring), with gradients of the given form. Computed on first use."""
        self.note(np.zeros(2), math.inf)
        if self._cells is None or self._cells.gradient_form != gradient:
            self._cells = OwnCells(self.env, self, gradient)
        return self._cells

    def tessellation(self) -> OwnCells:
        """:meth:`own_cells` in whichever gradient form it was last computed (its cells and
        labels are the same in both)."""
        return self._cells if self._cells is not None else self.own_cells()

    def seen(self, idx: NDArray[np.int64]) -> tuple[tuple[int, int, int], ...]:
        """``(id, row, col)`` of the robots ``idx``, sorted by id: what a plan depended on
        (equal exactly when the robots and their cells are)."""
        rows = self._rows
        if rows is None:
            rows = self._rows = [
                (i, r, c) for i, (r, c) in zip(self.ids.tolist(), self.rc.tolist(), strict=True)
            ]
        return tuple(sorted([rows[j] for j in idx.tolist()]))


class OwnCells:
    """The tessellation of a crowd's robots on the VGVD, per robot: its cell's vertices (flat,
    increasing) and their d*, its gradient ``I`` (line 17 or eq. 12), next cell (line 25) and
    cell cost, as :class:`~dsd.dijkstra.DijkstraResult` gives them for one robot."""

    def __init__(self, env: Environment, crowd: Crowd, gradient: Gradient = "line17") -> None:
        on = np.flatnonzero(crowd.on_vgvd)
        self._env = env
        self.gradient_form = gradient
        self._row = {int(crowd.ids[k]): i for i, k in enumerate(on.tolist())}
        self._cells = [(int(crowd.rc[k, 0]), int(crowd.rc[k, 1])) for k in on.tolist()]
        self._far: NDArray[np.float64] | None = None
        if on.size == 0:
            return
        res = search(env, self._cells, ranks=source_ranks(env, self._cells, crowd.ids[on].tolist()))
        verts = np.flatnonzero(res.done & (res.owner >= 0))
        owner = res.owner[verts]
        dist = res.dist[verts]
        src = crowd.flat[on]
        costs, grads = cell_sums(env, verts, owner, res.first[verts], dist, src, gradient)
        self._owner = np.full(env.shape[0] * env.shape[1], -1, np.int64)
        self._owner[verts] = owner
        self._grid_dist = res.dist  # every vertex's label: d* to its owner (ticks)
        self._flat = crowd.flat[on]
        self._ids = crowd.ids[on]
        self._scratch: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]] | None = None
        self._pts = crowd.centres[on]
        by = np.argsort(owner, kind="stable")  # each robot's vertices together, in flat order
        self._verts, self._dist = verts[by], dist[by]
        bounds = np.searchsorted(owner[by], np.arange(on.size + 1))
        self._span = bounds
        self._costs = costs * env.cell_area
        self._grads = grads

    def of(self, robot: int) -> OwnCell:
        """Robot ``robot``'s cell (it must stand on the VGVD)."""
        i = self._row[robot]
        a, b = int(self._span[i]), int(self._span[i + 1])
        grad = np.array(self._grads[i])
        return OwnCell(
            self._env,
            self._verts[a:b],
            self._dist[a:b],
            grad,
            line_25(self._env, self._cells[i], grad),
            float(self._costs[i]),
            self._touching(i),
        )

    def at_step(self, robot: int, step: tuple[int, int]) -> StepCell:
        """Robot ``robot``'s cell were it at ``step``, every other robot staying, and the
        nearest other robot of every vertex of its cell here (:func:`dsd._kernels.
        cell_at_step`: the labels a search from the robot at ``step`` and the others gives,
        bit for bit, at a cost of the two cells rather than of the search)."""
        env = self._env
        i = self._row[robot]
        a, b = int(self._span[i]), int(self._span[i + 1])
        vk = self._verts[a:b]
        if self._scratch is None:
            V = env.shape[0] * env.shape[1]
            self._scratch = (
                np.full(V, -1, np.int64),
                np.full(V, K.INF, np.int64),
                np.zeros(V, np.bool_),
            )
        pos, sd, done = self._scratch
        cell, dist, od, oo, border = K.cell_at_step(
            env.shape[1], env.edges.ravel(), env.vgvd.ravel(), env.ticks, vk, self._grid_dist,
            self._owner, self._flat, self._ids, i, env.flat(step), pos, sd, done,
        )  # fmt: skip
        return StepCell(self, vk, cell, dist, od, oo, border)

    def _touching(self, i: int) -> float:
        """Metres to the farthest robot whose cell touches robot ``i``'s (along an edge):
        with the robots that could claim part of it, all its cell depends on."""
        if self._far is None:  # for every robot at once, from every edge between two cells
            env = self._env
            C = env.shape[1]
            far = np.zeros(len(self._pts))
            ed = env.edges.ravel()[self._verts]
            for k in range(8):
                has = (ed >> k) & 1 == 1
                a = self._owner[self._verts[has]]
                b = self._owner[self._verts[has] + int(K.DIR_DR[k]) * C + int(K.DIR_DC[k])]
                two = (b >= 0) & (b != a)
                a, b = a[two], b[two]
                np.maximum.at(far, a, np.hypot(*(self._pts[b] - self._pts[a]).T))
            self._far = far
        return float(self._far[i])


class _Cell:
    """A robot's cell read like a :class:`~dsd.dijkstra.DijkstraResult`: its vertices (flat,
    increasing) and their d* (ticks, ``_dist``)."""

    _env: Environment
    _verts: NDArray[np.int64]
    _dist: NDArray[np.int64]

    def cell_vertices(self) -> NDArray[np.int64]:
        return self._verts

    def cell_distances(self) -> NDArray[np.float64]:
        return self._dist.astype(np.float64) * self._env.tick

    def cell_farthest(self) -> int | None:
        return int(self._dist.max()) if self._dist.size else None


class OwnCell(_Cell):
    """One robot's part of :class:`OwnCells`, read like a :class:`~dsd.dijkstra.DijkstraResult`."""

    def __init__(
        self,
        env: Environment,
        verts: NDArray[np.int64],
        dist: NDArray[np.int64],
        gradient: NDArray[np.float64],
        next_cell: tuple[int, int] | None,
        cell_cost: float,
        sources_reach: float,
    ) -> None:
        self._env = env
        self._verts = verts
        self._dist = dist
        self.gradient = gradient
        self.next_cell = next_cell
        self.cell_cost = cell_cost
        #: metres to the farthest robot whose cell touches this one
        self.sources_reach = sources_reach


class StepCell(_Cell):
    """:meth:`OwnCells.at_step`'s answer: the robot's cell at the step (read like a
    :class:`~dsd.dijkstra.DijkstraResult`), the robots owning a vertex next to it, and the
    nearest other robot of any vertex of the robot's cell here or at the step."""

    def __init__(
        self,
        cells: OwnCells,
        here: NDArray[np.int64],
        verts: NDArray[np.int64],
        dist: NDArray[np.int64],
        od: NDArray[np.int64],
        oo: NDArray[np.int64],
        border: NDArray[np.bool_],
    ) -> None:
        self._cells = cells
        self._env = cells._env
        self._here = here
        self._verts = verts
        self._dist = dist
        self._od = od
        self._oo = oo
        #: ids of the robots owning a vertex next to the cell at the step
        self.bordering = frozenset(cells._ids[np.flatnonzero(border)].tolist())

    def nearest_other(
        self, verts: NDArray[np.int64]
    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """For each vertex of ``verts`` (flat, in the robot's cell here or at the step): d*
        (ticks) to the nearest other robot and that robot's id (``INT64_MAX`` and -1 where
        none reaches it), with the crowd's tie-break."""
        here = self._here
        at = np.searchsorted(here, verts)
        inside = at < here.size
        inside[inside] = here[at[inside]] == verts[inside]
        d = self._cells._grid_dist[verts].copy()
        o = self._cells._owner[verts].copy()
        d[inside] = self._od[at[inside]]
        o[inside] = self._oo[at[inside]]
        d[o < 0] = K.INF
        ids = np.where(o >= 0, self._cells._ids[np.maximum(o, 0)], -1)
        return d, ids
