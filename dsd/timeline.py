"""A world that changes while the robots run: the density and the map in force, epoch by
epoch.

A run's world is a list of *epochs*. Epoch 0 is the scenario's environment; epoch ``e > 0``
is in force from iteration ``at`` up to the next epoch's: the decisions of that iteration
are taken in it, and H* after them is measured in it. Under the realtime and virtual
clocks an iteration is the time one step takes at the speed limit (``cell_size / speed``
seconds from the start), the round of :func:`dsd.decision.has_way`, so the density moves
with the world's time, not with how fast the agents decide.

Where epochs come from (``density:`` in a scenario, :class:`~dsd.scenario.DensitySpec`):

- ``moves``: a gaussian whose centre follows a path at a speed; the density in force is
  re-evaluated every ``every`` iterations (by default, the iterations the centre takes to
  cross one cell), and once more when the centre reaches the path's end;
- ``schedule``: densities of any kind, each in force from its iteration on;
- ``map.changes``: rectangles that become occupied, free or as loaded. Each makes a map
  version, built once at load time as a scenario's map is (:func:`dsd.build.environment_on`),
  its distance transforms updated from the version before
  (:func:`dsd.distance.updated_distance`). A change of the map that would leave a robot on a
  cell no longer free waits until none stands there (:meth:`Timeline.advance`).

An epoch keeps how to make its density, not the density: the environment of an epoch is
made when a run first reaches it (:meth:`Timeline.env`), shares every array but the density
with its map version's, and only the last few are kept, so a density that moves a thousand
times on a large map costs one grid at a time. A run with a changing world does not end at
rest before the last change (:meth:`Timeline.settled`); it counts a change as motion.
"""

from __future__ import annotations

import bisect
import dataclasses
import itertools
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .build import density_cells, environment_on
from .density import Density, Gaussian
from .distance import Distance, updated_distance
from .environment import Environment
from .errors import ScenarioError
from .maps import OccupancyMap
from .scenario import DensityMoves, MapChange, Scenario

__all__ = [
    "Epoch",
    "Timeline",
    "changed_occupancy",
    "path_point",
    "scenario_timeline",
    "with_density",
]

#: how many epochs' environments a timeline keeps made
_KEEP = 3


@dataclass(frozen=True)
class Epoch:
    """One change of the world, in force from iteration ``at`` on (or later: a change of
    the map waits for the robots, :meth:`Timeline.advance`): the density ``make()``
    returns (None: the density before stays), on the map of version ``map_version``
    (:attr:`Timeline.maps`); ``what`` says it in words."""

    at: int
    what: str
    make: Callable[[], NDArray[np.float64]] | None = None
    map_version: int = 0


def with_density(env: Environment, density: NDArray[np.float64]) -> Environment:
    """``env`` with another density: every other array is the same object."""
    return dataclasses.replace(env, density=np.asarray(density, dtype=np.float64))


class Timeline:
    """The epochs of one run's world over ``base`` (epoch 0); see the module docstring.
    ``maps[j - 1]()`` makes the environment of map version ``j`` (its density is the
    scenario's; an epoch puts its own in).

    Raises
    ------
    ValueError
        If the epochs do not start after iteration 0, in order, or name a map version
        there is none of.
    """

    def __init__(
        self,
        base: Environment,
        epochs: Sequence[Epoch] = (),
        maps: Sequence[Callable[[], Environment]] = (),
    ) -> None:
        planned = [0] + [e.at for e in epochs]
        if any(b < a for a, b in itertools.pairwise(planned)) or (epochs and planned[1] < 1):
            raise ValueError(f"epochs must start after iteration 0, in order: {planned}")
        if any(not 0 <= e.map_version <= len(maps) for e in epochs):
            raise ValueError("an epoch names a map version there is none of")
        self.base = base
        self.epochs = list(epochs)
        self.maps = list(maps)
        #: when each epoch was planned to start, and (``starts``) when each epoch the run
        #: has entered did
        self.planned = planned
        self.starts = [0]
        # the epoch whose density each epoch has (0: the scenario's)
        self._dens = [0]
        for i, ep in enumerate(self.epochs, start=1):
            self._dens.append(i if ep.make is not None else self._dens[-1])
        self._made: OrderedDict[int, Environment] = OrderedDict()  # the last few made
        self._map_envs: dict[int, Environment] = {0: base}
        #: the seconds each map version took to make (GVD, grid and all)
        self.map_seconds: dict[int, float] = {}
        #: what each epoch changed, logged when it is first made (``world_changes``)
        self.log: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.planned)

    @property
    def changes(self) -> bool:
        """Whether the world changes at all."""
        return bool(self.epochs)

    @property
    def epoch(self) -> int:
        """The last epoch entered."""
        return len(self.starts) - 1

    def epoch_at(self, iteration: int) -> int:
        """The epoch in force at ``iteration`` (of those entered so far)."""
        return bisect.bisect_right(self.starts, iteration) - 1

    def advance(self, iteration: int, cells: Sequence[tuple[int, int]] = ()) -> bool:
        """Enter every epoch due by ``iteration`` whose map has a free cell for each robot
        standing in ``cells``; True if one was entered. A change of the map that would put
        an obstacle where a robot stands waits, iteration by iteration, until none does
        (every epoch after it waits too): the world never drops a wall on a robot."""
        entered = False
        while self.epoch + 1 < len(self.planned) and self.planned[self.epoch + 1] <= iteration:
            nxt = self.epoch + 1
            if self.changes_map(nxt):
                free = self.map_env(self.epochs[nxt - 1].map_version).free
                if not all(free[c] for c in cells):
                    break
            self.starts.append(iteration)
            entered = True
        return entered

    def changes_map(self, epoch: int) -> bool:
        """Whether ``epoch`` changes the map (not only the density)."""
        before = self.epochs[epoch - 2].map_version if epoch > 1 else 0
        return epoch > 0 and self.epochs[epoch - 1].map_version != before

    def settled(self, iteration: int) -> bool:
        """Whether the last change came before ``iteration``: a run may come to rest from
        here on (not while a change is still to come, nor in the iteration of one)."""
        return self.epoch + 1 == len(self.planned) and iteration > self.starts[-1]

    def map_env(self, version: int) -> Environment:
        """The environment of map version ``version`` (made once), with the scenario's
        density."""
        got = self._map_envs.get(version)
        if got is None:
            t0 = time.perf_counter()
            got = self._map_envs[version] = self.maps[version - 1]()
            self.map_seconds[version] = time.perf_counter() - t0
        return got

    def env(self, epoch: int) -> Environment:
        """The environment of ``epoch``; the first time, it is made and what changed from
        the epoch before is logged."""
        if epoch == 0:
            return self.base
        got = self._made.get(epoch)
        if got is not None:
            self._made.move_to_end(epoch)
            return got
        if not 0 < epoch < len(self.planned):
            raise IndexError(f"no epoch {epoch} (the world has {len(self.planned)})")
        t0 = time.perf_counter()
        ep = self.epochs[epoch - 1]
        on = self.map_env(ep.map_version)
        d = self._dens[epoch]
        if d == 0:
            env = on if on.density is self.base.density else with_density(on, self.base.density)
        else:
            env = with_density(on, self.epochs[d - 1].make())  # type: ignore[misc]
        if epoch not in self.log:
            before = self.env(epoch - 1)
            row: dict[str, Any] = {
                "what": ep.what,
                "cells_changed": int(
                    np.count_nonzero((env.density != before.density) & env.free)
                    + np.count_nonzero(env.free != before.free)
                ),
                "update_s": round(time.perf_counter() - t0, 6),
            }
            if self.changes_map(epoch):
                row["free_cells_changed"] = int(np.count_nonzero(env.free != before.free))
                row["vgvd_cells_changed"] = int(np.count_nonzero(env.vgvd != before.vgvd))
                row["gvd_update_s"] = round(self.map_seconds.get(ep.map_version, 0.0), 6)
            self.log[epoch] = row
        self._made[epoch] = env
        while len(self._made) > _KEEP:
            self._made.popitem(last=False)
        return env

    def at(self, iteration: int) -> Environment:
        """The environment in force at ``iteration``."""
        return self.env(self.epoch_at(iteration))

    def on(self, base: Environment, method: Callable[[Environment], Environment]) -> Timeline:
        """The same epochs over ``base``, the method's decision environment of this one's
        (``method``: :func:`dsd.methods.decision_environment` for the run's method), which
        it makes of every map version too."""
        if base is self.base:
            return self
        maps = [lambda v=v: method(self.map_env(v)) for v in range(1, len(self.maps) + 1)]
        out = Timeline(base, self.epochs, maps)
        out.starts = self.starts  # one world: entering an epoch in one enters it in both
        return out

    def world_changes(self) -> list[dict[str, Any]]:
        """What changed, epoch by epoch, for every epoch the run entered:
        ``summary.json``'s ``world_changes``."""
        out = []
        for e in range(1, len(self.starts)):
            if e not in self.log:
                self.env(e)
            start, planned = self.starts[e], self.planned[e]
            when = {"epoch": e, "iteration": start, "planned": planned}
            out.append({**when, **self.log[e], "waited": start - planned})
        return out


def path_point(
    start: tuple[float, float], path: Sequence[tuple[float, float]], d: float
) -> tuple[float, float]:
    """The point ``d`` along the polyline from ``start`` through ``path`` (its end beyond)."""
    x, y = start
    for px, py in path:
        seg = math.hypot(px - x, py - y)
        if d <= seg and seg > 0:
            f = d / seg
            return (x + f * (px - x), y + f * (py - y))
        d -= seg
        x, y = px, py
    return (x, y)


def _moving(g: Gaussian, mv: DensityMoves, cell_units: float) -> list[tuple[int, Gaussian]]:
    """The iterations at which a gaussian moving by ``mv`` is re-evaluated, and where it is."""
    total, (x, y) = 0.0, (g.x0, g.y0)
    for px, py in mv.path:
        total += math.hypot(px - x, py - y)
        x, y = px, py
    if total <= 0:
        return []
    every = mv.every if mv.every is not None else max(1, math.ceil(cell_units / mv.speed))
    end = mv.start + math.ceil(total / mv.speed)
    ats = [*range(mv.start + every, end, every), end]
    out = []
    for at in ats:
        cx, cy = path_point((g.x0, g.y0), mv.path, min((at - mv.start) * mv.speed, total))
        out.append((at, dataclasses.replace(g, x0=cx, y0=cy)))
    return out


def changed_occupancy(
    scenario: Scenario, occ: OccupancyMap, changes: Sequence[MapChange], cell_size: float
) -> OccupancyMap:
    """``occ`` with ``changes`` made, in order (the scenario's units and frame).

    Raises
    ------
    ScenarioError
        Naming ``map.changes[i]``, for a rectangle that covers no pixel of the map.
    """
    free = occ.free.copy()
    raw = None if occ.raw_free is None else occ.raw_free.copy()
    occupied = None if occ.occupied is None else occ.occupied.copy()
    H, W = free.shape
    res = occ.resolution
    f = cell_size if scenario.units == "cells" else 1.0
    ox, oy = (occ.origin[0], occ.origin[1]) if scenario.frame == "map" else (0.0, 0.0)
    for i, ch in enumerate(changes):  # (a prefix of the scenario's: i is its index there)
        x0, y0, x1, y1 = (v * f for v in ch.rect)
        x0, x1, y0, y1 = x0 - ox, x1 - ox, y0 - oy, y1 - oy
        # the pixels whose centres lie in the rectangle
        c0, c1 = max(math.ceil(x0 / res - 0.5), 0), min(math.floor(x1 / res - 0.5), W - 1)
        r0, r1 = max(math.ceil(H - 0.5 - y1 / res), 0), min(math.floor(H - 0.5 - y0 / res), H - 1)
        if c0 > c1 or r0 > r1:
            raise ScenarioError(
                f"the rectangle {list(ch.rect)} covers no pixel of the map "
                f"({W * res:.2f} x {H * res:.2f} m at {res:g} m/px)",
                file=scenario.file,
                key=f"map.changes[{i}].{ch.kind}",
            )
        block = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        if ch.kind == "restore":  # as loaded
            free[block] = occ.free[block]
            if raw is not None and occ.raw_free is not None:
                raw[block] = occ.raw_free[block]
            if occupied is not None and occ.occupied is not None:
                occupied[block] = occ.occupied[block]
            continue
        to = ch.kind == "clear"
        free[block] = to
        if raw is not None:
            raw[block] = to
        if occupied is not None:
            occupied[block] = not to
    return dataclasses.replace(occ, free=free, raw_free=raw, occupied=occupied)


def scenario_timeline(scenario: Scenario, env: Environment) -> Timeline:
    """The epochs of ``scenario``'s world over ``env`` (built from it:
    :func:`dsd.build.build_environment`); one epoch, ``env``, if nothing changes.

    Raises
    ------
    ScenarioError
        Naming the key, if a density of an epoch is zero on every free cell, or is not on
        the map, or a map as a change leaves it holds no space for a robot (each is made
        once here, so a bad one fails at load time).
    """
    spec = scenario.density
    mapch = scenario.map.changes
    if not spec.changes and not mapch:
        return Timeline(env)
    occ = env.occupancy
    if mapch and (occ is None or scenario.gvd.roadmap is not None or scenario.method != "gvd"):
        raise ScenarioError(
            "a map that changes needs the gvd method with the GVD as its roadmap (not "
            "gvd.roadmap), on a map image",
            file=scenario.file,
            key="map.changes",
        )
    cell_units = 1.0 if scenario.units == "cells" else env.cell_size

    def maker(d: Density, key: str) -> Callable[[], NDArray[np.float64]]:
        def make() -> NDArray[np.float64]:
            return density_cells(
                scenario,
                d,
                env.free,
                env.cell_size,
                cell_px=env.cell_px,
                map_shape=None if occ is None else occ.shape,
                origin=env.frame_origin,
                key=key,
            )

        return make

    # (iteration, what, density maker or None for a map change); a map change first on ties
    plan: list[tuple[int, int, str, Callable[[], NDArray[np.float64]] | None]] = []
    if spec.moves is not None:
        assert isinstance(spec.density, Gaussian)
        for at, g in _moving(spec.density, spec.moves, cell_units):
            what = f"density: the gaussian's centre at ({g.x0:.3f}, {g.y0:.3f}) {scenario.units}"
            plan.append((at, 1, what, maker(g, "density.moves")))
    for i, step in enumerate(spec.schedule):
        what = f"density: schedule[{i}] ({type(step.density).__name__.lower()})"
        plan.append((step.at, 1, what, maker(step.density, f"density.schedule[{i}].density")))
    for ch in mapch:
        plan.append((ch.at, 0, f"map: {ch.kind} {list(ch.rect)} {scenario.units}", None))
    plan.sort(key=lambda p: (p[0], p[1]))
    epochs: list[Epoch] = []
    version = 0
    for at, is_density, what, make in plan:
        version += 1 - is_density
        epochs.append(Epoch(at, what, make, version))
    for ep in epochs:
        if ep.make is not None:
            ep.make()  # each one evaluated once: a bad density fails at load time

    # the last map made and its distance transforms: each map's are updated from the one
    # before's where a change reaches (dsd.distance.updated_distance: equal to computing
    # them anew), so the maps are made in order, here
    chain: list[tuple[int, Distance]] = []

    def map_maker(v: int) -> Callable[[], Environment]:
        def make() -> Environment:
            assert occ is not None
            done, before = chain.pop() if chain else (0, Distance.of(occ.free))
            assert done == v - 1, "maps are made in order"
            now = changed_occupancy(scenario, occ, mapch[:v], env.cell_size)
            chain.append((v, updated_distance(before, now.free)))
            return environment_on(scenario, now, distance=chain[-1][1])

        return make

    tl = Timeline(env, epochs, [map_maker(v) for v in range(1, len(mapch) + 1)])
    for v in range(1, len(mapch) + 1):
        tl.map_env(v)  # made once here: a map that holds no robot fails at load time
    chain.clear()  # (twelve bytes a pixel: not kept once every map is made)
    return tl
