"""Figures of a finished (or interrupted) run, written beside ``summary.json``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .clocks import clock_spec
from .environment import Environment
from .methods import METHODS, decision_environment, method_owner
from .plotting import plot_cost, plot_tessellation, plot_trajectories
from .record import Summary

__all__ = ["RUN_FIGURES", "write_figures"]

#: Figure files every run writes.
RUN_FIGURES = ("cost.png", "tessellation_initial.png", "tessellation_final.png", "trajectories.png")


def write_figures(
    env: Environment,
    out: Path,
    summary: Summary,
    positions: Sequence[np.ndarray],
    radius: float,
    method: str = "gvd",
    formats: Sequence[str] = (),
    *,
    final: Environment | None = None,
) -> list[Path]:
    """Write :data:`RUN_FIGURES` from the recorded positions (metres); returns their paths.
    ``final``: the environment in force at the end, where the world changed
    (:mod:`dsd.timeline`; ``env`` is the start's).

    The tessellations are the ``method``'s own cells (:mod:`dsd.methods`). ``formats``:
    also each figure as PDF and/or SVG beside its PNG (``--figures png,pdf``)."""
    pos = np.asarray(positions, dtype=np.float64)
    title = summary.scenario
    clock = summary.extra.get("clock", "lockstep")  # the reference engine's: iterations
    timed = not clock_spec(clock).stepped and len(summary.extra.get("H_t", ())) == len(summary.H)
    conv: float | None = summary.iterations_to_converge if summary.converged else None
    if timed and summary.converged:
        conv = summary.extra.get("converged_at_s")
    plot_cost(
        summary.H,
        out / "cost.png",
        title=f"{title}: deployment cost (H*), lower is better",
        converged_at=conv,
        t=summary.extra["H_t"] if timed else None,
        also=formats,
    )
    for name, k in (("tessellation_initial.png", 0), ("tessellation_final.png", -1)):
        at = env if k == 0 or final is None else final
        cells = [at.cell_of(p) for p in pos[k]]
        owner, H = method_owner(decision_environment(at, method), cells, method)
        it = 0 if k == 0 else len(pos) - 1
        what = METHODS[method].cells_label or f"{method} cells"
        plot_tessellation(
            at,
            out / name,
            owner=owner,
            cells=cells,
            radius=radius,
            title=f"{title}: {what} at iteration {it}, deployment cost (H*) {H:.4g}",
            also=formats,
        )
    plot_trajectories(
        env,
        out / "trajectories.png",
        positions=pos,
        radius=radius,
        title=f"{title}: trajectories",
        also=formats,
    )
    return [out / f for f in RUN_FIGURES] + [
        (out / f).with_suffix(f".{ext}") for ext in formats for f in RUN_FIGURES
    ]
