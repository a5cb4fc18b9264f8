"""Old neighbour information is used conservatively: its disc grows with its age."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from agents.bus import MemoryNetwork
from agents.mind import Mind
from agents.neighbours import Known
from agents.world import World
from dsd import DecisionRule, decide
from tests.agents.helpers import variant


def agent_for(tmp: Path, clock: str) -> Mind:
    """Robot 0's mind (no network: a mind has no I/O) in the maze's world."""
    sc = variant(tmp, "maze")
    world = World(sc, MemoryNetwork().bus(), run="stale", clock=clock, out=None, seed=0)
    stats = {"expired": 0, "stale": 0, "duplicate": 0, "copies": 0}
    return Mind(0, world.env, dataclasses.replace(world.cfg, clock=clock), stats)


def test_uncertainty_is_speed_times_age(tmp_path: Path) -> None:
    a = agent_for(tmp_path, "realtime")
    assert a.cfg is not None and a.env is not None
    a.k, a.now = 50, 5.0
    kn = Known((10, 10), (1.0, 1.0), seq=1, k_sent=40, time_sent=4.25)
    assert math.isclose(a.neighbours.uncertainty(kn, a.k, a.now), 0.75 * a.cfg.speed)
    a = agent_for(tmp_path, "lockstep")
    a.k, a.now = 50, 50.0
    assert a.env is not None
    u = a.neighbours.uncertainty(kn, a.k, a.now)
    assert math.isclose(u, 10 * math.sqrt(2) * a.env.cell_size)


def test_a_stale_neighbour_blocks_a_move_a_fresh_one_does_not(tmp_path: Path) -> None:
    a = agent_for(tmp_path, "realtime")
    env, cfg = a.env, a.cfg
    assert env is not None and cfg is not None
    starts = World(
        variant(tmp_path, "maze"),
        MemoryNetwork().bus(),
        run="s",
        clock="realtime",
        out=None,
        seed=0,
    ).cells
    a.cell = starts[0]
    p = env.centre(a.cell)
    a.xy = (float(p[0]), float(p[1]))
    rule = DecisionRule(radius=cfg.radius, margin=cfg.margin)
    me, _ = a.views()
    step = decide(env, me, [], rule).proposed
    assert step is not None
    u = env.centre(step) - p
    u = u / math.hypot(*u)
    reach = 2 * cfg.radius + cfg.margin
    q = p + u * (reach + 0.5 * env.cell_size)  # just beyond the collision rule's reach
    cell = env.cell_of(q)
    assert env.free[cell]
    a.now = 10.0
    fresh = Known(cell, (float(q[0]), float(q[1])), 1, 0, 10.0)
    stale = dataclasses.replace(fresh, time_sent=10.0 - env.cell_size / cfg.speed)  # 1 cell
    for kn, blocked in ((fresh, False), (stale, True)):
        a.neighbours.known = {1: kn}
        me, nbs = a.views()
        d = decide(env, me, nbs, rule)
        assert (d.mode == "blocked") == blocked, (kn, d.mode)
