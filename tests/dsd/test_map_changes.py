"""A map that changes while the robots run (issue 36, item 1): a door closes and opens again;
the world builds the new map's GVD and grid as it builds a scenario's, no wall drops on a
robot, and every robot stands on a free cell of the map in force at every iteration."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from dsd import load_scenario, run_scenario_reference
from dsd.build import build_environment
from dsd.errors import ScenarioError
from dsd.timeline import scenario_timeline
from tests.conftest import SCENARIOS, shipped_reference

DOOR = [16.8, 52.2, 17.25, 54.45]  # door_closes.yaml's doorway, metres


def _doc(name: str = "door_closes") -> dict:
    doc = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    doc["map"]["image"] = str((SCENARIOS / doc["map"]["image"]).resolve())
    return doc


def _write(tmp: Path, doc: dict, name: str = "s.yaml") -> Path:
    p = tmp / name
    p.write_text(yaml.safe_dump(doc))
    return p


def test_a_closed_door_is_the_map_with_the_door_drawn_in(tmp_path: Path) -> None:
    # the world's new map goes through the pipeline a scenario's map does: the same GVD,
    # grid, VGVD, edges and clearance as a map image that has the door closed
    sc = load_scenario(SCENARIOS / "door_closes.yaml")
    env = build_environment(sc)
    tl = scenario_timeline(sc, env)
    closed = tl.map_env(1)
    img = np.asarray(Image.open(SCENARIOS / "maps" / "office.png").convert("L")).copy()
    H = img.shape[0]
    x0, y0, x1, y1 = (v / 0.05 for v in DOOR)
    c0, c1 = int(np.ceil(x0 - 0.5)), int(np.floor(x1 - 0.5))
    r0, r1 = int(np.ceil(H - 0.5 - y1)), int(np.floor(H - 0.5 - y0))
    img[r0 : r1 + 1, c0 : c1 + 1] = 0
    Image.fromarray(img).save(tmp_path / "closed.png")
    doc = _doc()
    doc["map"]["image"] = str(tmp_path / "closed.png")
    del doc["map"]["changes"]
    drawn = build_environment(load_scenario(_write(tmp_path, doc)))
    for name in ("free", "vgvd", "edges", "clearance", "density"):
        assert np.array_equal(getattr(closed, name), getattr(drawn, name)), name
    assert np.array_equal(closed.gvd.mask, drawn.gvd.mask)  # type: ignore[union-attr]
    assert not np.array_equal(closed.free, env.free)
    # and opened again, it is the map as loaded
    assert np.array_equal(tl.map_env(2).free, env.free)
    assert np.array_equal(tl.map_env(2).gvd.mask, env.gvd.mask)  # type: ignore[union-attr]


def test_the_robots_deploy_on_the_map_in_force_at_every_iteration() -> None:
    summary, run, env = shipped_reference("door_closes")
    tl = run.world
    assert tl is not None and tl.starts == [0, 30, 160]
    for k, cells in enumerate(run.cells):
        free = tl.at(k).free
        assert all(free[c] for c in cells), k
    # while the door is shut, no robot is in the room, and the room's density is not
    # counted (cells no robot can reach do not count in H*); once it opens, robots go in
    room = [env.cell_of((x, y)) for x in (5.0, 8.0) for y in (53.0, 56.0)]
    assert all(c not in run.cells[k] for k in range(30, 161) for c in room)
    assert summary.H[31] < 0.1 * summary.H[29]
    end = np.array(env.centres(run.cells[-1]))
    assert (end[:, 0] < 16.8).sum() and (end[:, 1] > 47.5).sum()
    inside = ((end[:, 0] < 16.8) & (end[:, 1] > 47.5)).sum()
    assert inside >= 1
    assert summary.converged and summary.collisions == 0
    assert summary.min_clearance_m >= 0.25  # against the map in force at every step
    changes = summary.extra["world_changes"]
    assert [(c["iteration"], c["waited"]) for c in changes] == [(30, 0), (160, 0)]
    assert all(c["free_cells_changed"] > 0 and c["gvd_update_s"] > 0 for c in changes)


def test_a_wall_waits_for_the_robot_standing_where_it_would_be() -> None:
    sc = load_scenario(SCENARIOS / "door_closes.yaml")
    env = build_environment(sc)
    tl = scenario_timeline(sc, env)
    door = env.cell_of((17.0, 53.3))
    assert env.free[door] and not tl.map_env(1).free[door]
    elsewhere = env.cell_of((20.0, 45.0))  # the corridor
    assert tl.map_env(1).free[elsewhere]
    assert not tl.advance(30, [elsewhere, door])  # a robot in the doorway: not yet
    assert not tl.advance(31, [door]) and tl.epoch == 0 and not tl.settled(200)
    assert tl.advance(32, [elsewhere]) and tl.starts == [0, 32]
    assert not tl.advance(100, [elsewhere])  # the door opens at 160, not before
    assert tl.advance(170, [door]) and tl.starts == [0, 32, 170]  # opening drops no wall
    assert tl.settled(171) and not tl.settled(170)
    log = tl.world_changes()
    assert [(c["planned"], c["iteration"], c["waited"]) for c in log] == [
        (30, 32, 2),
        (160, 170, 10),
    ]


def test_a_robot_in_the_doorway_holds_the_door_open_in_a_run(tmp_path: Path) -> None:
    # a robot that starts in the doorway and whose neighbours keep it there a while: the door
    # closes only once it has left, and the run says how long it waited
    doc = _doc()
    doc["map"]["changes"] = [{"at": 1, "occupy": DOOR}]
    doc["robots"]["positions"] = [[17.0, 53.3], [5.0, 55.0]]
    summary, run, _ = run_scenario_reference(load_scenario(_write(tmp_path, doc)), None)
    (change,) = summary.extra["world_changes"]
    assert change["waited"] >= 1 and run.world is not None
    start = change["iteration"]
    assert run.cells[start - 1][0] != run.cells[0][0]  # it had left the doorway
    assert summary.collisions == 0


@pytest.mark.parametrize(
    ("change", "key", "words"),
    [
        ({"at": 5, "occupy": [900, 900, 901, 901]}, "map.changes[0].occupy", "covers no pixel"),
        ({"at": 5, "occupy": [3, 3, 2, 4]}, "map.changes[0].occupy", "x0 < x1"),
        ({"at": 5, "occupy": [1, 1, 2, 2], "clear": [1, 1, 2, 2]}, "map.changes[0]", "exactly one"),
        ({"at": 5, "shut": [1, 1, 2, 2]}, "map.changes[0]", "exactly one"),
        ({"at": 0, "occupy": [1, 1, 2, 2]}, "map.changes[0].at", ""),
        ({"at": 5, "occupy": [0, 0, 40, 60]}, "robots.radius", "no free space"),
    ],
)
def test_a_bad_map_change_names_its_key(tmp_path: Path, change: dict, key: str, words: str) -> None:
    doc = _doc()
    doc["map"]["changes"] = [change]
    with pytest.raises(ScenarioError) as err:
        sc = load_scenario(_write(tmp_path, doc))
        scenario_timeline(sc, build_environment(sc))
    assert err.value.key == key and words in str(err.value)


def test_changes_out_of_order_and_other_methods_are_refused(tmp_path: Path) -> None:
    doc = _doc()
    doc["map"]["changes"] = [{"at": 50, "occupy": DOOR}, {"at": 20, "restore": DOOR}]
    with pytest.raises(ScenarioError, match="must not come before") as err:
        load_scenario(_write(tmp_path, doc))
    assert err.value.key == "map.changes[1].at"
    doc = _doc()
    doc["method"] = "geodesic"
    sc = load_scenario(_write(tmp_path, doc))
    with pytest.raises(ScenarioError, match="gvd method") as err:
        scenario_timeline(sc, build_environment(sc))
    assert err.value.key == "map.changes"
    assert dataclasses.replace(sc, method="gvd").map.changes  # (the changes were read)


def test_inspect_draws_each_map_a_change_leaves(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agents.cli import main

    assert main(["inspect", str(SCENARIOS / "door_closes.yaml"), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "map change 1 at iteration 30: occupy" in out and "map change 2 at iteration 160" in out
    for name in ("inspect.png", "inspect_map_1.png", "inspect_map_2.png"):
        assert (tmp_path / name).stat().st_size > 10_000
