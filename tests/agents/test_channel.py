from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.channel import Channel
from dsd.errors import ScenarioError
from dsd.scenario import DelaySpec, FaultsSpec, LossSpec


def flood(ch: Channel, n_msgs: int, receivers: int = 2) -> None:
    pos = np.zeros((receivers + 1, 2))
    for k in range(n_msgs):
        ch.send(0, k, float(k), list(range(receivers + 1)), pos)


def test_bernoulli_loss_rate_within_binomial_bound() -> None:
    p, n = 0.3, 10_000
    ch = Channel(FaultsSpec(loss=LossSpec.of(p=p)), lockstep=False, seed=1)
    flood(ch, n, receivers=1)
    copies = ch.stats.copies
    sd = math.sqrt(copies * p * (1 - p))
    assert abs(ch.stats.lost - copies * p) < 4 * sd
    assert ch.stats.lost + len(ch.stats.delays) == copies


@pytest.mark.parametrize(
    "jitter",
    [
        DelaySpec.of(fixed=0.2, jitter="uniform", low=0.0, high=0.4),
        DelaySpec.of(fixed=0.1, jitter="exponential", mean=0.3),
        DelaySpec.of(fixed=0.05, jitter="lognormal", mu=-2.0, sigma=0.5),
    ],
)
def test_delay_never_shorter_than_its_minimum(jitter: DelaySpec) -> None:
    ch = Channel(FaultsSpec(delay=jitter), lockstep=False, seed=2)
    flood(ch, 5000, receivers=1)
    d = np.array(ch.stats.delays)
    assert d.min() >= jitter.fixed
    if jitter.jitter == "uniform":
        assert d.max() <= jitter.fixed + jitter.p["high"]
        assert abs(d.mean() - (jitter.fixed + 0.2)) < 0.01
    if jitter.jitter == "exponential":
        assert abs(d.mean() - (jitter.fixed + 0.3)) < 0.02


def test_jitter_reorders_and_due_returns_in_delivery_order() -> None:
    ch = Channel(
        FaultsSpec(delay=DelaySpec.of(jitter="uniform", low=0, high=5)), lockstep=False, seed=3
    )
    pos = np.zeros((2, 2))
    for k in range(200):
        ch.send(0, k, k * 0.1, [0, 1], pos)
    got = ch.due(1, 1e9)
    assert sorted(got) == list(range(200)) and got != list(range(200))


def test_lockstep_delays_are_whole_iterations_and_seeded() -> None:
    spec = FaultsSpec(
        delay=DelaySpec.of(fixed=1, jitter="uniform", low=0, high=2), loss=LossSpec.of(p=0.2)
    )
    a, b = (Channel(spec, lockstep=True, seed=7) for _ in range(2))
    flood(a, 300)
    flood(b, 300)
    assert a.stats.delays == b.stats.delays and a.stats.lost == b.stats.lost
    assert all(float(d).is_integer() and 1 <= d <= 3 for d in a.stats.delays)


def test_range_cuts_links() -> None:
    ch = Channel(FaultsSpec(range=5.0), lockstep=True, seed=0)
    pos = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.1]])
    ch.send(0, "x", 0.0, [0, 1, 2], pos)
    assert ch.due(1, 0.0) == ["x"] and ch.due(2, 0.0) == []
    assert ch.stats.out_of_range == 1


def test_a_new_jitter_model_is_one_registration(tmp_path: Path) -> None:
    # issue 11: a fault model used to be an if-chain in three places (loader, channel, mean)
    from dsd import load_scenario
    from dsd.jitter import JITTERS, Jitter, register_jitter
    from tests.conftest import SCENARIOS

    register_jitter(
        Jitter(
            "toy_steps",
            {"step": {"lo": 0.0, "lo_open": True, "hi": 10.0}, "steps": {"default": 3.0, "lo": 1}},
            lambda rng, p, n: p["step"] * rng.integers(0, int(p["steps"]), n),
            lambda p: p["step"] * (p["steps"] - 1) / 2.0,
        )
    )
    try:
        doc = (SCENARIOS / "maze.yaml").read_text().replace("maps/", f"{SCENARIOS / 'maps'}/")
        (tmp_path / "s.yaml").write_text(doc + "faults: {delay: {jitter: toy_steps, step: 0.5}}\n")
        sc = load_scenario(tmp_path / "s.yaml")
        assert sc.faults.delay.p == {"step": 0.5, "steps": 3.0}
        assert sc.faults.delay.mean == 0.5
        ch = Channel(sc.faults, lockstep=False, seed=4)
        flood(ch, 3000, receivers=1)
        assert set(np.round(ch.stats.delays, 9)) == {0.0, 0.5, 1.0}
        (tmp_path / "t.yaml").write_text(doc + "faults: {delay: {jitter: toy_steps}}\n")
        with pytest.raises(ScenarioError, match=r"faults\.delay\.step"):
            load_scenario(tmp_path / "t.yaml")
    finally:
        JITTERS.pop("toy_steps")


def test_a_new_loss_model_is_one_registration(tmp_path: Path) -> None:
    # issue 11: the loss models were if-chains in the loader, the channel and the summary
    from dsd import load_scenario
    from dsd.loss import LOSS_MODELS, LossModel, register_loss_model
    from tests.conftest import SCENARIOS

    def every_kth(rng: object, p: dict, state: object, src: int, rec: np.ndarray) -> np.ndarray:
        return (rec % int(p["k"])) == 0  # loses the copies to every k-th robot id

    register_loss_model(
        LossModel(
            "toy_every_kth",
            {"k": {"lo": 1, "hi": 100, "integer": True}},
            every_kth,  # type: ignore[arg-type]
            lambda p: 1.0 / p["k"],
            lambda p: True,
        )
    )
    try:
        doc = (SCENARIOS / "maze.yaml").read_text().replace("maps/", f"{SCENARIOS / 'maps'}/")
        (tmp_path / "s.yaml").write_text(doc + "faults: {loss: {model: toy_every_kth, k: 2}}\n")
        sc = load_scenario(tmp_path / "s.yaml")
        assert sc.faults.loss.mean == 0.5 and sc.faults.any
        ch = Channel(sc.faults, lockstep=False, seed=4, n=4)
        flood(ch, 100, receivers=3)
        assert ch.stats.lost > 0 and ch.stats.lost + len(ch.stats.delays) == ch.stats.copies
    finally:
        LOSS_MODELS.pop("toy_every_kth")


def test_a_copys_fate_is_the_same_whichever_other_copies_are_made() -> None:
    # issue 33, item 4: the draws were one stream, so routing one copy fewer changed the fate
    # of every later copy; now each is a function of (seed, sender, receiver, counter)
    spec = FaultsSpec(
        loss=LossSpec.of(p=0.3),
        delay=DelaySpec.of(fixed=0.1, jitter="exponential", mean=0.2),
        duplicate=0.2,
    )
    full, alone = (Channel(spec, lockstep=False, seed=9) for _ in range(2))
    pos = np.zeros((8, 2))
    for k in range(300):
        full.send(0, ("p", k), float(k), list(range(8)), pos)
        alone.send(0, ("p", k), float(k), [0, 5], pos)  # only the copy to robot 5
    assert full.due(5, 1e9) == alone.due(5, 1e9)  # same copies, duplicates, order
    assert 0 < alone.stats.lost < 300 and alone.stats.duplicated > 0


def test_gilbert_elliott_keeps_a_flag_per_bad_link_not_an_n_by_n_array() -> None:
    # issue 33, item 4: no N x N state (its rate and bursts: tests/agents/test_faults.py)
    spec = FaultsSpec(loss=LossSpec.of(model="gilbert_elliott", p_good_bad=0.05, p_bad_good=0.25))
    ch = Channel(spec, lockstep=True, seed=1)
    pos = np.zeros((41, 2))
    held = []
    for k in range(2000):
        ch.send(0, k, float(k), list(range(41)), pos)
        held.append(len(ch._bad))
    assert max(held) <= 40 and abs(np.mean(held) / 40 - 0.05 / 0.30) < 0.02


@pytest.mark.parametrize("lockstep", [True, False])
def test_arrivals_are_when_send_delivers_each_copy_first(lockstep: bool) -> None:
    # scoped delivery on lossy links draws copies' fates through arrivals() instead of
    # send(): the two must agree copy for copy (loss, delay, a duplicate's earlier arrival)
    delay = DelaySpec.of(fixed=0.05, jitter="exponential", mean=0.2)
    if lockstep:
        delay = DelaySpec.of(fixed=1, jitter="uniform", low=0, high=2)
    spec = FaultsSpec(loss=LossSpec.of(p=0.25), delay=delay, duplicate=0.3)
    ch = Channel(spec, lockstep=lockstep, seed=5)
    pos = np.zeros((6, 2))
    sent = [0.1 * k for k in range(60)]
    for k, t in enumerate(sent):
        ch.send(2, k, t, list(range(6)), pos)
    for dst in (0, 1, 3, 4, 5):
        first: dict[int, float] = {}
        for at, _order, payload in sorted(ch._queues.get(dst, [])):
            first.setdefault(payload, at)  # type: ignore[arg-type]
        want = [first.get(k, math.inf) for k in range(60)]
        got = ch.arrivals(
            np.full(60, 2, np.int64), dst, np.arange(60, dtype=np.int64), np.array(sent)
        )
        assert got.tolist() == want
        assert math.inf in want and len(set(want)) > 20  # losses, and delays that differ
