"""What one robot's step does to H* once the cells are re-drawn, from the robot's own view.

The dead-band of :mod:`dsd.decision` prices a step with the partition held fixed: the robot
moves only if the step lowers the cost of its *current* cell. That is safe (H* cannot rise)
but short-sighted: a step can lower H* only once the cells are re-drawn (the robot's cell
grows towards emptier ground while a neighbour's shrinks), and robots that refuse such steps
come to rest in a worse configuration (the office rests 20 % above the paper's rule).

:func:`move_gain` computes, exactly and locally, the change of H* when one robot moves to a
neighbouring cell and every other robot stays: only the vertices of its cell before or after
the step change owner, so the change is

    sum over V_k u V'_k of phi(v) (d_after(v)^2 - d_before(v)^2)

with ``d`` the distance to the vertex's owner, the robot itself (at its cell or at the step)
or the nearest other robot. It also names the robots whose cells change (the robots that
give or take a vertex): :mod:`dsd.decision` lets two such steps happen in one round only if
they touch disjoint sets of robots, which is what keeps H* from rising when several robots
take them at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _kernels as K
from .crowd import Crowd, StepCell
from .dijkstra import labels_within, source_ranks, target_labels
from .environment import Environment
from .fields import field_pool
from .neighbours import ClaimBound, OwnSearch, own_search, vgvd_distance

__all__ = ["Gain", "Reliance", "cannot_lower", "move_gain", "priced_gain", "priority"]

_MASK = (1 << 64) - 1


def priority(robot: int, round: int) -> int:
    """A robot's rank in round ``round`` among the robots whose re-partition steps conflict
    (the larger moves): splitmix64 of the pair, so every robot comes first now and then,
    whatever the ids, and every robot that knows the pair ranks it alike."""
    x = (int(robot) * 0x9E3779B97F4A7C15 + int(round) * 0xD1B54A32D192ED03 + 1) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


@dataclass(frozen=True)
class Gain:
    """The change of H* when robot ``robot`` steps from ``cell`` to ``step``, alone.

    Attributes
    ----------
    delta : float
        H* after the step minus H* before (H* units; negative: the step lowers H*).
    before : float
        The part of H* the step changes, before it (the scale of ``delta``).
    touched : frozenset of int
        Ids of the other robots whose cells change (they give or take a vertex).
    reach : float
        Metres from the robot's cell centre to the farthest robot of ``touched``.
    depends : float
        Metres: robots whose cell centre is farther from the robot's cannot change this
        answer (an exact bound, from the search).
    """

    robot: int
    cell: tuple[int, int]
    step: tuple[int, int]
    delta: float
    before: float
    touched: frozenset[int]
    reach: float
    depends: float

    @property
    def lowers(self) -> bool:
        """Whether the step lowers H* (beyond rounding)."""
        return self.delta < -1e-9 * self.before


def _cell(
    env: Environment, crowd: Crowd, robot: int, cell: tuple[int, int]
) -> tuple[NDArray[np.int64], NDArray[np.float64], float, OwnSearch, ClaimBound]:
    """The vertices and d* of the cell of robot ``robot`` standing at ``cell``, among the
    crowd's other robots on the VGVD (exact: :func:`dsd.neighbours.own_search`), the
    metres from ``cell`` beyond which no robot changes it (as a plan's reach), the search
    and the claim bound over the cell."""
    found = own_search(env, crowd, robot, cell)
    res = found.result
    claims = ClaimBound(env, res)
    reach = max(claims.reach(env.centre(cell)), found.shaped)
    return res.cell_vertices(), res.cell_distances(), reach, found, claims


@dataclass(frozen=True, eq=False)
class Reliance:
    """What a :class:`Gain` relies on beside the robot's cell before the step, so that it
    can be kept when robots it looked at move (:mod:`dsd.decision`): it holds while the
    robot keeps its cell, none of the ``robots`` changes cell or leaves the VGVD, and no
    robot that changed cell or came onto the VGVD stands where it might claim part of the
    cell after the step (``claims``) or be nearer to a vertex that changes owner than its
    owner is (``near``)."""

    robots: frozenset[int]  # the robots bordering the cell after the step, and `touched`
    claims: ClaimBound
    # the vertices that change owner: centres (metres), d* to their nearest other robot,
    # and (W1 - W2) h
    near: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]

    def spoilt_by(self, env: Environment, pts: NDArray[np.float64]) -> bool:
        """Whether a robot on the VGVD at one of ``pts`` (metres, ``(n, 2)``), not there
        when the gain was priced, might change it."""
        if self.claims.any_claim(pts):
            return True
        at, dist, floor = self.near
        guard = dist * (1 + 1e-9) + 1e-12
        for p in pts:
            if not np.all(guard < env.w2 * np.hypot(at[:, 0] - p[0], at[:, 1] - p[1]) + floor):
                return True
        return False


def _within(
    env: Environment,
    old_d: NDArray[np.float64],
    new_d: NDArray[np.float64],
    in_old: NDArray[np.bool_],
    in_new: NDArray[np.bool_],
    edge: int,
) -> int | None:
    """How far (ticks) the nearest other robot can be from a vertex that changes owner with
    a step: no farther than the robot before the step from one it loses (which the robot
    after the step does not win, though within one edge of it), nor than the robot after
    the step from one it gains (which the robot before it did not win): the larger of the
    two distances plus the step's ``edge`` (ticks)."""
    lost = old_d[~in_new[in_old]]
    won = new_d[~in_old[in_new]]
    far = max(float(lost.max()) if lost.size else 0.0, float(won.max()) if won.size else 0.0)
    if not math.isfinite(far):
        return None
    return math.ceil(far / env.tick) + 1 + edge


def _bound_terms(
    env: Environment, centre: NDArray[np.float64], verts: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The terms of the bound of :mod:`dsd.neighbours` at the flat vertices ``verts``: their
    centres (metres), distances from ``centre`` and ``(W1 - W2) h``."""
    C = env.shape[1]
    vx = env.centres(np.column_stack([verts // C, verts % C]))
    off = np.hypot(vx[:, 0] - centre[0], vx[:, 1] - centre[1])
    floor = (env.w1 - env.w2) * vgvd_distance(env).ravel()[verts]
    return vx, off, floor


def _nearest_other(
    env: Environment,
    crowd: Crowd,
    robot: int,
    centre: NDArray[np.float64],
    verts: NDArray[np.int64],
    within: int | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], float, NDArray[np.float64], NDArray[np.float64]]:
    """For each vertex of ``verts`` (flat, increasing): d* to the nearest robot on the VGVD
    but ``robot`` (``inf`` if none reaches it) and that robot's id (-1), with the crowd's
    tie-break; the radius (metres from ``centre``) beyond which no robot matters; and the
    vertices' centres and ``(W1 - W2) h`` (the bound's terms).

    Starts with the robots near ``centre`` and widens until every robot left out is provably
    farther from every vertex than the robot found: a robot on the VGVD ``rho`` or more from
    ``centre`` is at least ``W2 (rho - |v - centre|) + (W1 - W2) h(v)`` from vertex ``v``
    (the bound of :mod:`dsd.neighbours`). ``within``: as :func:`target_labels`'s, for the
    nearest other robot of any of ``verts`` (:func:`_within`)."""
    if verts.size == 0:
        return np.zeros(0), np.zeros(0, np.int64), 0.0, np.zeros((0, 2)), np.zeros(0)
    vx, off, floor = _bound_terms(env, centre, verts)
    total = len(crowd.others((robot,), on_vgvd=True))
    rho = float(off.max()) + 4.0 * env.cell_size
    while True:
        idx = crowd.near(centre, rho, exclude=(robot,), on_vgvd=True)
        dist = np.full(verts.size, np.inf)
        owner = np.full(verts.size, -1, np.int64)
        if idx.size:
            cells = [(int(crowd.rc[j, 0]), int(crowd.rc[j, 1])) for j in idx]
            ids = crowd.ids[idx]
            flat = crowd.flat[idx].astype(np.int64)
            ranks = source_ranks(env, cells, ids.tolist())
            got = (
                labels_within(env, flat, verts, within, ranks=ranks)
                if within is not None and len(idx) < total
                else target_labels(env, flat, verts, ranks=ranks, within=within)
            )
            if got is None:
                # a vertex's nearest robot among these is farther than its nearest of all
                # can be: one is left out, so the test below would fail; widen at once
                rho *= 2.0
                continue
            d, o = got
            hit = o >= 0
            dist[hit] = d[hit].astype(np.float64) * env.tick
            owner[hit] = ids[o[hit]]
        if bool(np.all(dist * (1 + 1e-9) + 1e-12 < env.w2 * (rho - off) + floor)):
            return dist, owner, rho, vx, floor
        if len(idx) >= total:
            # none is left out: no robot is farther than the bound's radius needs (a robot
            # that came there would be nearer to a vertex only if within it)
            return dist, owner, _bound_radius(env, dist, off, floor), vx, floor
        rho *= 2.0


def _bound_radius(
    env: Environment,
    dist: NDArray[np.float64],
    off: NDArray[np.float64],
    floor: NDArray[np.float64],
) -> float:
    """Metres from the centre beyond which no robot on the VGVD is nearer to any vertex than
    ``dist`` (``inf`` if a vertex has no robot): the bound of :func:`_nearest_other`."""
    if not bool(np.isfinite(dist).all()):
        return math.inf
    need = off + (dist * (1 + 1e-9) + 1e-12 - floor) / env.w2
    return max(float(need.max()), 0.0) * (1 + 1e-6) + 1e-6


def _farthest(env: Environment, crowd: Crowd, cell: tuple[int, int], ids: frozenset[int]) -> float:
    """Metres from ``cell``'s centre to the farthest of the robots ``ids`` (0 with none)."""
    if not ids:
        return 0.0
    pts = crowd.centres[[crowd.index[i] for i in ids]]
    c = env.centre(cell)
    return float(np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]).max())


def _others_known(
    env: Environment, centre: NDArray[np.float64], verts: NDArray[np.int64], at_step: StepCell
) -> tuple[NDArray[np.float64], NDArray[np.int64], float, NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_nearest_other` from the tessellation's labels (:meth:`StepCell.nearest_other`),
    with the radius beyond which no robot could be nearer to any of ``verts`` than the one
    found (the same bound: a robot on the VGVD ``rho`` from ``centre`` is at least ``W2 (rho
    - |v - centre|) + (W1 - W2) h(v)`` from ``v``)."""
    if verts.size == 0:
        return np.zeros(0), np.zeros(0, np.int64), 0.0, np.zeros((0, 2)), np.zeros(0)
    vx, off, floor = _bound_terms(env, centre, verts)
    d, owner = at_step.nearest_other(verts)
    hit = owner >= 0
    dist = np.full(verts.size, np.inf)
    dist[hit] = d[hit].astype(np.float64) * env.tick
    return dist, owner, _bound_radius(env, dist, off, floor), vx, floor


#: other robots up to which :func:`cannot_lower` scans the map (it reads every one's field
#: at every free cell it cannot settle sooner)
SCAN_SOURCES = 32


def cannot_lower(env: Environment, crowd: Crowd, robot: int, step: tuple[int, int]) -> bool:
    """True only if ``robot``'s step to ``step`` cannot lower H* (:attr:`Gain.lowers` of
    :func:`priced_gain` is False): a certificate from kept single-source fields
    (:mod:`dsd.fields`), at the cost of one pass over them. False says nothing: price it.

    With every other robot on the VGVD staying, H* changes by exactly ``sum phi (min(d_s,
    o)^2 - min(d_p, o)^2)`` over the map, ``d_s`` and ``d_p`` the distances from the step
    and from the robot's cell, ``o`` from the nearest other robot (who owns a cell does not
    change the distance it is served at, so ties do not matter). Where every field is kept,
    that sum is read off them; a sum at least ``1e-10`` of its own scale above zero is a
    true change of at least zero, and then :func:`priced_gain`'s (its rounding is some
    ``1e-13`` of the same scale) cannot fall below its ``-1e-9`` threshold. On the faulty
    office under the virtual clock 98 % of the priced steps do not lower H*."""
    pool = field_pool(env)
    if pool is None:
        return False
    k = crowd.index[robot]
    flat = crowd.flat.tolist()
    on = crowd.on_vgvd.tolist()
    others = [f for j, f in enumerate(flat) if j != k and on[j]]
    if len(others) > SCAN_SOURCES:
        return False
    slots = pool.kept([env.flat(step), flat[k], *others])
    if slots is None:
        return False
    delta, scale, ok = K.step_change(pool.dist, slots[0], slots[1], slots[2:], pool.density)
    return bool(ok) and delta >= 1e-10 * scale


def move_gain(
    env: Environment,
    crowd: Crowd,
    robot: int,
    step: tuple[int, int],
    before: tuple[NDArray[np.int64], NDArray[np.float64]] | None = None,
) -> Gain:
    """The change of H* when ``robot`` (on the VGVD, in ``crowd``) steps to ``step`` and every
    other robot of the crowd on the VGVD stays (see the module docstring).

    ``before``: the robot's current cell (vertices, d*), when the caller has it.
    """
    return priced_gain(env, crowd, robot, step, before)[0]


def priced_gain(
    env: Environment,
    crowd: Crowd,
    robot: int,
    step: tuple[int, int],
    before: tuple[NDArray[np.int64], NDArray[np.float64]] | None = None,
) -> tuple[Gain, Reliance | None]:
    """:func:`move_gain`, and what it relies on (None: on every robot within its
    ``depends``, as when the robot's cell after the step is empty)."""
    k = crowd.index[robot]
    cell = (int(crowd.rc[k, 0]), int(crowd.rc[k, 1]))
    old_v, old_d = before if before is not None else _cell(env, crowd, robot, cell)[:2]
    centre = env.centre(cell)
    at_step = None
    if crowd.shared and crowd.on_vgvd[k]:
        # every robot decides from this crowd: the step's cell and the nearest others from
        # the one tessellation of all of them, instead of two searches
        at_step = crowd.tessellation().at_step(robot, step)
        new_v, new_d = at_step.cell_vertices(), at_step.cell_distances()
        claims = ClaimBound(env, at_step)
        bordering = at_step.bordering
        new_reach = max(claims.reach(env.centre(step)), _farthest(env, crowd, step, bordering))
    else:
        new_v, new_d, new_reach, found, claims = _cell(env, crowd, robot, step)
        bordering = found.bordering
    verts, in_old, in_new = K.merge_sorted(old_v, new_v)  # both flat and increasing
    changed = in_old != in_new
    # only the vertices that change owner need the nearest other robot: the robot keeps the
    # others before and after, at its old and its new distance
    if at_step is not None:
        other, owner, rho, at, floor = _others_known(env, centre, verts[changed], at_step)
    else:
        other, owner, rho, at, floor = _nearest_other(
            env, crowd, robot, centre, verts[changed],
            _within(env, old_d, new_d, in_old, in_new, env.edge_ticks(cell, step)),
        )  # fmt: skip
    d_old = np.zeros(verts.size)
    d_old[in_old] = old_d
    d_old[changed & ~in_old] = other[~in_old[changed]]
    d_new = np.zeros(verts.size)
    d_new[in_new] = new_d
    d_new[changed & ~in_new] = other[~in_new[changed]]
    phi = env.density.ravel()[verts]
    h_old = float(np.dot(phi, d_old * d_old)) * env.cell_area
    h_new = float(np.dot(phi, d_new * d_new)) * env.cell_area
    touched = frozenset(int(i) for i in np.unique(owner) if i >= 0)
    reach = _farthest(env, crowd, cell, touched)
    delta = h_new - h_old if math.isfinite(h_new) and math.isfinite(h_old) else math.inf
    # robots farther than this from the robot's cell change neither the new cell nor the
    # nearest others of the changed vertices (the old cell is the caller's plan's)
    depends = max(rho, new_reach + float(np.hypot(*(env.centre(step) - centre))))
    gain = Gain(robot, cell, step, delta, h_old, touched, reach, depends)
    if new_v.size == 0:
        return gain, None
    return gain, Reliance(bordering | touched, claims, (at, other, floor))
