"""dsd.warmup: after it, a deployment's decisions load no compiled kernel."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dsd
from dsd import load_scenario
from tests.conftest import ROOT, crowded_warehouse

# Run in a fresh interpreter, where no kernel is loaded yet: take the warm-up, then decide
# for every robot of every iteration of a recorded run as a lockstep agent does (hearing
# every other robot, with a plan cache of its own), and say which kernels the warm-up loaded
# and which signatures the decisions added after it.
_REPLAY = """
import json, sys
import numpy as np
import pytest
import dsd._kernels as K
from numba.core.registry import CPUDispatcher
from dsd import load_scenario
from dsd.build import build_environment, decision_rule
from dsd.decision import PlanCache, RobotView, decide
from dsd.warmup import take_every_path

def loaded():
    return {(n, str(s)) for n, f in vars(K).items() if isinstance(f, CPUDispatcher)
            for s in f.signatures}

sc = load_scenario(sys.argv[1], sys.argv[3:])
pos = np.load(sys.argv[2])
env = build_environment(sc)
rule = decision_rule(sc, env)
take_every_path(rule)
warm = loaded()
caches = [PlanCache() for _ in range(pos.shape[1])]
for k, at in enumerate(pos):
    views = [RobotView(i, c) for i, c in enumerate(env.cells_of(at))]
    for v in views:
        decide(env, v, views, rule, caches[v.id], round=k + 1)
print(json.dumps({"warm": sorted({n for n, _ in warm}),
                  "new": sorted(f"{n} {s}" for n, s in loaded() - warm)}))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "method", ["gvd", pytest.param("geodesic", marks=pytest.mark.slow), "euclidean"]
)
def test_after_the_warm_up_fifty_robots_on_a_real_map_load_no_kernel(
    tmp_path: Path, method: str
) -> None:
    """The 50 robots of the two-host test on the AWS warehouse: their decisions take the
    paths a lone robot's do not (a crowd of more than 32, re-partition prices, kept plans
    checked against the claim bound, cells flooded from kept fields). Each such kernel
    loaded or compiled in the middle of a lockstep iteration; compiled, it outlasted the
    world's step timeout and the run was no longer the reference run."""
    scen = crowded_warehouse(tmp_path, 50)
    overrides = [f"method={method}"]
    run = dsd.run(load_scenario(scen, overrides))
    np.save(tmp_path / "pos.npy", run.positions)
    got = subprocess.run(
        [sys.executable, "-c", _REPLAY, str(scen), str(tmp_path / "pos.npy"), *overrides],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert got.returncode == 0, got.stderr
    said = json.loads(got.stdout.splitlines()[-1])
    assert said["new"] == []
    if method != "euclidean":  # the paths that went missing are among those it takes
        assert {"near_in_strip", "merge_sorted", "may_claim", "flood_cell"} <= set(said["warm"])


def test_the_kernels_not_yet_in_numbas_cache_are_named(tmp_path: Path) -> None:
    """What ``dsd run`` tells a newcomer before the first run compiles: with an empty cache
    every kernel is named; once one has been called (and so cached), it is not."""
    code = (
        "import json, numpy as np, dsd._kernels as K; a = K.uncached(); "
        "K.merge_sorted(np.arange(3), np.arange(2, 5)); print(json.dumps([a, K.uncached()]))"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    got = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
        timeout=300, check=False,
    )  # fmt: skip
    assert got.returncode == 0, got.stderr
    before, after = json.loads(got.stdout)
    assert {"merge_sorted", "dijkstra_grid", "near_in_strip"} <= set(before)
    assert set(before) - set(after) == {"merge_sorted"}


@pytest.mark.parametrize("method", ["gvd", "geodesic", "euclidean"])
def test_the_warm_up_takes_every_kind_of_rule(method: str) -> None:
    """Every dead-band and gradient a scenario may set, for each method: the warm-up's own
    deployment must decide under each (an agent takes it before it says hello)."""
    from dsd import warmup
    from dsd.decision import DEADBANDS, DecisionRule
    from dsd.dijkstra import GRADIENTS

    for deadband in DEADBANDS:
        for gradient in GRADIENTS:
            rule = DecisionRule(0.25, 0.1, deadband=deadband, method=method, gradient=gradient)
            warmup.take_every_path(rule)
            assert (deadband, method, gradient) in warmup._DONE
