"""The JSON Schema of scenario files (``dsd schema``).

The declared sections come from their dataclasses (:func:`dsd.schema.spec_schema`), the
choices from the registries (methods, jitter models, robot actions); the sections that
:mod:`dsd.scenario` reads by hand get their fragment here, one function per reader, named
after it. ``tests/dsd/test_schema.py`` checks that the schema and the loader accept and
reject the same documents.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .density import Gaussian, ImageDensity, Uniform
from .jitter import JITTERS
from .loss import LOSS_MODELS
from .methods import METHODS
from .scenario import (
    MAP_CHANGES,
    ROBOT_ACTIONS,
    DensityMoves,
    DensityStep,
    FaultsSpec,
    GridSpec,
    GvdSpec,
    MapChange,
    MapSpec,
    MetricSpec,
    RobotsSpec,
    RunSpec,
    RuntimeSpec,
    StopSpec,
)
from .schema import REQUIRED, field_schema, number_schema

__all__ = ["scenario_schema"]

_BIG = 1e12  # the loader refuses any number beyond this (dsd.schema.number)
_NUM = {"type": "number", "minimum": -_BIG, "maximum": _BIG}
_PAIR = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}


def _with(obj: dict[str, Any], **props: dict[str, Any]) -> dict[str, Any]:
    """``obj`` (an object's schema) with more properties."""
    return {**obj, "properties": {**obj["properties"], **props}}


def _obj(props: dict[str, Any], required: Sequence[str] = ()) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
    if required:
        out["required"] = list(required)
    return out


def _map_schema() -> dict[str, Any]:
    speckle = field_schema(MapSpec, "speckle_px")
    image = _obj(
        {
            "image": {"type": "string", "description": "PNG/PGM, relative to the scenario"},
            "resolution": field_schema(MapSpec, "resolution", default=REQUIRED),
            **{
                k: field_schema(MapSpec, k)
                for k in ("negate", "occupied_thresh", "free_thresh", "mode")
            },
            "speckle_px": speckle,
        },
        ["image", "resolution"],
    )
    ros = _obj(
        {"ros": {"type": "string", "description": "a ROS map_server YAML"}, "speckle_px": speckle},
        ["ros"],
    )
    rect = {"type": "array", "items": _NUM, "minItems": 4, "maxItems": 4}
    change = {
        "type": "object",
        "properties": {
            "at": field_schema(MapChange, "at"),
            **{k: rect for k in MAP_CHANGES},
        },
        "required": ["at"],
        "additionalProperties": False,
        "oneOf": [{"required": [k]} for k in MAP_CHANGES],
    }
    changes = {
        "anyOf": [{"type": "array", "items": change, "minItems": 1}, {"type": "null"}],
        "description": "rectangles that become occupied, free or as loaded, from an iteration on",
    }
    return {
        "oneOf": [_with(image, changes=changes), _with(ros, changes=changes)],
        "description": "the occupancy map",
    }


def _density_schema() -> dict[str, Any]:
    sigma = {"anyOf": [{"type": "number", "exclusiveMinimum": 0, "maximum": _BIG}, _PAIR]}
    gauss = {
        "kind": {"const": "gaussian"},
        "amplitude": field_schema(Gaussian, "amplitude", default=1.0),
        "center": _PAIR,
        "sigma": sigma,
        "variance": {"type": "number", "exclusiveMinimum": 0, "maximum": _BIG},
    }
    uniform = {
        "kind": {"const": "uniform"},
        "value": field_schema(Uniform, "value"),
    }
    g = _obj(gauss, ["kind", "center"])
    g["oneOf"] = [{"required": ["sigma"]}, {"required": ["variance"]}]  # one, not both
    u = _obj(uniform, ["kind"])
    mix = _obj(
        {
            "kind": {"const": "mixture"},
            "components": {"type": "array", "minItems": 1, "items": {"oneOf": [g, u]}},
        },
        ["kind", "components"],
    )
    img = _obj(
        {
            "kind": {"const": "image"},
            "image": {"type": "string"},
            "scale": field_schema(ImageDensity, "scale"),
        },
        ["kind", "image"],
    )
    one = {"oneOf": [g, u, mix, img]}
    # how the density changes while the robots run (dsd.timeline): a gaussian that moves,
    # or any density with a schedule of others (not both)
    moves = _obj(
        {
            "path": {"type": "array", "items": _PAIR, "minItems": 1},
            **{k: field_schema(DensityMoves, k) for k in ("speed", "start", "every")},
        },
        ["path", "speed"],
    )
    step = _obj({"at": field_schema(DensityStep, "at"), "density": one}, ["at", "density"])
    schedule = {"type": "array", "items": step, "minItems": 1}
    null = {"type": "null"}
    moving = _with(g, moves={"anyOf": [moves, null]})
    moving["oneOf"] = g["oneOf"]
    return {
        "oneOf": [_with(x, schedule={"anyOf": [schedule, null]}) for x in (moving, u, mix, img)],
        "not": {  # not both
            "properties": {"moves": {"type": "object"}, "schedule": {"type": "array"}},
            "required": ["moves", "schedule"],
        },
        "description": "phi, where coverage matters; with moves or schedule, it changes",
    }


def _robots_schema() -> dict[str, Any]:
    common = {
        "radius": field_schema(RobotsSpec, "radius"),
        "margin": field_schema(RobotsSpec, "margin", default=None),
    }
    starts = {"type": "array", "minItems": 1, "maxItems": 10_000, "items": _PAIR}
    cells = {
        "type": "array",
        "minItems": 1,
        "maxItems": 10_000,
        "items": {
            "type": "array",
            "items": {"type": "integer", "minimum": 0},
            "minItems": 2,
            "maxItems": 2,
        },
    }
    return {
        "oneOf": [
            _obj({**common, "positions": starts}, ["radius", "positions"]),
            _obj({**common, "cells": cells}, ["radius", "cells"]),
        ]
    }


def _variants(
    key: str, models: dict[str, Any], default: str, common: dict[str, Any]
) -> list[dict[str, Any]]:
    """One object per model of a registry (``key: NAME`` and the model's parameters); the
    ``default`` model may leave ``key`` out."""
    out = []
    for name, m in models.items():
        props: dict[str, Any] = {**common, key: {"const": name}}
        req = [key] if name != default else []
        for pname, o in m.params.items():
            props[pname] = number_schema(o)
            if "default" not in o:
                req.append(pname)
        out.append(_obj(props, req))
    return out


def _faults_schema() -> dict[str, Any]:
    fixed = {"type": "number", "minimum": 0, "maximum": 1e6, "default": 0.0}
    delays = _variants("jitter", JITTERS, "none", {"fixed": fixed})
    shorthand = {**number_schema(LOSS_MODELS["bernoulli"].params["p"]), "default": 0.0}
    losses = [shorthand, *_variants("model", LOSS_MODELS, "bernoulli", {})]  # `loss: 0.2` too
    loss = {"anyOf": losses}
    rid = {"type": "integer", "minimum": 0, "maximum": 9_999}
    part = _obj(
        {
            "groups": {
                "type": "array",
                "minItems": 2,
                "items": {"type": "array", "minItems": 1, "items": rid},
            },
            "start": {"type": "number", "minimum": 0, "maximum": 1e9},
            "end": {"anyOf": [{"type": "number", "minimum": 0, "maximum": 1e9}, {"type": "null"}]},
        },
        ["groups", "start"],
    )
    event = _obj(
        {
            "at": {"type": "number", "minimum": 0, "maximum": 1e9},
            "robot": rid,
            "do": {"enum": list(ROBOT_ACTIONS)},
        },
        ["at", "robot", "do"],
    )
    return _obj(
        {
            "delay": {"anyOf": delays},
            "loss": loss,
            "duplicate": field_schema(FaultsSpec, "duplicate"),
            "range": field_schema(FaultsSpec, "range"),
            "line_of_sight": field_schema(FaultsSpec, "line_of_sight"),
            "partitions": {"type": "array", "items": part},
            "robots": {"type": "array", "items": event, "description": "scheduled robot faults"},
            "localization": _obj({"sigma": field_schema(FaultsSpec, "localization_sigma")}),
        }
    )


def scenario_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (for editors: yaml-language-server, VS Code).

    It expresses each key's type, range, choices and default; a few rules across keys (W1 >=
    W2, ``free_thresh`` <= ``occupied_thresh``, a fault's robot within the robot count, the
    order of a robot's faults, start positions on free cells) only the loader checks."""
    from .schema import spec_schema

    top = _obj(
        {
            "name": {"type": "string", "pattern": "\\S", "maxLength": 200},
            "description": {"type": "string"},
            "seed": {"type": "integer", "minimum": 0, "maximum": _BIG, "default": 0},
            "units": {"enum": ["cells", "m"]},
            "method": {"enum": list(METHODS), "default": "gvd"},
            "frame": {"enum": ["image", "map"], "default": "image"},
            "map": _map_schema(),
            "grid": spec_schema(GridSpec),
            "gvd": _with(
                spec_schema(GvdSpec),
                roadmap={
                    "type": ["string", "null"],
                    "description": "an image of the roadmap on the map's pixels, in place of "
                    "the GVD (relative to the scenario)",
                },
            ),
            "metric": spec_schema(MetricSpec),
            "density": _density_schema(),
            "robots": _robots_schema(),
            "run": _with(spec_schema(RunSpec), stop=spec_schema(StopSpec)),
            "runtime": spec_schema(RuntimeSpec),
            "faults": _faults_schema(),
        },
        ["units", "map", "density", "robots"],
    )
    top["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    top["title"] = "dsd scenario"
    return top
