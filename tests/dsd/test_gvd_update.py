"""The incremental GVD (issue 36, item 1): after a change of the map, the distance and
feature transforms are recomputed only where the change can reach
(:func:`dsd.distance.updated_distance`), and the GVD made from them equals the GVD of the new map
computed anew, on random changes of every shipped map."""

from __future__ import annotations

import numpy as np
import pytest

from dsd import load_scenario
from dsd.build import default_min_separation_px, load_occupancy
from dsd.distance import Distance, updated_distance
from dsd.gvd import compute_gvd
from tests.conftest import SCENARIOS

SHIPPED = [
    "paper_simple_room",
    "paper_office",
    "maze",
    "narrow_corridor",
    "depot",
    "aws_small_warehouse",
    "playpen",
]


def _params(name: str) -> tuple[np.ndarray, dict[str, float]]:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    occ = load_occupancy(sc)
    res = occ.resolution
    cell = sc.grid.cell_px * res
    radius_px = sc.robots.radius / res
    sep = sc.gvd.min_separation_px or default_min_separation_px(radius_px)
    prune = (sc.gvd.prune_length if sc.gvd.prune_length is not None else 4 * cell) / res
    return occ.free, {"robot_radius_px": radius_px, "min_separation_px": sep, "prune_px": prune}


def _random_change(free: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A rectangle of 1-60 px a side made occupied, free, or flipped (walls and doors)."""
    H, W = free.shape
    h, w = (int(v) for v in rng.integers(1, 61, 2))
    r, c = int(rng.integers(0, H - h)), int(rng.integers(0, W - w))
    out = free.copy()
    kind = int(rng.integers(0, 3))
    block = out[r : r + h, c : c + w]
    out[r : r + h, c : c + w] = ~block if kind == 2 else bool(kind)
    return out


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    return (
        np.array_equal(a.mask, b.mask)
        and np.array_equal(a.edt, b.edt)
        and np.array_equal(a.safe, b.safe)
        and (a.components, a.bridged, a.seeded, a.pruned_px, a.empty_cycles_filled)
        == (b.components, b.bridged, b.seeded, b.pruned_px, b.empty_cycles_filled)
    )


def _check(name: str, n: int, seed: int) -> int:
    free, kw = _params(name)
    rng = np.random.default_rng(seed)
    d = Distance.of(free)
    now = free
    for _ in range(n):
        new = _random_change(now, rng)
        full = Distance.of(new)
        inc = updated_distance(d, new)
        assert np.array_equal(inc.feat, full.feat) and np.array_equal(inc.edt, full.edt)
        assert _same(compute_gvd(new, **kw, distance=inc), compute_gvd(new, **kw))
        d, now = inc, new  # changes pile up, as a run's do
    return n


def test_the_updated_gvd_equals_the_gvd_computed_anew() -> None:
    # the quick part: 20 changes on two small maps
    assert _check("paper_simple_room", 10, 1) + _check("maze", 10, 2) == 20


@pytest.mark.slow
def test_two_hundred_random_changes_on_the_shipped_maps() -> None:
    per = {name: 30 for name in SHIPPED}
    per["playpen"] = 20  # 1984 x 1984 px: the slowest to compute anew
    assert sum(_check(name, n, seed) for seed, (name, n) in enumerate(per.items())) == 200


def test_an_unchanged_map_keeps_its_transforms() -> None:
    free, _ = _params("maze")
    d = Distance.of(free)
    same = updated_distance(d, free.copy())
    assert same.feat is d.feat and same.edt is d.edt
