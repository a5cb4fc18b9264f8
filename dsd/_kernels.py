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

import heapq
import os

import numpy as np
from numba import njit

__all__ = [
    "DIR_DC",
    "DIR_DR",
    "GRAD_EQ12",
    "GRAD_LINE17",
    "MODE_FIRST_TARGET",
    "MODE_FULL",
    "MODE_OWN_CELL",
    "MODE_SETTLE_TARGETS",
    "accumulate",
    "bordering_owners",
    "cell_at_step",
    "claim_bound",
    "claim_reach",
    "dijkstra_grid",
    "field_labels",
    "flood_cell",
    "may_claim",
    "merge_sorted",
    "near_in_strip",
    "reset",
    "settled_labels",
    "step_change",
    "target_results",
    "uncached",
    "whole_grid_search",
]

DIR_DR = np.array([0, -1, -1, -1, 0, 1, 1, 1], dtype=np.int64)
DIR_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)

MODE_FULL = 0  # settle every reachable vertex
MODE_OWN_CELL = 1  # stop once no unsettled vertex is labelled `me`

INF = np.iinfo(np.int64).max
MODE_FIRST_TARGET = 2  # stop at the first settled target vertex
MODE_SETTLE_TARGETS = 3  # stop once every target vertex is settled


def uncached() -> list[str]:
    """The kernels of which numba's on-disk cache holds nothing yet: their first call in a
    process compiles them (all of them: about 20 s of CPU on the machine of the README's
    figures, against 2 s for a run once they are cached). Read from numba's cache index
    files, a detail of numba's; where they cannot be read, [] (nothing is claimed)."""
    from numba.core.registry import CPUDispatcher

    out = []
    try:
        for name, f in globals().items():
            if isinstance(f, CPUDispatcher) and not name.startswith("_"):
                index = f._cache._cache_file._index_path  # type: ignore[attr-defined]
                if not os.path.exists(index):
                    out.append(name)
    except AttributeError:  # another numba's layout
        return []
    return sorted(out)


@njit(cache=True, nogil=True, inline="always")
def _offsets(cols):
    """The flat offset of each of the 8 directions on a grid ``cols`` wide."""
    offs = np.empty(8, np.int64)
    for k in range(8):
        offs[k] = DIR_DR[k] * cols + DIR_DC[k]
    return offs


@njit(cache=True, nogil=True, inline="always")
def _edge_ticks(ticks, k, special_v, special_w):
    """The cost of the edge in direction ``k`` between two vertices: diagonal or straight,
    on the VGVD (both ends special) or not."""
    return ticks[(k & 1) + (2 if (special_v and special_w) else 0)]


@njit(cache=True)
def _grow(a, n):
    b = np.empty(max(2 * a.shape[0], n + 1), a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True, nogil=True)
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
    targets,
    excluded,
    vgvd_targets,
    blocked,
    bound,
    mark,
    dist,
    owner,
    first,
    pred,
    order,
    settled,
    touched,
):
    """Multi-source Dijkstra with canonical labels on the implicit grid.

    The work is proportional to the vertices the search reaches, not to the grid: the
    per-vertex arrays arrive in their reset state and every vertex the search writes is
    listed in ``touched``, so a caller that keeps them between searches resets only those
    (:func:`reset`).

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
    targets : int64[T]
        Target vertices for the two target modes.
    excluded : int64[X]
        With ``vgvd_targets``: the special vertices that are not targets.
    vgvd_targets : bool
        Every special vertex but the ``excluded`` ones is a target too.
    blocked : int64[B]
        Vertices the search never enters (e.g. cells occupied by other robots); not sources.
    bound : int
        ``MODE_SETTLE_TARGETS``: a distance (ticks) no target is thought to lie beyond, or
        ``INF``. A settled vertex whose distance plus the cheapest conceivable path to the
        targets' bounding box (W2 steps, straight and diagonal, :func:`_to_box`) exceeds it
        is not expanded: it lies on no path of at most ``bound`` to a target, so every target
        within ``bound`` gets the labels it gets without one (all its shortest paths, ties
        included, survive). A target beyond ``bound`` may come out unsettled or too far:
        the caller checks and searches again without it.
    mark : uint8[V], scratch
        Must arrive all zero; left all zero.
    dist, owner, first, pred : arrays of size V, outputs
        Must arrive filled with ``INT64_MAX``, -1, -1, -1.
    order : int64[V], output
        Settled vertices in settling order.
    settled : bool[V], output
        Must arrive all False; True where a vertex was settled.
    touched : int64[V], output
        The vertices whose labels were written, in the order first written.

    Returns
    -------
    n_settled : int
    hit : int
        The target reached in ``MODE_FIRST_TARGET`` (-1 if none).
    n_touched : int
    """
    # Blocked vertices carry distance -1: no candidate (always > 0) can improve them.
    for i in range(blocked.shape[0]):
        dist[blocked[i]] = -1
    remaining = 0
    box = np.array([rows, -1, cols, -1], np.int64)  # the targets' rows and columns
    for i in range(targets.shape[0]):
        v = targets[i]
        r, c = v // cols, v % cols
        box[0], box[1] = min(box[0], r), max(box[1], r)
        box[2], box[3] = min(box[2], c), max(box[3], c)
        if not mark[v] & 2:
            mark[v] |= 2
            remaining += 1
    for i in range(excluded.shape[0]):
        mark[excluded[i]] |= 4
    if mode != MODE_SETTLE_TARGETS or remaining == 0:
        bound = INF
    n_settled, hit, n_touched = _search(
        cols, edges, special, ticks, src, rank, me, mode, remaining, vgvd_targets, mark,
        dist, owner, first, pred, order, settled, touched, bound, box,
    )  # fmt: skip
    for i in range(blocked.shape[0]):
        dist[blocked[i]] = INF
    for i in range(targets.shape[0]):
        mark[targets[i]] = 0
    for i in range(excluded.shape[0]):
        mark[excluded[i]] = 0
    return n_settled, hit, n_touched


@njit(cache=True, nogil=True, inline="always")
def _to_box(q, cols, box, straight, diagonal):
    """The cheapest conceivable path from vertex ``q`` into the rows ``box[0]..box[1]`` and
    columns ``box[2]..box[3]``: the octile distance at the cheapest straight and diagonal
    edge costs (every path there makes at least that many steps of each kind)."""
    r, c = q // cols, q % cols
    dr = max(box[0] - r, r - box[1], 0)
    dc = max(box[2] - c, c - box[3], 0)
    lo, hi = min(dr, dc), max(dr, dc)
    return straight * (hi - lo) + diagonal * lo


@njit(cache=True, nogil=True)
def _search(
    cols, edges, special, ticks, src, rank, me, mode, remaining, vgvd_targets, mark,
    dist, owner, first, pred, order, settled, touched, bound, box,
):  # fmt: skip
    """The search proper of :func:`dijkstra_grid` (targets, exclusions and blocks marked)."""
    straight = min(ticks[0], ticks[2])
    diagonal = min(ticks[1], ticks[3], 2 * straight)
    n_touched = 0
    # Bucket queue of width 2**shift <= the smallest edge cost. Relaxing an edge adds at
    # least that much, so no vertex can improve another vertex of its own bucket: a bucket
    # is final when it is reached, its vertices settle at their current distance, in any
    # order. Pending keys span less than (largest edge + width): B circular buckets suffice.
    delta = ticks[0]
    tmax = ticks[0]
    for i in range(4):
        delta = min(delta, ticks[i])
        tmax = max(tmax, ticks[i])
    shift = 0
    while (np.int64(2) << shift) <= delta:
        shift += 1
    B = 1
    while B < (tmax >> shift) + 2:
        B *= 2
    mask = B - 1
    head = np.full(B, -1, np.int32)
    e_vert = np.empty(4096, np.int32)  # entries: a vertex and the next entry of its bucket
    e_next = np.empty(4096, np.int32)
    free = -1  # free list of entry slots, linked through e_next
    n_used = 0
    live = 0
    cnt_me = 0  # unsettled vertices tentatively labelled `me`
    if mode == MODE_SETTLE_TARGETS and remaining == 0:
        return 0, -1, 0
    offs = _offsets(cols)
    # Seed: a vertex holding several sources goes to the one of smallest rank.
    for s in range(src.shape[0]):
        v = src[s]
        if dist[v] == 0 and rank[owner[v]] <= rank[s]:
            continue
        if dist[v] == INF:
            touched[n_touched] = v
            n_touched += 1
        dist[v] = 0
        owner[v] = s
        first[v] = -1
        pred[v] = -1
    for s in range(src.shape[0]):
        v = src[s]
        if owner[v] == s:
            if n_used == e_vert.shape[0]:
                e_vert = _grow(e_vert, n_used)
                e_next = _grow(e_next, n_used)
            e = n_used
            n_used += 1
            e_vert[e] = v
            e_next[e] = head[0]
            head[0] = e
            live += 1
            if s == me:
                cnt_me += 1
    n_settled = 0
    hit = -1
    if mode == MODE_OWN_CELL and cnt_me == 0:
        return 0, -1, n_touched
    cur = 0  # current bucket number (absolute); its slot is cur & mask
    while live > 0:
        slot = cur & mask
        e = head[slot]
        if e < 0:
            if mode == MODE_FIRST_TARGET and hit >= 0:
                break  # the bucket that held the first target is done
            cur += 1
            continue
        head[slot] = e_next[e]
        q = e_vert[e] + np.int64(0)  # widen for index arithmetic
        e_next[e] = free
        free = e
        live -= 1
        if settled[q]:
            continue  # a duplicate entry: q was relabelled since
        settled[q] = True
        key = dist[q]
        order[n_settled] = q
        n_settled += 1
        k_own = owner[q]
        if k_own == me:
            cnt_me -= 1
        is_target = (mark[q] & 2) != 0 or (vgvd_targets and special[q] and not mark[q] & 4)
        if mode == MODE_FIRST_TARGET and is_target:
            # Every target of this bucket is final; keep the one of smallest (key, vertex).
            if hit < 0 or key < dist[hit] or (key == dist[hit] and q < hit):
                hit = q
        if mode == MODE_SETTLE_TARGETS and is_target:
            remaining -= 1
            if remaining == 0:
                break
        if bound != INF and key + _to_box(q, cols, box, straight, diagonal) > bound:
            continue  # on no path of at most `bound` to a target
        r_own = rank[k_own]
        f_q = first[q]
        is_src = key == 0
        ed = edges[q]
        sq = special[q]
        for k in range(8):
            if not (ed >> k) & 1:
                continue
            w = q + offs[k]
            d2 = key + _edge_ticks(ticks, k, sq, special[w])
            dw = dist[w]
            if d2 > dw:
                continue  # also every settled and every blocked vertex
            f_new = w if is_src else f_q
            if d2 == dw:
                ro = rank[owner[w]]
                if r_own > ro or (
                    r_own == ro and (f_new > first[w] or (f_new == first[w] and q >= pred[w]))
                ):
                    continue
            if dw == INF:
                touched[n_touched] = w
                n_touched += 1
            elif owner[w] == me:
                cnt_me -= 1  # w leaves the robot's tentative cell
            if k_own == me:
                cnt_me += 1
            dist[w] = d2
            owner[w] = k_own
            first[w] = f_new
            pred[w] = q
            if free >= 0:
                e2 = free
                free = e_next[e2]
            else:
                if n_used == e_vert.shape[0]:
                    e_vert = _grow(e_vert, n_used)
                    e_next = _grow(e_next, n_used)
                e2 = n_used
                n_used += 1
            b2 = (d2 >> shift) & mask
            e_vert[e2] = w
            e_next[e2] = head[b2]
            head[b2] = e2
            live += 1
        if mode == MODE_OWN_CELL and cnt_me == 0:
            break
    return n_settled, hit, n_touched


@njit(cache=True, nogil=True)
def settled_labels(order, n, cols, settled, dist, owner, first):
    """The ``n`` vertices a search settled (``order[:n]``), in increasing order, with their
    ``dist``, ``owner`` and ``first`` labels. A settled region is compact, so reading the
    ``settled`` flags over its bounding box row by row is cheaper than a sort; a sprawling
    one (a box more than four times its size) is sorted."""
    verts = np.empty(n, np.int64)
    if n > 0:
        r0 = r1 = order[0] // cols
        c0 = c1 = order[0] % cols
        for i in range(1, n):
            r, c = order[i] // cols, order[i] % cols
            r0, r1, c0, c1 = min(r0, r), max(r1, r), min(c0, c), max(c1, c)
        if (r1 - r0 + 1) * (c1 - c0 + 1) <= 4 * n + 64:
            m = 0
            for r in range(r0, r1 + 1):
                for v in range(r * cols + c0, r * cols + c1 + 1):
                    if settled[v]:
                        verts[m] = v
                        m += 1
        else:
            verts[:] = np.sort(order[:n])
    d = np.empty(n, dist.dtype)
    o = np.empty(n, owner.dtype)
    f = np.empty(n, first.dtype)
    for i in range(n):
        v = verts[i]
        d[i], o[i], f[i] = dist[v], owner[v], first[v]
    return verts, d, o, f


@njit(cache=True, nogil=True)
def bordering_owners(order, n, cols, edges, owner, me, n_src):
    """Which sources label a vertex next to source ``me``'s settled vertices, after a search
    that settled ``order[:n]``: ``out[s]`` is True when some edge joins a vertex settled for
    ``me`` to one labelled ``s`` (settled or not). After ``MODE_OWN_CELL`` these are the
    sources that bound ``me``'s cell; the others could be left out and the cell would stay."""
    out = np.zeros(n_src, np.bool_)
    offs = _offsets(cols)
    for i in range(n):
        q = order[i]
        if owner[q] != me:
            continue
        ed = edges[q]
        for k in range(8):
            if (ed >> k) & 1:
                o = owner[q + offs[k]]
                if o >= 0 and o != me:
                    out[o] = True
    return out


@njit(cache=True, nogil=True)
def field_labels(index, dist, slots, rank, targets):
    """The multi-source labels of ``targets`` from single-source distance fields
    (:mod:`dsd.fields`): each one's smallest ``(dist, rank)`` over the sources, as the
    distance (``INT64_MAX`` where none reaches it) and the source (-1 there)."""
    n = targets.shape[0]
    out_d = np.full(n, INF, np.int64)
    out_o = np.full(n, -1, np.int32)
    for t in range(n):
        i = index[targets[t]]
        if i < 0:
            continue  # not a free cell: no search reaches it
        for k in range(slots.shape[0]):
            d = dist[slots[k], i]
            if d < out_d[t] or (d == out_d[t] and d < INF and rank[k] < rank[out_o[t]]):
                out_d[t] = d
                out_o[t] = k
    return out_d, out_o


@njit(cache=True, nogil=True)
def merge_sorted(a, b):
    """The union of two increasing arrays of distinct integers, increasing, and for each of
    its elements whether it is in ``a`` and whether in ``b`` (``np.union1d`` and two
    ``np.isin`` in one pass)."""
    na, nb = a.shape[0], b.shape[0]
    out = np.empty(na + nb, np.int64)
    in_a = np.empty(na + nb, np.bool_)
    in_b = np.empty(na + nb, np.bool_)
    i = j = k = 0
    while i < na or j < nb:
        if j >= nb or (i < na and a[i] < b[j]):
            out[k], in_a[k], in_b[k] = a[i], True, False
            i += 1
        elif i >= na or b[j] < a[i]:
            out[k], in_a[k], in_b[k] = b[j], False, True
            j += 1
        else:
            out[k], in_a[k], in_b[k] = a[i], True, True
            i += 1
            j += 1
        k += 1
    return out[:k], in_a[:k], in_b[:k]


@njit(cache=True, nogil=True, inline="always")
def _wins(index, dist, slots, rank, me, v):
    """Whether source ``me`` has the smallest ``(distance, rank)`` at ``v``, and if not, the
    source that has."""
    i = index[v]
    dm = dist[slots[me], i]
    r_me = rank[me]
    best = -1
    best_d = dm
    best_r = r_me
    for k in range(slots.shape[0]):
        if k == me:
            continue
        d = dist[slots[k], i]
        if d < best_d or (d == best_d and rank[k] < best_r):
            best, best_d, best_r = k, d, rank[k]
    return best < 0 and dm < INF, best


@njit(cache=True, nogil=True)
def flood_cell(cols, edges, index, dist, slots, rank, me, me_v, mark):
    """Source ``me``'s cell from single-source distance fields (:mod:`dsd.fields`): the
    vertices ``v`` at which ``(dist[slots[me], index[v]], rank[me])`` is smaller than every
    other source's, found by a flood from ``me_v`` over them (the cell is connected through
    its shortest paths). ``mark`` (uint8 over the grid) must arrive all zero and is left so.
    Returns the cell's vertices, increasing, and which sources own a vertex next to it."""
    border = np.zeros(slots.shape[0], np.bool_)
    offs = _offsets(cols)
    cell = np.empty(256, np.int64)  # the cell's vertices, found so far; a queue
    rim = np.empty(256, np.int64)  # the vertices next to it that it does not win
    n_cell = 0
    n_rim = 0
    win, by = _wins(index, dist, slots, rank, me, me_v)
    if not win:
        if by >= 0:
            border[by] = True
        return cell[:0], border
    mark[me_v] = 1
    cell[0] = me_v
    n_cell = 1
    head = 0
    r0 = r1 = me_v // cols
    c0 = c1 = me_v % cols
    while head < n_cell:
        u = cell[head]
        head += 1
        r, c = u // cols, u % cols
        r0, r1, c0, c1 = min(r0, r), max(r1, r), min(c0, c), max(c1, c)
        ed = edges[u]
        for k in range(8):
            if not (ed >> k) & 1:
                continue
            w = u + offs[k]
            if mark[w]:
                continue
            win, by = _wins(index, dist, slots, rank, me, w)
            mark[w] = 1 if win else 2
            if win:
                if n_cell == cell.shape[0]:
                    cell = _grow(cell, n_cell)
                cell[n_cell] = w
                n_cell += 1
            else:
                if by >= 0:
                    border[by] = True
                if n_rim == rim.shape[0]:
                    rim = _grow(rim, n_rim)
                rim[n_rim] = w
                n_rim += 1
    # the cell in increasing order: read off its bounding box (a compact region), or sorted
    if (r1 - r0 + 1) * (c1 - c0 + 1) <= 4 * n_cell + 64:
        m = 0
        for r in range(r0, r1 + 1):
            for v in range(r * cols + c0, r * cols + c1 + 1):
                if mark[v] == 1:
                    cell[m] = v
                    m += 1
        out = cell[:n_cell].copy()
    else:
        out = np.sort(cell[:n_cell])
    for j in range(n_cell):
        mark[out[j]] = 0
    for j in range(n_rim):
        mark[rim[j]] = 0
    return out, border


@njit(cache=True, nogil=True)
def step_change(dist, s, p, others, phi):
    """What one source's step from ``p`` to ``s`` does to H*, from single-source fields
    (rows of ``dist``, ticks over the free cells, ``INF`` where unreachable), every source
    in ``others`` staying: ``sum phi (a^2 - b^2)`` and ``sum phi (a^2 + b^2)`` over the
    cells where they differ, ``a = min(d_s, o)``, ``b = min(d_p, o)``, ``o`` the nearest
    other source (ticks squared, in float64). ``ok`` is False where a cell is reached from
    one of ``s`` and ``p`` only (the sums are then not finite)."""
    delta = 0.0
    scale = 0.0
    for v in range(dist.shape[1]):
        a = dist[s, v]
        b = dist[p, v]
        if a == b:
            continue
        m = min(a, b)
        o = INF
        for k in range(others.shape[0]):
            d = dist[others[k], v]
            if d < o:
                o = d
                if o <= m:
                    break
        if o <= m:
            continue  # the nearest other robot keeps it, before and after
        if a > o:
            a = o
        if b > o:
            b = o
        if a == INF or b == INF:
            return 0.0, 0.0, False
        fa = float(a)
        fb = float(b)
        delta += phi[v] * (fa * fa - fb * fb)
        scale += phi[v] * (fa * fa + fb * fb)
    return delta, scale, True


@njit(cache=True, nogil=True)
def near_in_strip(by_x, xs, px, py, on, x0, y0, radius, wide, only_on, skip):
    """:meth:`dsd.crowd.Crowd.near` over a large crowd: the indices ``j`` (increasing) of
    the points ``(px[j], py[j])`` closer than ``radius`` to ``(x0, y0)``, among those in
    the strip ``|xs - x0| <= wide`` (``xs`` increasing, the x of the robots ``by_x``), on
    the VGVD (``on``) if ``only_on``, but the indices ``skip``."""
    lo = np.searchsorted(xs, x0 - wide, side="left")
    hi = np.searchsorted(xs, x0 + wide, side="right")
    out = np.empty(max(hi - lo, 0), np.int64)
    n = 0
    for i in range(lo, hi):
        j = by_x[i]
        if only_on and not on[j]:
            continue
        if not np.hypot(px[j] - x0, py[j] - y0) < radius:
            continue
        dropped = False
        for k in range(skip.shape[0]):
            if skip[k] == j:
                dropped = True
                break
        if not dropped:
            out[n] = j
            n += 1
    return np.sort(out[:n])


@njit(cache=True, nogil=True, inline="always")
def _ahead(d1, j1, d2, j2, flat, ids):
    """Whether label ``(d1, j1)`` beats ``(d2, j2)``: the smaller distance, then the source
    of smaller ``(flat cell, id)`` (:func:`dsd.dijkstra.source_ranks`); ``j`` -1: none."""
    if d1 != d2:
        return d1 < d2
    if j2 < 0:
        return j1 >= 0
    if j1 < 0:
        return False
    return flat[j1] < flat[j2] or (flat[j1] == flat[j2] and ids[j1] < ids[j2])


@njit(cache=True, nogil=True, inline="always")
def _other(v, pos, od, oo, dist, owner):
    """:func:`cell_at_step`'s label of the nearest other source at vertex ``v``: from the
    search inside the robot's cell there (``pos[v]`` its index in ``od``, ``oo``), else the
    tessellation's (never the robot's own: its vertices are all in that cell); ``(INF, -1)``
    where no other source reaches ``v``."""
    p = pos[v]
    d, j = (od[p], oo[p]) if p >= 0 else (dist[v], owner[v])
    return (d, j) if j >= 0 else (INF, np.int64(-1))


@njit(cache=True, nogil=True)
def cell_at_step(
    cols, edges, special, ticks, vk, dist, owner, flat, ids, me, s, pos, sd, done,
):  # fmt: skip
    """A robot's cell were it standing at vertex ``s``, every other source staying, from the
    tessellation of all of them (``dist``, ``owner``: its labels over the grid, owners as
    indices into ``flat`` and ``ids``, the sources' vertices and ids; ``me`` the robot's
    index, ``vk`` its cell there, flat and increasing).

    Outside ``vk`` the tessellation's label is the nearest other source's, with its tie-break.
    Inside, the nearest other source's shortest path last enters ``vk`` from a vertex outside
    it (or starts inside, from a source sharing the robot's vertex), so a search seeded from
    ``vk``'s rim with those labels, kept inside ``vk``, gives it (``od``, ``oo``, aligned with
    ``vk``). The robot's cell at ``s`` is then what a search from
    ``s`` alone wins against those labels (a cell holds the shortest paths to its vertices).

    ``pos`` (int64[V], all -1), ``sd`` (int64[V], all ``INF``) and ``done`` (bool[V], all
    False) are scratch, left as they came. Returns the cell's vertices (increasing), their
    d*, ``od``, ``oo``, and which sources own a vertex next to the cell (bool per source)."""
    nk = vk.shape[0]
    offs = _offsets(cols)
    for i in range(nk):
        pos[vk[i]] = i
    od = np.full(nk, INF, np.int64)
    oo = np.full(nk, -1, np.int64)
    heap = [(np.int64(0), np.int64(0))]
    heap.pop()
    for i in range(nk):
        v = vk[i]
        ev = edges[v]
        sv = special[v]
        for k in range(8):
            if not (ev >> k) & 1:
                continue
            w = v + offs[k]
            if pos[w] >= 0 or owner[w] < 0 or owner[w] == me:
                continue
            d = dist[w] + _edge_ticks(ticks, k, sv, special[w])
            if _ahead(d, owner[w], od[i], oo[i], flat, ids):
                od[i] = d
                oo[i] = owner[w]
    # another robot on the robot's own vertex is a source inside the cell (no other can be:
    # any other source's vertex is its own, or that of a robot there ranked before it)
    q = pos[flat[me]]
    for j in range(flat.shape[0]):
        if flat[j] == flat[me] and j != me and q >= 0:
            if _ahead(np.int64(0), np.int64(j), od[q], oo[q], flat, ids):
                od[q] = 0
                oo[q] = j
    for i in range(nk):
        if oo[i] >= 0:
            heapq.heappush(heap, (od[i], np.int64(i)))
    seen = np.zeros(nk, np.bool_)
    while len(heap) > 0:
        d, q = heapq.heappop(heap)
        if seen[q] or d != od[q]:
            continue
        seen[q] = True
        j = oo[q]
        v = vk[q]
        ev = edges[v]
        sv = special[v]
        for k in range(8):
            if not (ev >> k) & 1:
                continue
            w = v + offs[k]
            iw = pos[w]
            if iw < 0 or seen[iw]:
                continue
            nd = d + _edge_ticks(ticks, k, sv, special[w])
            if _ahead(nd, j, od[iw], oo[iw], flat, ids):
                od[iw] = nd
                oo[iw] = j
                heapq.heappush(heap, (nd, iw))
    # the robot's wave from s, kept where it wins
    ms_flat = np.empty(flat.shape[0] + 1, np.int64)
    ms_ids = np.empty(flat.shape[0] + 1, np.int64)
    ms_flat[:-1] = flat
    ms_ids[:-1] = ids
    ms_flat[-1] = s
    ms_ids[-1] = ids[me]
    mine = flat.shape[0]  # the robot at s, as a source after every other
    cell = np.empty(16, np.int64)
    n = 0
    heap2 = [(np.int64(0), np.int64(0))]
    heap2.pop()
    touched = np.empty(16, np.int64)
    nt = 0
    o_d, o_j = _other(s, pos, od, oo, dist, owner)
    if _ahead(np.int64(0), mine, o_d, o_j, ms_flat, ms_ids):
        sd[s] = 0
        touched[nt] = s
        nt += 1
        heapq.heappush(heap2, (np.int64(0), np.int64(s)))
    while len(heap2) > 0:
        d, v = heapq.heappop(heap2)
        if done[v] or d != sd[v]:
            continue
        done[v] = True
        if n == cell.shape[0]:
            cell = _grow(cell, n)
        cell[n] = v
        n += 1
        ev = edges[v]
        sv = special[v]
        for k in range(8):
            if not (ev >> k) & 1:
                continue
            w = v + offs[k]
            if done[w]:
                continue
            nd = d + _edge_ticks(ticks, k, sv, special[w])
            if nd >= sd[w]:
                continue
            o_d, o_j = _other(w, pos, od, oo, dist, owner)
            if not _ahead(nd, mine, o_d, o_j, ms_flat, ms_ids):
                continue
            if sd[w] == INF:
                if nt == touched.shape[0]:
                    touched = _grow(touched, nt)
                touched[nt] = w
                nt += 1
            sd[w] = nd
            heapq.heappush(heap2, (nd, w))
    cell = np.sort(cell[:n])
    cd = np.empty(n, np.int64)
    border = np.zeros(flat.shape[0], np.bool_)
    for a in range(n):
        v = cell[a]
        cd[a] = sd[v]
        ev = edges[v]
        for k in range(8):
            if not (ev >> k) & 1:
                continue
            w = v + offs[k]
            if done[w]:
                continue
            o_j = _other(w, pos, od, oo, dist, owner)[1]
            if o_j >= 0:
                border[o_j] = True
    for a in range(nt):
        sd[touched[a]] = INF
        done[touched[a]] = False
    for i in range(nk):
        pos[vk[i]] = -1
    return cell, cd, od, oo, border


@njit(cache=True, nogil=True)
def claim_bound(verts, dist, h, rows, cols, size, w12, rel, eps):
    """:func:`dsd.neighbours._claim_bound` in one pass: the centres ``(x, y)`` (metres) of
    the flat vertices ``verts`` and ``bound = (dist - w12 h[v]) rel + eps``, each operation
    as numpy does it on the arrays (so bit for bit the same)."""
    n = verts.shape[0]
    x = np.empty(n)
    y = np.empty(n)
    bound = np.empty(n)
    for i in range(n):
        v = verts[i]
        x[i] = ((v % cols) + 0.5) * size
        y[i] = (rows - v // cols - 0.5) * size
        bound[i] = (dist[i] - w12 * h[v]) * rel + eps
    return x, y, bound


@njit(cache=True, nogil=True)
def claim_reach(x, y, bound, cx, cy, w2):
    """``max(hypot(x - cx, y - cy) + bound / w2)`` (:meth:`ClaimBound.reach`); 0 if empty."""
    top = 0.0
    for i in range(x.shape[0]):
        r = np.hypot(x[i] - cx, y[i] - cy) + bound[i] / w2
        if i == 0 or r > top:
            top = r
    return top


@njit(cache=True, nogil=True)
def may_claim(x, y, bound, px, py, w2, any_only):
    """For each point ``(px[i], py[i])``, whether ``w2 |p - q_j| <= bound[j]`` for some
    ``j`` (``q_j = (x[j], y[j])``), as :class:`dsd.neighbours.ClaimBound` asks it; with
    ``any_only``, stops at the first point for which it holds. A point farther from the
    box of the ``q_j`` than ``max(bound) / w2`` is not tested further (exact: the distance
    to the box bounds the distance to every ``q_j`` from below)."""
    n = px.shape[0]
    m = x.shape[0]
    out = np.zeros(n, np.bool_)
    if m == 0:
        return out
    x0 = x.min()
    x1 = x.max()
    y0 = y.min()
    y1 = y.max()
    top = bound.max()
    for i in range(n):
        gx = max(max(x0 - px[i], px[i] - x1), 0.0)
        gy = max(max(y0 - py[i], py[i] - y1), 0.0)
        if w2 * np.hypot(gx, gy) > top:
            continue
        for j in range(m):
            if w2 * np.hypot(x[j] - px[i], y[j] - py[i]) <= bound[j]:
                out[i] = True
                break
        if out[i] and any_only:
            break
    return out


@njit(cache=True, nogil=True)
def target_results(targets, done, dist, owner, bound):
    """The labels of ``targets`` after a search: each one's distance (``INF`` where it was
    not settled) and owner (-1 there), and whether every target was settled within
    ``bound`` (ticks)."""
    n = targets.shape[0]
    d = np.empty(n, np.int64)
    o = np.empty(n, np.int32)
    ok = True
    for i in range(n):
        v = targets[i]
        if done[v]:
            d[i] = dist[v]
            o[i] = owner[v]
            if dist[v] > bound:
                ok = False
        else:
            d[i] = INF
            o[i] = -1
            ok = False
    return d, o, ok


@njit(cache=True, nogil=True)
def reset(touched, n_touched, dist, owner, first, pred, settled):
    """Put back the reset state of the vertices a search wrote (see :func:`dijkstra_grid`)."""
    for i in range(n_touched):
        v = touched[i]
        dist[v] = INF
        owner[v] = -1
        first[v] = -1
        pred[v] = -1
        settled[v] = False


GRAD_LINE17 = 0  # Algorithm 2, line 17: I += phi d (P(s) - P(p))
GRAD_EQ12 = 1  # eq. 12: I += phi d W unit(P(s) - P(p)), W = W2 on a VGVD edge, else W1


@njit(cache=True, nogil=True)
def accumulate(
    cols, verts, owner, first, dist, phi, src, tick, cell_size, n_src, special, w1, w2, form
):
    """Per-source H* share and gradient I over settled vertices.

    ``verts`` are the settled vertices in increasing flat index, ``owner``, ``first`` and
    ``dist`` their labels (aligned with ``verts``). Sums run in flat-index order, so any two
    searches with equal labels give bit-equal results. ``form`` is the gradient's:
    ``GRAD_LINE17`` (Algorithm 2, line 17: the first edge's displacement) or ``GRAD_EQ12``
    (eq. 12: its direction with magnitude W2 when both ends are on the VGVD, ``special``,
    else W1). Returns ``(costs[n_src], grads[n_src, 2])`` with ``costs`` not yet multiplied
    by the cell area; both forms point down the gradient of H*.
    """
    costs = np.zeros(n_src)
    grads = np.zeros((n_src, 2))
    inv_diag = 1.0 / np.sqrt(2.0)
    for i in range(verts.shape[0]):
        v = verts[i]
        o = owner[i]
        if o < 0:
            continue
        d = dist[i] * tick
        wv = phi[v] * d
        costs[o] += wv * d
        f = first[i]
        if f >= 0:
            p = src[o]
            fr = f // cols
            pr = p // cols
            dx = (f - fr * cols) - (p - pr * cols)
            dy = -(fr - pr)
            if form == GRAD_LINE17:
                grads[o, 0] += wv * dx * cell_size
                grads[o, 1] += wv * dy * cell_size
            else:
                w = w2 if (special[p] and special[f]) else w1
                if dx != 0 and dy != 0:
                    w = w * inv_diag
                grads[o, 0] += wv * w * dx
                grads[o, 1] += wv * w * dy
    return costs, grads


def whole_grid_search(
    rows, cols, edges, special, ticks, src, rank, *,
    me=-1, mode=MODE_FULL, targets=None, blocked=None,
):  # fmt: skip
    """:func:`dijkstra_grid` on freshly allocated arrays over the whole grid (plain Python).

    Returns ``(dist, owner, first, pred, order, settled, n_settled, hit)``."""
    V = rows * cols
    none = np.zeros(0, np.int64)
    dist = np.full(V, INF, np.int64)
    owner = np.full(V, -1, np.int32)
    first = np.full(V, -1, np.int64)
    pred = np.full(V, -1, np.int64)
    order = np.empty(V, np.int64)
    settled = np.zeros(V, np.bool_)
    n_settled, hit, _ = dijkstra_grid(
        rows, cols, edges, special, ticks, src, rank, me, mode,
        none if targets is None else targets, none, False, none if blocked is None else blocked,
        INF, np.zeros(V, np.uint8), dist, owner, first, pred, order, settled,
        np.empty(V, np.int64),
    )  # fmt: skip
    return dist, owner, first, pred, order, settled, n_settled, hit
