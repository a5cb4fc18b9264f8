"""Scenario variants for runtime tests (written next to the test, map paths absolute)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from dsd import Scenario, load_scenario
from tests.conftest import SCENARIOS


def variant(tmp: Path, name: str, **sections: dict[str, Any]) -> Scenario:
    """Load ``scenarios/<name>.yaml`` with some sections merged in, from a copy in ``tmp``."""
    doc = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    doc = copy.deepcopy(doc)
    for key in ("image", "ros"):
        if key in doc["map"]:
            doc["map"][key] = str((SCENARIOS / doc["map"][key]).resolve())
    for sec, vals in sections.items():
        if isinstance(vals, dict):
            doc.setdefault(sec, {}).update(vals)
        else:
            doc[sec] = vals
    p = tmp / f"{name}-variant.yaml"
    p.write_text(yaml.safe_dump(doc))
    return load_scenario(p)


def until_iteration(world: Any, k: int, *, timeout: float = 60.0, poll: float = 0.001) -> bool:
    """(A thread beside a run.) Wait until ``world`` has reached iteration or tick ``k``, at
    most ``timeout`` s; whether it did."""
    import time

    deadline = time.monotonic() + timeout
    while world.k < k and time.monotonic() < deadline:
        time.sleep(poll)
    return world.k >= k


def client_of(world: Any) -> Any:
    """A keyless Zenoh client session on ``world``'s endpoint (a stranger's, for attacks),
    with multicast scouting off."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", str(world.endpoint).replace("'", '"'))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(cfg)
