"""``--set KEY=VALUE``: change a scenario's keys from the command line.

``KEY`` is dotted into the scenario's sections (``faults.loss``, ``robots.radius``,
``runtime.clock``); ``VALUE`` is YAML (``0.2``, ``true``, ``[1, 2]``, ``{fixed: 1}``). The
changed document goes through the same strict loader as the file, so a wrong key or value
gets the same one-line error, which names the ``--set`` it came from. A file path given in
an override (``map.image``, ``map.ros``, ``density.image``) is relative to the current
folder, not to the scenario file.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from .errors import ScenarioError

__all__ = ["PATH_KEYS", "apply_overrides", "parse_set", "set_dotted"]

#: the keys that hold file paths
PATH_KEYS = ("map.image", "map.ros", "density.image")


def parse_set(text: str) -> tuple[str, Any]:
    """``"faults.loss=0.2"`` -> ``("faults.loss", 0.2)``."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {text!r}: give KEY=VALUE, e.g. --set faults.loss=0.2")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as err:
        raise ScenarioError(f"--set {key}: the value {raw!r} is not YAML ({err})") from err
    return key, value


def set_dotted(doc: dict[str, Any], key: str, value: Any) -> str | None:
    """Set ``doc[a][b]... = value`` for ``key = "a.b..."``; the problem in words, or None."""
    parts = key.split(".")
    if not all(parts):
        return f"'{key}' is not a dotted key like faults.loss"
    cur = doc
    for p in parts[:-1]:
        nxt = cur.get(p)
        if nxt is None:
            nxt = cur[p] = {}
        if not isinstance(nxt, dict):
            return f"'{key}': '{p}' is not a section of the scenario"
        cur = nxt
    cur[parts[-1]] = copy.deepcopy(value)
    return None


def apply_overrides(doc: Any, sets: Sequence[str], *, cwd: Path | None = None) -> list[str]:
    """Apply ``--set`` texts to the scenario document ``doc`` (in place); returns the keys."""
    if not isinstance(doc, dict):
        return []
    here = Path.cwd() if cwd is None else cwd
    keys = []
    for text in sets:
        key, value = parse_set(text)
        if key in PATH_KEYS and isinstance(value, str):
            value = str((here / value).resolve())
        bad = set_dotted(doc, key, value)
        if bad:
            raise ScenarioError(f"--set {key}: {bad}")
        keys.append(key)
    return keys
