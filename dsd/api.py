"""The Python API for notebooks and scripts: one call runs a scenario and returns its result.

    import dsd
    res = dsd.run("scenarios/paper_office.yaml", **{"faults.loss": 0.2}, engine="zenoh")
    res.summary.outcome, res.H[-1]
    res.positions.shape          # (samples, robots, 2), metres
    res.dataframe()              # a pandas DataFrame, when pandas is installed
    res.plot()                   # map, trajectories and H*, a matplotlib figure

Overrides are the command line's ``--set`` (:mod:`dsd.overrides`): a dotted key and its
value, passed as keyword arguments (``**{"faults.loss": 0.2}``, or ``runtime__clock="realtime"``
with ``__`` for the dots).

Engines are a registry, :data:`ENGINES`: ``reference`` is the library's; the distributed
runtime (:mod:`agents`, which this package does not import) registers ``zenoh`` when it is
imported, which :func:`run` does on demand.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .clocks import clock_spec
from .environment import Environment
from .errors import DsdError
from .record import Summary
from .scenario import Scenario, load_scenario, parse_scenario

__all__ = ["ENGINES", "Result", "run"]


@dataclasses.dataclass
class Result:
    """What a run gives back: its summary, its samples and its environment."""

    scenario: Scenario
    summary: Summary
    env: Environment
    positions: NDArray[np.float64]  # (samples, robots, 2) metres, image frame
    times: NDArray[np.float64]  # per sample: the iteration (lockstep) or seconds (realtime)
    alive: NDArray[np.bool_]  # (samples, robots): whose disc was in the arena

    @property
    def H(self) -> NDArray[np.float64]:
        """H* per sample."""
        return np.asarray(self.summary.H, dtype=np.float64)

    def dataframe(self) -> Any:
        """One row per sample and robot (``t``, ``robot``, ``x``, ``y``, ``alive``, ``H``), as a
        pandas DataFrame; pandas is not a dependency of dsd, so it must be installed."""
        try:
            import pandas as pd
        except ImportError as err:
            raise DsdError("Result.dataframe() needs pandas: pip install pandas") from err
        k, n = self.positions.shape[:2]
        return pd.DataFrame(
            {
                "sample": np.repeat(np.arange(k), n),
                "t": np.repeat(self.times, n),
                "robot": np.tile(np.arange(n), k),
                "x": self.positions[:, :, 0].ravel(),
                "y": self.positions[:, :, 1].ravel(),
                "alive": self.alive.ravel(),
                "H": np.repeat(self.H, n),
            }
        )

    def plot(self) -> Any:
        """A matplotlib figure: the map with the trajectories, and H* over the run."""
        import matplotlib.pyplot as plt

        from .plotting import _background, _robots

        fig, (ax, ah) = plt.subplots(1, 2, figsize=(12, 5), width_ratios=[3, 2])
        _background(ax, self.env)
        for i in range(self.positions.shape[1]):
            ax.plot(self.positions[:, i, 0], self.positions[:, i, 1], lw=1.2, zorder=4)
        _robots(ax, self.positions[-1], self.scenario.robots.radius)
        ax.set_title(f"{self.scenario.name}: trajectories")
        ah.plot(self.times, self.H)
        # the reference engine's and lockstep's samples are iterations, the other clocks'
        # seconds
        timed = not clock_spec(self.summary.extra.get("clock", "lockstep")).stepped
        ah.set_xlabel("time (s)" if timed else "iteration")
        ah.set_ylabel("deployment cost H* (lower is better)")
        ah.grid(alpha=0.3)
        fig.tight_layout()
        return fig


Engine = Callable[[Scenario, Path | None, dict[str, Any]], Result]

#: every engine by name: ``engine(scenario, out, options) -> Result``
ENGINES: dict[str, Engine] = {}


def _reference(sc: Scenario, out: Path | None, options: dict[str, Any]) -> Result:
    from .reference import run_scenario_reference

    if options:
        raise DsdError(f"the reference engine takes no {', '.join(sorted(options))}")
    summary, ref, env = run_scenario_reference(sc, out)
    positions = np.stack([env.centres(c) for c in ref.cells])
    return Result(
        sc,
        summary,
        env,
        positions,
        np.arange(len(positions), dtype=np.float64),
        np.ones(positions.shape[:2], dtype=bool),
    )


ENGINES["reference"] = _reference


def run(
    scenario: str | Path | Scenario | dict[str, Any],
    *,
    engine: str = "reference",
    out: str | Path | None = None,
    **overrides: Any,
) -> Result:
    """Run ``scenario`` (a file, a loaded :class:`Scenario` or a scenario document) and
    return its :class:`Result`.

    ``engine``: ``reference`` (default), or ``zenoh`` (the distributed runtime; then
    ``clock=`` lockstep or realtime, and ``agents=`` tasks or processes). ``out``: also
    write the results folder there. Any other keyword is a scenario override, a dotted key
    (``**{"faults.loss": 0.2}``) or with ``__`` for the dots (``faults__loss=0.2``)."""
    options: dict[str, Any] = {
        k: overrides.pop(k) for k in ("clock", "agents", "seed") if k in overrides
    }
    sets = [f"{k.replace('__', '.')}={_yaml(v)}" for k, v in overrides.items()]
    if isinstance(scenario, Scenario):
        if sets:
            raise DsdError("overrides need a scenario file or document, not a loaded Scenario")
        sc = scenario
    elif isinstance(scenario, dict):
        import copy

        from .overrides import apply_overrides

        d = copy.deepcopy(scenario)  # the caller's document is not changed
        apply_overrides(d, sets)
        sc = parse_scenario(d, None)
    else:
        sc = load_scenario(scenario, sets)
    if engine not in ENGINES and engine == "zenoh":
        importlib.import_module("agents.api")  # the runtime registers itself
    if engine not in ENGINES:
        raise DsdError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    return ENGINES[engine](sc, None if out is None else Path(out), options)


def _yaml(v: Any) -> str:
    import json

    return json.dumps(v)  # JSON is YAML: the value reaches the loader as it was given
