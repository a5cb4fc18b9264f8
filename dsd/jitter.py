"""Delay jitter models: the random part of a link's delay (``faults.delay.jitter``).

One registry, :data:`JITTERS`. A :class:`Jitter` says everything a model is: its parameters
(each a number key of ``faults.delay`` with its default and range), how it draws ``n``
delays from the copies' counter-based draws (:class:`dsd.draws.LinkDraws`: a Generator's
``uniform``, ``exponential``, ``lognormal``, ``normal`` and ``integers``), its mean (for
the neighbour timeout's default), and any check across its parameters. The scenario
loader reads the parameters of the model named, the world's channel draws from it, and
``dsd schema`` can describe it. To add one, register a :class:`Jitter`
(:func:`register_jitter`) in a module that the world's process imports.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["JITTERS", "Jitter", "register_jitter"]

Params = Mapping[str, float]


@dataclass(frozen=True)
class Jitter:
    """A jitter model: ``params`` maps each parameter to its ``Section.number`` options
    (``default`` among them; none: required)."""

    name: str
    params: dict[str, dict[str, Any]]
    draw: Callable[[Any, Params, int], NDArray[np.float64]]  # (draws, params, n): dsd.draws
    mean: Callable[[Params], float]
    # a check across the parameters: (key at fault, what is wrong), or None
    check: Callable[[Params], tuple[str, str] | None] = field(default=lambda p: None)
    # the smallest value a draw can take (draws are never negative); the virtual clock
    # lets robots decide together within it (agents.world.clocks)
    low: Callable[[Params], float] = field(default=lambda p: 0.0)


#: every jitter model, by name
JITTERS: dict[str, Jitter] = {}


def register_jitter(j: Jitter) -> Jitter:
    if j.name in JITTERS:
        raise ValueError(f"jitter {j.name!r} is already registered")
    JITTERS[j.name] = j
    return j


register_jitter(Jitter("none", {}, lambda rng, p, n: np.zeros(n), lambda p: 0.0))
register_jitter(
    Jitter(
        "uniform",
        {
            "low": {"default": 0.0, "lo": 0.0, "hi": 1e6},
            "high": {"default": 0.0, "lo": 0.0, "hi": 1e6},
        },
        lambda rng, p, n: rng.uniform(p["low"], p["high"], n),
        lambda p: (p["low"] + p["high"]) / 2.0,
        lambda p: (
            ("high", f"must be at least low ({p['low']}), got {p['high']}")
            if p["high"] < p["low"]
            else None
        ),
        lambda p: p["low"],
    )
)
register_jitter(
    Jitter(
        "exponential",
        {"mean": {"lo": 0.0, "lo_open": True, "hi": 1e6}},
        lambda rng, p, n: rng.exponential(p["mean"], n),
        lambda p: p["mean"],
    )
)
register_jitter(
    Jitter(
        "lognormal",
        {
            "mu": {"default": 0.0, "lo": -1e3, "hi": 1e3},
            "sigma": {"lo": 0.0, "lo_open": True, "hi": 10.0},
        },
        lambda rng, p, n: rng.lognormal(p["mu"], p["sigma"], n),
        lambda p: math.exp(p["mu"] + p["sigma"] ** 2 / 2.0),
    )
)
