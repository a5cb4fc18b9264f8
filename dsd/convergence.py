"""How fast a run converged, in measures that compare across runs, engines and papers.

The paper reads "converged after 65 iterations" off a plot of H*; ``dsd`` ends a run at its
last move. Neither says how much of the run was needed: an H* that sits near its end value
for a hundred iterations while two robots cross the map looks slow by the last-move count
and fast by the plot. :func:`convergence` gives them side by side, in the run's unit
(iterations, or seconds under the realtime and virtual clocks):

``to_rest``
    the last move (``iterations_to_converge``, ``converged_at_s``); None if never at rest;
``to_1pct``, ``to_0.1pct``
    the first sample from which H* stays within 1 % (0.1 %) of its final value;
``lower_bound_steps``
    the longest shortest path, in grid steps (8-connected, any edge one step), from a
    robot's start cell to its final cell: no robot moves more than a cell per iteration,
    so no run that ends there can be at rest sooner;
``lower_bound``
    the same in the run's unit (a step takes one iteration, or a cell's length at the
    speed limit);
``ratio``
    ``to_rest / lower_bound``: 1 is as fast as the geometry allows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _kernels as K
from .environment import Environment

__all__ = ["convergence", "steps_between"]

_UNIT_STEPS = np.ones(4, dtype=np.int64)  # every edge one step, diagonals too


def steps_between(env: Environment, a: tuple[int, int], b: tuple[int, int]) -> int | None:
    """Grid steps on the shortest path from cell ``a`` to cell ``b`` (None: unreachable)."""
    if a == b:
        return 0
    R, C = env.shape
    src = np.array([a[0] * C + a[1]], dtype=np.int64)
    target = np.array([b[0] * C + b[1]], dtype=np.int64)
    dist, *_rest, hit = K.whole_grid_search(
        R,
        C,
        env.edges.ravel(),
        env.vgvd.ravel(),
        _UNIT_STEPS,
        src,
        np.zeros(1, dtype=np.int64),
        mode=K.MODE_FIRST_TARGET,
        targets=target,
    )
    return int(dist[target[0]]) if hit >= 0 else None


def _settled_from(H: Sequence[float], t: Sequence[float], tol: float) -> float | None:
    """The first time from which every later H is within ``tol`` (relative) of the last."""
    if not H:
        return None
    h = np.asarray(H, dtype=np.float64)
    end = h[-1]
    off = np.abs(h - end) > tol * abs(end)
    if not off.any():
        return float(t[0])
    last_off = int(np.flatnonzero(off)[-1])
    return float(t[last_off + 1]) if last_off + 1 < len(t) else None


def convergence(
    env: Environment,
    H: Sequence[float],
    times: Sequence[float] | None,
    starts: Sequence[tuple[int, int]],
    finals: Sequence[tuple[int, int]],
    *,
    to_rest: float | None,
    step_time: float = 1.0,
    unit: str = "iterations",
) -> dict[str, Any]:
    """The measures of the module docstring. ``times``: the time of each ``H`` (None: its
    index, iterations); ``step_time``: how long one grid step takes in ``unit``."""
    t = list(range(len(H))) if times is None or len(times) != len(H) else list(times)
    steps = [steps_between(env, a, b) for a, b in zip(starts, finals, strict=True)]
    known = [s for s in steps if s is not None]
    bound_steps = max(known) if known else 0
    bound = bound_steps * step_time
    ratio = None
    if to_rest is not None and bound > 0:
        ratio = float(to_rest) / bound
    out = {
        "unit": unit,
        "to_rest": None if to_rest is None else float(to_rest),
        "to_1pct": _settled_from(H, t, 0.01),
        "to_0.1pct": _settled_from(H, t, 0.001),
        "lower_bound_steps": int(bound_steps),
        "lower_bound": float(bound),
        "ratio": ratio,
    }
    return {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()
    }
