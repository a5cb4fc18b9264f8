from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dsd import MapError, load_image, load_map, load_ros_map
from dsd.maps import classify_pixels, remove_speckles
from tests.conftest import SCENARIOS, SHARED_MAPS


def test_depot_loads_as_real_nav2_map() -> None:
    path = (
        SHARED_MAPS / "depot.yaml"
        if (SHARED_MAPS / "depot.yaml").exists()
        else (SCENARIOS / "maps" / "depot.yaml")
    )
    m = load_ros_map(path)
    assert m.shape == (307, 604)
    assert m.resolution == pytest.approx(0.05)
    raw = np.asarray(Image.open(path.parent / "depot.pgm"))
    # trinary: 254 free, 205 unknown, 0 occupied; unknown must not be free
    assert not m.free[raw == 205].any()
    assert not m.free[raw == 0].any() or m.speckles_removed > 0
    assert m.free[raw == 254].all()
    assert 0.3 < m.free.mean() < 0.95


def test_trinary_thresholds_and_negate() -> None:
    grey = np.array([[0.0, 100.0, 205.0, 254.0, 255.0]])
    free, occ = classify_pixels(grey, occupied_thresh=0.65, free_thresh=0.25)
    # occupancy p = (255 - v) / 255: 1.0, 0.61, 0.196, 0.004, 0. 205 is map_saver's
    # unknown and stays unknown although 0.196 < free_thresh.
    assert free.tolist() == [[False, False, False, True, True]]
    assert occ.tolist() == [[True, False, False, False, False]]
    neg, _ = classify_pixels(grey, negate=True, occupied_thresh=0.65, free_thresh=0.25)
    assert neg.tolist() == [[True, False, False, False, False]]
    scale, _ = classify_pixels(grey, mode="scale", occupied_thresh=0.65, free_thresh=0.25)
    assert scale.tolist() == [[False, False, True, True, True]]


def test_transparent_pixels_are_not_free(tmp_path: Path) -> None:
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[..., :3] = 255
    rgba[..., 3] = 255
    rgba[1, 1, 3] = 0
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    m = load_image(tmp_path / "a.png", resolution=0.1, speckle_px=0)
    assert not m.free[1, 1] and m.free.sum() == 15


def test_speckles_removed_but_not_walls() -> None:
    free = np.ones((20, 20), bool)
    free[0, :] = False  # border wall, touches the edge: kept
    free[5, 5] = False  # 1 px speckle
    free[10:12, 10] = False  # 2 px speckle
    free[14:18, 14:18] = False  # 16 px blob: kept
    out, n, _ = remove_speckles(free, 4)
    assert n == 3
    unknown_speck = free.copy()
    occupied = ~free
    occupied[5, 5] = False  # this speck is unknown, not occupied: it must stay
    out2, n2, _ = remove_speckles(unknown_speck, 4, occupied)
    assert n2 == 2 and not out2[5, 5]
    assert out[5, 5] and out[10, 10] and out[11, 10]
    assert not out[0].any() and not out[14:18, 14:18].any()


def test_plain_image_needs_resolution(png) -> None:  # type: ignore[no-untyped-def]
    p = png(np.ones((5, 5), bool))
    with pytest.raises(MapError, match="resolution"):
        load_map(p)
    assert load_map(p, resolution=0.1).shape == (5, 5)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"not an image at all", "not an image"), (None, "no such image")],
)
def test_unreadable_images_name_the_file(tmp_path: Path, content: bytes | None, match: str) -> None:
    p = tmp_path / "bad.png"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(MapError, match=match) as err:
        load_image(p, resolution=0.1)
    assert "bad.png" in str(err.value)


def test_truncated_png(tmp_path: Path, png) -> None:  # type: ignore[no-untyped-def]
    good = png(np.random.default_rng(0).random((64, 64)) > 0.5)
    data = good.read_bytes()
    bad = tmp_path / "trunc.png"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapError, match=r"trunc\.png"):
        load_image(bad, resolution=0.1)


def test_all_occupied_map_is_an_error(png) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(MapError, match="no free pixel"):
        load_image(png(np.zeros((10, 10), bool)), resolution=0.1)


@pytest.mark.parametrize(
    ("yaml_text", "match"),
    [
        ("image: missing.pgm\nresolution: 0.05\n", "does not exist"),
        ("image: m.png\nresolution: 0.05\nresolutoin: 1\n", "did you mean 'resolution'"),
        ("image: m.png\nresolution: -1\n", "positive"),
        ("image: m.png\n", "missing key 'resolution'"),
        ("image: m.png\nresolution: 0.05\nmode: fancy\n", "mode"),
        ("image: m.png\nresolution: 0.05\nimage: n.png\n", "duplicate key"),
        ("[1, 2", "invalid YAML"),
    ],
)
def test_bad_ros_yaml(tmp_path: Path, png, yaml_text: str, match: str) -> None:  # type: ignore[no-untyped-def]
    png(np.ones((8, 8), bool), "m.png")
    y = tmp_path / "map.yaml"
    y.write_text(yaml_text)
    with pytest.raises(MapError, match=match) as err:
        load_ros_map(y)
    assert "map.yaml" in str(err.value)
