"""Seeded random start placements and the deadlock battery that uses them.

A battery runs a scenario many times from random starts and counts what went wrong: runs
that ended with a robot held back by another (``deadlocked``), off the roadmap or with
nowhere to go (``stuck``), that ran out of iterations, and collisions. Two kinds of
placement:

- ``uniform``: robots drawn one by one uniformly over the free cells of the largest
  robot-usable component, each at least ``2 r + s`` (one cell more than touching) from the
  robots already placed;
- ``packed``: a random point of that component, then the free cells nearest to it taken
  greedily at that same minimum spacing, so that all robots stand within a few metres of
  one point, as close as the start check allows.

Used by ``tests/dsd/test_stress.py`` and ``bench/bench_deadlock.py``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .build import build_environment, components, deadlock_patience, decision_rule
from .environment import Environment
from .errors import ScenarioError
from .methods import decision_environment
from .outcome import Outcome
from .reference import run_reference
from .scenario import Scenario

__all__ = ["BatteryRun", "random_starts", "run_battery", "with_starts"]

Placement = Literal["uniform", "packed"]


def _usable_cells(env: Environment) -> NDArray[np.int64]:
    """Flat indices of the free cells of the largest component that holds VGVD cells."""
    n, lab = components(env)
    best, best_size = -1, 0
    for k in range(n):
        m = lab == k
        if env.vgvd[m].any():
            size = int(m.sum())
            if size > best_size:
                best, best_size = k, size
    if best < 0:
        raise ScenarioError("no free component holds a VGVD cell: nothing to deploy on")
    return np.flatnonzero((lab == best).ravel())


def random_starts(
    env: Environment,
    n: int,
    *,
    radius: float,
    kind: Placement,
    rng: np.random.Generator,
) -> list[tuple[int, int]]:
    """``n`` start cells, discs at least ``2 radius + cell_size`` apart (see module doc).

    Raises
    ------
    ScenarioError
        If the component cannot hold ``n`` robots at that spacing.
    """
    if kind not in ("uniform", "packed"):
        raise ValueError(f"`kind` must be 'uniform' or 'packed', got {kind!r}")
    cand = _usable_cells(env)
    cells = np.stack(np.divmod(cand, env.shape[1]), axis=1)
    xy = env.centres(cells)
    spacing = 2.0 * radius + env.cell_size
    if kind == "uniform":
        order = rng.permutation(cand.size)
    else:
        centre = xy[rng.integers(cand.size)]
        d = np.hypot(*(xy - centre).T)
        order = np.lexsort((rng.random(cand.size), d))
    taken: list[int] = []
    for k in order:
        if taken:
            dk = np.hypot(*(xy[taken] - xy[k]).T)
            if float(dk.min()) < spacing:
                continue
        taken.append(int(k))
        if len(taken) == n:
            return [(int(cells[k, 0]), int(cells[k, 1])) for k in taken]
    raise ScenarioError(
        f"the map's largest component holds only {len(taken)} robots {spacing:.3f} m apart, not {n}"
    )


def with_starts(scenario: Scenario, cells: Sequence[tuple[int, int]]) -> Scenario:
    """The scenario with its robots starting in ``cells`` (given as cells)."""
    starts = tuple(("cell", (float(r), float(c))) for r, c in cells)
    robots = dataclasses.replace(scenario.robots, starts=starts)  # type: ignore[arg-type]
    return dataclasses.replace(scenario, robots=robots)


@dataclass(frozen=True)
class BatteryRun:
    """One run of a battery: where it started and how it ended."""

    scenario: str
    kind: Placement
    seed: int
    starts: tuple[tuple[int, int], ...]
    outcome: Outcome
    iterations: int
    collisions: int


def _collisions(env: Environment, history: Sequence[Sequence[tuple[int, int]]], r: float) -> int:
    """Robot pairs whose discs overlap at the end of an iteration or along a step."""
    from .record import pair_min_distances

    count = 0
    prev = env.centres(history[0])
    for cells in history[1:]:
        now = env.centres(cells)
        count += int((pair_min_distances(prev, now) < 2.0 * r - 1e-9).sum())
        prev = now
    return count


def run_battery(
    scenario: Scenario,
    seeds: Iterable[int],
    kinds: Sequence[Placement] = ("uniform", "packed"),
    *,
    n_robots: int | None = None,
    env: Environment | None = None,
    jobs: int = 1,
) -> list[BatteryRun]:
    """Run the reference engine from random starts, one run per (kind, seed), in that
    order. ``jobs``: processes to share the runs (each builds the environment once, and
    ``env``, if given, serves only ``jobs=1``); every run is a pure function of its kind and
    seed, so the list is the same for any ``jobs``."""
    cases = [(kind, int(seed)) for kind in kinds for seed in seeds]
    if jobs > 1 and len(cases) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(
            max_workers=min(jobs, len(cases)),
            mp_context=multiprocessing.get_context("spawn"),  # no fork of a threaded process
            initializer=_battery_worker,
            initargs=(scenario, n_robots),
        ) as pool:
            return list(pool.map(_battery_case, cases))
    battery = _Battery(scenario, n_robots, env)
    return [battery.run(kind, seed) for kind, seed in cases]


class _Battery:
    """One scenario's environment and rule, built once for many battery runs."""

    def __init__(self, scenario: Scenario, n_robots: int | None, env: Environment | None):
        self.scenario = scenario
        self.env = build_environment(scenario) if env is None else env
        self.rule = decision_rule(scenario, self.env)
        self.denv = decision_environment(self.env, scenario.method)
        self.n = len(scenario.robots.starts) if n_robots is None else n_robots

    def run(self, kind: Placement, seed: int) -> BatteryRun:
        sc, env = self.scenario, self.env
        rng = np.random.default_rng([seed, 0 if kind == "uniform" else 1])
        starts = random_starts(env, self.n, radius=sc.robots.radius, kind=kind, rng=rng)
        run = run_reference(
            self.denv,
            starts,
            self.rule,
            max_iterations=sc.run.max_iterations,
            convergence_window=sc.run.convergence_window,
            patience=deadlock_patience(sc),
        )
        assert run.outcome is not None
        return BatteryRun(
            scenario=sc.name,
            kind=kind,
            seed=int(seed),
            starts=tuple(starts),
            outcome=run.outcome,
            iterations=run.iterations,
            collisions=_collisions(env, run.cells, sc.robots.radius),
        )


_WORKER: _Battery | None = None  # a battery worker process's scenario, built once


def _battery_worker(scenario: Scenario, n_robots: int | None) -> None:
    global _WORKER
    _WORKER = _Battery(scenario, n_robots, None)


def _battery_case(case: tuple[Placement, int]) -> BatteryRun:
    assert _WORKER is not None
    return _WORKER.run(*case)
