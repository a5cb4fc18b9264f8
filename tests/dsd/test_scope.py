"""Scoped delivery (issue 33): a robot told only the robots within its scope decides exactly
as it does knowing every robot, and says so (``Decision.reach``) whenever it does not.

Each robot of a reference run decides twice per iteration, as an agent does (its own crowd
and plan cache): knowing every robot, and knowing only those within its scope (its last
decision's reach plus :func:`agents.scope.scope_slack`), with ``partial=True``. When the
scoped decision says it read no farther than the scope (:func:`agents.scope.read_from`),
it must be the full-knowledge one; otherwise the robot widens (here: decides from all),
as the runtime's robots do. A fixed small scope, the control, must change decisions:
otherwise this test could not see a missed robot.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.scope import read_from, scope_slack
from dsd import Environment, build_environment, load_scenario
from dsd.build import decision_rule, start_cells
from dsd.decision import DecisionRule, PlanCache, RobotView, decide
from dsd.reference import run_reference
from dsd.stress import random_starts

from ..conftest import crowded_warehouse
from .helpers import random_env

ROOT = Path(__file__).resolve().parents[2]


def _replay(
    env: Environment,
    starts: list[tuple[int, int]],
    rule: DecisionRule,
    iterations: int,
    *,
    fixed: float | None = None,
) -> dict[str, int]:
    """Counts over every decision of a reference run (``fixed``: every robot's scope is
    that many metres, and it never widens)."""
    run = run_reference(env, starts, rule, max_iterations=iterations)
    n = len(starts)
    full = [PlanCache() for _ in range(n)]
    scoped = [PlanCache() for _ in range(n)]
    scope = [math.inf] * n
    out = {"decisions": 0, "widened": 0, "differ": 0, "told": 0}
    slack = scope_slack(env.cell_size)
    for it, cells in enumerate(run.cells[:-1], start=1):
        views = [RobotView(i, c) for i, c in enumerate(cells)]
        xy = env.centres(cells)
        for i in range(n):
            want = decide(env, views[i], views, rule, full[i], round=it)
            assert want == run.decisions[it - 1][i]  # an agent's crowd: the reference's
            radius = scope[i] if fixed is None else fixed
            gap = np.hypot(*(xy - xy[i]).T)
            told = [views[j] for j in range(n) if j != i and gap[j] < radius]
            got = decide(env, views[i], told, rule, scoped[i], round=it, partial=True)
            here = (float(xy[i][0]), float(xy[i][1]))
            if fixed is None and not read_from(got.reach, here, here, env.cell_size) < radius:
                out["widened"] += 1  # the runtime asks for more and decides again
                got = decide(env, views[i], views, rule, scoped[i], round=it, partial=True)
            out["decisions"] += 1
            out["told"] += len(told)
            out["differ"] += got != want
            scope[i] = got.reach + math.sqrt(0.5) * env.cell_size + slack
    return out


@pytest.mark.parametrize("seed", range(4))
def test_scoped_decisions_are_those_of_full_knowledge_on_random_maps(seed: int) -> None:
    env = random_env(seed, 48, 64)
    rule = DecisionRule(radius=0.3 * env.cell_size, margin=2 * math.sqrt(2) * env.cell_size)
    starts = random_starts(
        env, 24, radius=rule.radius, kind="uniform", rng=np.random.default_rng(seed)
    )
    got = _replay(env, starts, rule, 40)
    assert got["differ"] == 0, got
    assert got["decisions"] > 0


@pytest.mark.slow
def test_scoped_decisions_on_a_real_map_with_many_robots(tmp_path: Path) -> None:
    """The AWS warehouse (a SLAM map) with 60 robots: scopes cut most robots out."""
    sc = load_scenario(crowded_warehouse(tmp_path, 60))
    env = build_environment(sc)
    got = _replay(env, start_cells(sc, env), decision_rule(sc, env), 30)
    assert got["differ"] == 0, got
    # the scopes did cut: each robot was told fewer than all the others on average
    assert got["told"] < 0.8 * 59 * got["decisions"], got


def test_a_scope_too_narrow_changes_decisions(tmp_path: Path) -> None:
    """The control: with every scope 3 cells and no widening, decisions differ (so the
    comparisons above would see a robot missed)."""
    sc = load_scenario(crowded_warehouse(tmp_path, 30))
    env = build_environment(sc)
    got = _replay(env, start_cells(sc, env), decision_rule(sc, env), 10, fixed=3 * env.cell_size)
    assert got["differ"] > 0, got
