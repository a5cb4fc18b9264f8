"""A roadmap brought by the user (``gvd.roadmap``, issue 36 item 4): on the Nav2 depot map (a
real map), the medial axis of the robot-safe space (skimage's skeleton: a roadmap that is not
the GVD) drives a deployment that converges, collision-free, with lockstep equal to the
reference; bad roadmaps fail in one line naming the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from scipy import ndimage as ndi
from skimage.morphology import skeletonize

from dsd import build_environment, load_scenario, run_scenario_reference
from dsd.errors import ScenarioError
from dsd.grid import discretise

ROOT = Path(__file__).resolve().parents[2]
DEPOT = ROOT / "scenarios" / "depot.yaml"


def _with_roadmap(tmp: Path, mask: np.ndarray) -> Path:
    """The depot scenario, its roadmap the image of ``mask`` (white = roadmap)."""
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(tmp / "roadmap.png")
    doc = yaml.safe_load(DEPOT.read_text())
    doc["map"]["ros"] = str((DEPOT.parent / doc["map"]["ros"]).resolve())
    doc["gvd"]["roadmap"] = "roadmap.png"
    out = tmp / "depot_roadmap.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def _skeleton(safe: np.ndarray) -> np.ndarray:
    """The medial axis of the largest robot-safe region (one connected piece)."""
    lab, _ = ndi.label(safe, structure=np.ones((3, 3), bool))
    big = lab == 1 + int(np.argmax(np.bincount(lab.ravel())[1:]))
    return skeletonize(big)


def test_a_medial_axis_roadmap_deploys_the_depot(tmp_path: Path) -> None:
    gvd_env = build_environment(load_scenario(DEPOT))
    axis = _skeleton(gvd_env.gvd.safe)
    assert (axis != gvd_env.gvd.mask).sum() > 100  # a different roadmap, not the GVD again
    sc = load_scenario(_with_roadmap(tmp_path, axis))
    env = build_environment(sc)
    assert np.array_equal(env.gvd.mask, axis & env.gvd.safe)
    cg = discretise(env.occupancy.free, env.gvd.safe, axis, env.gvd.edt, sc.grid.cell_px)
    assert np.array_equal(env.vgvd, cg.vgvd)  # the cells come from the user's pixels
    s, run, _ = run_scenario_reference(sc, tmp_path / "ref")
    assert s.outcome == "converged" and s.collisions == 0
    assert all(env.vgvd[c] for c in run.cells[-1])  # every robot rests on the user's roadmap


@pytest.mark.asyncio
async def test_lockstep_on_a_user_roadmap_equals_the_reference(tmp_path: Path) -> None:
    from agents.launch import run_distributed

    gvd_env = build_environment(load_scenario(DEPOT))
    sc = load_scenario(_with_roadmap(tmp_path, _skeleton(gvd_env.gvd.safe)))
    ref, _, _ = run_scenario_reference(sc, None)
    got, _ = await run_distributed(sc, out=None, clock="lockstep")
    assert got.H == ref.H and got.outcome == ref.outcome


def test_bad_roadmaps_are_refused_naming_the_key(tmp_path: Path) -> None:
    env = build_environment(load_scenario(DEPOT))
    H, W = env.gvd.safe.shape
    for mask, says in (
        (np.ones((H, W + 1), bool), "draw it on the map's own pixels"),
        (~env.gvd.safe, "no pixel of the roadmap is where a robot can stand"),
    ):
        with pytest.raises(ScenarioError, match=r"gvd\.roadmap") as err:
            build_environment(load_scenario(_with_roadmap(tmp_path, mask)))
        assert says in str(err.value)
    axis = _skeleton(env.gvd.safe)
    cut = axis.copy()
    rows = np.flatnonzero(cut.any(axis=1))
    cut[rows[len(rows) // 2] - 3 : rows[len(rows) // 2] + 3, :] = False  # a gap across it
    with pytest.raises(ScenarioError, match="more than one piece"):
        build_environment(load_scenario(_with_roadmap(tmp_path, cut)))
