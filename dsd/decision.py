"""The per-robot decision rule (Algorithm 1), as a pure function.

``decide(env, me, neighbours, rule)`` returns where robot ``me`` goes next from what it knows:

1. **Off the VGVD**: one step along the shortest path to the nearest VGVD cell that no known
   robot occupies and that keeps ``2 r + h`` from the robots already on the VGVD, by a path
   that keeps as far from every robot (one search from the robot, stopped at the first such
   cell); failing that, the paper's nearest unoccupied VGVD cell by a path that avoids
   occupied cells.
2. **On the VGVD**: the modified Dijkstra (Algorithm 2) from the robot and the known
   neighbours that stand on the VGVD, stopped early once the robot's own cell is settled;
   the proposal is line 25's next cell. Only the neighbours that could claim part of the
   robot's cell are passed (:mod:`dsd.neighbours`, an exact filter), so a decision costs the
   robot's neighbourhood, not the map, however many robots it knows.
3. **Dead-band and rest.** The paper's argmax always moves, so at the optimum robots would
   oscillate between two cells (``deadband="none"``, the paper's rule as written).

   *Descent steps* (``deadband="descent"``, and the first half of the default): a gradient
   step is taken only if it lowers the cost of the robot's *current* cell,
   ``sum_{q in GGVD*_i} phi(q) d*(q, p')^2 < sum_{q in GGVD*_i} phi(q) d*(q, p)^2``, or
   failing that another VGVD step that does. Holding the partition fixed every such step
   lowers H*, and re-partitioning can only lower it further (Lloyd's argument). This alone
   rests too early: on the office 20 % above the paper's rule, one step short of a cascade
   that only a step priced *after* re-partitioning starts.

   *Re-partition steps* (``deadband="repartition"``, the default): once every robot the
   robot knows within :func:`repartition_reach` stands on the VGVD, a robot whose descent
   plan is to rest takes its line-25 step ``t_k`` if that lowers H* when it alone moves, the
   cells re-drawn (:func:`dsd.repartition.move_gain`: exact, from the robot's own cell
   before and after and the nearest other robot of each vertex of either; a step that kept
   distance fields prove cannot lower H*, :func:`dsd.repartition.cannot_lower`, is not
   priced), and if in round ``r``:

   (i) every robot of ``N_k``, the robots whose cells that step changes, plans to rest
       (no descent step), and
   (ii) no robot ``m`` that ranks higher in round ``r`` (:func:`dsd.repartition.priority`)
        wants such a step with ``({m} u N_m)`` meeting ``({k} u N_k)``.

   Steps whose ``N_k`` reaches beyond :data:`REPARTITION_CELLS` cells are not taken, so
   (ii) need only look at robots within twice that; nor are steps that the collision rule
   forbids in every round (with the right of way over every robot) while the others stay
   where they are, since (i) asks them to stay: such a step waits for the others to move.

   *Pressed robots rest.* Once every robot it knows within :func:`settle_reach` stands on
   the VGVD, known exactly (no stale or noisy position), a descent step that the collision
   rule forbids in every round while the others stand where they are (with the right of way
   over every robot), when every other step that lowers the cell's cost is forbidden so too,
   is not wanted either: the robot is pressed against its neighbours (robots too large for
   their room, whose optimum would have them closer than the rule allows) and rests, mode
   ``rest`` with ``blocked_by`` naming the robot in the way. A step forbidden only in this
   round still waits for its turn (``blocked``).

   *Claim: H* never increases once every robot is on the VGVD.* Let ``V`` be the partition
   before the round, ``F`` the robots taking descent steps, ``Q`` those taking re-partition
   steps and ``V^k`` the partition when only ``k`` of ``Q`` has moved. Only the vertices of
   ``D_k``, ``k``'s cell before or after, change owner in ``V^k``, and each between ``k``
   and a robot of ``N_k`` (distances are from each robot alone; the tie-break order of two
   robots does not change when a third moves). By (i) and (ii) no robot of ``N_k`` moves (a
   robot of ``N_k`` that wants a re-partition step conflicts with ``k``, and only one of a
   conflicting pair moves), the sets ``{k} u N_k`` of ``Q`` are pairwise disjoint, and none
   meets ``F``. Assign each vertex of ``D_k`` its owner in ``V^k`` and every other vertex
   its owner in ``V``. Summed over vertices with the robots at their new places, this
   assignment costs ``H*(before) + sum_{i in F} (own cell's cost change, < 0) + sum_{k in Q}
   (H*(V^k) - H*(before), < 0)``, each vertex being counted once; H* after the round, the
   cost of the best assignment, is no larger. Once every robot is on the VGVD nobody gives
   way (item 6), so every round in which a robot moves lowers H*, and there are finitely
   many configurations: the robots come to rest. They rest when no re-partition step and no
   descent step but pressed ones is left: when robots want re-partition steps and nobody
   takes a descent step, the one ranking highest moves or waits for its turn of the right of
   way (mode ``blocked``, held), so a round in which nothing moves and nobody is held means
   none is wanted. The argument needs every robot to know what its neighbours know (the
   reference engine, lockstep without faults); with stale information it is a heuristic, as
   giving way is.
4. **Collision rule** (Sect. 5.2, made deadlock-free), per pair of robots, with
   ``h = margin / 2`` the longest step either may take in one round (default margin
   ``2 sqrt(2) s``, so ``h`` is a diagonal step). A step ``p -> t`` of robot i against robot
   j at ``q`` is allowed (:func:`step_allowed`) if

   (a) the swept segment keeps ``2 r + h`` from ``q``: whatever j does in the round (it moves
       at most ``h``), the discs stay apart;
   (b) it does not approach ``q`` (``(t - p) . (q - p) <= 0``, the paper's rule): if j's step
       is (a) or (b) too, neither shortens the gap (``|q' - p'|^2 >= |q - p|^2`` when both
       projections are non-positive; against an (a) step, ``|t - q'| >= 2 r + h - h``);
   (c) i has the **right of way** over j this round (:func:`has_way`), positions are exact,
       and the step keeps ``2 r`` from ``q`` and from the segment ``S`` of half-length ``h``
       through ``q`` perpendicular to ``q - p``, on i's side of it. Without the right of
       way, j may take only (a) or (b) steps against i. An (a) step is safe against
       anything. A (b) step keeps j, all along it, in the half-disc of radius ``h`` behind
       ``S`` (convex, holding both ends of the step), and a point on i's side of ``S``'s
       line is nearest that half-disc on ``S`` itself; i's whole step is on that side and
       keeps ``2 r`` from ``S``. So the discs stay apart.

   A neighbour's position uncertainty (stale information, localisation noise) is added to
   every distance and turns (c) off. Far from every robot (``2 r + h`` plus the step)
   nothing is checked. ``tests/dsd/test_stress.py`` enumerates every pair of grid steps over
   random geometries and checks the discs never overlap along the way.
5. **Right of way** (:func:`has_way`): in every four rounds each robot of a pair has it
   for a turn of two, which goes first drawn from a hash of the pair. Each robot of a pair
   has it half the time, never more than four rounds in a row without, so none waits for
   ever behind a neighbour that stays put; two rounds, so that a robot that steps aside in
   the first round lets the other pass in the second; a hash per pair, so that a robot
   has the way over one neighbour in rounds in which it lacks it over another (with one
   order for all pairs, a robot could never make room for one by stepping toward another).
6. **Giving way**: a robot that would stay put predicts the plan of each close neighbour
   with the right of way over it, from its own knowledge; if that plan's step is not allowed
   against this robot (or is held up by a third robot while this one takes away the
   neighbour's other way out), the robot takes an allowed step that frees it or makes room
   (mode ``yield``). The prediction only picks among allowed steps, so safety never rests on
   it; liveness does, and it is exact when both robots know the same robots (the reference
   engine, lockstep without faults). Under a dead-band, once every robot the robot knows
   within :func:`settle_reach` stands on the VGVD, known exactly, it gives no way to a
   descent step: the neighbour would
   take the room it leaves only for its own descent to want it back (robots of 0.3 m in the
   simple room so cycled until the iteration limit), and a yield is the one step that may
   raise H* (item 7). Before then, yields clear the way for robots still going to the VGVD;
   a dense warehouse needs them.
7. **H* and giving way**: a yield step may raise the yielding robot's own cell cost; every
   other step lowers (or keeps) its robot's cell cost with the partition fixed. Under a
   dead-band robots known exactly give way only while some robot is off the VGVD (item 6),
   so H* is non-increasing once every robot is on it; under the paper's rule robots give way
   to any step, and H* may rise in an iteration with a yield step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .cost import region_cost
from .crowd import Crowd, OwnCell
from .dijkstra import GRADIENTS, DijkstraResult, Gradient, local_search
from .environment import Environment
from .errors import GraphError
from .methods import METHODS, euclidean_cells, free_centres, load_rules
from .neighbours import ClaimBound, claim_reach, own_search
from .repartition import Gain, Reliance, cannot_lower, priced_gain, priority

__all__ = [
    "DEADBANDS",
    "STAY_MODES",
    "Deadband",
    "Decision",
    "DecisionRule",
    "PlanCache",
    "RobotView",
    "decide",
    "default_margin",
]

_T = TypeVar("_T")
Mode = Literal["to_vgvd", "gradient", "repartition", "yield", "rest", "blocked", "stuck"]
Deadband = Literal["repartition", "descent", "none"]
DEADBANDS: tuple[str, ...] = ("repartition", "descent", "none")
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
    deadband : {"repartition", "descent", "none"}
        See the module docstring.
    gradient : {"line17", "eq12"}
        The form of the gradient of H* the roadmap step follows
        (:data:`dsd.dijkstra.GRADIENTS`).
    """

    radius: float
    margin: float
    deadband: Deadband = "repartition"
    method: str = "gvd"  # a name in dsd.methods.METHODS
    gradient: Gradient = "line17"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            load_rules()  # a rule of one's own (dsd.rules), named in DSD_RULES
        if self.method not in METHODS:
            raise GraphError(f"`method` must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.deadband not in DEADBANDS:
            raise GraphError(
                f"`deadband` must be one of {', '.join(DEADBANDS)}, got {self.deadband!r}"
            )
        if self.gradient not in GRADIENTS:
            raise GraphError(f"`gradient` must be 'line17' or 'eq12', got {self.gradient!r}")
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
        ``to_vgvd``, ``gradient`` (moving), ``repartition`` (moving: a step that lowers H*
        only once the cells are re-drawn), ``yield`` (giving way), ``rest`` (dead-band),
        ``blocked`` (collision rule), ``stuck`` (nowhere to go).
    proposed : tuple of int or None
        The move before the dead-band and collision rule.
    gradient : ndarray or None
        ``I_i`` when the modified Dijkstra ran.
    blocked_by : int or None
        Id of the robot that blocked the move (for ``rest``: the robot that a pressed
        robot's descent step would come too close to, module docstring item 3).
    cell_size : int
        Number of cells in the robot's own GGVD* cell (0 off the VGVD).
    reach : float
        Metres from the robot's position beyond which no robot it knows could have changed
        this decision (``inf``: it rests on a statement about every robot). Robots farther
        away may be left out of what the robot is told, and its decision stays the same
        (:meth:`dsd.crowd.Crowd.watch`). Not compared.
    """

    target: tuple[int, int]
    mode: Mode
    proposed: tuple[int, int] | None = None
    gradient: NDArray[np.float64] | None = field(default=None, compare=False)
    blocked_by: int | None = None
    cell_size: int = 0
    reach: float = field(default=math.inf, compare=False)

    @property
    def moves(self) -> bool:
        return self.mode not in STAY_MODES


def _pos(env: Environment, view: RobotView) -> NDArray[np.float64]:
    if view.position is None:
        return env.centre(view.cell)
    return np.asarray(view.position, dtype=np.float64)


def _seg_dist(a: NDArray[np.float64], b: NDArray[np.float64], q: NDArray[np.float64]) -> float:
    """Distance from point ``q`` to the segment ``a``-``b``."""
    ab = b - a
    L2 = float(ab @ ab)
    t = 0.0 if L2 == 0.0 else min(max(float((q - a) @ ab) / L2, 0.0), 1.0)
    e = a + t * ab - q
    return math.hypot(float(e[0]), float(e[1]))


def has_way(a: int, b: int, k: int) -> bool:
    """Whether robot ``a`` has the right of way over robot ``b`` in round ``k``.

    In every four rounds, each robot of a pair has it for a turn of two: which goes first
    is drawn from a hash of the pair and of those four rounds
    (:func:`dsd.repartition.priority`). Both robots of a pair work it out alike, in every
    round one robot of the pair has it, and neither goes more than four rounds in a row
    without it, so no robot waits for ever on a neighbour that stays put. Two rounds, not
    one: a robot that steps aside in the first round of a turn lets the other pass in the
    second, before the turn goes back (see the module docstring).

    Why the hash: with the same order for every pair (the smaller id first, then the larger)
    a robot has the way over all its neighbours in the same rounds, and over none in the
    others. A robot at rest that must make room for a larger id, by a step toward a third,
    still larger robot, then never may: it has the way over the third only in the rounds in
    which it need not make room (30 robots packed in the warehouse at 0.3 m cells: 8 of 20
    runs had not come to rest after 600 iterations).
    """
    lo, hi = (a, b) if a < b else (b, a)
    turn = (k // 2 + priority(priority(lo, hi), k // 4)) % 2
    return (a < b) != (turn == 1)


def planning_clearance(rule: DecisionRule) -> float:
    """How far from other robots' centres a robot plans its path to the VGVD:
    ``2 r + margin / 2``, the distance at which no step of theirs can matter."""
    return 2.0 * rule.radius + 0.5 * rule.margin


def _seg_seg_dist(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], d: NDArray[np.float64]
) -> float:
    """Distance between segments ``a``-``b`` and ``c``-``d`` that do not cross."""
    return min(_seg_dist(a, b, c), _seg_dist(a, b, d), _seg_dist(c, d, a), _seg_dist(c, d, b))


def step_allowed(
    rule: DecisionRule,
    p: NDArray[np.float64],
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    *,
    way: bool,
    slack: float = 0.0,
) -> bool:
    """The collision rule for one pair: may a robot step from ``p`` to ``t`` with another
    robot at ``q``? ``way``: it has the right of way (:func:`has_way`); ``slack``: both
    robots' position uncertainty, metres.

    With ``h = margin / 2``, the longest step either robot may take in one round:

    (a) the swept step keeps ``2 r + h`` from ``q``: safe whatever the other does;
    (b) the step does not approach ``q`` (non-positive projection, the paper's rule): safe
        against (a) and (b) steps of the other, since then neither step shortens the gap;
    (c) right of way, with exact positions only: the step keeps ``2 r``
        from ``q`` and from the segment of half-length ``h`` through ``q`` across the line
        between the robots, on the mover's side of it. The other robot may then take only
        (a) steps, safe against anything, or (b) steps, which keep it in the half-disc
        behind that segment; so the discs stay apart (module docstring, item 4).
    """
    e = t - p
    ds = _seg_dist(p, t, q)
    h = 0.5 * rule.margin
    if ds >= 2.0 * rule.radius + h + slack:
        return True
    if float(e @ (q - p)) <= 0.0:
        return True
    if way and slack == 0.0 and ds >= 2.0 * rule.radius:
        n = p - q
        nn = math.hypot(float(n[0]), float(n[1]))
        if nn > 0.0:
            n = n / nn
            if float((t - q) @ n) > 0.0:
                perp = np.array([-n[1], n[0]])
                return _seg_seg_dist(p, t, q - h * perp, q + h * perp) >= 2.0 * rule.radius
    return False


def _blocker(
    env: Environment,
    me: RobotView,
    crowd: Crowd,
    step: tuple[int, int],
    rule: DecisionRule,
    k: int,
    skip: tuple[int, ...] = (),
    *,
    way: bool = False,
) -> int | None:
    """The robot of ``crowd`` (but ``me`` and ``skip``; smallest id) against which the step
    is not allowed in round ``k`` (``way``: as if ``me`` had the right of way over all)."""
    p = _pos(env, me)
    t = env.centre(step)
    far = 2.0 * rule.radius + rule.margin * 0.5 + float(math.hypot(*(t - p)))
    reach = far + me.uncertainty + crowd.max_uncertainty
    hit: int | None = None
    for j in crowd.near(p, _tight(reach), exclude=(me.id, *skip), by="position"):
        nb = crowd.views[j]
        q = crowd.xy[j]
        slack = nb.uncertainty + me.uncertainty
        if math.hypot(float(q[0] - p[0]), float(q[1] - p[1])) >= far + slack:
            continue  # too far for any step to matter
        if not step_allowed(rule, p, t, q, way=way or has_way(me.id, nb.id, k), slack=slack):
            if hit is None or nb.id < hit:
                hit = nb.id
    return hit


@dataclass
class _Plan:
    """The graph part of a decision: a pure function of the cells (no positions)."""

    step: tuple[int, int] | None  # None: stay (``mode`` says why)
    mode: Mode
    proposed: tuple[int, int] | None
    gradient: NDArray[np.float64] | None
    cell_size: int
    # gradient steps under the dead-band: the own cell and its cost, from which the other
    # VGVD steps that also lower that cost are found when the step is blocked (then kept)
    origin: tuple[int, int] | None = None
    region: NDArray[np.int64] | None = None  # flat vertices of the own cell
    region_d: NDArray[np.float64] | None = None  # and their d* (rest plans on the VGVD)
    # a rest plan's re-partition price: the robots it depended on, the price (None: proved
    # not to lower H*), and what the price relies on beyond the plan's own cell
    gain: tuple[tuple[object, ...], Gain | None, Reliance | None] | None = None
    here: float = 0.0
    within: int | None = None  # no vertex of `region` farther from `origin` (ticks)
    alts: list[tuple[int, int]] | None = None
    # robots farther than ``reach`` metres (cell centres) cannot change the plan
    reach: float = math.inf
    # from the robot's own search: what the plan relies on (see `_still_holds`)
    border: tuple[frozenset[int], ClaimBound] | None = None

    def alternatives(self, env: Environment) -> list[tuple[int, int]]:
        """Other steps that lower the own cell's cost (partition fixed), best first."""
        if self.alts is None:
            self.alts = (
                []
                if self.origin is None or self.region is None
                else _cheaper_steps(
                    env, self.origin, self.region, self.here, skip=self.step, within=self.within
                )
            )
        return self.alts


def _cheaper_steps(
    env: Environment,
    cell: tuple[int, int],
    region: NDArray[np.int64],
    here: float,
    *,
    skip: tuple[int, int] | None = None,
    within: int | None = None,
) -> list[tuple[int, int]]:
    """The VGVD steps from ``cell`` (but ``skip``) that lower the cost of ``region`` (flat
    vertices) below ``here``, cheapest first (``within``: the largest d* from ``cell`` to
    ``region``, if known)."""
    ranked: list[tuple[float, tuple[int, int]]] = []
    for c in env.neighbours(cell):
        if c == skip or not env.vgvd[c]:
            continue
        cost = region_cost(env, c, region, within=_plus(within, env.edge_ticks(cell, c)))
        if cost < here * (1.0 - 1e-12):
            ranked.append((cost, c))
    return [c for _, c in sorted(ranked)]


class PlanCache:
    """Remembers a robot's last plan, keyed by its cell and the cells it took into account.

    The plan (modified Dijkstra, dead-band) depends only on cells, so while neither the
    robot nor any neighbour it considered has changed cell, the previous plan is the plan:
    re-using it is exact. A plan from the robot's own search is also kept while only robots
    it does not rely on moved (:func:`_still_holds`: not the robots whose cells border its
    own, and none now standing where it might claim part of it), and so is a rest plan's
    re-partition price (:class:`~dsd.repartition.Reliance`). Only the collision rule, which
    uses positions, runs every time. One cache per robot; it also keeps the plans the robot
    predicted for the neighbours it gives way to.
    """

    def __init__(self) -> None:
        self.key: tuple[object, ...] | None = None
        self.plan: _Plan | None = None
        self.peers: dict[int, tuple[tuple[object, ...], _Plan]] = {}
        self.crowd: Crowd | None = None  # the last crowd built (its cells' arrays are re-used)
        self.hits = 0
        self.misses = 0


def _plan_euclidean(
    env: Environment, me: RobotView, others: Sequence[RobotView], rule: DecisionRule
) -> _Plan:
    """Lloyd's step on the grid: to the neighbour that most lowers the own cell's cost."""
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
    ranked = sorted(cands, key=lambda c: (cost(c), c))
    best = ranked[0]
    centroid = S / M if M > 0 else q.mean(axis=0)
    grad = centroid - env.centre(me.cell)
    if rule.deadband != "none" and not cost(best) < here * (1.0 - 1e-12):
        return _Plan(None, "rest", best, grad, int(mine.size))
    plan = _Plan(best, "gradient", best, grad, int(mine.size))
    plan.alts = [c for c in ranked[1:] if cost(c) < here * (1.0 - 1e-12)]
    return plan


#: step rules other than the paper's roadmap step, by the name a MethodSpec gives in ``step``
STEPS: dict[str, Callable[[Environment, RobotView, Sequence[RobotView], DecisionRule], _Plan]] = {
    "lloyd": _plan_euclidean
}


def _footprints(
    env: Environment, crowd: Crowd, idx: NDArray[np.int64], rule: DecisionRule
) -> NDArray[np.int64]:
    """Flat vertices, sorted, whose centre is within :func:`planning_clearance` of the cell
    centre of one of the robots ``idx``."""
    R, C = env.shape
    reach = planning_clearance(rule) / env.cell_size
    k = math.ceil(reach)
    d = np.arange(-k, k + 1, dtype=np.float64)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    disc = dr * dr + dc * dc < reach * reach
    orr, occ = dr[disc].astype(np.int64), dc[disc].astype(np.int64)
    rr = crowd.rc[idx, 0][:, None] + orr[None, :]
    cc = crowd.rc[idx, 1][:, None] + occ[None, :]
    inside = (rr >= 0) & (rr < R) & (cc >= 0) & (cc < C)
    return np.unique(rr[inside] * C + cc[inside])


def _start_reach(env: Environment, rule: DecisionRule) -> float:
    """The first radius (metres) within which a plan looks at other robots."""
    return 16.0 * env.cell_size + 2.0 * planning_clearance(rule)


def _plan_to_vgvd(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, reach: float
) -> _Plan:
    """The step towards the VGVD (module docstring, item 1), looking at the robots within
    ``reach`` of the robot's cell centre, then farther until the searches stay clear of
    every robot left out (exact: a robot farther than the searches' reach, one step and
    :func:`planning_clearance` cannot change what they see, in this configuration or in
    any other that differs only farther away)."""
    cell = me.cell
    own = env.flat(cell)
    src = np.array([own], dtype=np.int64)
    centre = env.centre(cell)
    clear = planning_clearance(rule)
    total = len(crowd) - (1 if me.id in crowd.index else 0)
    vg = env.vgvd.ravel()
    while True:
        idx = crowd.near(centre, reach, exclude=(me.id,))
        occupied = np.unique(crowd.flat[idx])
        on = crowd.on_vgvd[idx]
        settled = _footprints(env, crowd, idx[on], rule)
        moving = _footprints(env, crowd, idx[~on], rule)
        # target: VGVD cells neither occupied nor near a settled robot; blocked: footprints
        # that are not targets (the own cell is a source, never blocked)
        excluded = np.union1d(occupied, settled)
        foot = np.union1d(settled, moving[~vg[moving] | np.isin(moving, occupied)])
        foot = foot[foot != own]
        res = local_search(
            env, src, mode=K.MODE_FIRST_TARGET, excluded=excluded, vgvd_targets=True, blocked=foot
        )
        seen = res.reach
        if res.hit < 0:
            res = local_search(
                env,
                src,
                mode=K.MODE_FIRST_TARGET,
                excluded=occupied,
                vgvd_targets=True,
                blocked=occupied[occupied != own],
            )
            seen = max(seen, res.reach)
        # every vertex the searches looked at (written, or blocked next to one written)
        # is within `seen` plus one diagonal step; a robot's footprint within `clear`
        need = _tight(seen + math.sqrt(2.0) * env.cell_size + clear)
        if len(idx) == total or need < reach:
            break
        reach = max(2.0 * reach, need + 2.0 * env.cell_size)
    # the plan depends only on the robots within `need`: every robot within it was looked
    # at (the query reached farther, or none was left out)
    if res.hit < 0:
        return _Plan(None, "stuck", None, None, 0, reach=need)
    step = env.unflat(res.hit_first)
    return _Plan(step, "to_vgvd", step, None, 0, reach=need)


def _tight(r: float) -> float:
    """A radius just beyond ``r`` metres, clear of rounding in the distances compared (a
    place query with it finds a superset of what an exact test at ``r`` keeps)."""
    return r * (1 + 1e-6) + 1e-6


def _shares_cells(crowd: Crowd, me: RobotView) -> bool:
    """Whether ``me``'s cell is its cell in the crowd's shared tessellation: the crowd is
    shared and holds ``me``, on the VGVD, as it is."""
    k = crowd.index.get(me.id)
    return crowd.shared and k is not None and crowd.views[k] == me


def _plan_gradient(env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule) -> _Plan:
    """The modified Dijkstra step (module docstring, items 2-3): in a shared crowd, the
    robot's cell in its one tessellation; else the robot's own search from the robots on
    the VGVD it knows (the exact filter of :mod:`dsd.neighbours` picks the sources).

    The plan depends on the robots that could claim part of the own cell and on those that
    shaped it (the sources used; in a shared tessellation, the robots whose cells touch
    it): while every robot within ``reach`` is unchanged, so is the plan."""
    cell = me.cell
    centre = env.centre(cell)
    res_md: DijkstraResult | OwnCell
    border = None
    if _shares_cells(crowd, me):
        res_md = crowd.own_cells(rule.gradient).of(me.id)
        reach = _tight(max(claim_reach(env, res_md, centre), res_md.sources_reach))
    else:
        found = own_search(env, crowd, me.id, cell, rule.gradient)
        res_md = found.result
        claims = ClaimBound(env, res_md)
        reach = _tight(max(claims.reach(centre), found.shaped))
        if res_md.cell_vertices().size:
            border = (found.bordering, claims)
    plan = _plan_cell(env, me, rule, res_md, reach)
    plan.border = border
    return plan


def _plan_cell(
    env: Environment,
    me: RobotView,
    rule: DecisionRule,
    res_md: DijkstraResult | OwnCell,
    reach: float,
) -> _Plan:
    """:func:`_plan_gradient`'s plan from the robot's cell ``res_md``."""
    cell = me.cell
    grad = res_md.gradient
    own = res_md.cell_vertices()
    size = int(own.size)
    if res_md.next_cell is None:
        return _Plan(None, "stuck", None, grad, size, reach=reach)
    step = res_md.next_cell
    if rule.deadband != "none":
        here = res_md.cell_cost
        # a step is no farther from any vertex of the cell than the cell's largest d* plus
        # the step's edge (the triangle inequality): a bound for the searches that price it
        within = res_md.cell_farthest()
        there = region_cost(env, step, own, within=_plus(within, env.edge_ticks(cell, step)))
        if not there < here * (1.0 - 1e-12):
            alts = _cheaper_steps(env, cell, own, here, skip=step, within=within)
            if not alts:
                rest = _Plan(None, "rest", step, grad, size, region=own, reach=reach)
                rest.region_d = res_md.cell_distances()
                return rest
            return _Plan(
                alts[0],
                "gradient",
                step,
                grad,
                size,
                origin=cell,
                region=own,
                here=here,
                within=within,
                alts=alts[1:],
                reach=reach,
            )
        return _Plan(
            step, "gradient", step, grad, size, origin=cell, region=own, here=here,
            within=within, reach=reach,
        )  # fmt: skip
    return _Plan(step, "gradient", step, grad, size, reach=reach)


def _plus(within: int | None, ticks: int) -> int | None:
    return None if within is None else within + ticks


def _plan(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, reach: float | None = None
) -> _Plan:
    """``me``'s plan from the robots of ``crowd`` but itself; ``reach``: where the search
    for the VGVD starts looking (metres, the last plan's; the result does not depend on
    it)."""
    rule_kind = METHODS[rule.method].step
    if rule_kind != "roadmap":
        others = [crowd.views[j] for j in crowd.others((me.id,))]
        return STEPS[rule_kind](env, me, others, rule)
    if not env.vgvd[me.cell]:
        # The nearest VGVD cell clear of the robots already on the VGVD, by a path clear of
        # every robot's disc; failing that, the paper's "closest cell not occupied", by a
        # path not through another robot's cell (the collision rule then holds the robot
        # until the way clears). Robots still off the VGVD do not move the target: they are
        # on their way too, and aiming away from where they just were makes two robots
        # side by side re-aim after each other for ever.
        start = _start_reach(env, rule)
        if reach is not None and math.isfinite(reach):
            start = max(start, 1.25 * reach)  # the last plan's reach: a good guess
        return _plan_to_vgvd(env, me, crowd, rule, start)
    return _plan_gradient(env, me, crowd, rule)


def _plan_key(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, reach: float
) -> tuple[object, ...]:
    """What ``me``'s plan depends on: its cell, and the cells of the robots within the
    plan's ``reach`` that enter it (every robot for a step rule other than the roadmap's)."""
    if METHODS[rule.method].step != "roadmap" or not math.isfinite(reach):
        idx = crowd.others((me.id,))
    elif not env.vgvd[me.cell]:
        idx = crowd.near(env.centre(me.cell), reach, exclude=(me.id,))
    else:
        # only the robots on the VGVD enter the modified Dijkstra
        idx = crowd.near(env.centre(me.cell), reach, exclude=(me.id,), on_vgvd=True)
    return (me.id, me.cell, rule, reach, crowd.seen(idx))


def _cached_plan(
    env: Environment,
    me: RobotView,
    crowd: Crowd,
    rule: DecisionRule,
    cache: PlanCache | None,
    *,
    peer: bool = False,
) -> _Plan:
    """``me``'s plan, re-used from ``cache`` while the cells it depends on are unchanged.

    ``peer``: ``me`` is a neighbour whose plan this robot predicts (the cache keeps one per
    neighbour, and counts only its own robot's hits and misses)."""
    if cache is None:
        return _noted(env, me, crowd, _quietly(crowd, _plan, env, me, crowd, rule))
    old = cache.peers.get(me.id) if peer else (cache.key, cache.plan)
    reach = None
    if old is not None and old[0] is not None and old[1] is not None:
        plan = old[1]
        reach = plan.reach
        key = _quietly(crowd, _plan_key, env, me, crowd, rule, reach)
        if old[0] == key or (
            plan.border is not None
            and _still_holds(env, old[0], key, plan.border[0], plan.border[1].any_claim)
        ):
            if peer:
                cache.peers[me.id] = (key, plan)
            else:
                cache.key = key
            cache.hits += 0 if peer else 1
            return _noted(env, me, crowd, plan)
    cache.misses += 0 if peer else 1
    plan = _quietly(crowd, _plan, env, me, crowd, rule, reach)
    key = _quietly(crowd, _plan_key, env, me, crowd, rule, plan.reach)
    if peer:
        cache.peers[me.id] = (key, plan)
    else:
        cache.key, cache.plan = key, plan
    return _noted(env, me, crowd, plan)


def _quietly(crowd: Crowd, f: Callable[..., _T], *args: object) -> _T:
    """``f(*args)`` with ``crowd``'s reads not counted (:meth:`Crowd.quiet`): a plan states
    what it read as its reach, a cache key reads what the answer it keys already did."""
    crowd.quiet(True)
    try:
        return f(*args)
    finally:
        crowd.quiet(False)


def _noted(env: Environment, me: RobotView, crowd: Crowd, plan: _Plan) -> _Plan:
    """``plan``, its reach counted as read (:meth:`Crowd.note`): the robots it depends on."""
    crowd.note(env.centre(me.cell), plan.reach)
    return plan


def _rows(seen: object) -> set[tuple[int, int, int]]:
    """The ``(id, row, col)`` rows of a :meth:`Crowd.seen` answer."""
    assert isinstance(seen, tuple)
    return set(seen)


def _still_holds(
    env: Environment,
    old: tuple[object, ...],
    new: tuple[object, ...],
    robots: frozenset[int],
    spoilt_by: Callable[[NDArray[np.float64]], NDArray[np.bool_] | bool],
) -> bool:
    """Whether what was computed when the robots looked at were as in the key ``old`` (a
    plan, a gain) is still right with them as in ``new``: the same robot, cell and radius,
    none of ``robots`` (those it relies on) changed cell, came or went, and ``spoilt_by``
    finds none of the robots that came or changed cell where it could change the answer.

    A plan from the robot's own search relies on the robots whose cells border its own,
    and on no robot standing where it might claim part of it (:class:`~dsd.neighbours.
    OwnSearch`): the cell, and so the plan, is then the same as with the robots as they
    were. A robot that moves without touching either may make every decision around it
    re-plan otherwise (a third of them on the office under the virtual clock)."""
    if old[:-1] != new[:-1]:
        return False
    was, now = _rows(old[-1]), _rows(new[-1])
    if any(r[0] in robots for r in was ^ now):
        return False
    came = sorted(now - was)
    if not came:
        return True
    return not np.any(spoilt_by(env.centres([(r, c) for _, r, c in came])))


#: cells: a re-partition step that changes the cell of a robot farther away than this many
#: cells is not taken, so that a robot need look only twice as far for the steps it could
#: conflict with (the shipped scenarios' farthest is 52 cells, on the playpen)
REPARTITION_CELLS = 64.0


#: a crowd memo's answer for a step not priced yet
_UNPRICED = object()


def _cached_gain(env: Environment, me: RobotView, crowd: Crowd, plan: _Plan) -> Gain | None:
    """:func:`dsd.repartition.move_gain` of the step of ``me``'s resting ``plan``, or None
    where :func:`dsd.repartition.cannot_lower` proves that it does not lower H* (the price
    is then not needed): once per snapshot in a shared crowd, else kept on the plan (whose
    own cell it prices) while the robots it depends on keep their cells (every other robot,
    for a proof)."""
    assert plan.proposed is not None and plan.region is not None and plan.region_d is not None
    memo_key = ("gain", me.id, plan.proposed)
    if crowd.shared:
        hit = crowd.memo.get(memo_key, _UNPRICED)
        if hit is None or isinstance(hit, Gain):
            crowd.note(env.centre(me.cell), math.inf if hit is None else hit.depends)
            return hit
    centre = env.centre(me.cell)
    if plan.gain is not None:
        was, gain, relies = plan.gain
        depends = math.inf if gain is None else gain.depends
        key = _quietly(crowd, _gain_key, env, me, crowd, depends)
        if was == key or (
            relies is not None
            and _still_holds(env, was, key, relies.robots, partial(relies.spoilt_by, env))
        ):
            plan.gain = (key, gain, relies)
            crowd.note(centre, depends)
            return gain
    priced: Gain | None = None
    relies = None
    # a proof that the step cannot lower H* is about every robot: not from a partial crowd
    if crowd.partial or not cannot_lower(env, crowd, me.id, plan.proposed):
        priced, relies = _quietly(
            crowd, priced_gain, env, crowd, me.id, plan.proposed, (plan.region, plan.region_d)
        )
    if crowd.shared:
        crowd.memo[memo_key] = priced
    depends = math.inf if priced is None else priced.depends
    plan.gain = (_quietly(crowd, _gain_key, env, me, crowd, depends), priced, relies)
    crowd.note(centre, depends)
    return priced


def _gain_key(env: Environment, me: RobotView, crowd: Crowd, depends: float) -> tuple[object, ...]:
    if math.isfinite(depends):
        idx = crowd.near(env.centre(me.cell), _tight(depends), exclude=(me.id,), on_vgvd=True)
    else:
        idx = crowd.others((me.id,), on_vgvd=True)
    return (me.id, me.cell, depends, crowd.seen(idx))


def _wants(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, plan: _Plan
) -> Gain | None:
    """The re-partition step ``me`` would take (module docstring, item 3), before the
    turn-taking: its line-25 step, when the dead-band keeps it, the step lowers H* and the
    collision rule allows it in some round (with the right of way over every robot)."""
    if plan.mode != "rest" or plan.proposed is None or plan.region_d is None:
        return None
    gain = _cached_gain(env, me, crowd, plan)
    if gain is None or not gain.lowers or gain.reach > REPARTITION_CELLS * env.cell_size:
        return None
    if _blocker(env, me, crowd, gain.step, rule, 0, way=True) is not None:
        # forbidden in every round while the others stand still, which (i) asks of them:
        # the step would wait for ever
        return None
    return gain


def _repartition_step(
    env: Environment,
    me: RobotView,
    crowd: Crowd,
    rule: DecisionRule,
    plan: _Plan,
    k: int,
    cache: PlanCache | None,
) -> tuple[int, int] | None:
    """The step that lowers H* only once the cells are re-drawn, if ``me`` may take it in
    round ``k`` (module docstring, item 3): every robot whose cell it changes stays put
    (its own plan is to rest), and no robot that ranks higher this round
    (:func:`dsd.repartition.priority`) wants such a step touching any of the same robots."""
    if rule.deadband != "repartition":
        return None
    if METHODS[rule.method].step != "roadmap" or not env.vgvd[me.cell]:
        return None
    gain = _wants(env, me, crowd, rule, plan)
    if gain is None:
        return None
    # every robot whose plan the conditions below can read stands on the VGVD (asked after
    # the step is found wanted, so that a robot that wants none reads no farther than its
    # price did: the answer is the same in either order)
    if not crowd.all_near(env.centre(me.cell), repartition_reach(env, rule)):
        return None
    for j in sorted(gain.touched):
        nb = crowd.views[crowd.index[j]]
        if _cached_plan(env, nb, crowd, rule, cache, peer=True).step is not None:
            return None  # a robot whose cell this step changes moves itself
    claim = gain.touched | {me.id}
    mine = (priority(me.id, k), me.id)
    # A robot m that wants a step reaches at most `most` from its cell to every robot of
    # N_m, so it conflicts only if it is that close to a robot of the claim: farther ones
    # cannot, and their plans need not be predicted.
    most = _tight(REPARTITION_CELLS * env.cell_size)
    at = crowd.centres[[crowd.index[i] for i in sorted(claim)]]
    wide = _tight(gain.reach + most)
    for j in crowd.near(env.centre(me.cell), wide, exclude=(me.id,), on_vgvd=True).tolist():
        other = int(crowd.ids[j])
        if (priority(other, k), other) < mine:
            continue
        q = crowd.centres[j]
        if float(np.hypot(at[:, 0] - q[0], at[:, 1] - q[1]).min()) >= most:
            continue
        nb = crowd.views[j]
        theirs = _wants(env, nb, crowd, rule, _cached_plan(env, nb, crowd, rule, cache, peer=True))
        if theirs is not None and (theirs.touched | {other}) & claim:
            return None
    return gain.step


def settle_reach(rule: DecisionRule) -> float:
    """Metres within which every robot must stand on the VGVD, known exactly, for a robot to
    rest when pressed and give no way to descent steps (:func:`_settled`): ``2 (2 r +
    margin) + margin``, the robots it can hold up or be held up by in one round (``2 r +
    margin`` and a step) and the robots those can, so that a robot that gives way or not and
    the neighbour it predicts look at the same robots near them."""
    return 2.0 * (2.0 * rule.radius + rule.margin) + rule.margin


def repartition_reach(env: Environment, rule: DecisionRule) -> float:
    """Metres from a robot's cell centre within which every robot must stand on the VGVD for
    it to take a re-partition step: the robots whose plans conditions (i) and (ii) read (at
    most twice :data:`REPARTITION_CELLS` cells away), and their :func:`settle_reach`."""
    return _tight(2.0 * REPARTITION_CELLS * env.cell_size + settle_reach(rule))


def _settled(env: Environment, rule: DecisionRule, crowd: Crowd, me: RobotView) -> bool:
    """Whether ``me``, deciding from ``crowd``, rests when pressed against its neighbours and
    gives no way to descent steps (module docstring, items 3 and 6): under a dead-band on
    the roadmap's steps, once every robot within :func:`settle_reach` of it stands on the
    VGVD and is known exactly (no stale or noisy position: a crashed robot's ghost is not
    pressed against)."""
    return (
        rule.deadband != "none"
        and METHODS[rule.method].step == "roadmap"
        and crowd.all_near(_pos(env, me), _tight(settle_reach(rule)), by="position", exact=True)
    )


def _pressed(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, plan: _Plan
) -> bool:
    """Whether ``me`` finds its descent step and every other step that lowers its cell's cost
    forbidden in every round while the others stand where they are (given the right of way
    over every robot), when :func:`_settled`: it is pressed against its neighbours, and
    rests (module docstring, item 3)."""
    if not _settled(env, rule, crowd, me) or plan.mode != "gradient" or plan.step is None:
        return False
    return all(
        _blocker(env, me, crowd, c, rule, 0, way=True) is not None
        for c in (plan.step, *plan.alternatives(env))
    )


def _give_way(
    env: Environment,
    me: RobotView,
    crowd: Crowd,
    rule: DecisionRule,
    k: int,
    cache: PlanCache | None,
) -> Decision | None:
    """A step out of the way of a neighbour with the right of way that this robot holds up.

    For each close neighbour that has the right of way over this robot in round ``k`` (in
    id order), the robot predicts that neighbour's plan from what it knows itself (exact
    when both know the same robots, as in the reference engine). If the neighbour's step is
    not allowed against this robot, the robot takes an allowed step of its own that frees
    the neighbour's step or, failing that, makes room for it (moves away from its target):
    freeing first, then VGVD cells, then the farthest from the target. If the neighbour's
    step is held up by a third robot while this one takes away a step the neighbour could
    otherwise take (the way out of a dead end, say), this robot moves away from the
    neighbour. The prediction only chooses among allowed steps: safety never rests on it.
    """
    p = _pos(env, me)
    near = 2.0 * rule.radius + rule.margin
    wide = _tight(near + me.uncertainty + crowd.max_uncertainty)
    close = crowd.near(p, wide, exclude=(me.id,), by="position")
    settled = _settled(env, rule, crowd, me)
    for j in sorted(close.tolist(), key=lambda j: int(crowd.ids[j])):
        nb = crowd.views[j]
        if not has_way(nb.id, me.id, k):
            continue
        q = crowd.xy[j]
        slack = nb.uncertainty + me.uncertainty
        if math.hypot(float(q[0] - p[0]), float(q[1] - p[1])) >= near + slack:
            continue
        # the neighbour's view: this robot and the others, all but itself
        theirs = _cached_plan(env, nb, crowd, rule, cache, peer=True)
        if theirs.step is None or (theirs.mode == "gradient" and settled):
            continue  # no step, or a descent step among robots all on the VGVD, known exactly
        t = env.centre(theirs.step)
        if step_allowed(rule, q, t, p, way=True, slack=slack):
            # Not held up by this robot. Held up by another, though, with this robot taking
            # away a step it could otherwise take (say the one way out of a dead end)? Then
            # make room: move away from it.
            if _blocker(env, nb, crowd, theirs.step, rule, k) is None:
                continue
            hemmed = any(
                _blocker(env, nb, crowd, c, rule, k, skip=(me.id,)) is None
                and not step_allowed(rule, q, env.centre(c), p, way=True, slack=slack)
                for c in env.neighbours(nb.cell)
            )
            if not hemmed:
                continue
            t = q
        d_now = math.hypot(float(p[0] - t[0]), float(p[1] - t[1]))
        best: tuple[tuple[int, int, float, tuple[int, int]], tuple[int, int]] | None = None
        for c in env.neighbours(me.cell):
            pc = env.centre(c)
            frees = step_allowed(rule, q, t, pc, way=True, slack=slack)
            d_t = math.hypot(float(pc[0] - t[0]), float(pc[1] - t[1]))
            if not frees and d_t <= d_now:
                continue  # neither frees the step nor makes room for it
            if _blocker(env, me, crowd, c, rule, k) is not None:
                continue
            score = (0 if frees else 1, 0 if env.vgvd[c] else 1, -d_t, c)
            if best is None or score < best[0]:
                best = (score, c)
        if best is not None:
            return Decision(target=best[1], mode="yield", proposed=best[1], blocked_by=nb.id)
    return None


def _crowd(
    env: Environment,
    me: RobotView,
    neighbours: Sequence[RobotView] | Crowd,
    cache: PlanCache | None = None,
    partial: bool = False,
) -> Crowd:
    """The crowd a decision queries: ``neighbours`` itself when it is a :class:`Crowd` that
    holds ``me`` as it is (the reference engine's, shared by every robot), else one built
    from ``me`` and the neighbours (but any that carries ``me``'s id), with what depends on
    cells only taken from the robot's last crowd (``cache``) where no cell changed."""
    if isinstance(neighbours, Crowd):
        k = neighbours.index.get(me.id)
        if k is not None and neighbours.views[k] == me:
            return neighbours
        views: list[RobotView] = neighbours.views
    else:
        views = list(neighbours)
    like = None if cache is None else cache.crowd
    crowd = Crowd(env, [me, *(nb for nb in views if nb.id != me.id)], partial=partial, like=like)
    if cache is not None:
        cache.crowd = crowd
    return crowd


def decide(
    env: Environment,
    me: RobotView,
    neighbours: Sequence[RobotView] | Crowd,
    rule: DecisionRule,
    cache: PlanCache | None = None,
    *,
    round: int = 0,
    partial: bool = False,
) -> Decision:
    """Algorithm 1 for one robot: where to go from what it knows (see module docstring).

    ``neighbours``: the views of the other robots (one with ``me``'s id is ignored), or a
    :class:`~dsd.crowd.Crowd` that may hold ``me`` too (built once, shared by many
    decisions). ``round`` is the iteration (lockstep) or decision number, which decides the
    right of way between close robots (:func:`has_way`). With a ``cache`` (one per robot)
    the graph part is re-used while no cell it depends on has changed; the result is the
    same as without one.

    ``partial``: ``neighbours`` may hold only the robots near ``me`` (those within a
    distance it was told, not every robot there is); then no part of the decision rests on
    a statement about every robot (which can cost time, never changes the result), and the
    decision is the one ``me`` makes knowing every robot whenever its
    :attr:`Decision.reach` falls within that distance.
    """
    cell = env.check_cell(me.cell, "own cell")
    if not env.free[cell]:
        raise GraphError(f"robot {me.id} stands in {cell}, which is not a free cell")
    me = me if me.cell == cell else RobotView(me.id, cell, me.position, me.uncertainty)
    crowd = _crowd(env, me, neighbours, cache, partial)
    crowd.watch(_pos(env, me))
    try:
        d = _decide(env, me, crowd, rule, cache, round)
    finally:
        reach = crowd.unwatch()
    return replace(d, reach=reach)


def _decide(
    env: Environment, me: RobotView, crowd: Crowd, rule: DecisionRule, cache: PlanCache | None,
    round: int,
) -> Decision:  # fmt: skip
    """:func:`decide` from the crowd of what ``me`` knows."""
    cell = me.cell
    plan = _cached_plan(env, me, crowd, rule, cache)
    grad, size = plan.gradient, plan.cell_size
    own: Decision
    if plan.step is None and plan.mode == "rest":
        step = _repartition_step(env, me, crowd, rule, plan, round, cache)
        if step is not None:
            plan = _Plan(step, "repartition", step, grad, size, reach=plan.reach)
            plan.alts = []
    if plan.step is None:
        own = Decision(
            target=cell, mode=plan.mode, proposed=plan.proposed, gradient=grad, cell_size=size
        )
    else:
        step = plan.step
        blocker = _blocker(env, me, crowd, step, rule, round)
        if blocker is None:
            return Decision(
                target=step, mode=plan.mode, proposed=step, gradient=grad, cell_size=size
            )
        for alt in plan.alternatives(env):
            if _blocker(env, me, crowd, alt, rule, round) is None:
                return Decision(
                    target=alt, mode=plan.mode, proposed=step, gradient=grad, cell_size=size
                )
        own = Decision(
            target=cell,
            mode="rest" if _pressed(env, me, crowd, rule, plan) else "blocked",
            proposed=step,
            gradient=grad,
            blocked_by=blocker,
            cell_size=size,
        )
    way = _give_way(env, me, crowd, rule, round, cache)
    if way is not None:
        return Decision(
            target=way.target,
            mode="yield",
            proposed=own.proposed,
            gradient=grad,
            blocked_by=way.blocked_by,
            cell_size=size,
        )
    return own
