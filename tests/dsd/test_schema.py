"""``dsd schema``: the JSON Schema of the scenario format agrees with the loader."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dsd.errors import ScenarioError
from dsd.scenario import parse_scenario
from dsd.scenario_schema import scenario_schema
from tests.conftest import ROOT, SCENARIOS

jsonschema = pytest.importorskip("jsonschema")
VALIDATOR = jsonschema.Draft202012Validator(scenario_schema())


def _doc(name: str) -> dict[str, Any]:
    doc = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    for sec, key in (("map", "image"), ("map", "ros"), ("density", "image")):
        if key in doc.get(sec, {}):
            doc[sec][key] = str(SCENARIOS / doc[sec][key])
    return doc


def test_the_schema_is_valid_and_every_shipped_scenario_follows_it() -> None:
    jsonschema.Draft202012Validator.check_schema(scenario_schema())
    for p in sorted(SCENARIOS.glob("*.yaml")):
        errors = list(VALIDATOR.iter_errors(yaml.safe_load(p.read_text())))
        assert not errors, (p.name, errors[0].message)


def test_dsd_schema_prints_it(capsys: pytest.CaptureFixture[str]) -> None:
    from agents.cli import main

    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(scenario_schema()))


# keys whose rules the schema expresses whole (the cross-key rules are the loader's alone)
_KEYS = [
    "name", "seed", "units", "method", "frame", "description",
    "grid.cell_px", "gvd.min_separation_px", "gvd.prune_length",
    "run.max_iterations", "run.convergence_window", "run.deadband",
    "runtime.clock", "runtime.world_hz", "runtime.agent_hz", "runtime.agent_jitter",
    "runtime.speed", "runtime.neighbour_timeout", "runtime.settle_time", "runtime.max_time",
    "runtime.step_timeout", "runtime.join_timeout",
    "robots.radius", "robots.margin", "density.amplitude", "density.sigma",
    "faults.duplicate", "faults.loss", "faults.range", "faults.line_of_sight",
    "faults.localization.sigma", "faults.delay.fixed", "map.resolution", "map.mode",
    "map.negate", "map.speckle_px", "faults.loss.p", "faults.loss.model",
    "faults.loss.p_bad_good", "density.value", "faults.partitions",
    "density.moves.speed", "density.moves.start", "density.moves.every",
    "density.moves.path", "density.moves", "density.schedule", "density.moves.x",
    "map.changes",
    "grid.cell_pxx", "runtime.clok", "faults.los", "bogus",  # unknown keys
]  # fmt: skip
_VALUES = st.one_of(
    st.floats(0.01, 50.0),  # in range for most keys
    st.integers(1, 100),
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.integers(-(10**13), 10**13),
    st.floats(-1e13, 1e13, allow_nan=False, allow_infinity=False).filter(
        lambda v: v not in (0.0, 1.0)  # a float 0.0 / 1.0 as a flag: JSON Schema's enum
    ),  # cannot tell it from 0 / 1 (the loader refuses it)
    st.sampled_from(["", " ", "x", "m", "cells", "gvd", "euclidean", "realtime", "none"]),
    st.lists(st.integers(0, 3), max_size=3),
    st.dictionaries(st.sampled_from(["p", "fixed", "x"]), st.floats(0, 1), max_size=2),
)


def _set(doc: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    cur = doc
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
        if not isinstance(cur, dict):
            return
    cur[parts[-1]] = value


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["maze", "paper_office", "depot", "moving_density", "door_closes"]),
    st.lists(st.tuples(st.sampled_from(_KEYS), _VALUES), min_size=1, max_size=3),
)
def test_the_schema_and_the_loader_accept_and_refuse_alike(
    base: str, changes: list[tuple[str, Any]]
) -> None:
    doc = copy.deepcopy(_doc(base))
    if base in ("paper_office", "moving_density"):
        doc["density"].pop("variance", None)  # a sigma to fuzz, not both
        doc["density"]["sigma"] = 3.5
    for key, value in changes:
        _set(doc, key, value)
    by_schema = VALIDATOR.is_valid(doc)
    try:
        parse_scenario(copy.deepcopy(doc), Path(ROOT / "scenarios" / f"{base}.yaml"))
        by_loader = True
    except ScenarioError:
        by_loader = False
    assert by_schema == by_loader, (changes, by_schema, by_loader)
