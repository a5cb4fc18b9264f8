"""Parameter sweeps: the sweep file, its expansion into runs, and the tables and plots.

A sweep file names a base scenario, axes to sweep and repetitions per point::

    name: office_loss_delay
    base: ../paper_office.yaml      # relative to this file
    clock: realtime                 # lockstep | realtime
    engine: zenoh                   # zenoh | reference (no faults there)
    agents: tasks                   # tasks | processes
    repetitions: 3                  # seeds seed, seed + 1, ...
    seed: 0
    set:                            # fixed overrides, merged into the base
      runtime: {max_time: 400}
    axes:                           # dotted keys into the scenario; the grid is their product
      faults.loss: [0.0, 0.3]
      faults.delay: [{fixed: 0.0}, {fixed: 0.3, jitter: uniform, low: 0.0, high: 0.4}]
      robots.count: [4, 6]          # special: the first N robots of the base
    baseline: true                  # also run each point with no faults (same seed)
    survivor_reference: true        # after a crash: reference run of the survivors

Every run gets its own folder with the exact scenario it ran (``scenario.yaml``) and its
results; ``runs.csv`` has one row per run, ``summary.md`` a table per point, and the plots
show the H_final ratio and convergence time against each axis and H* over time per point.
This module is pure (no asyncio, no Zenoh): :mod:`agents.experiment` executes the runs.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._yaml import load_yaml
from .errors import ScenarioError, file_problem
from .scenario import parse_scenario
from .schema import Section

__all__ = [
    "RunSpec",
    "Sweep",
    "load_sweep",
    "parse_sweep",
    "plot_sweep",
    "write_runs_csv",
    "write_summary_md",
]

_TOP = (
    "name",
    "description",
    "base",
    "clock",
    "engine",
    "agents",
    "repetitions",
    "seed",
    "set",
    "axes",
    "baseline",
    "survivor_reference",
)
_PATH_KEYS = (("map", "image"), ("map", "ros"), ("density", "image"))


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a point of the grid and a seed."""

    run_id: str  # folder name under runs/ (or baselines/)
    point: str  # point id ("p03")
    values: dict[str, Any]  # axis -> value
    seed: int
    doc: dict[str, Any]  # the full scenario document (paths absolute)
    clock: str
    engine: str
    agents: str
    baseline_of: str | None = None  # set on a baseline run: the point it serves
    has_faults: bool = False  # any fault configured (else the run is its own baseline)


@dataclass
class Sweep:
    """A loaded sweep file."""

    name: str
    file: Path | None
    base: Path
    clock: str
    engine: str
    agents: str
    repetitions: int
    seed: int
    axes: dict[str, list[Any]]
    baseline: bool
    survivor_reference: bool
    base_doc: dict[str, Any]
    description: str = ""
    runs: list[RunSpec] = field(default_factory=list)
    baselines: dict[str, RunSpec] = field(default_factory=dict)  # key -> run

    @property
    def digest(self) -> str:
        """Identifies the sweep's content (a resumed sweep must be the same sweep)."""
        blob = json.dumps(
            {
                "base": self.base_doc,
                "axes": self.axes,
                "reps": self.repetitions,
                "seed": self.seed,
                "clock": self.clock,
                "engine": self.engine,
                "agents": self.agents,
                "baseline": self.baseline,
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def baseline_for(self, run: RunSpec) -> RunSpec | None:
        return self.baselines.get(_baseline_key(run.doc, run.seed))


def _err(file: Path | None, key: str, msg: str) -> ScenarioError:
    return ScenarioError(msg, file=file, key=key)


def _absolute_paths(doc: dict[str, Any], base_dir: Path) -> None:
    for sec, key in _PATH_KEYS:
        s = doc.get(sec)
        if isinstance(s, dict) and isinstance(s.get(key), str):
            s[key] = str((base_dir / s[key]).resolve())


def _set_dotted(doc: dict[str, Any], key: str, value: Any, file: Path | None, where: str) -> None:
    if key == "robots.count":
        robots = doc.get("robots")
        lists = [k for k in ("positions", "cells") if isinstance(robots, dict) and k in robots]
        if not lists:
            raise _err(file, where, "robots.count needs the base's robots.positions or cells")
        have = robots[lists[0]]  # type: ignore[index]
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= len(have):
            raise _err(
                file, where, f"robots.count must be an integer in [1, {len(have)}], got {value!r}"
            )
        robots[lists[0]] = have[:value]  # type: ignore[index]
        return
    parts = key.split(".")
    if not all(parts):
        raise _err(file, where, f"'{key}' is not a dotted key like faults.loss")
    cur = doc
    for p in parts[:-1]:
        nxt = cur.get(p)
        if nxt is None:
            nxt = cur[p] = {}
        if not isinstance(nxt, dict):
            raise _err(file, where, f"'{key}': '{p}' is not a section of the scenario")
        cur = nxt
    cur[parts[-1]] = copy.deepcopy(value)


def _merge(dst: dict[str, Any], src: dict[str, Any]) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _merge(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)


def _baseline_key(doc: dict[str, Any], seed: int) -> str:
    free = {k: v for k, v in doc.items() if k not in ("faults", "name")}
    blob = json.dumps(free, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12] + f"-s{seed}"


def _label(v: Any) -> str:
    if isinstance(v, dict | list):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return str(v)


def parse_sweep(doc: Any, file: Path | None = None) -> Sweep:
    """Validate a sweep document and expand it into runs (each scenario validated)."""
    if not isinstance(doc, dict):
        raise _err(file, "", "a sweep file must be a mapping")
    for k in doc:
        if k not in _TOP:
            from ._yaml import did_you_mean

            raise _err(file, str(k), f"unknown key{did_you_mean(str(k), _TOP)}")

    # the scenario loader's reader: one rule for numbers, booleans and choices in every file
    top = Section(doc, file, "")
    top.used.update(doc)  # unknown keys were refused above, against _TOP

    name = doc.get("name", file.stem if file else "sweep")
    if not isinstance(name, str) or not name.strip() or len(name) > 100:
        raise _err(file, "name", f"must be a non-empty string, got {name!r}")
    base_raw = doc.get("base")
    if not isinstance(base_raw, str) or not base_raw:
        raise _err(file, "base", "must name the base scenario file")
    here = file.parent if file is not None else Path.cwd()
    base = (here / base_raw).resolve()
    bad = file_problem(base)
    if bad:
        raise _err(file, "base", f"file {base} {bad}")
    base_doc = load_yaml(base, ScenarioError)
    if not isinstance(base_doc, dict):
        raise _err(base, "", "a scenario must be a mapping")
    _absolute_paths(base_doc, base.parent)
    clock = top.choice("clock", ("lockstep", "realtime"), "lockstep")
    engine = top.choice("engine", ("zenoh", "reference"), "zenoh")
    agents = top.choice("agents", ("tasks", "processes"), "tasks")
    if engine == "reference" and clock != "lockstep":
        raise _err(file, "clock", "the reference engine has synchronous rounds: use lockstep")
    reps = int(top.number("repetitions", 1, lo=1, hi=10_000, integer=True))
    seed0 = int(top.number("seed", 0, lo=0, hi=2**62, integer=True))
    sets = doc.get("set", {}) or {}
    if not isinstance(sets, dict):
        raise _err(file, "set", "must be a mapping of scenario sections to merge in")
    axes_raw = doc.get("axes", {}) or {}
    if not isinstance(axes_raw, dict):
        raise _err(file, "axes", "must be a mapping of dotted keys to lists of values")
    axes: dict[str, list[Any]] = {}
    for k, vals in axes_raw.items():
        if not isinstance(k, str):
            raise _err(file, "axes", f"axis names must be strings, got {k!r}")
        if not isinstance(vals, list) or not vals:
            raise _err(file, f"axes.{k}", "must be a non-empty list of values")
        axes[k] = vals
    n_points = math.prod(len(v) for v in axes.values())
    if n_points * reps > 100_000:
        raise _err(file, "axes", f"{n_points} points x {reps} repetitions is too many runs")
    sw = Sweep(
        name=name,
        file=file,
        base=base,
        clock=clock,
        engine=engine,
        agents=agents,
        repetitions=reps,
        seed=seed0,
        axes=axes,
        baseline=top.boolean("baseline", True),
        survivor_reference=top.boolean("survivor_reference", False),
        base_doc=base_doc,
        description=str(doc.get("description", "")),
    )
    keys = list(axes)
    width = max(2, len(str(n_points - 1)))
    for p_i, combo in enumerate(itertools.product(*(axes[k] for k in keys))):
        point = f"p{p_i:0{width}d}"
        pdoc = copy.deepcopy(base_doc)
        _merge(pdoc, sets)
        values = dict(zip(keys, combo, strict=True))
        for k, v in values.items():
            _set_dotted(pdoc, k, v, file, f"axes.{k}[{axes[k].index(v)}]")
        pdoc["name"] = f"{name}-{point}"
        try:
            faulty = parse_scenario(copy.deepcopy(pdoc), file).faults.any
        except ScenarioError as err:
            raise _err(
                file,
                f"axes ({point}: {', '.join(f'{k}={_label(v)}' for k, v in values.items())})",
                f"gives an invalid scenario: {err}",
            ) from err
        if engine == "reference" and pdoc.get("faults"):
            raise _err(file, "engine", "the reference engine has no channel: faults need zenoh")
        for r in range(reps):
            seed = seed0 + r
            run = RunSpec(
                run_id=f"{point}-s{seed}",
                point=point,
                values=values,
                seed=seed,
                doc=pdoc,
                clock=clock,
                engine=engine,
                agents=agents,
                has_faults=faulty,
            )
            sw.runs.append(run)
            if sw.baseline and run.has_faults:
                bk = _baseline_key(pdoc, seed)
                if bk not in sw.baselines:
                    bdoc = {k: v for k, v in copy.deepcopy(pdoc).items() if k != "faults"}
                    bdoc["name"] = f"{name}-baseline"
                    sw.baselines[bk] = RunSpec(
                        run_id=f"b-{bk}",
                        point="baseline",
                        values={},
                        seed=seed,
                        doc=bdoc,
                        clock=clock,
                        engine=engine,
                        agents=agents,
                        baseline_of=point,
                    )
    return sw


def load_sweep(path: str | Path) -> Sweep:
    """Load, validate and expand a sweep file; errors name the file and key."""
    p = Path(path)
    return parse_sweep(load_yaml(p, ScenarioError), p)


# -- results -------------------------------------------------------------------------------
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
    run: RunSpec, summary: dict[str, Any] | None, free: dict[str, Any] | None
) -> dict[str, Any]:
    """One ``runs.csv`` row from a run's ``summary.json`` (None: not run / failed)."""
    row: dict[str, Any] = {"run_id": run.run_id, "point": run.point, "seed": run.seed}
    row.update({f"axis:{k}": _label(v) for k, v in run.values.items()})
    row.update(clock=run.clock, engine=run.engine)
    if summary is None:
        row["status"] = "missing"
        return row
    m = summary.get("messages", {})
    if run.clock == "realtime":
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
    unit = "s" if sweep.clock == "realtime" else "iterations"
    lines = [
        f"# Sweep `{sweep.name}`",
        "",
        *([sweep.description.strip(), ""] if sweep.description.strip() else []),
        f"Base scenario `{sweep.base.name}`, {sweep.clock} clock, {sweep.engine} engine, "
        f"agents as {sweep.agents}; {sweep.repetitions} seed(s) per point from {sweep.seed}. "
        "Cells: median [min, max] over the seeds. H ratio: H_final over the fault-free "
        "H_final of the same scenario and seed (lower is better coverage).",
        "",
    ]
    head = [
        "point",
        *list(sweep.axes),
        "runs",
        "converged",
        f"time to converge ({unit})",
        "H_final",
        "H ratio",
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
        vals = [_label(v) for v in next(x for x in sweep.runs if x.point == point).values.values()]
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


def plot_sweep(
    out: Path, sweep: Sweep, rows: Sequence[dict[str, Any]], histories: dict[str, Any]
) -> list[Path]:
    """H ratio and convergence time against each axis; H* over time per point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    done = [r for r in rows if r.get("status") == "finished"]
    unit = "s" if sweep.clock == "realtime" else "iterations"
    for axis, values in sweep.axes.items():
        labels = [_label(v) for v in values]
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
        for ax, col, title in (
            (axs[0], "H_ratio", "H_final / fault-free H_final"),
            (axs[1], "time_to_converge", f"time to converge ({unit})"),
        ):
            med, lo, hi = [], [], []
            for lab in labels:
                v = [
                    float(r[col])
                    for r in done
                    if r.get(f"axis:{axis}") == lab and r.get(col) not in (None, "")
                ]
                med.append(float(np.median(v)) if v else np.nan)
                lo.append(min(v) if v else np.nan)
                hi.append(max(v) if v else np.nan)
            x = np.arange(len(labels))
            m = np.array(med)
            ax.errorbar(
                x,
                m,
                yerr=[m - np.array(lo), np.array(hi) - m],
                fmt="o-",
                capsize=4,
            )
            ax.set_xticks(x, [lab if len(lab) < 18 else lab[:15] + "..." for lab in labels])
            ax.set_xlabel(axis)
            ax.set_title(title)
            ax.grid(alpha=0.3)
            if col == "H_ratio":
                ax.axhline(1.0, color="grey", lw=0.8)
        fig.suptitle(f"{sweep.name}: median and range over seeds")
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
            title = (
                point + ": " + ", ".join(f"{k.split('.')[-1]}={_label(v)}" for k, v in vals.items())
            )
            ax.set_title("\n".join(textwrap.wrap(title, 60)[:3]), fontsize=7)
            ax.set_xlabel(unit)
            ax.set_ylabel("H*")
            ax.grid(alpha=0.3)
        for ax in axs.ravel()[len(points) :]:
            ax.axis("off")
        fig.tight_layout()
        p = out / "sweep_H_over_time.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
