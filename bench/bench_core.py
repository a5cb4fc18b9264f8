"""Core-library benchmarks: modified Dijkstra, full tessellation and GVD against scipy.

    python bench/bench_core.py            # full size (1000 x 1000 cells, 4000 x 4000 px)
    python bench/bench_core.py --quick    # quarter size, for a smoke run

Every figure is a ratio against a baseline measured in the same process, on the same data:

* one robot's fast modified Dijkstra (early stop; sources: the robot and its Voronoi
  neighbours) vs one ``scipy.sparse.csgraph.dijkstra(min_only=True)`` over all robots —
  target <= 0.1;
* the full tessellation (owners, distances, first vertices, every gradient, H*) vs the same
  scipy call — target <= 1.2;
* the GVD of a 4000 x 4000 px map vs ``scipy.ndimage.distance_transform_edt`` on it —
  target <= 2;
* the pure-Python reference Dijkstra, once, for scale.

Compile time is excluded (every kernel runs once before timing).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra as sp_dijkstra

from dsd import Environment, compute_gvd, modified_dijkstra, tessellate
from dsd._kernels import DIR_DC, DIR_DR


def timeit(fn, repeat: int) -> list[float]:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def obstacle_map(n: int, seed: int, n_blocks: int) -> np.ndarray:
    """A square free mask with rectangular obstacles and a wall all round."""
    rng = np.random.default_rng(seed)
    free = np.ones((n, n), bool)
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    for _ in range(n_blocks):
        r, c = rng.integers(0, n, 2)
        h, w = rng.integers(n // 200 + 2, n // 25 + 3, 2)
        free[r : r + h, c : c + w] = False
    return free


def environment(n: int, seed: int) -> Environment:
    free = obstacle_map(n, seed, n_blocks=n // 4)
    g = compute_gvd(free, robot_radius_px=1.0, prune_px=8.0)
    vgvd = g.mask & free
    x = np.arange(n)
    dens = 1.0 + 4.0 * np.exp(
        -((x[None, :] - 0.7 * n) ** 2 + (x[:, None] - 0.3 * n) ** 2) / (2 * (0.2 * n) ** 2)
    )
    return Environment.from_arrays(free, vgvd, dens, w1=10.0, w2=1.0, cell_size=0.1)


def csr(env: Environment):  # type: ignore[no-untyped-def]
    R, C = env.shape
    us, vs, ws = [], [], []
    for k in range(8):
        rr, cc = np.nonzero((env.edges >> k) & 1)
        nr, nc = rr + int(DIR_DR[k]), cc + int(DIR_DC[k])
        both = env.vgvd[rr, cc] & env.vgvd[nr, nc]
        length = env.cell_size * (math.sqrt(2) if k & 1 else 1.0)
        us.append(rr * C + cc)
        vs.append(nr * C + nc)
        ws.append(np.where(both, env.w2, env.w1) * length)
    return coo_matrix(
        (np.concatenate(ws), (np.concatenate(us), np.concatenate(vs))), shape=(R * C, R * C)
    ).tocsr()


def voronoi_neighbours(owner: np.ndarray, i: int) -> list[int]:
    mine = owner == i
    ring = ndi.binary_dilation(mine, structure=np.ones((3, 3), bool)) & ~mine
    return sorted(int(j) for j in np.unique(owner[ring]) if j >= 0 and j != i)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="quarter-size maps")
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "core.json"))
    args = ap.parse_args()
    n_cells = 250 if args.quick else 1000
    n_px = 1000 if args.quick else 4000
    rng = np.random.default_rng(0)
    print(f"building a {n_cells} x {n_cells}-cell environment ...", flush=True)
    env = environment(n_cells, 1)
    cand = np.argwhere(env.vgvd)
    cells = [
        tuple(int(v) for v in cand[i]) for i in rng.choice(len(cand), args.robots, replace=False)
    ]
    G = csr(env)
    flat = [r * n_cells + c for r, c in cells]

    # warm-up (compilation) for every kernel
    tessellate(env, cells)
    modified_dijkstra(env, cells[:3], 0, early_stop=True)
    sp_dijkstra(G, indices=flat, min_only=True)

    base = statistics.median(timeit(lambda: sp_dijkstra(G, indices=flat, min_only=True), 5))
    tess_t = timeit(lambda: tessellate(env, cells), 5)
    tess = tessellate(env, cells)
    one = []
    sizes = []
    for i in range(len(cells)):
        nb = voronoi_neighbours(tess.owner, i)
        src = [cells[i]] + [cells[j] for j in nb]
        t = time.perf_counter()
        res = modified_dijkstra(env, src, 0, ids=[i, *nb], early_stop=True)
        one.append(time.perf_counter() - t)
        sizes.append(len(src))
        assert np.array_equal(res.owner == 0, tess.owner == i)
    one_med = statistics.median(one)
    tess_med = statistics.median(tess_t)

    print(f"building a {n_px} x {n_px}-px map for the GVD ...", flush=True)
    big = obstacle_map(n_px, 2, n_blocks=n_px // 4)
    compute_gvd(big[: n_px // 4, : n_px // 4], robot_radius_px=3.0, prune_px=20.0)  # warm-up
    edt_t = statistics.median(timeit(lambda: ndi.distance_transform_edt(big), 3))
    gvd_t = statistics.median(
        timeit(lambda: compute_gvd(big, robot_radius_px=3.0, prune_px=20.0), 3)
    )

    print("pure-Python reference (one run) ...", flush=True)
    small = n_cells if args.quick else 300
    env_s = environment(small, 3) if small != n_cells else env
    cand_s = np.argwhere(env_s.vgvd)
    cells_s = [tuple(int(v) for v in cand_s[i]) for i in rng.choice(len(cand_s), 10, replace=False)]
    t = time.perf_counter()
    modified_dijkstra(env_s, cells_s, 0, method="plain")
    plain_t = time.perf_counter() - t
    t = time.perf_counter()
    modified_dijkstra(env_s, cells_s, 0)
    fast_s = time.perf_counter() - t

    rows = [
        ("scipy dijkstra(min_only) over all robots [baseline]", base, 1.0, None),
        ("one robot's modified Dijkstra (early stop), median", one_med, one_med / base, 0.1),
        ("full tessellation + gradients + H*, median", tess_med, tess_med / base, 1.2),
        (f"scipy distance_transform_edt {n_px}^2 px [baseline]", edt_t, 1.0, None),
        (f"GVD {n_px}^2 px, median", gvd_t, gvd_t / edt_t, 2.0),
        (
            f"pure-Python modified Dijkstra {small}^2 cells, 10 sources",
            plain_t,
            plain_t / fast_s,
            None,
        ),
    ]
    print()
    print(f"{'measurement':58s} {'seconds':>9s} {'ratio':>9s} {'target':>7s}")
    ok = True
    for name, sec, ratio, target in rows:
        verdict = ""
        if target is not None:
            good = ratio <= target
            ok &= good
            verdict = f"<= {target:g} {'ok' if good else 'MISSED'}"
        print(f"{name:58s} {sec:9.4f} {ratio:9.4f} {verdict}")
    print(
        f"(pure-Python ratio is against the fast full search on the same "
        f"{small}^2 map: {fast_s:.4f} s)"
    )
    print(
        f"one-robot sources: median {statistics.median(sizes):.0f} "
        f"(robot + Voronoi neighbours); cells {n_cells}^2, robots {len(cells)}"
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps({r[0]: {"s": r[1], "ratio": r[2], "target": r[3]} for r in rows}, indent=2)
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
