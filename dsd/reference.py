"""The reference simulator: synchronous rounds with perfect information.

Every iteration, every robot decides from the same snapshot of all positions (each robot
knows every other robot) with :func:`~dsd.decision.decide`, then all move at once, one cell at
most. It is the ground truth the distributed runtime must reproduce in lockstep mode without
faults, and the fault-free baseline of every experiment.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .build import (
    build_environment,
    deadlock_patience,
    decision_rule,
    start_cells,
    start_warnings,
)
from .crowd import Crowd
from .decision import Decision, DecisionRule, PlanCache, RobotView, decide
from .environment import Environment
from .errors import ScenarioError
from .methods import METHODS, decision_environment, method_cost
from .outcome import HELD_MODES, Outcome, last_of, run_outcome, stop_test
from .record import RunRecorder, Summary
from .scenario import Scenario, StopSpec, fault_keys
from .timeline import Timeline, scenario_timeline

log = logging.getLogger("dsd")

__all__ = [
    "ReferenceRun",
    "decide_all",
    "run_reference",
    "run_scenario_reference",
    "survivors_reference",
]


@dataclass
class ReferenceRun:
    """History of a reference run.

    Attributes
    ----------
    cells : list of list of (row, col)
        Robot cells after each iteration; ``cells[0]`` is the start.
    H : list of float
        H* after each iteration (``H[0]`` at the start).
    decisions : list of list of Decision
        ``decisions[k]`` are the decisions taken in iteration ``k + 1``.
    converged : bool
        Every robot at rest on the VGVD, none held back (``outcome.name == "converged"``).
    at_rest : bool
        The rest test ended the run (:class:`~dsd.outcome.RestTest`): nothing moved for
        ``convergence_window`` iterations, or for ``patience`` with a robot held back.
    iterations_to_converge : int or None
        The last iteration in which a robot moved (when at rest).
    outcome : Outcome or None
        How the run ended (:mod:`dsd.outcome`).
    """

    cells: list[list[tuple[int, int]]] = field(default_factory=list)
    H: list[float] = field(default_factory=list)
    decisions: list[list[Decision]] = field(default_factory=list)
    converged: bool = False
    at_rest: bool = False
    iterations_to_converge: int | None = None
    interrupted: bool = False
    outcome: Outcome | None = None
    #: the environment in force at the end (the one the run started in, unless the world
    #: changed: :mod:`dsd.timeline`)
    env: Environment | None = None
    #: the world's epochs (:mod:`dsd.timeline`), from a scenario
    world: Timeline | None = None

    @property
    def iterations(self) -> int:
        return len(self.cells) - 1


def decide_all(
    env: Environment,
    cells: Sequence[tuple[int, int]],
    ids: Sequence[int],
    rule: DecisionRule,
    caches: Sequence[PlanCache] | None = None,
    *,
    round: int = 0,
) -> list[Decision]:
    """Every robot's decision from one snapshot with perfect information.

    ``caches`` (one :class:`PlanCache` per robot) make the result no different, only faster
    once robots rest; the runtime's agents use them too.
    """
    views = [RobotView(int(i), tuple(c)) for i, c in zip(ids, cells, strict=True)]  # type: ignore[arg-type]
    crowd = Crowd(env, views, shared=True)  # every robot knows every robot: one tessellation
    out = {
        k: decide(env, views[k], crowd, rule, None if caches is None else caches[k], round=round)
        for k in _near_first(views)
    }
    return [out[k] for k in range(len(views))]


_TILE = 32  # cells: robots decide tile by tile


def _near_first(views: Sequence[RobotView]) -> list[int]:
    """The robots' indices, tile by tile of the grid (row-major within a tile): neighbours
    decide one after the other, so each search finds the per-vertex arrays around it still
    in the CPU's cache. Decisions from one snapshot do not depend on their order."""
    return sorted(
        range(len(views)),
        key=lambda k: (
            views[k].cell[0] // _TILE,
            views[k].cell[1] // _TILE,
            views[k].cell[0],
            views[k].cell[1],
        ),
    )


def run_reference(
    env: Environment,
    starts: Sequence[tuple[int, int]],
    rule: DecisionRule,
    *,
    ids: Sequence[int] | None = None,
    max_iterations: int = 500,
    convergence_window: int = 3,
    patience: int | None = None,
    recorder: RunRecorder | None = None,
    on_iteration: Callable[[int, list[tuple[int, int]], float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    stop: StopSpec | None = None,
    timeline: Timeline | None = None,
) -> ReferenceRun:
    """Run synchronous rounds until the robots rest or ``max_iterations``.

    ``stop`` is the scenario's end test (``run.stop``; default: at rest, no robot moved for
    ``convergence_window`` iterations). ``patience`` (default ``convergence_window + 20``, the
    lockstep runtime's default neighbour timeout) is how long positions may stand still while a
    robot is held back before the run ends as deadlocked. ``recorder`` (if given) gets one
    sample per iteration; ``on_iteration(k, cells, H)`` is called after each. ``timeline``
    (:mod:`dsd.timeline`, over ``env``) changes the world while the robots run: iteration
    ``k`` decides, and measures H*, in the environment in force at ``k``.
    """
    idv = list(range(len(starts))) if ids is None else [int(i) for i in ids]
    cells = [tuple(c) for c in starts]
    run = ReferenceRun()
    H = method_cost(env, cells, idv, rule.method)  # type: ignore[arg-type]
    run.cells.append(list(cells))  # type: ignore[arg-type]
    run.H.append(H)
    if recorder is not None:
        recorder.sample(0, env.centres(cells), H)
    rest = stop_test(
        StopSpec() if stop is None else stop,
        convergence_window,
        convergence_window + 20 if patience is None else patience,
        env.cell_size,
    )
    caches = [PlanCache() for _ in idv]
    tl = Timeline(env) if timeline is None else timeline
    for it in range(1, max_iterations + 1):
        if should_stop is not None and should_stop():
            run.interrupted = True
            break
        if tl.advance(it, cells):  # type: ignore[arg-type]
            env = tl.env(tl.epoch)
            caches = [PlanCache() for _ in idv]  # a plan is exact in the world it was made in
            if recorder is not None:
                recorder.world(env)  # safety is measured against the map in force
        decisions = decide_all(env, cells, idv, rule, caches, round=it)  # type: ignore[arg-type]
        new = [d.target for d in decisions]
        moved = any(a != b for a, b in zip(new, cells, strict=True))
        cells = new  # type: ignore[assignment]
        H = method_cost(env, cells, idv, rule.method)  # type: ignore[arg-type]
        run.cells.append(list(cells))  # type: ignore[arg-type]
        run.H.append(H)
        run.decisions.append(decisions)
        if recorder is not None:
            recorder.sample(it, env.centres(cells), H, modes=[d.mode for d in decisions])
        if on_iteration is not None:
            on_iteration(it, list(cells), H)  # type: ignore[arg-type]
        held = any(d.mode in HELD_MODES for d in decisions)
        if not tl.settled(it):
            rest.changed(it)  # no rest before the world's last change
        elif rest.update(it, moved=moved, held=held, xy=env.centres(cells)) is not None:
            run.at_rest = True
            run.iterations_to_converge = rest.last_move
            break
    run.env = env
    run.outcome = run_outcome(
        env,
        run.cells[-1],
        last_of(run.decisions[-1]) if run.decisions else [],
        converged=run.at_rest,
        interrupted=run.interrupted,
        ids=idv,
        roadmap=METHODS[rule.method].roadmap,
    )
    run.converged = run.outcome.name == "converged"
    return run


def run_scenario_reference(
    scenario: Scenario,
    out: Path | None = None,
    *,
    should_stop: Callable[[], bool] | None = None,
    progress: Callable[[int, float, float], None] | None = None,
) -> tuple[Summary, ReferenceRun, Environment]:
    """Build the scenario, run the reference simulator, write results to ``out``;
    ``progress(iteration, time, H*)`` after every iteration, if given.

    On KeyboardInterrupt the results gathered so far are written (``finished: false``) and
    the interrupt is re-raised.

    Raises
    ------
    ScenarioError
        If the scenario asks for faults: this engine has no channel and no world to inject
        them, and a run that silently left them out would look like one that had them.
    """
    faults = fault_keys(scenario.faults)
    if faults:
        raise ScenarioError(
            f"the reference engine injects no faults ({', '.join(faults)}); the Zenoh "
            "runtime does: dsd run without --engine reference, or dsd.run(..., "
            'engine="zenoh")',
            file=scenario.file,
            key=faults[0],
        )
    env = build_environment(scenario)
    starts = start_cells(scenario, env)
    warns = start_warnings(env, starts)
    for w in warns:
        log.warning("%s: %s", scenario.name, w)
    rule = decision_rule(scenario, env)
    ids = list(range(len(starts)))
    truth = scenario_timeline(scenario, env)
    rec = RunRecorder(
        env,
        scenario_name=scenario.name,
        engine="reference",
        radius=scenario.robots.radius,
        ids=ids,
        out=out,
        seed=scenario.seed,
    )
    rec.progress = progress
    run = ReferenceRun()
    denv = decision_environment(env, scenario.method)
    world = truth.on(denv, lambda e: decision_environment(e, scenario.method))
    try:
        run = run_reference(
            denv,
            starts,
            rule,
            ids=ids,
            max_iterations=scenario.run.max_iterations,
            convergence_window=scenario.run.convergence_window,
            patience=deadlock_patience(scenario),
            recorder=rec,
            should_stop=should_stop,
            stop=scenario.run.stop,
            timeline=world,
        )
    except KeyboardInterrupt:
        rec.finish(
            converged=False, iterations_to_converge=None, finished=False, stop_reason="interrupted"
        )
        raise
    assert run.outcome is not None
    run.env = truth.at(run.iterations)  # the true environment in force at the end
    run.world = truth
    summary = rec.finish(
        converged=run.converged,
        iterations_to_converge=run.iterations_to_converge,
        finished=not run.interrupted,
        stop_reason=run.outcome.name,
        outcome=run.outcome,
        extra={
            "method": scenario.method,
            "graph": graph_stats(env),
            "warnings": warns,
            **({"world_changes": world.world_changes()} if world.changes else {}),
        },
    )
    return summary, run, env


def graph_stats(env: Environment) -> dict[str, object]:
    """Sizes of the grid graph, for summaries and ``dsd inspect``."""
    import numpy as np

    R, C = env.shape
    n_edges = int(np.unpackbits(env.edges).sum()) // 2
    out: dict[str, object] = {
        "rows": R,
        "cols": C,
        "cell_size_m": env.cell_size,
        "free_cells": int(env.free.sum()),
        "vgvd_cells": int(env.vgvd.sum()),
        "edges": n_edges,
        "w1": env.w1,
        "w2": env.w2,
    }
    if env.gvd is not None:
        out.update(
            gvd_pixels=int(env.gvd.mask.sum()),
            safe_components=env.gvd.components,
            gvd_bridged=env.gvd.bridged,
            gvd_seeded=env.gvd.seeded,
            gvd_pruned_px=env.gvd.pruned_px,
        )
    if env.gvd is not None and env.occupancy is not None:
        from .gvd_quality import gvd_quality

        out["gvd_empty_cycles_filled"] = env.gvd.empty_cycles_filled
        out["gvd_quality"] = gvd_quality(
            env.gvd.mask,
            env.occupancy.free,
            env.gvd.safe,
            resolution=env.occupancy.resolution,
            min_area_px=(env.cell_px or 1) ** 2,
        ).as_dict()
    if env.occupancy is not None:
        out.update(
            map_px=list(env.occupancy.shape),
            resolution_m=env.occupancy.resolution,
            speckles_removed_px=env.occupancy.speckles_removed,
            speckle_blobs_removed=env.occupancy.speckle_blobs,
            clearance_measured_on="the map as loaded",
        )
    return out


def survivors_reference(
    scenario: Scenario,
    env: Environment,
    cells: Sequence[tuple[int, int]],
    ids: Sequence[int],
) -> dict[str, Any]:
    """The reference engine from given cells: what the survivors of a crash should reach.

    ``cells[k]`` is where robot ``ids[k]`` stood; ties keep the original ids."""
    rule = decision_rule(scenario, env)
    run = run_reference(
        decision_environment(env, scenario.method),
        [tuple(c) for c in cells],  # type: ignore[misc]
        rule,
        ids=list(ids),
        max_iterations=scenario.run.max_iterations,
        convergence_window=scenario.run.convergence_window,
        patience=deadlock_patience(scenario),
        stop=scenario.run.stop,
    )
    return {
        "robots": list(ids),
        "start_cells": [list(c) for c in cells],
        "converged": run.converged,
        "iterations_to_converge": run.iterations_to_converge,
        "H_final": run.H[-1],
    }
