from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from dsd import Environment, GraphError, compute_gvd
from dsd._kernels import DIR_DC, DIR_DR
from dsd.grid import discretise, grid_edges, segment_offsets
from tests.dsd.helpers import edge_list, graph_csr


def test_from_arrays_edges_and_diagonal_rule() -> None:
    free = np.array([[1, 1, 0], [0, 1, 1], [1, 1, 1]], dtype=bool)
    env = Environment.from_arrays(free, np.zeros_like(free), 1.0, w1=10, w2=1, cell_size=0.5)
    # (0,1)-(1,2) diagonal: side cells (0,2) blocked -> no edge; (1,1)-(2,0): side (1,0)
    # blocked -> no edge; (1,1)-(2,2): sides (1,2), (2,1) free -> edge.
    assert (1, 2) not in env.neighbours((0, 1))
    assert (2, 0) not in env.neighbours((1, 1))
    assert (2, 2) in env.neighbours((1, 1))
    assert sorted(env.neighbours((1, 1))) == [(0, 1), (1, 2), (2, 1), (2, 2)]
    assert env.neighbours((0, 0)) == [(0, 1)]


def test_centre_convention_and_cell_of() -> None:
    env = Environment.from_arrays(
        np.ones((4, 6), bool), np.zeros((4, 6), bool), 1.0, w1=2, w2=1, cell_size=0.5
    )
    # centre of (r, c) is ((c + 0.5) s, (rows - r - 0.5) s)
    assert env.centre((0, 0)).tolist() == [0.25, 1.75]
    assert env.centre((3, 5)).tolist() == [2.75, 0.25]
    for r in range(4):
        for c in range(6):
            assert env.cell_of(env.centre((r, c))) == (r, c)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 5), st.floats(-2, 5)), max_size=12))
def test_cells_of_is_the_cell_of_every_point(points: list[tuple[float, float]]) -> None:
    """``floor(x / s)``, rows counted from the top; on cell borders too (multiples of 0.3
    are not exact) and outside the grid (clipped)."""
    env = Environment.from_arrays(
        np.ones((7, 9), bool), np.zeros((7, 9), bool), 1.0, w1=2, w2=1, cell_size=0.3
    )
    border = [(0.3 * k, 0.3 * (k + 1)) for k in range(-1, 11)]
    pts = np.array(points + border, np.float64).reshape(-1, 2)
    want = [
        (min(max(6 - math.floor(float(y) / 0.3), 0), 6), min(max(math.floor(float(x) / 0.3), 0), 8))
        for x, y in pts
    ]
    assert env.cells_of(pts) == want
    assert [env.cell_of(p) for p in pts] == want


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 8)), max_size=70))
def test_centres_of_a_few_cells_are_those_of_many(cells: list[tuple[int, int]]) -> None:
    env = Environment.from_arrays(
        np.ones((7, 9), bool), np.zeros((7, 9), bool), 1.0, w1=2, w2=1, cell_size=0.3
    )
    a = np.array(cells, np.int64).reshape(-1, 2)
    got = env.centres(a)
    want = env.centres(a.astype(np.float64))  # numpy's arithmetic
    assert got.dtype == want.dtype and got.shape == want.shape == (len(cells), 2)
    assert np.array_equal(got, want)


def test_padding_keeps_the_lower_left_corner() -> None:
    # 25 x 35 px with 10 px cells -> 3 x 4 cells; 5 px padded on top, 5 px on the right.
    free = np.ones((25, 35), bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    g = compute_gvd(free, robot_radius_px=0.5, prune_px=0)
    cg = discretise(free, g.safe, g.mask, g.edt, 10)
    assert cg.free.shape == (3, 4)
    # The padded top row and right column hold no free pixel: never free.
    assert not cg.free[0].any() and not cg.free[:, 3].any()
    # The image's bottom-left pixels fall in grid cell (2, 0): its lower-left corner.
    assert not cg.free[2, 0]  # holds the border wall pixel, so not free


def test_thin_wall_never_vanishes() -> None:
    free = np.ones((40, 40), bool)
    free[:, 23] = False  # a 1 px wall through cells of column 2
    g = compute_gvd(free, robot_radius_px=0.5, prune_px=0)
    cg = discretise(free, g.safe, g.mask, g.edt, 10)
    assert not cg.free[:, 2].any()
    # and nothing crosses it
    _n, lab = connected_components(graph_csr(cg.edges, cg.free), directed=False)
    assert lab[1 * 4 + 1] != lab[1 * 4 + 3]


def test_segment_offsets_straight_and_diagonal() -> None:
    east = {tuple(o) for o in segment_offsets(10, 0)}
    # centre of a 10 px cell is the corner between pixels 4 and 5: the segment runs along
    # that corner line from x=5 to x=15, touching rows 4 and 5, columns 4..15.
    assert east == {(r, c) for r in (4, 5) for c in range(4, 16)}
    ne = {tuple(o) for o in segment_offsets(10, 1)}
    assert (4, 5) in ne and (-5, 14) in ne
    assert all(-6 <= r <= 5 and 4 <= c <= 15 for r, c in ne)


def test_edges_are_disc_safe_and_symmetric() -> None:
    rng = np.random.default_rng(1)
    free = np.ones((120, 160), bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    for _ in range(10):
        r, c = rng.integers(5, 110), rng.integers(5, 150)
        free[r : r + rng.integers(2, 12), c : c + rng.integers(2, 12)] = False
    radius = 6.0
    g = compute_gvd(free, robot_radius_px=radius, prune_px=10)
    cg = discretise(free, g.safe, g.mask, g.edt, 8)
    occ = np.argwhere(~np.pad(free, 1)) - 1  # obstacle pixel centres (incl. the border)
    for u, v in edge_list(cg.edges):
        (r0, c0), (r1, c1) = u, v
        a = np.array([r0 * 8 + 4.0, c0 * 8 + 4.0])  # centre points (pixel corners, p even)
        b = np.array([r1 * 8 + 4.0, c1 * 8 + 4.0])
        t = np.linspace(0, 1, 9)[:, None]
        pts = a + t * (b - a)
        # distance from every sampled point of the segment to the nearest obstacle *square*
        d = np.sqrt(((pts[:, None, :] - (occ[None] + 0.5)) ** 2).sum(-1)).min(1) - math.sqrt(0.5)
        assert d.min() >= radius - 1e-9, (u, v)
        k = [(int(DIR_DR[i]), int(DIR_DC[i])) for i in range(8)].index((r0 - r1, c0 - c1))
        assert (cg.edges[v] >> k) & 1  # symmetric


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_property_vgvd_connected_in_each_free_component(seed: int) -> None:
    rng = np.random.default_rng(seed)
    free = np.ones((100, 140), bool)
    for _ in range(int(rng.integers(0, 10))):
        r, c = rng.integers(0, 95), rng.integers(0, 135)
        free[r : r + rng.integers(2, 30), c : c + rng.integers(2, 30)] = False
    g = compute_gvd(free, robot_radius_px=float(rng.uniform(1, 6)), prune_px=10)
    cg = discretise(free, g.safe, g.mask, g.edt, int(rng.integers(4, 11)))
    assert not np.any(cg.vgvd & ~cg.free)
    _n_free, lab_free = connected_components(graph_csr(cg.edges, cg.free), directed=False)
    _n_vg, lab_vg = connected_components(graph_csr(cg.edges, cg.vgvd), directed=False)
    fl = lab_free.reshape(cg.free.shape)
    vl = lab_vg.reshape(cg.free.shape)
    for comp in np.unique(fl[cg.free]):
        cells = cg.free & (fl == comp)
        assert cg.vgvd[cells].any()
        assert len(np.unique(vl[cells & cg.vgvd])) == 1


def test_environment_validation() -> None:
    free = np.ones((3, 3), bool)
    with pytest.raises(GraphError, match="w1 >= w2"):
        Environment.from_arrays(free, free, 1.0, w1=1, w2=2, cell_size=1)
    v = np.zeros((3, 3), bool)
    v[0, 0] = True
    f2 = free.copy()
    f2[0, 0] = False
    with pytest.raises(GraphError, match="not free"):
        Environment.from_arrays(f2, v, 1.0, w1=2, w2=1, cell_size=1)
    with pytest.raises(GraphError, match="density"):
        Environment.from_arrays(free, v, -1.0, w1=2, w2=1, cell_size=1)


def test_grid_edges_degree_in_open_field() -> None:
    e = grid_edges(np.ones((3, 3), bool))
    assert bin(int(e[1, 1])).count("1") == 8
    assert bin(int(e[0, 0])).count("1") == 3
