"""Strict YAML reading shared by the map and scenario loaders.

PyYAML silently keeps the last of two equal keys; a typo'd duplicate in a scenario
would then change a run without a word. :func:`load_yaml` rejects duplicates and
turns every parse error into a :class:`~dsd.errors.DsdError` subclass naming the file.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from .errors import DsdError
from .limits import MAX_TEXT_BYTES, read_limited

__all__ = ["did_you_mean", "load_yaml"]


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    mapping: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError as err:
            raise yaml.constructor.ConstructorError(
                None, None, f"unhashable key {key!r}", key_node.start_mark
            ) from err
        if key in mapping:
            line = key_node.start_mark.line + 1
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key '{key}' (line {line})", key_node.start_mark
            )
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
    _construct_mapping,
)


def load_yaml(path: Path, error: type[DsdError], *, max_bytes: int = MAX_TEXT_BYTES) -> Any:
    """Read one YAML document from ``path`` strictly.

    Parameters
    ----------
    path
        File to read.
    error
        Exception class to raise (``MapError`` or ``ScenarioError``); it is called
        with a message that names the file.
    max_bytes
        Larger files are refused before parsing.
    """
    data = read_limited(path, max_bytes=max_bytes, error=error)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from err
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err)
        raise error(f"{path}: invalid YAML{where}: {problem}") from err
    except RecursionError as err:
        raise error(f"{path}: YAML nested too deeply") from err


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
