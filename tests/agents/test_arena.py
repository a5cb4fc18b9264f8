"""The world's clear-of-all test: its Python loop for a few robots answers as the vectorised
form, and a mover it finds clear never clashes, whichever robots have moved before it."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.world import arena as arena_mod
from agents.world.arena import Arena
from tests.dsd.helpers import random_env


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), spread=st.floats(0.3, 3.0))
def test_the_few_robots_loop_answers_as_the_vectorised_form(seed, n, spread):
    env = random_env(seed % 50, p_block=0.0)
    rng = np.random.default_rng(seed)
    arena = Arena(env, [(0, 0)] * n, radius=0.25)
    arena.xy = rng.uniform(0.0, spread * math.sqrt(n), (n, 2))
    live = sorted(rng.choice(n, size=int(rng.integers(2, n + 1)), replace=False).tolist())
    movers = [i for i in live if rng.random() < 0.6] or live[:1]
    prop = {i: (arena.xy[i] + rng.normal(0.0, 0.2, 2), 0.1, 0.2) for i in movers}
    few = arena._clear_of_all(live, movers, prop)
    old, arena_mod._FEW_PAIRS = arena_mod._FEW_PAIRS, 0
    try:
        vectorised = arena._clear_of_all(live, movers, prop)
    finally:
        arena_mod._FEW_PAIRS = old
    assert few == vectorised
    # clear of every old and new position: no clash in any order of moving
    for i in movers:
        if few[i]:
            for moved in (set(), set(movers) - {i}):
                xy = arena.xy.copy()
                for j in moved:
                    xy[j] = prop[j][0]
                probe = Arena(env, [(0, 0)] * n, radius=0.25)
                probe.xy = xy
                assert not probe._clashes(i, prop[i][0], live)
