"""Compiled kernels (numba). Private: the public wrappers live in the modules that use them.

The grid graph is implicit: vertex ``v = row * cols + col``; ``edges[v]`` is a bit mask of
the 8 directions in which ``v`` has an edge, bit ``k`` for offset ``DIRS[k]``::

    k:   0   1    2   3    4   5    6   7
         E   NE   N   NW   W   SW   S   SE

Odd ``k`` are diagonals. Edge costs are integers ("ticks"): ``ticks[diag + 2 * special]``
where ``special`` means both end vertices are special (on the VGVD). Integer sums are exact
and associative, so equal path lengths tie exactly and the canonical tie rule below gives the
same labels whatever order the heap pops equal keys in.

Labels. Every settled vertex ``w`` gets ``owner[w]`` (index of its source), ``pred[w]`` and
``first[w]`` (the first vertex after the source on its shortest path; -1 at a source). When two
candidate labels reach ``w`` at the same distance the smaller ``(rank[owner], first, pred)``
wins, ``rank`` being a caller-given total order of the sources (e.g. by cell, then robot id).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "DIR_DC",
    "DIR_DR",
    "MODE_FIRST_TARGET",
    "MODE_FULL",
    "MODE_OWN_CELL",
    "MODE_SETTLE_TARGETS",
    "dijkstra_grid",
]

DIR_DR = np.array([0, -1, -1, -1, 0, 1, 1, 1], dtype=np.int64)
DIR_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)

MODE_FULL = 0  # settle every reachable vertex
MODE_OWN_CELL = 1  # stop once no heap entry belongs to source `me`
MODE_FIRST_TARGET = 2  # stop at the first settled target vertex
MODE_SETTLE_TARGETS = 3  # stop once every target vertex is settled

_INF = np.iinfo(np.int64).max


@njit(cache=True, inline="always")
def _less(ka, va, kb, vb):
    return ka < kb or (ka == kb and va < vb)


@njit(cache=True)
def _push(hk, hv, ho, n, key, vert, own):
    """Push onto the binary min-heap (hk, hv, ho) of size n; returns arrays, new size."""
    if n == hk.shape[0]:
        cap = 2 * n
        nk = np.empty(cap, np.int64)
        nv = np.empty(cap, np.int64)
        no = np.empty(cap, np.int32)
        nk[:n] = hk
        nv[:n] = hv
        no[:n] = ho
        hk, hv, ho = nk, nv, no
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if _less(key, vert, hk[p], hv[p]):
            hk[i] = hk[p]
            hv[i] = hv[p]
            ho[i] = ho[p]
            i = p
        else:
            break
    hk[i] = key
    hv[i] = vert
    ho[i] = own
    return hk, hv, ho, n + 1


@njit(cache=True)
def _pop(hk, hv, ho, n):
    """Remove the root; caller reads it first. Returns new size."""
    n -= 1
    if n == 0:
        return 0
    key = hk[n]
    vert = hv[n]
    own = ho[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _less(hk[c + 1], hv[c + 1], hk[c], hv[c]):
            c += 1
        if _less(hk[c], hv[c], key, vert):
            hk[i] = hk[c]
            hv[i] = hv[c]
            ho[i] = ho[c]
            i = c
        else:
            break
    hk[i] = key
    hv[i] = vert
    ho[i] = own
    return n


@njit(cache=True)
def dijkstra_grid(
    rows,
    cols,
    edges,
    special,
    ticks,
    src,
    rank,
    me,
    mode,
    target,
    blocked,
    dist,
    owner,
    first,
    pred,
    order,
):
    """Multi-source Dijkstra with canonical labels on the implicit grid.

    Parameters
    ----------
    rows, cols : int
        Grid shape.
    edges : uint8[V]
        Direction bit masks.
    special : bool[V]
        VGVD membership (W2 edges join two special vertices).
    ticks : int64[4]
        Edge costs ``[normal straight, normal diagonal, special straight, special diagonal]``.
    src, rank : int64[S]
        Source vertices and their tie-break ranks (distinct).
    me : int
        Source index for ``MODE_OWN_CELL`` (ignored otherwise).
    mode : int
        One of the ``MODE_*`` constants.
    target : bool[V] or bool[0]
        Targets for the two target modes.
    blocked : bool[V] or bool[0]
        Vertices the search never enters (e.g. cells occupied by other robots).
    dist, owner, first, pred : arrays of size V, outputs
        Must arrive filled with ``INT64_MAX``, -1, -1, -1.
    order : int64[V], output
        Settled vertices in settling order.

    Returns
    -------
    n_settled : int
    hit : int
        The target reached in ``MODE_FIRST_TARGET`` (-1 if none).
    """
    V = rows * cols
    settled = np.zeros(V, np.bool_)
    if blocked.shape[0] == V:
        settled[:] = blocked
    cap = 1024
    hk = np.empty(cap, np.int64)
    hv = np.empty(cap, np.int64)
    ho = np.empty(cap, np.int32)
    n = 0
    cnt_me = 0
    remaining = 0
    if mode == MODE_SETTLE_TARGETS:
        for v in range(target.shape[0]):
            if target[v]:
                remaining += 1
        if remaining == 0:
            return 0, -1
    # Seed: a vertex holding several sources goes to the one of smallest rank.
    for s in range(src.shape[0]):
        v = src[s]
        if dist[v] == 0 and rank[owner[v]] <= rank[s]:
            continue
        dist[v] = 0
        owner[v] = s
        first[v] = -1
        pred[v] = -1
    for s in range(src.shape[0]):
        v = src[s]
        if owner[v] == s:
            hk, hv, ho, n = _push(hk, hv, ho, n, 0, v, s)
            if s == me:
                cnt_me += 1
    n_settled = 0
    hit = -1
    if mode == MODE_OWN_CELL and cnt_me == 0:
        return 0, -1
    while n > 0:
        key = hk[0]
        q = hv[0]
        own_entry = ho[0]
        n = _pop(hk, hv, ho, n)
        if own_entry == me:
            cnt_me -= 1
        if settled[q] or key != dist[q]:
            if mode == MODE_OWN_CELL and cnt_me == 0:
                break
            continue
        settled[q] = True
        order[n_settled] = q
        n_settled += 1
        if mode == MODE_FIRST_TARGET and target[q]:
            hit = q
            break
        if mode == MODE_SETTLE_TARGETS and target[q]:
            remaining -= 1
            if remaining == 0:
                break
        k_own = owner[q]
        r_own = rank[k_own]
        f_q = first[q]
        is_src = dist[q] == 0
        e = edges[q]
        sq = special[q]
        qr = q // cols
        qc = q - qr * cols
        for k in range(8):
            if not (e >> k) & 1:
                continue
            w = (qr + DIR_DR[k]) * cols + (qc + DIR_DC[k])
            if settled[w]:
                continue
            t = ticks[(k & 1) + 2 * (1 if (sq and special[w]) else 0)]
            d2 = key + t
            f_new = w if is_src else f_q
            dw = dist[w]
            better = d2 < dw
            if not better and d2 == dw:
                ro = rank[owner[w]]
                if r_own < ro:
                    better = True
                elif r_own == ro:
                    if f_new < first[w] or (f_new == first[w] and q < pred[w]):
                        better = True
            if better:
                dist[w] = d2
                owner[w] = k_own
                first[w] = f_new
                pred[w] = q
                hk, hv, ho, n = _push(hk, hv, ho, n, d2, w, k_own)
                if k_own == me:
                    cnt_me += 1
        if mode == MODE_OWN_CELL and cnt_me == 0:
            break
    return n_settled, hit
