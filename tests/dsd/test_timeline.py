"""A density that moves (issue 36, item 2): the scenario's keys, the epochs they make, and the
reference engine deciding and measuring in the density in force at every iteration."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsd import load_scenario
from dsd.build import build_environment
from dsd.density import Gaussian, density_grid
from dsd.errors import ScenarioError
from dsd.methods import method_cost
from dsd.timeline import path_point, scenario_timeline
from tests.conftest import SCENARIOS, shipped_reference

FAST = ["density.moves.speed=1"]  # 146 cells of path in 146 iterations, not 584


def _variant(tmp: Path, name: str, density: dict) -> Path:
    doc = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    doc["map"]["image"] = str((SCENARIOS / doc["map"]["image"]).resolve())
    doc["density"] = density
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def test_a_moving_gaussian_walks_its_path_one_cell_per_epoch() -> None:
    sc = load_scenario(SCENARIOS / "moving_density.yaml")
    env = build_environment(sc)
    tl = scenario_timeline(sc, env)
    # 30 + 90 + 26 cells of path at a quarter of a cell per iteration, re-evaluated every
    # 4 iterations (the time to cross one cell)
    assert tl.planned == list(range(0, 585, 4))
    assert not tl.settled(585)  # no epoch entered yet
    assert tl.advance(584) and tl.starts == [0] + [584] * 146  # all due by 584, at once
    tl = scenario_timeline(sc, env)
    for k in range(1, 586):
        tl.advance(k)
    assert tl.starts == tl.planned
    assert tl.settled(585) and not tl.settled(584) and tl.epoch_at(583) == 145
    R, C = env.shape
    s = env.cell_size
    for e, centre in [(1, (11, 110)), (30, (40, 110)), (31, (40, 109)), (146, (66, 20))]:
        assert path_point((10, 110), [(40, 110), (40, 20), (66, 20)], e) == pytest.approx(centre)
        x, y = centre
        want = density_grid(
            Gaussian(7.0, x * s, y * s, math.sqrt(50) * s, math.sqrt(50) * s), R, C, s
        )
        assert np.array_equal(tl.env(e).density, want)
        # every array but the density is the scenario's own
        assert tl.env(e).vgvd is env.vgvd and tl.env(e).free is env.free
    assert tl.env(0) is env


def test_the_reference_decides_and_measures_in_the_density_in_force() -> None:
    summary, run, env = shipped_reference("moving_density", *FAST)
    tl = run.world
    assert tl is not None and len(tl) == 147 and tl.starts[-1] == 146
    ids = list(range(len(run.cells[0])))
    for k in (0, 1, 2, 60, 146, 147, run.iterations):
        assert run.H[k] == method_cost(tl.at(k), run.cells[k], ids, "gvd")
    # a measure in the start's density would differ, and the robots went after it
    assert run.H[100] != method_cost(env, run.cells[100], ids, "gvd")
    end = np.array(env.centres(run.cells[-1]))
    goal = np.array([66, 20]) * env.cell_size
    start = np.array(env.centres(run.cells[0]))
    assert np.hypot(*(end - goal).T).min() < 0.5 * np.hypot(*(start - goal).T).min()
    assert summary.converged and summary.collisions == 0
    assert summary.iterations_to_converge > 146  # no rest before the last change
    changes = summary.extra["world_changes"]
    assert [c["iteration"] for c in changes] == tl.starts[1:]
    assert all(c["cells_changed"] > 0 and c["what"].startswith("density") for c in changes)
    assert run.env is not None and np.array_equal(run.env.density, tl.env(146).density)


def test_a_scheduled_density_takes_over_and_the_robots_follow(tmp_path: Path) -> None:
    # the simple room's robots come to rest before iteration 120; a new density there
    # sets them moving again, and the run does not end before it
    doc = yaml.safe_load((SCENARIOS / "paper_simple_room.yaml").read_text())
    p = _variant(
        tmp_path,
        "paper_simple_room",
        {
            **doc["density"],
            "schedule": [{"at": 120, "density": {**doc["density"], "center": [10, 10]}}],
        },
    )
    from dsd import run_scenario_reference

    summary, run, _ = run_scenario_reference(load_scenario(p), None)
    _, still, _ = shipped_reference("paper_simple_room")
    n = len(still.cells)
    assert n < 120 and run.cells[:n] == still.cells  # the same run until it came to rest,
    assert all(run.cells[k] == still.cells[-1] for k in range(n, 120))  # then at rest, not ended
    assert run.cells[-1] != run.cells[119] and summary.iterations_to_converge > 120
    assert summary.converged and summary.collisions == 0
    assert [c["iteration"] for c in summary.extra["world_changes"]] == [120]


def test_a_scenario_whose_world_stays_has_one_epoch_and_no_changes_listed() -> None:
    summary, run, _ = shipped_reference("paper_simple_room")
    assert run.world is not None and not run.world.changes and len(run.world) == 1
    assert "world_changes" not in summary.extra


@pytest.mark.parametrize(
    ("density", "key", "words"),
    [
        ({"kind": "uniform", "moves": {"path": [[1, 1]], "speed": 1}}, "density.moves", "gaussian"),
        (
            {"kind": "uniform", "moves": {}, "schedule": []},
            "density.schedule",
            "not both",
        ),
        (
            {"kind": "gaussian", "center": [5, 5], "sigma": 2, "moves": {"path": [], "speed": 1}},
            "density.moves.path",
            "non-empty",
        ),
        (
            {
                "kind": "gaussian",
                "center": [5, 5],
                "sigma": 2,
                "moves": {"path": [[6, 6]], "speed": 0},
            },
            "density.moves.speed",
            "",
        ),
        (
            {
                "kind": "uniform",
                "schedule": [
                    {"at": 20, "density": {"kind": "uniform"}},
                    {"at": 20, "density": {"kind": "uniform"}},
                ],
            },
            "density.schedule[1].at",
            "after",
        ),
        (
            {
                "kind": "uniform",
                "schedule": [
                    {"at": 5, "density": {"kind": "gaussian", "center": [900, 900], "sigma": 1}}
                ],
            },
            "density.schedule[0].density",
            "no mass on the map|nothing to cover",
        ),
        (
            {
                "kind": "gaussian",
                "center": [5, 5],
                "sigma": 1,
                "moves": {"path": [[900, 5]], "speed": 50},
            },
            "density.moves",
            "no mass on the map|nothing to cover",
        ),
        (
            {"kind": "uniform", "schedule": [{"at": 5, "density": {"kind": "uniform"}, "x": 1}]},
            "density.schedule[0].x",
            "unknown key",
        ),
    ],
)
def test_a_bad_changing_density_names_its_key(
    tmp_path: Path, density: dict, key: str, words: str
) -> None:
    p = _variant(tmp_path, "paper_simple_room", density)
    with pytest.raises(ScenarioError) as err:
        sc = load_scenario(p)
        scenario_timeline(sc, build_environment(sc))
    assert err.value.key == key and re.search(words, str(err.value))
