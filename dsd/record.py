"""Recording a run and writing its results folder.

A :class:`RunRecorder` takes one sample per iteration (robot positions in metres and H*), keeps
the safety metrics up to date, and streams ``trajectories.csv`` to disk as it goes (flushed each
iteration), so an interrupted run loses nothing already computed. :meth:`RunRecorder.finish`
writes ``summary.json``; it is also what a Ctrl-C handler calls, with ``finished=False``.

The same recorder serves the reference simulator and the distributed runtime's world process.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .clearance import exact_clearance
from .convergence import convergence
from .environment import Environment
from .outcome import Outcome

__all__ = [
    "RunRecorder",
    "Summary",
    "pair_min_distances",
    "segment_min_distance",
    "write_final_poses",
    "write_summary",
]


def segment_min_distance(
    a0: NDArray[np.float64],
    a1: NDArray[np.float64],
    b0: NDArray[np.float64],
    b1: NDArray[np.float64],
) -> float:
    """Smallest distance between two points moving linearly from a0->a1 and b0->b1 over the
    same time interval."""
    d0 = b0 - a0
    dv = (b1 - b0) - (a1 - a0)
    vv = float(np.dot(dv, dv))
    t = 0.0 if vv == 0.0 else min(max(-float(np.dot(d0, dv)) / vv, 0.0), 1.0)
    p = d0 + t * dv
    return float(math.hypot(p[0], p[1]))


@functools.lru_cache(maxsize=8)
def _pairs(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``np.triu_indices(n, 1)``, read-only: a run asks for the same ``n`` at every sample."""
    a, b = np.triu_indices(n, 1)
    a.flags.writeable = b.flags.writeable = False
    return a, b


def pair_min_distances(p0: NDArray[np.float64], p1: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`segment_min_distance` for every pair ``a < b`` of points moving p0 -> p1.

    Returns the condensed vector (pairs in ``np.triu_indices(n, 1)`` order).
    """
    if p0.shape[0] <= _FEW:
        return _pair_min_few(p0.tolist(), p1.tolist())
    return _pair_min_numpy(p0, p1)


def _pair_min_numpy(p0: NDArray[np.float64], p1: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`pair_min_distances`, vectorised."""
    a, b = _pairs(p0.shape[0])
    d0 = p0[b] - p0[a]
    dv = (p1[b] - p0[b]) - (p1[a] - p0[a])
    vv = np.einsum("ij,ij->i", dv, dv)
    num = -np.einsum("ij,ij->i", d0, dv)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(vv > 0.0, np.clip(num / np.where(vv > 0.0, vv, 1.0), 0.0, 1.0), 0.0)
    q = d0 + t[:, None] * dv
    return np.hypot(q[:, 0], q[:, 1])


#: up to this many points, :func:`pair_min_distances` loops in Python: in a run, between
#: other work, its dozen numpy calls on a few points cost more than the arithmetic
_FEW = 24


def _pair_min_few(p0: list[list[float]], p1: list[list[float]]) -> NDArray[np.float64]:
    """:func:`pair_min_distances` of a few points, bit for bit: the same operations in the
    same order on Python floats (numpy's two-term dot product rounds each product, then adds
    them, as below), and numpy's ``hypot`` for the last step (``math.hypot`` rounds
    differently)."""
    n = len(p0)
    qx: list[float] = []
    qy: list[float] = []
    for a in range(n):
        ax, ay = p0[a]
        ux = p1[a][0] - ax
        uy = p1[a][1] - ay
        for b in range(a + 1, n):
            bx, by = p0[b]
            d0x = bx - ax
            d0y = by - ay
            dvx = (p1[b][0] - bx) - ux
            dvy = (p1[b][1] - by) - uy
            vv = dvx * dvx + dvy * dvy
            t = min(max(-(d0x * dvx + d0y * dvy) / vv, 0.0), 1.0) if vv > 0.0 else 0.0
            qx.append(d0x + t * dvx)
            qy.append(d0y + t * dvy)
    return np.hypot(np.array(qx, np.float64), np.array(qy, np.float64))


def write_final_poses(path: Path, summary: Summary) -> None:
    """``final_poses.yaml``: every robot's final pose, in the scenario's frame, in a form a
    Nav2 user can paste (``frame_id``, then ``x``, ``y``, ``yaw`` per robot)."""
    frame = summary.extra.get("frame", "image")
    lines = [
        f"# {summary.scenario}: final poses ({summary.outcome or summary.stop_reason}), "
        + (
            "in the ROS map frame"
            if frame == "map"
            else "in metres from the map image's lower-left corner (frame: image)"
        ),
        f"frame_id: {'map' if frame == 'map' else 'image'}",
        "poses:",
    ]
    for r in summary.extra["final"]:
        if r.get("alive", True):
            x, y = r["xy"]
            lines.append(f"  - {{robot: {r['robot']}, x: {x:.4f}, y: {y:.4f}, yaw: 0.0}}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_summary(folder: Path, data: dict[str, Any]) -> None:
    """``folder/summary.json``, atomically (a reader never sees half a file)."""
    tmp = folder / "summary.json.tmp"
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, folder / "summary.json")


@dataclass
class Summary:
    """The fields of ``summary.json`` (see the README for their meaning)."""

    scenario: str
    engine: str
    robots: int
    iterations: int = 0
    converged: bool = False
    iterations_to_converge: int | None = None
    H: list[float] = field(default_factory=list)
    H_final: float | None = None
    collisions: int = 0
    interferences: int = 0
    min_pair_distance_m: float = math.inf
    min_clearance_m: float = math.inf
    on_vgvd_fraction: float = 0.0
    on_vgvd_final: float = 0.0
    path_length_m: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    finished: bool = False
    stop_reason: str = ""
    outcome: str = ""
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d.update(self.extra)
        for k, v in list(d.items()):
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        return d


class RunRecorder:
    """Accumulates per-iteration samples and writes results to ``out`` (if given).

    Parameters
    ----------
    env
        The environment (for clearance and VGVD membership).
    scenario_name, engine
        Written to the summary.
    radius
        Robot radius in metres (a collision is two centres closer than ``2 * radius``).
    ids
        Robot ids, in the order positions are given.
    out
        Results folder, created if needed; ``None`` keeps everything in memory.
    """

    def __init__(
        self,
        env: Environment,
        *,
        scenario_name: str,
        engine: str,
        radius: float,
        ids: Sequence[int],
        out: Path | None = None,
        seed: int = 0,
    ) -> None:
        self.env = env
        self.radius = float(radius)
        self.ids = list(ids)
        self.n = len(self.ids)
        self.summary = Summary(
            scenario=scenario_name,
            engine=engine,
            robots=self.n,
            seed=seed,
            path_length_m=[0.0] * self.n,
        )
        self.positions: list[NDArray[np.float64]] = []
        self.times: list[float] = []
        # the unit of ``times`` and how long a grid step takes in it (dsd.convergence): one
        # iteration, unless a timed clock says otherwise
        self.time_unit = "iterations"
        self.step_time = 1.0
        self.alive: list[NDArray[np.bool_]] = []  # per sample: which robots were in the run
        self.modes: list[list[str | None] | None] = []  # per sample: decision modes, if known
        self._on_vgvd = 0
        self._samples = 0
        self._exact = exact_clearance(env)
        # called after every sample with (iteration, time, H*): a progress line, say
        self.progress: Callable[[int, float, float], None] | None = None
        self._t0 = time.perf_counter()
        self.out = out
        self._csv = None
        self._writer: Any = None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self._csv = open(out / "trajectories.csv", "w", newline="", encoding="utf-8")
            self._writer = csv.writer(self._csv)
            self._writer.writerow(
                ["iteration", "t", "robot", "x", "y", "row", "col", "on_vgvd", "H"]
            )

    def world(self, env: Environment) -> None:
        """From the next sample on, measure in ``env`` (the map in force, where the world
        changes: :mod:`dsd.timeline`): clearance, collisions with the map and the VGVD."""
        if env.occupancy is not self.env.occupancy:
            self._exact = exact_clearance(env)
        self.env = env

    # -- samples ----------------------------------------------------------------------
    def _measure_clearance(
        self, pts: NDArray[np.float64], cells: list[tuple[int, int]], idx: list[int]
    ) -> None:
        """Lower ``min_clearance_m`` to the exact clearance (:mod:`dsd.clearance`) of each
        robot that might be nearer an obstacle than any before: a robot whose cell's field
        value, less its distance from the cell's centre and a pixel, is not below the least
        so far cannot be (the field is at most 0.92 px above the exact clearance of the
        centre), so the exact measure is taken only near walls."""
        assert self._exact is not None
        s = self.summary
        env = self.env
        here = np.array([cells[i] for i in idx], dtype=np.int64).reshape(-1, 2)
        mine = pts[idx]
        off = np.hypot(*(mine - env.centres(here)).T)
        low = env.clearance[here[:, 0], here[:, 1]] - off - self._exact.resolution
        near = low < s.min_clearance_m
        if near.any():
            s.min_clearance_m = min(s.min_clearance_m, float(self._exact(mine[near]).min()))

    def sample(
        self,
        iteration: int,
        points: ArrayLike,
        H: float,
        *,
        t: float | None = None,
        alive: Sequence[bool] | None = None,
        modes: Sequence[str | None] | None = None,
    ) -> None:
        """Record robot positions (``(n, 2)`` metres) and H* after ``iteration``, and each
        robot's last decision mode if known (for the recordings, not the CSV)."""
        pts = np.asarray(points, dtype=np.float64).reshape(self.n, 2)
        flags = [True] * self.n if alive is None else [bool(a) for a in alive]
        live = np.array(flags, bool).reshape(self.n)
        s = self.summary
        prev = self.positions[-1] if self.positions else None
        cells = self.env.cells_of(pts)
        clearance, vgvd = self.env.clearance, self.env.vgvd
        steps = None if prev is None else (pts - prev).tolist()
        idx = [i for i in range(self.n) if flags[i]]
        on_now: list[bool] = []
        if self._exact is None:
            for i in idx:
                s.min_clearance_m = min(s.min_clearance_m, float(clearance[cells[i]]))
        else:
            self._measure_clearance(pts, cells, idx)
        for i in idx:
            c = cells[i]
            on = bool(vgvd[c])
            on_now.append(on)
            self._on_vgvd += on
            self._samples += 1
            if steps is not None:
                s.path_length_m[i] += math.hypot(*steps[i])
        if len(idx) >= 2:
            if len(idx) <= _FEW:  # the Python loop on lists, without the copies and calls
                now = pts.tolist()
                was = now if prev is None else prev.tolist()
                d = _pair_min_few([was[i] for i in idx], [now[i] for i in idx]).tolist()
            else:
                d = _pair_min_numpy(pts[idx] if prev is None else prev[idx], pts[idx]).tolist()
            s.min_pair_distance_m = min(s.min_pair_distance_m, min(d))
            lim = 2.0 * self.radius - 1e-9
            s.collisions += sum(1 for x in d if x < lim)
        s.H.append(float(H))
        s.iterations = iteration
        # the share of live robots on the VGVD (as numpy's mean of the flags: an exact
        # count over an exact count, rounded once)
        s.on_vgvd_final = sum(on_now) / len(on_now) if on_now else 0.0
        self.positions.append(pts.copy())
        self.alive.append(live.copy())
        self.modes.append(None if modes is None else list(modes))
        tt = float(iteration) if t is None else float(t)
        self.times.append(tt)
        if self.progress is not None:
            self.progress(iteration, tt, float(H))
        if self._writer is not None:
            out = self.env.to_frame(pts)  # the scenario's frame (the ROS map frame, or image)
            for i in range(self.n):
                self._writer.writerow(
                    [
                        iteration,
                        f"{tt:.6f}",
                        self.ids[i],
                        f"{out[i, 0]:.6f}",
                        f"{out[i, 1]:.6f}",
                        cells[i][0],
                        cells[i][1],
                        int(self.env.vgvd[cells[i]]),
                        f"{H:.9g}",
                    ]
                )
            assert self._csv is not None
            self._csv.flush()

    # -- end ----------------------------------------------------------------------------
    def checkpoint(self, extra: dict[str, Any] | None = None) -> None:
        """Write ``summary.json`` as it stands, marked ``finished: false`` and
        ``stop_reason: "running"``: if the process dies now (SIGKILL, power), what is on
        disk is readable and says the run did not finish."""
        if self.out is None:
            return
        s = self.summary
        data = s.to_json()
        data.update(
            finished=False,
            stop_reason="running",
            H_final=s.H[-1] if s.H else None,
            wall_s=time.perf_counter() - self._t0,
        )
        if extra:
            data.update(extra)
        self._write_summary(data)

    def _write_summary(self, data: dict[str, Any]) -> None:
        assert self.out is not None
        write_summary(self.out, data)

    def finish(
        self,
        *,
        converged: bool,
        iterations_to_converge: int | None,
        finished: bool,
        stop_reason: str,
        outcome: Outcome | None = None,
        extra: dict[str, Any] | None = None,
    ) -> Summary:
        """Complete the summary and write ``summary.json`` (atomically).

        With an ``outcome`` (:mod:`dsd.outcome`) the summary says it (``outcome``, and
        ``final``: one record per robot) and ``converged`` is ``outcome == "converged"``;
        without one (an interrupted run) the outcome is ``interrupted``.
        """
        s = self.summary
        s.converged = bool(converged)
        if outcome is not None:
            s.outcome = outcome.name
            s.converged = outcome.name == "converged"
            ox, oy = self.env.origin_xy
            final = [r.as_dict() for r in outcome.robots]
            for rec in final:  # poses in the scenario's frame, as in trajectories.csv
                rec["xy"] = [round(rec["xy"][0] + ox, 6), round(rec["xy"][1] + oy, 6)]
            s.extra["final"] = final
        elif not finished:
            s.outcome = "interrupted"
        s.iterations_to_converge = iterations_to_converge
        s.finished = bool(finished)
        s.stop_reason = stop_reason
        s.H_final = s.H[-1] if s.H else None
        s.on_vgvd_fraction = self._on_vgvd / self._samples if self._samples else 0.0
        s.wall_s = time.perf_counter() - self._t0
        if extra:
            s.extra.update(extra)
        if self._csv is not None:
            self._csv.flush()
            self._csv.close()
            self._csv = None
        if self.positions:
            timed = self.time_unit != "iterations"
            s.extra["convergence"] = convergence(
                self.env,
                s.H,
                self.times,
                [self.env.cell_of(p) for p in self.positions[0]],
                [self.env.cell_of(p) for p in self.positions[-1]],
                to_rest=(s.extra.get("converged_at_s") if timed else iterations_to_converge)
                if s.converged
                else None,
                step_time=self.step_time,
                unit=self.time_unit,
            )
        s.extra.setdefault("frame", "image" if self.env.frame_origin is None else "map")
        if self.env.frame_origin is not None:
            s.extra.setdefault("frame_origin", list(self.env.frame_origin))
        if self.out is not None:
            self._write_summary(s.to_json())
            if "final" in s.extra:
                write_final_poses(self.out / "final_poses.yaml", s)
        return s
