"""The baselines: geodesic Voronoi coverage and Euclidean Lloyd, beside the paper's method."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from dsd import DecisionRule, RobotView, decide, load_scenario, run_scenario_reference
from dsd.build import build_environment, start_cells
from dsd.cli import reference_runner
from dsd.compare import compare_methods
from dsd.methods import decision_environment, euclidean_cells, method_cost, plain_geodesic_cost
from tests.conftest import SCENARIOS, shipped_reference
from tests.dsd.helpers import random_env, random_sources


def test_geodesic_is_one_weight_and_no_roadmap() -> None:
    env = random_env(3, 20, 30, p_vgvd=0.3, w1=10.0)
    g = decision_environment(env, "geodesic")
    assert g.vgvd.sum() == g.free.sum() and g.w1 == g.w2 == env.w2
    cells = random_sources(env, 3, 4)
    # with w2 = 1 the geodesic method's own H is the plain geodesic H
    assert np.isclose(method_cost(g, cells, None, "geodesic"), plain_geodesic_cost(env, cells))


def test_euclidean_cells_are_the_euclidean_voronoi_cells() -> None:
    env = random_env(5, 25, 25, p_vgvd=0.3)
    cells = random_sources(env, 5, 6)
    pts = env.centres(cells)
    idx, d2, own = euclidean_cells(env, pts, [5, 4, 3, 2, 1, 0])
    R, C = env.shape
    q = np.stack([((idx % C) + 0.5) * env.cell_size, (R - idx // C - 0.5) * env.cell_size], 1)
    D = cdist(q, pts, "sqeuclidean")
    assert np.allclose(d2, D.min(axis=1))
    ties = np.isclose(D, D.min(axis=1, keepdims=True))
    ids = np.array([5, 4, 3, 2, 1, 0])
    expect = [int(np.flatnonzero(t)[np.argmin(ids[t])]) for t in ties]  # smaller id wins
    assert own.tolist() == expect


def test_euclidean_step_lowers_the_own_cell_cost() -> None:
    env = random_env(7, 30, 30, p_vgvd=0.3)
    cells = random_sources(env, 7, 5)
    views = [RobotView(i, c) for i, c in enumerate(cells)]
    rule = DecisionRule(radius=0.01, margin=0.0, method="euclidean")
    for k, me in enumerate(views):
        d = decide(env, me, views[:k] + views[k + 1 :], rule)
        if d.mode != "gradient":
            continue
        assert env.free[d.target] and d.target in env.neighbours(me.cell)
        idx, _, own = euclidean_cells(env, env.centres(cells), list(range(len(cells))))
        mine = idx[own == k]
        R, C = env.shape
        q = np.stack([((mine % C) + 0.5) * env.cell_size, (R - mine // C - 0.5) * env.cell_size], 1)
        phi = env.density.ravel()[mine]

        moved, stayed = (
            float(phi @ ((q - env.centre(c)) ** 2).sum(axis=1)) for c in (d.target, me.cell)
        )
        assert moved < stayed


@pytest.mark.parametrize("method", ["geodesic", "euclidean"])
def test_baselines_come_to_rest_safely(method: str) -> None:
    sc = dataclasses.replace(load_scenario(SCENARIOS / "paper_simple_room.yaml"), method=method)
    s, run, env = run_scenario_reference(sc, None)
    assert s.converged and s.collisions == 0
    assert all(env.free[c] for cells in run.cells for c in cells)
    # H under the method's own metric never increases once robots move by gradient steps
    H = np.array(s.H)
    assert np.all(np.diff(H) <= 1e-9 * H[:-1])


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["paper_simple_room", "paper_office", "depot", "maze", "narrow_corridor"]
)
def test_gvd_keeps_the_largest_clearance_on_every_shipped_scenario(
    name: str, tmp_path: Path
) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    rows = {r["method"]: r for r in compare_methods(sc, tmp_path, reference_runner(True))}
    assert (tmp_path / "compare.png").stat().st_size > 10_000  # the comparison figure
    gvd = rows["gvd"]["min_clearance_m"]
    if name == "narrow_corridor":
        # every robot must cross the 0.75 m single-file corridor: half its width bounds the
        # min clearance of any method that crosses it on the centre line, as the GVD does
        # (geodesic robots, which cut the corners at its mouths diagonally, get 0.356 m)
        assert gvd == pytest.approx(0.375) and gvd >= rows["geodesic"]["min_clearance_m"]
        assert rows["gvd"]["mean_clearance_m"] > rows["geodesic"]["mean_clearance_m"]
    else:
        assert gvd > rows["geodesic"]["min_clearance_m"]
    assert gvd > rows["euclidean"]["min_clearance_m"]
    assert all(r["collisions"] == 0 for r in rows.values())
    assert (tmp_path / "gvd" / "summary.json").exists()


def test_method_is_a_scenario_key(tmp_path: Path) -> None:
    from tests.agents.helpers import variant

    sc = variant(tmp_path, "maze", method="euclidean")
    assert sc.method == "euclidean"
    env = build_environment(sc)
    assert len(start_cells(sc, env)) == 4
    from dsd import ScenarioError

    with pytest.raises(ScenarioError, match="method"):
        variant(tmp_path, "maze", method="voronoi")


def test_a_new_method_is_one_registration(tmp_path: Path) -> None:
    # issue 11: a method used to take seven edits (five `if method == "euclidean"`); now one
    # MethodSpec says what it is, and the loader, the decision rule, the engine, the outcome
    # and the figures read it
    from dsd.methods import METHODS, MethodSpec, register_method

    register_method(
        MethodSpec(
            "toy_heavy",
            "the paper's method with leaving the VGVD 50 times dearer",
            lambda env: dataclasses.replace(env, w1=50 * env.w2),
            cells_label="heavy cells",
        )
    )
    try:
        with pytest.raises(ValueError, match="already registered"):
            register_method(METHODS["toy_heavy"])
        doc = (SCENARIOS / "maze.yaml").read_text() + "\nmethod: toy_heavy\n"
        (tmp_path / "maze_toy.yaml").write_text(doc.replace("maps/", str(SCENARIOS / "maps") + "/"))
        sc = load_scenario(tmp_path / "maze_toy.yaml")
        summary, _, _ = run_scenario_reference(sc, None)
        gvd, _, _ = shipped_reference("maze")
        assert summary.outcome == "converged" and summary.collisions == 0
        assert summary.H[0] != gvd.H[0]  # its own metric: W1 = 50 W2 off the VGVD
        from dsd.cli import main

        out = tmp_path / "out"
        argv = ["run", str(tmp_path / "maze_toy.yaml"), "--engine", "reference", "--out", str(out)]
        assert main(argv) == 0
        assert (out / "tessellation_final.png").exists()
    finally:
        METHODS.pop("toy_heavy")
    with pytest.raises(Exception, match="method"):
        load_scenario(tmp_path / "maze_toy.yaml")
