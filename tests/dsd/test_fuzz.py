"""Fuzzing the loaders: whatever the document, the outcome is a scenario or a DsdError that
names the file (and, below the top level, the key). Nothing else escapes."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dsd import DsdError, ScenarioError
from dsd._yaml import load_yaml
from dsd.scenario import parse_scenario
from dsd.sweep import parse_sweep
from tests.conftest import SCENARIOS

FILE = Path("/fuzz/scenario.yaml")
VALID: dict[str, Any] = {
    "name": "fuzz",
    "units": "m",
    "map": {"image": str((SCENARIOS / "maps" / "maze.png").resolve()), "resolution": 0.05},
    "grid": {"cell_px": 10},
    "gvd": {"prune_length": 1.0},
    "metric": {"w1": 10, "w2": 1},
    "density": {"kind": "gaussian", "amplitude": 5, "center": [24.0, 3.0], "sigma": 6.0},
    "robots": {"radius": 0.25, "positions": [[1.7, 25.7], [4.7, 25.7]]},
    "run": {"max_iterations": 100},
    "runtime": {"clock": "realtime", "agent_hz": 10},
    "faults": {
        "delay": {"fixed": 0.1, "jitter": "uniform", "low": 0, "high": 0.2},
        "loss": {"model": "gilbert_elliott", "p_good_bad": 0.1, "p_bad_good": 0.5},
        "partitions": [{"groups": [[0], [1]], "start": 1, "end": 5}],
        "robots": [{"robot": 1, "at": 3, "do": "crash"}],
    },
}

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0, -1, 2**63]),
    st.text(max_size=12),
    st.sampled_from(["../../etc/passwd", "/nonexistent.png", "", "\x00", "maps/maze.png"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=8,
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


PATHS = _paths(VALID)[1:]


@st.composite
def mutated(draw: st.DrawFn) -> Any:
    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        cur: Any = doc
        try:
            for p in path[:-1]:
                cur = cur[p]
            op = draw(st.sampled_from(["set", "delete", "extra"]))
            if op == "set":
                cur[path[-1]] = draw(values)
            elif op == "delete" and isinstance(cur, dict):
                cur.pop(path[-1], None)
            elif isinstance(cur, dict):
                cur[draw(st.text(max_size=8))] = draw(values)
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation changed the shape: fine, keep what we have
    if draw(st.integers(0, 20)) == 0:
        return draw(values)  # sometimes not a mapping at all
    return doc


def check(doc: Any) -> None:
    try:
        parse_scenario(doc, FILE)
    except ScenarioError as err:
        assert err.file == str(FILE), err
        assert str(FILE) in str(err)
        # below the top level, the key at fault is named
        assert err.key or str(err).split(": ", 1)[-1].startswith("must be a mapping"), err
    except DsdError as err:
        assert str(FILE) in str(err) or "scenario" in str(err), err


@pytest.mark.slow
@settings(
    max_examples=10_000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutated())
def test_scenario_loader_fuzz(doc: Any) -> None:
    check(doc)


@settings(max_examples=1_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300) | st.text(max_size=300))
def test_yaml_layer_fuzz(tmp_path_factory: Any, data: bytes | str) -> None:
    p = tmp_path_factory.mktemp("y") / "s.yaml"
    if isinstance(data, str):
        p.write_text(data, encoding="utf-8", errors="surrogatepass")
    else:
        p.write_bytes(data)
    try:
        doc = load_yaml(p, ScenarioError)
    except ScenarioError as err:
        assert str(p) in str(err)
        return
    check(doc)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.dictionaries(
        st.sampled_from(["name", "clock", "engine", "agents", "repetitions", "seed", "axes", "x"]),
        values,
        max_size=4,
    )
)
def test_sweep_loader_fuzz(tmp_path_factory: Any, extra: dict[str, Any]) -> None:
    d = tmp_path_factory.mktemp("s")
    base = d / "base.yaml"
    base.write_text(yaml.safe_dump(VALID))
    f = d / "sweep.yaml"
    try:
        parse_sweep({"base": str(base), **extra}, f)
    except ScenarioError as err:
        assert err.file is not None and ("sweep.yaml" in err.file or "base.yaml" in err.file)
