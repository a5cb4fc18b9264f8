"""Passages a robot can use at pixel resolution stay in the cell graph, or are named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from dsd import load_scenario
from dsd.build import build_environment, components, start_cells, start_warnings
from dsd.grid import discretise
from dsd.passages import lost_passages

N = 240  # px, 0.01 m/px: a 2.4 m square


def _scenario(tmp: Path, free: np.ndarray, *, cell_px: int, starts: list[list[float]]) -> Path:
    img = np.where(free, 254, 0).astype(np.uint8)
    Image.fromarray(img).save(tmp / "map.png")
    (tmp / "s.yaml").write_text(
        "units: m\n"
        "map: {image: map.png, resolution: 0.01}\n"
        f"grid: {{cell_px: {cell_px}}}\n"
        "density: {kind: uniform, value: 1}\n"
        f"robots: {{radius: 0.03, positions: {starts}}}\n"
    )
    return tmp / "s.yaml"


def _rooms_and_diagonal(width_px: float) -> np.ndarray:
    """A room at the bottom left and one at the top right, joined only by a corridor at 45
    degrees of the given perpendicular width."""
    r, c = np.mgrid[0:N, 0:N]
    free = np.zeros((N, N), bool)
    free[150:230, 10:90] = True  # bottom-left room (rows grow downwards)
    free[10:90, 150:230] = True  # top-right room
    # the corridor: along the anti-diagonal row + col = N, between the rooms
    along = (r + c - N) / np.sqrt(2.0)
    across = (c - r) / np.sqrt(2.0)
    free |= (np.abs(along) <= width_px / 2) & (np.abs(across) < 60)
    return free


def test_a_diagonal_pinch_is_a_passage(tmp_path: Path) -> None:
    sc = load_scenario(
        _scenario(tmp_path, _rooms_and_diagonal(26), cell_px=10, starts=[[0.5, 0.5], [1.9, 1.9]])
    )
    env = build_environment(sc)
    _n, lab = components(env)
    cells = start_cells(sc, env)
    assert lab[cells[0]] == lab[cells[1]] >= 0  # one component: the corridor is kept
    assert lost_passages(env) == []
    assert not any("passage lost" in w for w in start_warnings(env, cells))
    # with the old rule (a diagonal needs both side cells free) the corridor was lost
    assert env.gvd is not None and env.occupancy is not None
    old = discretise(
        env.occupancy.free, env.gvd.safe, env.gvd.mask, env.gvd.edt, 10, diagonal_pinches=False
    )
    assert int(np.unpackbits(old.edges).sum()) < int(np.unpackbits(env.edges).sum())


def test_a_passage_narrower_than_a_cell_is_named_with_the_cell_size_that_keeps_it(
    tmp_path: Path,
) -> None:
    free = np.zeros((N, N), bool)
    free[20:220, 20:100] = True  # left room
    free[20:220, 140:220] = True  # right room
    free[110:122, 100:140] = True  # a 12 px (0.12 m) corridor: robot-safe for 0.03 m discs
    sc = load_scenario(_scenario(tmp_path, free, cell_px=20, starts=[[0.5, 1.2], [1.9, 1.2]]))
    env = build_environment(sc)
    _n, lab = components(env)
    cells = start_cells(sc, env)
    assert lab[cells[0]] != lab[cells[1]]  # 0.2 m cells cannot follow a 0.12 m corridor
    lost = lost_passages(env)
    assert len(lost) == 1
    x, y = lost[0].xy
    assert 0.9 < x < 1.5 and 1.0 < y < 1.4  # at the corridor
    keep = lost[0].keep_cell_px
    assert keep is not None and keep < 20
    warns = start_warnings(env, cells)
    assert any("passage lost near" in w and f"grid.cell_px: {keep}" in w for w in warns)
    # and that cell size does keep it
    again = load_scenario(_scenario(tmp_path, free, cell_px=keep, starts=[[0.5, 1.2], [1.9, 1.2]]))
    env2 = build_environment(again)
    _n2, lab2 = components(env2)
    c2 = start_cells(again, env2)
    assert lab2[c2[0]] == lab2[c2[1]]


def test_past_the_eighth_lost_passage_the_warnings_say_how_many_there_are(
    tmp_path: Path,
) -> None:
    # issue 38, item 6: the warnings stopped at 8 without saying how many there were
    free = np.zeros((240, 600), bool)
    free[100:140, 20:580] = True  # a hall of 2 cells' height
    for k in range(6):  # six rooms above it and six below, each behind a 0.12 m corridor
        x = 30 + 90 * k
        free[20:80, x : x + 60] = True
        free[80:100, x + 24 : x + 36] = True
        free[160:220, x : x + 60] = True
        free[140:160, x + 24 : x + 36] = True
    sc = load_scenario(_scenario(tmp_path, free, cell_px=20, starts=[[3.0, 1.2]]))
    env = build_environment(sc)
    warns = start_warnings(env, start_cells(sc, env))
    assert sum("passage lost near" in w for w in warns) == 8
    assert any("and 4 more passages lost (12 in all" in w for w in warns), warns
