"""``dsd compare``: the three methods (:mod:`dsd.methods`) on one scenario, side by side.

Each method runs through the same engine into ``OUT/<method>/`` (the usual results folder
and figures); ``compare.md`` and ``compare.csv`` put them in one table:

- iterations (or seconds) to converge;
- H_final under the method's own metric and under the plain geodesic metric (shortest paths
  in metres through free cells), so coverage quality is comparable;
- clearance to obstacles (distance from a robot's centre to the nearest obstacle, metres):
  the minimum and the mean over every recorded position of every robot, and the same at the
  final positions; the minima exact (to the nearest obstacle pixel's square, as the
  summary's, :mod:`dsd.clearance`), the means the environment's field of the robots' cells
  (from the cell's centre to the nearest obstacle pixel's centre, less half a pixel);
- total path length, the share of it travelled on the GVD (both ends of a step on a VGVD
  cell), collisions.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .clearance import exact_clearance
from .environment import Environment
from .methods import METHODS, plain_geodesic_cost
from .record import Summary
from .scenario import Scenario

__all__ = ["COLUMNS", "compare_methods", "method_metrics", "write_compare"]

#: ``run(scenario, out) -> (summary, positions per sample (n, 2) metres, true environment)``
Runner = Callable[[Scenario, Path], tuple[Summary, Sequence[NDArray[np.float64]], Environment]]

COLUMNS = (
    "method",
    "converged",
    "time_to_converge",
    "H_final_own",
    "H_final_geodesic",
    "H_geodesic_vs_gvd",
    "min_clearance_m",
    "mean_clearance_m",
    "min_clearance_final_m",
    "mean_clearance_final_m",
    "path_length_m",
    "path_on_gvd_share",
    "collisions",
)


def method_metrics(
    env: Environment, summary: Summary, positions: Sequence[NDArray[np.float64]]
) -> dict[str, Any]:
    """The comparison's figures for one finished run (positions in metres, per sample)."""
    pos = np.asarray(positions, dtype=np.float64)  # (samples, n, 2)
    T, n, _ = pos.shape
    R, C = env.shape
    s = env.cell_size
    cols = np.clip((pos[..., 0] / s).astype(np.int64), 0, C - 1)
    rows = np.clip((R - pos[..., 1] / s).astype(np.int64), 0, R - 1)
    clear = env.clearance[rows, cols]
    exact = exact_clearance(env)
    on = env.vgvd[rows, cols]
    steps = np.hypot(*(pos[1:] - pos[:-1]).transpose(2, 0, 1)) if T > 1 else np.zeros((0, n))
    on_step = on[1:] & on[:-1] if T > 1 else np.zeros((0, n), bool)
    length = float(steps.sum())
    final_cells = [(int(r), int(c)) for r, c in zip(rows[-1], cols[-1], strict=True)]
    conv = summary.extra.get("converged_at_s", summary.iterations_to_converge)
    return {
        "converged": summary.converged,
        "time_to_converge": conv if summary.converged else None,
        "H_final_own": summary.H_final,
        "H_final_geodesic": plain_geodesic_cost(env, final_cells),
        "min_clearance_m": summary.min_clearance_m if exact else float(clear.min()),
        "mean_clearance_m": float(clear.mean()),
        "min_clearance_final_m": float(exact(pos[-1]).min()) if exact else float(clear[-1].min()),
        "mean_clearance_final_m": float(clear[-1].mean()),
        "path_length_m": length,
        "path_on_gvd_share": float(steps[on_step].sum() / length) if length > 0 else 1.0,
        "collisions": summary.collisions,
    }


def compare_methods(
    scenario: Scenario, out: Path, run: Runner, methods: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Run every method of ``methods`` (default: every registered one, :data:`METHODS`)
    with ``run`` and return one row per method."""
    rows = []
    runs = []
    for m in list(METHODS) if methods is None else methods:
        sc = dataclasses.replace(scenario, method=m, name=f"{scenario.name}-{m}")
        summary, positions, env = run(sc, out / m)
        rows.append({"method": m, **method_metrics(env, summary, positions)})
        runs.append((m, summary, positions, env))
    gvd = next((r for r in rows if r["method"] == "gvd"), None)
    for r in rows:
        r["H_geodesic_vs_gvd"] = (
            r["H_final_geodesic"] / gvd["H_final_geodesic"]
            if gvd is not None and gvd["H_final_geodesic"]
            else None
        )
    plot_compare(out / "compare.png", scenario, rows, runs)
    return rows


def plot_compare(
    path: Path,
    scenario: Scenario,
    rows: Sequence[dict[str, Any]],
    runs: Sequence[tuple[str, Summary, Sequence[NDArray[np.float64]], Environment]],
) -> None:
    """One figure: each method's trajectories side by side, then its clearance and its final
    H* on the common geodesic scale (lower is better)."""
    from .plotting import _background, _legend, _mpl, _robots, _view

    plt = _mpl()
    k = len(runs)
    env0 = runs[0][3]
    (x0, x1), (y0, y1) = _view(env0)
    map_h = max(2.5, min(7.0, 4.2 * (y1 - y0) / max(x1 - x0, 1e-9)))
    fig = plt.figure(figsize=(4.2 * k, map_h + 4.2))
    grid = fig.add_gridspec(2, 1, height_ratios=[map_h + 0.6, 3.0])
    top = grid[0].subgridspec(1, k)
    bottom = grid[1].subgridspec(1, 2)
    for j, (m, summary, positions, env) in enumerate(runs):
        ax = fig.add_subplot(top[0, j])
        _background(ax, env, vgvd=METHODS[m].roadmap)
        pos = np.asarray(positions, dtype=np.float64)
        for i in range(pos.shape[1]):
            ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.1, zorder=4)
        _robots(ax, pos[-1], scenario.robots.radius, labels=False)
        ax.set_title(f"{m}: min clearance {summary.min_clearance_m:.3g} m", fontsize=9)
        if j == k // 2:
            _legend(ax, env)
    names = [r["method"] for r in rows]
    for col, (key, what) in enumerate(
        (
            ("min_clearance_m", "min clearance to obstacles (m), higher is safer"),
            ("H_final_geodesic", "final deployment cost (H*), geodesic metres, lower is better"),
        )
    ):
        ax = fig.add_subplot(bottom[0, col])
        vals = [float(r[key]) for r in rows]
        bars = ax.bar(names, vals, color=["tab:red" if n == "gvd" else "tab:gray" for n in names])
        ax.bar_label(bars, fmt="%.3g", fontsize=8)
        ax.set_title(what, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{scenario.name}: the deployment methods compared")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)


def write_compare(out: Path, scenario: Scenario, rows: Sequence[dict[str, Any]], unit: str) -> str:
    """Write ``compare.csv`` and ``compare.md``; returns the Markdown table."""
    with open(out / "compare.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in COLUMNS})
    head = [
        "method",
        "converged",
        f"to converge ({unit})",
        "H_final (own metric)",
        "H_final (geodesic)",
        "geodesic H vs gvd",
        "min clearance (m)",
        "mean clearance (m)",
        "min clearance, final (m)",
        "mean clearance, final (m)",
        "path length (m)",
        "path on GVD",
        "collisions",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k in COLUMNS) + " |")
    table = "\n".join(lines)
    best = max(rows, key=lambda r: r["min_clearance_m"])
    text = (
        f"# `{scenario.name}`: the three methods\n\n{table}\n\n"
        f"Largest min clearance: **{best['method']}**. Clearance is from a robot's centre to "
        f"the nearest obstacle (radius {scenario.robots.radius:g} m). H (geodesic) is every "
        "method's final positions scored with plain shortest paths in metres (lower is "
        "better coverage).\n"
    )
    (out / "compare.md").write_text(text, encoding="utf-8")
    return table
