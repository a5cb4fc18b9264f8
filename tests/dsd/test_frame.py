"""The ROS map frame (`frame: map`) and the errors a newcomer meets with ROS maps."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsd import load_scenario, run_scenario_reference
from dsd.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
MAPS = ROOT / "scenarios" / "maps"
ORIGIN = (-7.0, -10.5)  # aws_small_warehouse.yaml's origin


def _write(tmp: Path, doc: dict, name: str = "s.yaml") -> Path:
    p = tmp / name
    p.write_text(yaml.safe_dump(doc))
    return p


def _warehouse(**over: object) -> dict:
    doc = yaml.safe_load((ROOT / "scenarios" / "aws_small_warehouse.yaml").read_text())
    doc["map"]["ros"] = str(MAPS / "aws_small_warehouse.yaml")
    doc["robots"]["positions"] = doc["robots"]["positions"][:4]
    doc.update(over)
    return doc


def _shift(doc: dict, dx: float, dy: float) -> dict:
    doc["robots"]["positions"] = [[x + dx, y + dy] for x, y in doc["robots"]["positions"]]
    for c in doc["density"]["components"]:
        if "center" in c:
            c["center"] = [c["center"][0] + dx, c["center"][1] + dy]
    return doc


def test_the_map_frame_is_the_image_frame_shifted_by_the_origin(tmp_path: Path) -> None:
    img = _write(tmp_path, _warehouse(), "image.yaml")
    ros = _write(tmp_path, _shift(_warehouse(frame="map"), *ORIGIN), "map.yaml")
    a_out, b_out = tmp_path / "a", tmp_path / "b"
    sa, ra, _ = run_scenario_reference(load_scenario(img), a_out)
    sb, rb, _ = run_scenario_reference(load_scenario(ros), b_out)
    assert ra.cells == rb.cells and sa.H == sb.H  # the same run
    assert sb.extra["frame"] == "map" and sb.extra["frame_origin"] == list(ORIGIN)
    with open(a_out / "trajectories.csv") as fa, open(b_out / "trajectories.csv") as fb:
        for x, y in zip(csv.DictReader(fa), csv.DictReader(fb), strict=True):
            assert float(y["x"]) == pytest.approx(float(x["x"]) + ORIGIN[0], abs=2e-6)
            assert float(y["y"]) == pytest.approx(float(x["y"]) + ORIGIN[1], abs=2e-6)
    fa_, fb_ = sa.extra["final"], sb.extra["final"]
    for p, q in zip(fa_, fb_, strict=True):
        assert q["xy"] == pytest.approx([p["xy"][0] + ORIGIN[0], p["xy"][1] + ORIGIN[1]])
    poses = yaml.safe_load((b_out / "final_poses.yaml").read_text())
    assert poses["frame_id"] == "map"
    got = np.array([(p["x"], p["y"]) for p in poses["poses"]])
    assert np.allclose(got, [r["xy"] for r in fb_], atol=1e-4)
    assert json.loads((b_out / "summary.json").read_text())["frame"] == "map"


def test_frame_map_needs_metres_and_a_ros_map(tmp_path: Path) -> None:
    doc = _warehouse(frame="map", units="cells")
    with pytest.raises(ScenarioError, match="frame") as e:
        load_scenario(_write(tmp_path, doc))
    assert "units: m" in str(e.value)


def test_a_rotated_map_frame_is_refused_clearly(tmp_path: Path) -> None:
    ros = yaml.safe_load((MAPS / "aws_small_warehouse.yaml").read_text())
    ros["image"] = str(MAPS / "aws_small_warehouse.pgm")
    ros["origin"] = [-7.0, -10.5, 0.5]
    (tmp_path / "rot.yaml").write_text(yaml.safe_dump(ros))
    doc = _shift(_warehouse(frame="map"), *ORIGIN)
    doc["map"]["ros"] = str(tmp_path / "rot.yaml")
    from dsd.build import build_environment

    with pytest.raises(ScenarioError, match=r"key 'frame'.*yaw of 0\.5 rad"):
        build_environment(load_scenario(_write(tmp_path, doc)))


def test_ros_pointing_at_the_image_says_to_point_it_at_the_yaml(tmp_path: Path) -> None:
    doc = _warehouse()
    doc["map"]["ros"] = str(MAPS / "aws_small_warehouse.pgm")
    with pytest.raises(ScenarioError, match=r"map\.ros.*aws_small_warehouse\.yaml is beside it"):
        load_scenario(_write(tmp_path, doc))


def test_a_start_in_unknown_space_says_unknown(tmp_path: Path) -> None:
    from dsd.build import build_environment, start_cells

    doc = _warehouse()
    doc["robots"]["positions"][1] = [1.0, 18.0]  # the grey frame round the warehouse
    sc = load_scenario(_write(tmp_path, doc))
    env = build_environment(sc)
    with pytest.raises(ScenarioError, match=r"positions\[1\].*unknown space"):
        start_cells(sc, env)


@pytest.mark.slow
def test_inspect_draws_bad_starts_instead_of_refusing(tmp_path: Path) -> None:
    doc = _warehouse()
    doc["robots"]["positions"][1] = [1.0, 18.0]
    doc["robots"]["positions"][2] = [18.05, 2.0]  # on top of robot 0
    p = _write(tmp_path, doc)
    out = tmp_path / "inspect"
    r = subprocess.run(
        [sys.executable, "-m", "dsd.cli", "inspect", str(p), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 2
    assert (out / "inspect.png").stat().st_size > 0
    err = r.stderr
    assert "robots.positions[1]" in err and "unknown space" in err
    assert "robots.positions[2]" in err and "overlaps robot 0" in err
    assert "Traceback" not in err
    stats = json.loads(r.stdout[: r.stdout.rindex("}") + 1])
    assert stats["robots"] == 4 and np.isfinite(stats["cell_size_m"])
