"""The convergence measures of every summary (``dsd.convergence``)."""

from __future__ import annotations

import numpy as np
import pytest

from dsd import Environment
from dsd.convergence import _settled_from, convergence, steps_between
from tests.conftest import shipped_reference


def test_steps_count_grid_moves_diagonals_as_one() -> None:
    free = np.ones((5, 5), bool)
    env = Environment.from_arrays(free, free.copy(), 1.0, w1=10, w2=1, cell_size=0.5)
    assert steps_between(env, (0, 0), (0, 0)) == 0
    assert steps_between(env, (0, 0), (0, 4)) == 4
    assert steps_between(env, (0, 0), (4, 4)) == 4  # diagonal moves
    assert steps_between(env, (0, 0), (4, 2)) == 4
    wall = free.copy()
    wall[:, 2] = False
    env2 = Environment.from_arrays(wall, wall.copy(), 1.0, w1=10, w2=1, cell_size=0.5)
    assert steps_between(env2, (0, 0), (0, 4)) is None  # another component


def test_settled_means_stays_within_the_tolerance_for_good() -> None:
    H = [100.0, 50.0, 10.5, 12.0, 10.05, 10.0]
    t = [0, 1, 2, 3, 4, 5]
    assert _settled_from(H, t, 0.01) == 4  # 10.5 is within 5 %, not 1 %
    assert _settled_from(H, t, 0.1) == 4  # 12.0 at t=3 is 20 % off
    assert _settled_from(H, t, 0.5) == 2
    assert _settled_from([3.0, 3.0], [0, 1], 0.001) == 0


@pytest.mark.parametrize("name", ["maze", "paper_simple_room"])
def test_no_run_rests_sooner_than_its_lower_bound(name: str) -> None:
    s, run, env = shipped_reference(name)
    c = s.extra["convergence"]
    assert c["unit"] == "iterations" and c["to_rest"] == s.iterations_to_converge
    assert 0 < c["lower_bound_steps"] <= c["to_rest"]  # a cell per iteration at most
    assert c["ratio"] >= 1.0
    assert c["to_0.1pct"] >= c["to_1pct"] and c["to_0.1pct"] <= c["to_rest"]
    # the bound is the longest start-to-end walk of one robot
    walks = [steps_between(env, a, b) for a, b in zip(run.cells[0], run.cells[-1], strict=True)]
    assert c["lower_bound_steps"] == max(w for w in walks if w is not None)


def test_timed_units_scale_the_bound() -> None:
    free = np.ones((1, 6), bool)
    env = Environment.from_arrays(free, free.copy(), 1.0, w1=10, w2=1, cell_size=0.5)
    c = convergence(
        env, [4.0, 2.0, 1.0], [0.0, 1.5, 3.0], [(0, 0)], [(0, 5)], to_rest=3.0,
        step_time=0.25, unit="s",
    )  # fmt: skip
    assert c["lower_bound_steps"] == 5 and c["lower_bound"] == 1.25 and c["ratio"] == 3.0 / 1.25
