"""The results of a sweep: one row per run (``runs.csv``), a table per point
(``summary.md``) and the plots (H_final ratio and convergence time against each axis, H*
over time per point). Pure, like :mod:`dsd.sweep`: :mod:`agents.experiment` calls it.
"""

from __future__ import annotations

import csv
import math
import textwrap
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .clocks import clock_spec
from .sweep import Sweep, SweepRun, label

__all__ = [
    "ROW_FIELDS",
    "plot_sweep",
    "readable",
    "result_row",
    "write_runs_csv",
    "write_summary_md",
]


ROW_FIELDS = (
    "run_id",
    "point",
    "seed",
    "status",
    "clock",
    "engine",
    "robots",
    "outcome",
    "converged",
    "held_back",
    "time_to_converge",
    "H_final",
    "H_free",
    "H_ratio",
    "H_survivor_reference",
    "H_survivor_ratio",
    "collisions",
    "interferences",
    "min_clearance_m",
    "min_pair_distance_m",
    "sent",
    "delivered",
    "dropped",
    "wall_s",
)


def _dropped(m: dict[str, Any]) -> int:
    return int(
        sum(m.get(k, 0) for k in ("lost", "partitioned", "out_of_range", "no_line_of_sight"))
    )


def result_row(
    run: SweepRun, summary: dict[str, Any] | None, free: dict[str, Any] | None
) -> dict[str, Any]:
    """One ``runs.csv`` row from a run's ``summary.json`` (None: not run / failed)."""
    row: dict[str, Any] = {"run_id": run.run_id, "point": run.point, "seed": run.seed}
    row.update({f"axis:{k}": label(v) for k, v in run.values.items()})
    row.update(clock=run.clock, engine=run.engine)
    if summary is None:
        row["status"] = "missing"
        return row
    m = summary.get("messages", {})
    if not clock_spec(run.clock).stepped:
        ttc = summary.get("converged_at_s")
    else:
        ttc = summary.get("iterations_to_converge")
    H = summary.get("H_final")
    Hf = free.get("H_final") if free else None
    Hs = summary.get("survivor_reference", {}).get("H_final")
    row.update(
        status="finished" if summary.get("finished") else "unfinished",
        robots=summary.get("robots"),
        outcome=summary.get("outcome") or summary.get("stop_reason"),
        converged=bool(summary.get("converged")),
        held_back=sum(
            1
            for r in summary.get("final", [])
            if r.get("alive") and r.get("blocked_by") is not None
        ),
        time_to_converge=ttc,
        H_final=H,
        H_free=Hf,
        H_ratio=(H / Hf) if (H is not None and Hf) else None,
        H_survivor_reference=Hs,
        H_survivor_ratio=(H / Hs) if (H is not None and Hs) else None,
        collisions=summary.get("collisions"),
        interferences=summary.get("interferences"),
        min_clearance_m=summary.get("min_clearance_m"),
        min_pair_distance_m=summary.get("min_pair_distance_m"),
        sent=m.get("sent"),
        delivered=m.get("delivered"),
        dropped=_dropped(m) if m else None,
        wall_s=summary.get("wall_s"),
    )
    return row


def write_runs_csv(path: Path, rows: Sequence[dict[str, Any]], axes: Iterable[str]) -> None:
    cols = ["run_id", "point", "seed"] + [f"axis:{a}" for a in axes] + list(ROW_FIELDS[3:])
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    tmp.replace(path)


def _stats(vals: list[float]) -> str:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    if not v:
        return "—"
    med = float(np.median(v))
    if len(v) == 1:
        return f"{med:.4g}"
    return f"{med:.4g} [{min(v):.4g}, {max(v):.4g}]"


def write_summary_md(path: Path, sweep: Sweep, rows: Sequence[dict[str, Any]]) -> None:
    """Medians and spreads ([min, max]) per point."""
    unit = clock_spec(sweep.clock).unit
    lines = [
        f"# Sweep `{sweep.name}`",
        "",
        *([sweep.description.strip(), ""] if sweep.description.strip() else []),
        f"Base scenario `{sweep.base.name}`, {sweep.clock} clock, {sweep.engine} engine, "
        f"agents as {sweep.agents}; {sweep.repetitions} seed(s) per point from {sweep.seed}. "
        "Cells: median [min, max] over the seeds. H* ratio: the final deployment cost over "
        "the fault-free one of the same scenario and seed (lower is better; above 1, the "
        "faults cost coverage).",
        "",
    ]
    head = [
        "point",
        *list(sweep.axes),
        "runs",
        "converged",
        f"time to converge ({unit})",
        "H_final",
        "H* ratio (lower is better)",
        "H / survivors' reference",
        "collisions",
        "interferences",
        "min pair distance (m)",
    ]
    lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    by_point: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    for point, rs in by_point.items():
        done = [r for r in rs if r.get("status") == "finished"]
        point_values = next(x for x in sweep.runs if x.point == point).values.values()
        vals = [readable(v) for v in point_values]
        conv = sum(1 for r in done if r.get("converged"))
        cells = [
            point,
            *vals,
            f"{len(done)}/{len(rs)}",
            f"{conv}/{len(done)}",
            _stats([r.get("time_to_converge") for r in done]),  # type: ignore[misc]
            _stats([r.get("H_final") for r in done]),  # type: ignore[misc]
            _stats([r.get("H_ratio") for r in done]),  # type: ignore[misc]
            _stats([r.get("H_survivor_ratio") for r in done]),  # type: ignore[misc]
            str(max((r.get("collisions") or 0 for r in done), default=0)),
            str(max((r.get("interferences") or 0 for r in done), default=0)),
            _stats([r.get("min_pair_distance_m") for r in done]),  # type: ignore[misc]
        ]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    total_c = sum(int(r.get("collisions") or 0) for r in rows)
    total_i = sum(int(r.get("interferences") or 0) for r in rows)
    lines += ["", f"All runs: {total_c} collisions, {total_i} interferences.", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def readable(v: Any) -> str:
    """An axis value for people: ``fixed 0.3, jitter uniform, low 0, high 0.4`` rather than
    its JSON, ``[0, 1]`` for a list."""
    if isinstance(v, dict):
        return ", ".join(f"{k} {readable(x)}" for k, x in v.items()) or "{}"
    if isinstance(v, list):
        return "[" + ", ".join(readable(x) for x in v) + "]"
    return str(v)


def axis_series(
    axes: dict[str, list[Any]], axis: str
) -> tuple[str | None, list[tuple[str | None, str]], str]:
    """How a sweep's plot against ``axis`` treats the other axes: with one other axis of
    at most six values, a series per value of it (``split``); with more, every run of a
    value of ``axis`` pooled, which the title says. Returns ``(split, [(value label or
    None, legend)], what the medians are over)``."""
    others = [a for a in axes if a != axis]
    if len(others) == 1 and len(axes[others[0]]) <= 6:
        split = others[0]
        return split, [(label(v), f"{split}: {readable(v)}") for v in axes[split]], "seeds"
    over = "seeds" + (", pooled over " + ", ".join(others) if others else "")
    return None, [(None, "median over seeds")], over


def plot_sweep(
    out: Path, sweep: Sweep, rows: Sequence[dict[str, Any]], histories: dict[str, Any]
) -> list[Path]:
    """H ratio and convergence time against each axis; H* over time per point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    done = [r for r in rows if r.get("status") == "finished"]
    from matplotlib.lines import Line2D

    unit = clock_spec(sweep.clock).unit
    for axis, values in sweep.axes.items():
        labels = [label(v) for v in values]
        split, series, over = axis_series(sweep.axes, axis)
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
        for ax, col, title in (
            (axs[0], "H_ratio", "final H* / fault-free final H* (lower is better)"),
            (axs[1], "time_to_converge", f"time to come to rest ({unit})"),
        ):
            handles = []
            for s, (other, name) in enumerate(series):
                med, lo, hi = [], [], []
                for lab in labels:
                    v = [
                        float(r[col])
                        for r in done
                        if r.get(f"axis:{axis}") == lab
                        and (other is None or r.get(f"axis:{split}") == other)
                        and r.get(col) not in (None, "")
                    ]
                    med.append(float(np.median(v)) if v else np.nan)
                    lo.append(min(v) if v else np.nan)
                    hi.append(max(v) if v else np.nan)
                shift = 0.08 * (s - (len(series) - 1) / 2)  # the series side by side
                x = np.arange(len(labels)) + shift
                m = np.array(med)
                ax.errorbar(
                    x,
                    m,
                    yerr=[m - np.array(lo), np.array(hi) - m],
                    fmt="o-",
                    capsize=4,
                    color=f"C{s % 10}",
                )
                handles.append(Line2D([], [], marker="o", color=f"C{s % 10}", label=name))
            ticks = ["\n".join(textwrap.wrap(readable(v), 16)[:4]) for v in values]
            ax.set_xticks(np.arange(len(labels)), ticks, fontsize=8)
            ax.set_xlabel(axis)
            ax.set_title(title, fontsize=10)
            ax.grid(alpha=0.3)
            handles.append(Line2D([], [], color="black", lw=1, label="bar: min to max"))
            if col == "H_ratio":
                ax.axhline(1.0, color="grey", lw=0.8)
                handles.append(Line2D([], [], color="grey", lw=0.8, label="as without faults"))
            ax.legend(handles=handles, fontsize=7, loc="best")
        fig.suptitle(f"{sweep.name}: median and range over {over}")
        fig.tight_layout()
        p = out / f"sweep_{axis.replace('.', '_')}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    points = sorted({r["point"] for r in done})
    if points:
        cols = min(3, len(points))
        nrows = math.ceil(len(points) / cols)
        fig, axs = plt.subplots(nrows, cols, figsize=(4.5 * cols, 3.2 * nrows), squeeze=False)
        for ax, point in zip(axs.ravel(), points, strict=False):
            for r in done:
                if r["point"] != point or r["run_id"] not in histories:
                    continue
                t, H = histories[r["run_id"]]
                ax.plot(t, H, lw=1, label=f"seed {r['seed']}")
            vals = next(x for x in sweep.runs if x.point == point).values
            title = point + ": " + ", ".join(f"{k}: {readable(v)}" for k, v in vals.items())
            ax.set_title("\n".join(textwrap.wrap(title, 60)[:3]), fontsize=7)
            ax.set_xlabel(unit)
            ax.set_ylabel("deployment cost (H*)")
            ax.grid(alpha=0.3)
            if ax.lines:
                ax.legend(fontsize=6, loc="upper right")
        for ax in axs.ravel()[len(points) :]:
            ax.axis("off")
        fig.tight_layout()
        p = out / "sweep_H_over_time.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
