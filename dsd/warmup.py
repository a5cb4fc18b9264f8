"""Every compiled path of a decision, taken once, before a run's clock starts.

A decision calls the numba kernels of :mod:`dsd._kernels`. The first call of each kernel in
a process loads it from numba's cache, or compiles it where the cache has not got it (a
fresh install, or a kernel no run on this machine has called with those argument types):
from a few milliseconds to several seconds a kernel, holding the GIL. Which kernels a
decision calls depends on its situation: a robot that knows more than 32 others looks them
up through a sorted strip, a resting robot prices re-partition steps, a robot whose kept
plan still holds checks it against the claim bound, a map whose distance fields are kept
floods cells from them. Taken on one robot alone, a warm-up missed half of those; the first
iteration with 50 robots then compiled them, more than ten seconds in each of two agent
processes on a loaded machine, and the lockstep world timed every robot out: the run was no
longer the reference run.

:func:`take_every_path` runs a small deployment of its own, on a corridor built to take all
of them in a few rounds: 36 robots (a crowd above the strip's threshold), on the VGVD of a
uniform corridor where they are soon at rest, deciding with plan caches round after round.
Nothing it computes is kept for a run but the compiled kernels and its own map's caches,
which go with the map, so a run does not change (the kernels compute the same with or
without it). ``tests/dsd/test_warmup.py`` checks, in a fresh process, that after it the
decisions of a 50-robot deployment on a real map load no kernel.
"""

from __future__ import annotations

import threading

import numpy as np

from .decision import Decision, DecisionRule, PlanCache, RobotView, decide
from .environment import Environment

__all__ = ["take_every_path"]

#: robots of the warm-up deployment: more than the 32 above which a crowd looks its robots
#: up through a sorted strip (:meth:`dsd.crowd.Crowd.near`)
ROBOTS = 36
#: rounds of the warm-up deployment: enough for the robots to come to rest and price
#: re-partition steps (under the default dead-band 138 of its 146 decisions are to rest)
ROUNDS = 4
#: robots of the second, small warm-up deployment (see :func:`take_every_path`)
FEW = 8

_DONE: set[tuple[str, str, str]] = set()  # the rules' kinds this process has taken
_LOCK = threading.Lock()


def _corridor(rule: DecisionRule) -> Environment:
    """A straight corridor with its VGVD along the middle, its cells sized so that robots two
    cells apart keep more than ``2 r + margin`` between them."""
    rows, cols = 9, 2 * ROBOTS + 8
    free = np.ones((rows, cols), bool)
    vgvd = np.zeros((rows, cols), bool)
    vgvd[rows // 2] = True
    cell = (2 * rule.radius + rule.margin) / 1.5
    density = np.ones((rows, cols))
    density[:, cols // 3 :] = 2.0  # a step in the density: the robots' cells differ
    return Environment.from_arrays(free, vgvd, density, w1=10.0, w2=1.0, cell_size=cell)


def _deploy(
    env: Environment, rule: DecisionRule, cells: list[tuple[int, int]]
) -> list[tuple[int, int]]:
    """:data:`ROUNDS` rounds of robots at ``cells`` deciding with plan caches; where they end."""
    caches = [PlanCache() for _ in cells]
    for k in range(1, ROUNDS + 1):
        views = [RobotView(i, c) for i, c in enumerate(cells)]
        moves: list[Decision] = [
            decide(env, views[i], views, rule, caches[i], round=k) for i in range(len(cells))
        ]
        taken = set(cells)
        for i, d in enumerate(moves):
            if d.moves and d.target not in taken:
                taken.discard(cells[i])
                taken.add(d.target)
                cells[i] = d.target
    return cells


def take_every_path(rule: DecisionRule) -> None:
    """Take every compiled path :func:`dsd.decision.decide` can take under ``rule`` (its
    dead-band, method and gradient; the robot size does not change which kernels run), once
    per process: see the module docstring."""
    kind = (rule.deadband, rule.method, rule.gradient)
    with _LOCK:
        if kind in _DONE:
            return
        _DONE.add(kind)
    env = _corridor(rule)
    row = env.shape[0] // 2
    cells = _deploy(env, rule, [(row, 4 + 2 * i) for i in range(ROBOTS)])
    # and a few (at most 32 others on the VGVD: a step's price is then first tried on the
    # kept fields, :func:`dsd.repartition.cannot_lower`), as a large run is before most of
    # its robots reach the VGVD
    _deploy(env, rule, [(row, 4 + 6 * i) for i in range(FEW)])
    # a robot off the VGVD among them, and one alone
    off = RobotView(ROBOTS, (0, 2 * ROBOTS))
    decide(env, off, [RobotView(i, c) for i, c in enumerate(cells)], rule)
    decide(env, RobotView(0, cells[0]), [], rule)
