"""The world's scoped cuts (:mod:`agents.scope`): the realtime clock's incremental cut of
every robot at once tells each robot exactly what the whole cut does, on random motion,
poses, reaches (some unbounded) and re-joins."""

from __future__ import annotations

import numpy as np
import pytest

from agents.messages import Pose
from agents.scope import Scoped


@pytest.mark.parametrize("seed", range(3))
def test_cut_all_equals_cutting_each_robot_whole(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 60
    xy = rng.uniform(0, 30, (n, 2))
    starts = [((0, 0), (float(x), float(y))) for x, y in xy]
    starts[5] = None  # a robot whose start nobody knows
    inc, whole = Scoped(starts, 0.25), Scoped(starts, 0.25)
    for tick in range(1, 150):
        xy += rng.normal(0, 0.1, (n, 2))
        for i in range(n):
            if rng.random() < 0.1:
                p = Pose(i, (tick << 16) + i, tick, tick * 0.05, (1, 1), tuple(map(float, xy[i])))
                reach = float(rng.uniform(2, 8)) if rng.random() < 0.9 else None
                for sc in (inc, whole):
                    sc.post(p)
                    sc.decided(i, reach)
            if rng.random() < 0.002:  # a robot re-joins: it knows the starts only
                inc.reset(i)
                whole.reset(i)
        ids = sorted(rng.choice(n, n - 3, replace=False).tolist())  # some not live
        centres = {i: inc.centre(i, (0.0, 0.0)) for i in ids}
        got = inc.cut_all(ids, centres)
        for i in ids:
            poses, scope, gone = whole.cut(i, centres[i])
            assert sorted(got[i][0]) == sorted(poses), (tick, i)
            assert got[i][1] == scope and sorted(got[i][2] or ()) == sorted(gone or ())
        assert inc.heard == whole.heard
    assert inc.copies == whole.copies and inc.gone == whole.gone > 0
