"""Counter-based link draws: uniform, independent, and a pure function of the link."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from dsd.draws import LinkDraws, link_key, uniforms


def test_the_uniforms_are_uniform_and_independent_across_links_counters_and_streams() -> None:
    key = link_key(3)
    dst = np.arange(2000)
    u = np.stack([uniforms(key, 7, dst, c, s) for c in range(50) for s in range(2)])
    assert u.min() >= 0 and u.max() < 1
    assert stats.kstest(u.ravel(), "uniform").pvalue > 1e-3  # 200 000 values
    # neighbours in every input are uncorrelated: receivers, counters, streams, senders
    flat = u.reshape(50, 2, 2000)
    for a, b in (
        (flat[:, 0, :-1], flat[:, 0, 1:]),
        (flat[:-1, 0], flat[1:, 0]),
        (flat[:, 0], flat[:, 1]),
        (flat[:, 0], np.stack([uniforms(key, 8, dst, c, 0) for c in range(50)])),
    ):
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.01
    assert not np.array_equal(uniforms(key, 7, dst, 0, 0), uniforms(link_key(4), 7, dst, 0, 0))


def test_a_receivers_draw_does_not_depend_on_the_other_receivers() -> None:
    key = link_key(11)
    many = LinkDraws(key, 2, 40, [0, 1, 3, 5, 9])
    one = LinkDraws(key, 2, 40, [5])
    assert many.random(5)[3] == one.random(1)[0]
    assert many.exponential(0.3, 5)[3] == one.exponential(0.3, 1)[0]  # the next stream, alike


@pytest.mark.parametrize(
    "draw,mean,var",
    [
        (lambda d, n: d.uniform(0.2, 0.6, n), 0.4, 0.4**2 / 12),
        (lambda d, n: d.exponential(0.3, n), 0.3, 0.09),
        (lambda d, n: d.normal(1.0, 2.0, n), 1.0, 4.0),
        (lambda d, n: d.lognormal(-2.0, 0.5, n), math.exp(-2 + 0.125), None),
        (lambda d, n: d.integers(0, 3, n).astype(float), 1.0, 2 / 3),
    ],
)
def test_the_distributions_have_their_moments(draw, mean: float, var: float | None) -> None:
    n = 200_000
    x = draw(LinkDraws(link_key(5), 1, 0, np.arange(n)), n)
    sd = math.sqrt(var if var is not None else np.var(x))
    assert abs(x.mean() - mean) < 5 * sd / math.sqrt(n)
    if var is not None:
        assert abs(x.var() - var) < 0.02 * var


def test_a_draw_must_be_one_value_per_receiver() -> None:
    with pytest.raises(ValueError, match="one value per receiver"):
        LinkDraws(1, 0, 0, [1, 2]).random(3)


def test_one_receivers_draw_is_the_vectors_bit_for_bit() -> None:
    from dsd.draws import uniform_one

    key = link_key(21)
    dst = np.array([0, 1, 2**40, 2**63 - 1])
    for counter, stream in ((0, 0), (7, 3), (2**50, 31)):
        many = uniforms(key, 5, dst, counter, stream)
        one = [uniform_one(key, 5, int(d), counter, stream) for d in dst]
        assert many.tolist() == one
        assert uniforms(key, 5, dst, counter, stream, open_low=True).tolist() == [
            uniform_one(key, 5, int(d), counter, stream, open_low=True) for d in dst
        ]
