from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi
from skimage.morphology import thin

from dsd import MapError, compute_gvd, load_ros_map
from dsd.gvd import _LUT1, _LUT2, _band, _thin
from tests.conftest import SCENARIOS

EIGHT = np.ones((3, 3), bool)


def n_components(mask: np.ndarray) -> int:
    return int(ndi.label(mask, structure=EIGHT)[1])


def corridor() -> np.ndarray:
    """A 13 x 60 image: free rows 1..11, free cols 1..58, the border is wall."""
    free = np.zeros((13, 60), bool)
    free[1:12, 1:59] = True
    return free


def test_corridor_gvd_is_its_centre_line() -> None:
    g = compute_gvd(corridor(), robot_radius_px=2.0, prune_px=5.0)
    # Away from the ends the GVD is one straight row within one pixel of the centre row 6
    # (6 px from both walls; row 6 is an exact tie of the distance transform, so the band
    # is two rows and thinning keeps one of them).
    core = g.mask[:, 8:52]
    rows = set(np.nonzero(core)[0].tolist())
    assert len(rows) == 1 and abs(rows.pop() - 6) <= 1
    assert core.any(axis=0).all()  # no gap along the corridor
    # Pruning took one of the two 45-degree corner branches at each end (the other one is
    # then the end of the line, not a spur): at most 3 px of hook per end.
    assert g.mask[:, :8].sum() <= 4 and g.mask[:, 52:].sum() <= 4
    assert n_components(g.mask) == 1
    assert g.components == 1


def test_room_whose_walls_all_touch_the_border_gets_a_loop_around_a_pillar() -> None:
    free = np.zeros((60, 100), bool)
    free[5:55, 5:95] = True
    free[25:35, 45:55] = False  # pillar
    # One obstacle component touches the border; a component-labelling GVD would miss
    # the outer room entirely. Here the GVD must separate the pillar from the walls.
    assert ndi.label(~free)[1] == 2
    g = compute_gvd(free, robot_radius_px=2.0, prune_px=5.0)
    assert n_components(g.mask) == 1
    lab, _ = ndi.label(free & ~g.mask)  # 4-connected regions left after removing the GVD
    pillar_side = set(np.unique(lab[24, 45:55])) | set(np.unique(lab[35, 45:55]))
    wall_side = set(np.unique(lab[5, 5:95]))
    pillar_side.discard(0)
    wall_side.discard(0)
    assert pillar_side and wall_side and not (pillar_side & wall_side)


def test_single_room_with_every_wall_on_the_border_has_a_gvd() -> None:
    free = np.zeros((40, 40), bool)
    free[1:39, 1:39] = True
    g = compute_gvd(free, robot_radius_px=3.0, prune_px=0.0)
    assert g.mask.any()
    assert n_components(g.mask) == 1


def test_no_gvd_pixel_closer_than_the_robot_radius() -> None:
    m = load_ros_map(SCENARIOS / "maps" / "depot.yaml")
    r = 4.0
    g = compute_gvd(m.free, robot_radius_px=r, prune_px=60)
    assert g.mask.any()
    assert np.all(g.edt[g.mask] - math.sqrt(2) >= r)
    assert np.all(g.safe[g.mask])


def test_one_gvd_component_per_component_that_can_hold_a_robot_on_depot() -> None:
    m = load_ros_map(SCENARIOS / "maps" / "depot.yaml")
    g = compute_gvd(m.free, robot_radius_px=4.0, prune_px=60)
    labels, n = ndi.label(g.safe, structure=EIGHT)
    assert n == g.components
    for comp in range(1, n + 1):
        assert n_components(g.mask & (labels == comp)) == 1


@pytest.mark.parametrize(("door", "expected"), [(4, 2), (20, 1)])
def test_door_narrower_than_a_robot_separates_the_rooms(door: int, expected: int) -> None:
    free = np.zeros((40, 81), bool)
    free[1:39, 1:80] = True
    free[:, 40] = False
    free[20 - door // 2 : 20 + door // 2, 40] = True
    g = compute_gvd(free, robot_radius_px=3.0, prune_px=5.0)
    assert g.components == expected
    assert n_components(g.mask) == expected


def test_pruning_removes_spurs_but_never_disconnects() -> None:
    rng = np.random.default_rng(3)
    free = np.ones((200, 300), bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    for _ in range(12):
        r, c = rng.integers(10, 180), rng.integers(10, 280)
        free[r : r + rng.integers(5, 25), c : c + rng.integers(5, 25)] = False
    raw = compute_gvd(free, robot_radius_px=2.0, prune_px=0.0)
    pruned = compute_gvd(free, robot_radius_px=2.0, prune_px=40.0)
    assert pruned.mask.sum() < raw.mask.sum()
    assert np.all(raw.mask | ~pruned.mask)  # pruning only removes pixels
    assert n_components(pruned.mask) == n_components(raw.mask) == raw.components


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_restricted_guo_hall_equals_skimage_thin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    img = ndi.binary_dilation(rng.random((40, 40)) > 0.93, iterations=int(rng.integers(1, 3)))
    img[[0, -1], :] = False
    img[:, [0, -1]] = False
    ours = img.astype(np.uint8)
    rr, cc = _band(ours)
    _thin(ours, rr, cc, _LUT1, _LUT2)
    assert np.array_equal(ours.astype(bool), thin(img))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 4.0))
def test_property_one_gvd_component_per_safe_component(seed: int, radius: float) -> None:
    rng = np.random.default_rng(seed)
    free = np.ones((60, 80), bool)
    for _ in range(int(rng.integers(0, 8))):
        r, c = rng.integers(0, 55), rng.integers(0, 75)
        free[r : r + rng.integers(2, 20), c : c + rng.integers(2, 30)] = False
    if not free.any():
        return
    g = compute_gvd(free, robot_radius_px=radius, prune_px=8.0)
    labels, n = ndi.label(g.safe, structure=EIGHT)
    assert not np.any(g.mask & ~g.safe)
    for comp in range(1, n + 1):
        assert n_components(g.mask & (labels == comp)) == 1


def test_bad_arguments() -> None:
    with pytest.raises(MapError, match="robot_radius_px"):
        compute_gvd(np.ones((5, 5), bool), robot_radius_px=-1)
    with pytest.raises(MapError, match="2-D"):
        compute_gvd(np.ones(5, bool), robot_radius_px=1)
