"""A world that changes while the robots run: the density in force, epoch by epoch.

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
- ``schedule``: densities of any kind, each in force from its iteration on.

An epoch keeps how to make its density, not the density: the environment of an epoch is
made when a run first reaches it (:meth:`Timeline.env`), shares every array but the density
with epoch 0's, and only the last few are kept, so a density that moves a thousand times on
a large map costs one grid at a time. A run with a changing world does not end at rest
before the last change (:meth:`Timeline.settled`); it counts a change as motion.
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

from .build import density_cells
from .density import Density, Gaussian
from .environment import Environment
from .scenario import DensityMoves, Scenario

__all__ = ["Epoch", "Timeline", "path_point", "scenario_timeline", "with_density"]

#: how many epochs' environments a timeline keeps made
_KEEP = 3


@dataclass(frozen=True)
class Epoch:
    """One change of the world: from iteration ``at`` on, the density ``make()`` returns
    (cells of the environment's grid, non-negative) is in force; ``what`` says it in words."""

    at: int
    what: str
    make: Callable[[], NDArray[np.float64]]


def with_density(env: Environment, density: NDArray[np.float64]) -> Environment:
    """``env`` with another density: every other array is the same object."""
    return dataclasses.replace(env, density=np.asarray(density, dtype=np.float64))


class Timeline:
    """The epochs of one run's world over ``base`` (epoch 0); see the module docstring.

    Raises
    ------
    ValueError
        If the epochs do not start after iteration 0, each after the one before.
    """

    def __init__(self, base: Environment, epochs: Sequence[Epoch] = ()) -> None:
        starts = [0] + [e.at for e in epochs]
        if any(b <= a for a, b in itertools.pairwise(starts)):
            raise ValueError(f"epochs must start after iteration 0, in order: {starts}")
        self.base = base
        self.epochs = list(epochs)
        self.starts = starts
        self._made: OrderedDict[int, Environment] = OrderedDict()  # the last few made
        #: what each epoch changed, filled as a run reaches it (``world_changes``)
        self.log: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def changes(self) -> bool:
        """Whether the world changes at all."""
        return bool(self.epochs)

    def epoch_at(self, iteration: int) -> int:
        """The epoch in force at ``iteration``."""
        return bisect.bisect_right(self.starts, iteration) - 1

    def settled(self, iteration: int) -> bool:
        """Whether the last change came before ``iteration``: a run may come to rest from
        here on (not while a change is still to come, nor in the iteration of one)."""
        return iteration > self.starts[-1]

    def density(self, epoch: int) -> NDArray[np.float64]:
        """The density of ``epoch`` (made anew for an epoch not kept)."""
        return self.env(epoch).density

    def env(self, epoch: int) -> Environment:
        """The environment of ``epoch``; the first time, it is made and what changed from
        the epoch before is logged."""
        if epoch == 0:
            return self.base
        got = self._made.get(epoch)
        if got is not None:
            self._made.move_to_end(epoch)
            return got
        if not 0 < epoch < len(self.starts):
            raise IndexError(f"no epoch {epoch} (the world has {len(self.starts)})")
        t0 = time.perf_counter()
        phi = self.epochs[epoch - 1].make()
        env = with_density(self.base, phi)
        if epoch not in self.log:
            before = self.env(epoch - 1).density
            free = self.base.free
            self.log[epoch] = {
                "epoch": epoch,
                "iteration": self.starts[epoch],
                "what": self.epochs[epoch - 1].what,
                "cells_changed": int(np.count_nonzero((phi != before) & free)),
                "update_s": round(time.perf_counter() - t0, 6),
            }
        self._made[epoch] = env
        while len(self._made) > _KEEP:
            self._made.popitem(last=False)
        return env

    def at(self, iteration: int) -> Environment:
        """The environment in force at ``iteration``."""
        return self.env(self.epoch_at(iteration))

    def on(self, base: Environment) -> Timeline:
        """The same epochs over another environment of the same grid (the method's
        decision environment: :func:`dsd.methods.decision_environment`)."""
        if base is self.base:
            return self
        return Timeline(base, self.epochs)

    def world_changes(self, upto: int | None = None) -> list[dict[str, Any]]:
        """What changed, epoch by epoch, up to iteration ``upto`` (every epoch if None):
        ``summary.json``'s ``world_changes``."""
        out = []
        for e in range(1, len(self.starts)):
            if upto is not None and self.starts[e] > upto:
                break
            if e not in self.log:
                self.env(e)
            out.append(self.log[e])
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


def scenario_timeline(scenario: Scenario, env: Environment) -> Timeline:
    """The epochs of ``scenario``'s world over ``env`` (built from it:
    :func:`dsd.build.build_environment`); one epoch, ``env``, if nothing changes.

    Raises
    ------
    ScenarioError
        Naming the key, if a density of an epoch is zero on every free cell, or is not on
        the map (each is evaluated once here, so a bad one fails at load time).
    """
    spec = scenario.density
    if not spec.changes:
        return Timeline(env)
    occ = env.occupancy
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

    epochs: list[Epoch] = []
    if spec.moves is not None:
        assert isinstance(spec.density, Gaussian)
        for at, g in _moving(spec.density, spec.moves, cell_units):
            what = f"density: the gaussian's centre at ({g.x0:.3f}, {g.y0:.3f}) {scenario.units}"
            epochs.append(Epoch(at, what, maker(g, "density.moves")))
    for i, step in enumerate(spec.schedule):
        what = f"density: schedule[{i}] ({type(step.density).__name__.lower()})"
        epochs.append(Epoch(step.at, what, maker(step.density, f"density.schedule[{i}].density")))
    for ep in epochs:
        ep.make()  # each one evaluated once: a bad density fails at load time
    return Timeline(env, epochs)
