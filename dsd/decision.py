"""The per-robot decision rule (Algorithm 1), as a pure function.

``decide(env, me, neighbours, rule)`` returns where robot ``me`` goes next from what it knows:

1. **Off the VGVD**: one step along the shortest path to the nearest VGVD cell that no known
   robot occupies, the path avoiding occupied cells (one search from the robot, stopped at
   the first such cell).
2. **On the VGVD**: the modified Dijkstra (Algorithm 2) from the robot and the known
   neighbours that stand on the VGVD, stopped early once the robot's own cell is settled;
   the proposal is line 25's next cell. Only the neighbours that could claim part of the
   robot's cell are passed (:mod:`dsd.neighbours`, an exact filter), so a decision costs the
   robot's neighbourhood, not the map, however many robots it knows.
3. **Dead-band** (``deadband="descent"``, the default). The paper's argmax always moves, so
   at the optimum robots would oscillate between two cells. A gradient step is taken only if
   it lowers the cost of the robot's *current* cell:
   ``sum_{q in GGVD*_i} phi(q) d*(q, p')^2 < sum_{q in GGVD*_i} phi(q) d*(q, p)^2``.
   Holding the partition fixed, every such step lowers H*, and re-partitioning can only
   lower it further (Lloyd's argument), so when every robot knows every VGVD neighbour, H*
   never increases under gradient steps and the robots come to rest in finitely many
   iterations. ``deadband="none"`` is the paper's rule as written.
4. **Collision rule** (Sect. 5.2): if another robot is closer than ``2 r + margin`` (plus its
   position uncertainty), the move is allowed only if its direction has a non-positive
   projection onto the segment toward that robot; otherwise the robot stops. With moves of at
   most one cell per iteration a margin of at least twice the longest step (``2 sqrt(2) s``)
   guarantees no two discs ever overlap in synchronous rounds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .cost import cell_costs
from .dijkstra import search
from .environment import Environment
from .errors import GraphError
from .neighbours import relevant_sources

__all__ = [
    "STAY_MODES",
    "Decision",
    "DecisionRule",
    "PlanCache",
    "RobotView",
    "decide",
    "default_margin",
]

Mode = Literal["to_vgvd", "gradient", "rest", "blocked", "stuck"]
STAY_MODES: frozenset[str] = frozenset({"rest", "blocked", "stuck"})  # decisions not to move


def default_margin(cell_size: float) -> float:
    """Twice the longest one-iteration step: ``2 * sqrt(2) * cell_size``."""
    return 2.0 * math.sqrt(2.0) * cell_size


@dataclass(frozen=True)
class RobotView:
    """What a robot knows of one robot (itself or a neighbour).

    Attributes
    ----------
    id : int
        Robot id (also the tie-break key of the tessellation).
    cell : tuple of int
        ``(row, col)`` of the robot's cell.
    position : tuple of float or None
        ``(x, y)`` metres; ``None`` means the centre of ``cell``.
    uncertainty : float
        Metres the robot may have moved since this was known (stale information): its disc
        is inflated by this much in the collision rule.
    """

    id: int
    cell: tuple[int, int]
    position: tuple[float, float] | None = None
    uncertainty: float = 0.0


@dataclass(frozen=True)
class DecisionRule:
    """Parameters of :func:`decide`.

    Attributes
    ----------
    radius : float
        Robot radius r in metres.
    margin : float
        Extra distance beyond ``2 r`` at which the collision rule engages, metres.
    deadband : {"descent", "none"}
        See the module docstring.
    """

    radius: float
    margin: float
    deadband: Literal["descent", "none"] = "descent"
    method: Literal["gvd", "geodesic", "euclidean"] = "gvd"

    def __post_init__(self) -> None:
        if self.method not in ("gvd", "geodesic", "euclidean"):
            raise GraphError(f"`method` must be gvd, geodesic or euclidean, got {self.method!r}")
        if self.deadband not in ("descent", "none"):
            raise GraphError(f"`deadband` must be 'descent' or 'none', got {self.deadband!r}")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise GraphError(f"`radius` must be a positive number of metres, got {self.radius!r}")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise GraphError(f"`margin` must be a non-negative number, got {self.margin!r}")


@dataclass(frozen=True)
class Decision:
    """Outcome of :func:`decide`.

    Attributes
    ----------
    target : tuple of int
        The cell to move to (the robot's own cell when it stays).
    mode : str
        ``to_vgvd``, ``gradient`` (moving), ``rest`` (dead-band), ``blocked`` (collision
        rule), ``stuck`` (nowhere to go).
    proposed : tuple of int or None
        The move before the dead-band and collision rule.
    gradient : ndarray or None
        ``I_i`` when the modified Dijkstra ran.
    blocked_by : int or None
        Id of the robot that blocked the move.
    cell_size : int
        Number of cells in the robot's own GGVD* cell (0 off the VGVD).
    """

    target: tuple[int, int]
    mode: Mode
    proposed: tuple[int, int] | None = None
    gradient: NDArray[np.float64] | None = field(default=None, compare=False)
    blocked_by: int | None = None
    cell_size: int = 0

    @property
    def moves(self) -> bool:
        return self.mode not in STAY_MODES


def _pos(env: Environment, view: RobotView) -> NDArray[np.float64]:
    if view.position is None:
        return env.centre(view.cell)
    return np.asarray(view.position, dtype=np.float64)


def _blocker(
    env: Environment,
    me: RobotView,
    neighbours: Sequence[RobotView],
    step: tuple[int, int],
    rule: DecisionRule,
) -> int | None:
    p = _pos(env, me)
    delta = env.centre(step) - p
    reach = 2.0 * rule.radius + rule.margin
    for nb in neighbours:
        q = _pos(env, nb) - p
        if float(np.hypot(q[0], q[1])) < reach + nb.uncertainty + me.uncertainty:
            if float(np.dot(delta, q)) > 0.0:
                return nb.id
    return None


@dataclass(frozen=True)
class _Plan:
    """The graph part of a decision: a pure function of the cells (no positions)."""

    step: tuple[int, int] | None  # None: stay (``mode`` says why)
    mode: Mode
    proposed: tuple[int, int] | None
    gradient: NDArray[np.float64] | None
    cell_size: int


class PlanCache:
    """Remembers a robot's last plan, keyed by its cell and the cells it took into account.

    The plan (modified Dijkstra, dead-band) depends only on cells, so while neither the
    robot nor any neighbour it considered has changed cell, the previous plan is the plan:
    re-using it is exact. Only the collision rule, which uses positions, runs every time.
    One cache per robot.
    """

    def __init__(self) -> None:
        self.key: tuple[object, ...] | None = None
        self.plan: _Plan | None = None
        self.hits = 0
        self.misses = 0


def _plan_euclidean(
    env: Environment, me: RobotView, others: Sequence[RobotView], rule: DecisionRule
) -> _Plan:
    """Lloyd's step on the grid: to the neighbour that most lowers the own cell's cost."""
    from .methods import euclidean_cells, free_centres

    cells = [me.cell] + [nb.cell for nb in others]
    idx, _, own = euclidean_cells(env, env.centres(cells), [me.id] + [nb.id for nb in others])
    ours = own == 0
    mine = idx[ours]
    if mine.size == 0:
        return _Plan(None, "stuck", None, None, 0)
    q = free_centres(env)[1][ours]
    phi = env.density.ravel()[mine]
    M = float(phi.sum())
    S = phi @ q
    Q = float(phi @ (q * q).sum(axis=1))

    def cost(c: tuple[int, int]) -> float:  # sum phi |q - p|^2, the partition held fixed
        p = env.centre(c)
        return Q - 2.0 * float(p @ S) + M * float(p @ p)

    here = cost(me.cell)
    cands = env.neighbours(me.cell)
    if not cands:
        return _Plan(None, "stuck", None, None, int(mine.size))
    best = min(cands, key=lambda c: (cost(c), c))
    centroid = S / M if M > 0 else q.mean(axis=0)
    grad = centroid - env.centre(me.cell)
    if rule.deadband == "descent" and not cost(best) < here * (1.0 - 1e-12):
        return _Plan(None, "rest", best, grad, int(mine.size))
    return _Plan(best, "gradient", best, grad, int(mine.size))


def _plan(
    env: Environment, me: RobotView, others: Sequence[RobotView], rule: DecisionRule
) -> _Plan:
    cell = me.cell
    if rule.method == "euclidean":
        return _plan_euclidean(env, me, others, rule)
    if not env.vgvd[cell]:
        occupied = np.zeros(env.shape, dtype=bool)
        for nb in others:
            r, c = nb.cell
            if 0 <= r < occupied.shape[0] and 0 <= c < occupied.shape[1]:
                occupied[r, c] = True
        # The path must not run through another robot, nor end in its cell.
        res = search(
            env, [cell], mode=K.MODE_FIRST_TARGET, target=env.vgvd & ~occupied, blocked=occupied
        )
        if res.hit < 0:
            return _Plan(None, "stuck", None, None, 0)
        step = env.unflat(int(res.first[res.hit]))
        return _Plan(step, "to_vgvd", step, None, 0)
    on = [nb for nb in others if env.vgvd[nb.cell]]
    res_md, _ = relevant_sources(env, cell, me.id, [(nb.id, nb.cell) for nb in on])
    grad = res_md.gradient
    own = res_md.cell_mask()
    size = int(own.sum())
    if res_md.next_cell is None:
        return _Plan(None, "stuck", None, grad, size)
    step = res_md.next_cell
    if rule.deadband == "descent":
        here = res_md.cell_cost
        there = cell_costs(env, step, own)
        if not there < here * (1.0 - 1e-12):
            return _Plan(None, "rest", step, grad, size)
    return _Plan(step, "gradient", step, grad, size)


def _plan_key(
    env: Environment, me: RobotView, others: Sequence[RobotView], rule: DecisionRule
) -> tuple[object, ...]:
    seen: tuple[object, ...]
    if rule.method == "euclidean":
        seen = tuple(sorted((nb.id, nb.cell) for nb in others))
    elif env.vgvd[me.cell]:
        # only the robots on the VGVD enter the modified Dijkstra
        seen = tuple(sorted((nb.id, nb.cell) for nb in others if env.vgvd[nb.cell]))
    else:
        seen = tuple(sorted({nb.cell for nb in others}))
    return (me.id, me.cell, rule.deadband, rule.method, seen)


def decide(
    env: Environment,
    me: RobotView,
    neighbours: Sequence[RobotView],
    rule: DecisionRule,
    cache: PlanCache | None = None,
) -> Decision:
    """Algorithm 1 for one robot: where to go from what it knows (see module docstring).

    With a ``cache`` (one per robot) the graph part is re-used while no cell it depends on
    has changed; the result is the same as without one.
    """
    cell = env.check_cell(me.cell, "own cell")
    if not env.free[cell]:
        raise GraphError(f"robot {me.id} stands in {cell}, which is not a free cell")
    me = me if me.cell == cell else RobotView(me.id, cell, me.position, me.uncertainty)
    others = [nb for nb in neighbours if nb.id != me.id]
    for nb in others:
        env.check_cell(nb.cell, f"robot {nb.id} cell")
    if cache is None:
        plan = _plan(env, me, others, rule)
    else:
        key = _plan_key(env, me, others, rule)
        if key == cache.key and cache.plan is not None:
            cache.hits += 1
            plan = cache.plan
        else:
            cache.misses += 1
            plan = _plan(env, me, others, rule)
            cache.key, cache.plan = key, plan
    grad, size = plan.gradient, plan.cell_size
    if plan.step is None:
        return Decision(
            target=cell, mode=plan.mode, proposed=plan.proposed, gradient=grad, cell_size=size
        )
    step = plan.step
    blocker = _blocker(env, me, others, step, rule)
    if blocker is not None:
        return Decision(
            target=cell,
            mode="blocked",
            proposed=step,
            gradient=grad,
            blocked_by=blocker,
            cell_size=size,
        )
    return Decision(target=step, mode=plan.mode, proposed=step, gradient=grad, cell_size=size)
