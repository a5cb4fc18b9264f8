"""Exceptions raised by :mod:`dsd`.

Every error a user can cause (a bad file, a bad key, an impossible map) is a
:class:`DsdError`. Its message names the file and, for scenarios, the key at fault,
so the CLI can print it as one line instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DsdError", "GraphError", "MapError", "ScenarioError", "file_problem"]


def file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as a file, in a few words (``"is a folder, not a file"``),
    or None when it is a file."""
    if path.is_file():
        return None
    if path.is_dir():
        return "is a folder, not a file"
    if path.exists():
        return "is not a regular file"
    return "does not exist"


class DsdError(Exception):
    """Base class of all errors raised by dsd on bad input."""


class MapError(DsdError):
    """An occupancy map cannot be read or cannot hold a robot."""


class ScenarioError(DsdError):
    """A scenario file is malformed: wrong key, type, range or path.

    Parameters
    ----------
    message
        What is wrong.
    file
        The scenario file (or ``None`` for a scenario built in memory).
    key
        Dotted path of the key at fault, e.g. ``"robots.positions[2]"``.
    """

    def __init__(self, message: str, *, file: object = None, key: str | None = None) -> None:
        self.file = None if file is None else str(file)
        self.key = key
        self.message = message
        where = []
        if self.file is not None:
            where.append(self.file)
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class GraphError(DsdError):
    """An environment (grid, VGVD, density) is inconsistent or unusable."""
