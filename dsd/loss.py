"""Loss models: which copies of a pose a link loses (``faults.loss``).

One registry, :data:`LOSS_MODELS`. A :class:`LossModel` says everything a model is: its
parameters (number keys of ``faults.loss`` with default and range), how it draws the losses
of one pose's copies (with per-link state it may keep, such as Gilbert-Elliott's channel
state), its long-run loss rate, whether it loses anything at all, and whether a link under it
is perfect (then the channel draws nothing). The loader, the channel and ``dsd schema`` read
it. To add one, :func:`register_loss_model` in a module the world's process imports.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["LOSS_MODELS", "LossModel", "register_loss_model"]

Params = Mapping[str, float]
#: ``draw(rng, params, state, src, receivers) -> lost`` (one bool per receiver). ``rng`` gives
#: the copies' counter-based draws (:class:`dsd.draws.LinkDraws`: ``random(size)`` and the
#: like, one value per receiver per call); ``state`` is a flag per directed link, the model's
#: to use (``state[src, receivers]`` to read and set; Gilbert-Elliott: the link is "bad")
Draw = Callable[[Any, Params, Any, int, NDArray[np.int64]], Any]


@dataclass(frozen=True)
class LossModel:
    name: str
    params: dict[str, dict[str, Any]]  # Section.number options, ``default`` among them
    draw: Draw
    mean: Callable[[Params], float]  # the long-run share of copies lost
    lossy: Callable[[Params], bool]  # whether it can lose a copy at all
    perfect: Callable[[Params], bool] = lambda p: False  # no draw needed at all
    # whether a copy's fate depends on its own draws alone (no state kept between copies):
    # then it can be drawn for any copy, at any time, in any order (scoped delivery does)
    memoryless: bool = False


#: every loss model, by name
LOSS_MODELS: dict[str, LossModel] = {}


def register_loss_model(m: LossModel) -> LossModel:
    if m.name in LOSS_MODELS:
        raise ValueError(f"loss model {m.name!r} is already registered")
    LOSS_MODELS[m.name] = m
    return m


def _bernoulli(rng: np.random.Generator, p: Params, state: Any, src: int, rec: Any) -> Any:
    return rng.random(len(rec)) < p["p"]


def _gilbert_elliott(rng: np.random.Generator, p: Params, state: Any, src: int, rec: Any) -> Any:
    u = rng.random(len(rec))
    bad = state[src, rec]
    flip = rng.random(len(rec))
    bad = np.where(bad, flip >= p["p_bad_good"], flip < p["p_good_bad"])
    state[src, rec] = bad
    return u < np.where(bad, p["loss_bad"], p["loss_good"])


def _ge_mean(p: Params) -> float:
    s = p["p_good_bad"] + p["p_bad_good"]
    bad = p["p_good_bad"] / s if s > 0 else 0.0
    return (1 - bad) * p["loss_good"] + bad * p["loss_bad"]


_P01 = {"lo": 0.0, "hi": 1.0}
register_loss_model(
    LossModel(
        "bernoulli",  # each copy lost independently with probability p
        {"p": dict(_P01)},
        _bernoulli,
        lambda p: p["p"],
        lambda p: p["p"] > 0,
        lambda p: p["p"] == 0,
        memoryless=True,
    )
)
register_loss_model(
    LossModel(
        # each directed link a two-state Markov chain stepped once per copy (good -> bad with
        # p_good_bad, bad -> good with p_bad_good), losing a copy with loss_good or loss_bad:
        # losses come in bursts of mean length 1 / p_bad_good
        "gilbert_elliott",
        {
            "p_good_bad": dict(_P01),
            "p_bad_good": {"lo": 0.0, "lo_open": True, "hi": 1.0},
            "loss_good": {**_P01, "default": 0.0},
            "loss_bad": {**_P01, "default": 1.0},
        },
        _gilbert_elliott,
        _ge_mean,
        lambda p: p["loss_good"] > 0 or (p["p_good_bad"] > 0 and p["loss_bad"] > 0),
    )
)
