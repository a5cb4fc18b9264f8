"""Test helpers: the grid graph as a scipy sparse matrix, edge lists, random environments."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from dsd import Environment
from dsd._kernels import DIR_DC, DIR_DR


def edge_list(edges: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    out = []
    R, C = edges.shape
    for r in range(R):
        for c in range(C):
            for k in range(8):
                if (int(edges[r, c]) >> k) & 1:
                    out.append(((r, c), (r + int(DIR_DR[k]), c + int(DIR_DC[k]))))
    return out


def graph_csr(
    edges: np.ndarray,
    mask: np.ndarray,
    weights: np.ndarray | None = None,
    vgvd: np.ndarray | None = None,
) -> csr_matrix:
    """Directed sparse graph over flat vertices, edges restricted to ``mask``.

    ``weights`` = (w1, w2, cell_size) gives eq. 9 costs (needs ``vgvd``), else unit weights.
    """
    R, C = edges.shape
    us, vs, ws = [], [], []
    for k in range(8):
        dr, dc = int(DIR_DR[k]), int(DIR_DC[k])
        rr, cc = np.nonzero(((edges >> k) & 1).astype(bool) & mask)
        nr, nc = rr + dr, cc + dc
        ok = mask[nr, nc]
        rr, cc, nr, nc = rr[ok], cc[ok], nr[ok], nc[ok]
        us.append(rr * C + cc)
        vs.append(nr * C + nc)
        if weights is None:
            ws.append(np.ones(rr.size))
        else:
            w1, w2, s = weights
            length = s * (math.sqrt(2.0) if k & 1 else 1.0)
            both = vgvd[rr, cc] & vgvd[nr, nc]  # type: ignore[index]
            ws.append(np.where(both, w2, w1) * length)
    u = np.concatenate(us)
    v = np.concatenate(vs)
    w = np.concatenate(ws)
    return coo_matrix((w, (u, v)), shape=(R * C, R * C)).tocsr()


def random_env(
    seed: int,
    rows: int = 24,
    cols: int = 30,
    *,
    p_block: float = 0.18,
    p_vgvd: float = 0.5,
    w1: float = 10.0,
    w2: float = 1.0,
    cell: float = 0.5,
) -> Environment:
    rng = np.random.default_rng(seed)
    free = rng.random((rows, cols)) > p_block
    vgvd = free & (rng.random((rows, cols)) < p_vgvd)
    density = rng.random((rows, cols)) * 3
    return Environment.from_arrays(free, vgvd, density, w1=w1, w2=w2, cell_size=cell)


def random_sources(env: Environment, seed: int, n: int) -> list[tuple[int, int]]:
    rng = np.random.default_rng(seed + 1)
    cells = np.argwhere(env.free)
    pick = rng.choice(len(cells), size=min(n, len(cells)), replace=False)
    return [(int(cells[i][0]), int(cells[i][1])) for i in pick]
