"""Parameter sweeps: the sweep file and its expansion into runs (the tables and plots of
the results are in :mod:`dsd.sweep_results`).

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
import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._yaml import load_yaml
from .clocks import CLOCK_SPECS
from .errors import ScenarioError, file_problem
from .overrides import apply_overrides, set_dotted
from .scenario import parse_scenario
from .schema import Section

__all__ = ["Sweep", "SweepRun", "label", "load_sweep", "parse_sweep"]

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
class SweepRun:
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
    runs: list[SweepRun] = field(default_factory=list)
    baselines: dict[str, SweepRun] = field(default_factory=dict)  # key -> run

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

    def baseline_for(self, run: SweepRun) -> SweepRun | None:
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
    bad = set_dotted(doc, key, value)
    if bad:
        raise _err(file, where, bad)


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


def label(v: Any) -> str:
    """How an axis value is written in tables and titles."""
    if isinstance(v, dict | list):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return str(v)


def parse_sweep(doc: Any, file: Path | None = None, overrides: Sequence[str] = ()) -> Sweep:
    """Validate a sweep document and expand it into runs (each scenario validated);
    ``overrides`` (``--set KEY=VALUE``) change every run's scenario after the sweep's own
    ``set:`` and before its axes."""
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
    clock = top.choice("clock", tuple(CLOCK_SPECS), "lockstep")
    engine = top.choice("engine", ("zenoh", "reference"), "zenoh")
    agents = top.choice("agents", ("tasks", "processes"), "tasks")
    if engine == "reference" and not CLOCK_SPECS[clock].stepped:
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
        apply_overrides(pdoc, overrides)
        values = dict(zip(keys, combo, strict=True))
        for k, v in values.items():
            _set_dotted(pdoc, k, v, file, f"axes.{k}[{axes[k].index(v)}]")
        pdoc["name"] = f"{name}-{point}"
        try:
            faulty = parse_scenario(copy.deepcopy(pdoc), file).faults.any
        except ScenarioError as err:
            raise _err(
                file,
                f"axes ({point}: {', '.join(f'{k}={label(v)}' for k, v in values.items())})",
                f"gives an invalid scenario: {err}",
            ) from err
        if engine == "reference" and pdoc.get("faults"):
            raise _err(file, "engine", "the reference engine has no channel: faults need zenoh")
        for r in range(reps):
            seed = seed0 + r
            run = SweepRun(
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
                    sw.baselines[bk] = SweepRun(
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


def load_sweep(path: str | Path, overrides: Sequence[str] = ()) -> Sweep:
    """Load, validate and expand a sweep file; errors name the file and key."""
    p = Path(path)
    return parse_sweep(load_yaml(p, ScenarioError), p, overrides)
