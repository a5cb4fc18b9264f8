"""The summaries' clearance is the exact distance to the nearest obstacle pixel's square."""

from __future__ import annotations

import numpy as np
import pytest

from dsd.clearance import ExactClearance


def _brute(free: np.ndarray, res: float, pts: np.ndarray) -> np.ndarray:
    """Every obstacle square, the image's outside as a ring of them, one by one."""
    H, W = free.shape
    padded = np.zeros((H + 2, W + 2), dtype=bool)
    padded[1:-1, 1:-1] = free
    rows, cols = np.nonzero(~padded)
    lo_u, lo_v = cols - 1.0, rows - 1.0  # each square's corner nearest the origin, in pixels
    out = []
    for x, y in pts:
        u, v = x / res, H - y / res
        du = np.maximum(np.maximum(lo_u - u, u - (lo_u + 1)), 0.0)
        dv = np.maximum(np.maximum(lo_v - v, v - (lo_v + 1)), 0.0)
        out.append(float(np.hypot(du, dv).min()) * res)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_the_exact_clearance_is_the_distance_to_the_nearest_obstacle_square(seed: int) -> None:
    rng = np.random.default_rng(seed)
    H, W = rng.integers(5, 40, size=2)
    free = rng.random((H, W)) > rng.uniform(0.02, 0.4)
    res = float(rng.uniform(0.01, 0.2))
    # points anywhere on the image, on pixel centres and corners as well as between
    pts = np.column_stack([rng.uniform(0, W * res, 300), rng.uniform(0, H * res, 300)])
    grid = np.array(
        [(c * res / 2, r * res / 2) for r in range(2 * H + 1) for c in range(2 * W + 1)]
    )
    pts = np.vstack([pts, grid])
    got = ExactClearance(free, res)(pts)
    np.testing.assert_allclose(got, _brute(free, res, pts), rtol=0, atol=1e-12)


def test_diagonal_to_a_corner_is_shorter_than_centre_to_centre_less_half_a_pixel() -> None:
    # one obstacle pixel at the top left of a free 9 x 9 image at 1 m/px, seen from the
    # centre of pixel (3, 3): its centre is sqrt(18) = 4.243 px away, the field's measure is
    # that less 0.5 (3.743 m), the square's corner is sqrt(2 * 2.5^2) = 3.536 m away
    free = np.ones((9, 9), dtype=bool)
    free[0, 0] = False
    ex = ExactClearance(free, 1.0)
    got = float(ex(np.array([[3.5, 9 - 3.5]]))[0])
    # the image's outside is an obstacle too: the border is 3.5 m away straight on
    assert got == pytest.approx(3.5)
    free = np.ones((20, 20), dtype=bool)
    free[5, 5] = False
    got = float(ExactClearance(free, 1.0)(np.array([[8.5, 20 - 8.5]]))[0])
    assert got == pytest.approx(np.hypot(2.5, 2.5))


def test_a_run_reports_the_exact_clearance_of_every_recorded_position() -> None:
    """Issue 38, item 6: ``min_clearance_m`` read the field of the robots' cells (centre to
    the nearest obstacle pixel's centre, less half a pixel) where the exact distance to the
    pixel's square is smaller on a diagonal. On the AWS warehouse (a real SLAM map, odd
    cells of 5 px) the field said 0.291 m of a run whose robots came within 0.285 m."""
    import dsd
    from tests.conftest import SCENARIOS

    r = dsd.run(SCENARIOS / "aws_small_warehouse.yaml", engine="reference")
    env, pos = r.env, np.asarray(r.positions)
    occ = env.occupancy
    assert occ is not None
    free = occ.raw_free if occ.raw_free is not None else occ.free
    cells = [c for step in pos for c in env.cells_of(step)]
    field = min(float(env.clearance[c]) for c in cells)
    every = _brute(free, occ.resolution, np.unique(pos.reshape(-1, 2), axis=0))
    assert r.summary.min_clearance_m == pytest.approx(float(every.min()), abs=1e-12)
    assert r.summary.min_clearance_m < field - 0.005  # the field was optimistic here
    assert r.summary.min_clearance_m >= r.scenario.robots.radius  # and the run still safe
