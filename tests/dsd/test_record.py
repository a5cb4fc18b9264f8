"""The recorder's pair distances agree with the two-segment formula, and its Python loop for a
few robots with the vectorised form bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsd.record import _pair_min_few, _pair_min_numpy, pair_min_distances, segment_min_distance

coords = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(
    p0=arrays(np.float64, (6, 2), elements=coords),
    step=arrays(np.float64, (6, 2), elements=coords),
    still=arrays(np.bool_, (6,)),
)
def test_pair_min_distances_match_segment_formula(p0, step, still):
    p1 = p0 + np.where(still[:, None], 0.0, step)  # some robots stand still
    d = pair_min_distances(p0, p1)
    a, b = np.triu_indices(6, 1)
    ref = [segment_min_distance(p0[i], p1[i], p0[j], p1[j]) for i, j in zip(a, b, strict=True)]
    np.testing.assert_allclose(d, ref, rtol=1e-9, atol=1e-9)


def test_crossing_robots_touch_midway():
    # two robots swapping places along one line meet in the middle even though both end
    # points are far apart
    p0 = np.array([[0.0, 0.0], [1.0, 0.0]])
    p1 = p0[::-1].copy()
    assert pair_min_distances(p0, p1)[0] == 0.0


@settings(max_examples=300, deadline=None)
@given(
    n=st.integers(2, 30),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
    seed=st.integers(0, 2**32 - 1),
    still=st.floats(0.0, 1.0),
)
def test_the_few_robots_loop_is_the_vectorised_form_bit_for_bit(n, scale, seed, still):
    rng = np.random.default_rng(seed)
    p0 = rng.normal(0.0, scale, (n, 2))
    p1 = p0 + np.where(rng.random((n, 1)) < still, 0.0, rng.normal(0.0, scale, (n, 2)))
    p1[:2] = p0[:2]  # robots 0 and 1 still: a pair with no relative motion (t = 0)
    want = _pair_min_numpy(p0, p1)
    got = _pair_min_few(p0.tolist(), p1.tolist())
    assert got.view(np.int64).tolist() == want.view(np.int64).tolist()  # the bits, sign included
    assert pair_min_distances(p0, p1).view(np.int64).tolist() == want.view(np.int64).tolist()
