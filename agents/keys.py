"""Key expressions of a run — the only place they are built.

Everything of a run lives under ``dsd/<run>/`` so two runs on one network never see each
other::

    dsd/<run>/world/env          queryable: environment and run parameters (msgpack)
    dsd/<run>/world/alive        liveliness token of the world
    dsd/<run>/alive/<robot>      liveliness token of each robot agent
    dsd/<run>/up/<robot>         robot -> world: hello, pose, cmd, bye
    dsd/<run>/down/<robot>       world -> robot: tick, deliver, stop
    dsd/<run>/state              world -> anyone: the true state after every iteration/tick

Robots never publish to each other: every pose goes up to the world, which applies the
channel model (delay, loss, range) and delivers it down to the neighbours.
"""

from __future__ import annotations

import re

from dsd.errors import DsdError

__all__ = [
    "ANY_RUN",
    "alive",
    "alive_all",
    "check_run_id",
    "down",
    "env",
    "parse_robot_id",
    "robot_of",
    "state",
    "up",
    "up_all",
    "world_alive",
    "world_alive_any",
]

_RUN_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
ROOT = "dsd"


def check_run_id(run: str) -> str:
    """A run id is 1-64 characters of ``[A-Za-z0-9_-]`` (no key-expression syntax)."""
    if not isinstance(run, str) or not _RUN_RE.match(run):
        raise DsdError(f"run id must match [A-Za-z0-9_-]{{1,64}}, got {run!r}")
    return run


def env(run: str) -> str:
    return f"{ROOT}/{run}/world/env"


def world_alive(run: str) -> str:
    return f"{ROOT}/{run}/world/alive"


def world_alive_any() -> str:
    """Matches every run's world token (to discover runs)."""
    return f"{ROOT}/*/world/alive"


def alive(run: str, robot: int) -> str:
    return f"{ROOT}/{run}/alive/{int(robot)}"


def alive_all(run: str) -> str:
    return f"{ROOT}/{run}/alive/*"


def up(run: str, robot: int) -> str:
    return f"{ROOT}/{run}/up/{int(robot)}"


def up_all(run: str) -> str:
    return f"{ROOT}/{run}/up/*"


def down(run: str, robot: int) -> str:
    return f"{ROOT}/{run}/down/{int(robot)}"


def state(run: str) -> str:
    return f"{ROOT}/{run}/state"


#: the run segment that matches every run, for access-control lists (:mod:`agents.secure`)
ANY_RUN = "*"


_ID_RE = re.compile(r"(0|[1-9][0-9]{0,8})")  # ASCII decimal, no leading zeros, < 10**9
_ROBOT_KINDS = ("up", "down", "alive")


def parse_robot_id(text: str) -> int | None:
    """A robot id written as in the key expressions (``3``, never ``03``, ``+3`` or ``٣``)."""
    return int(text) if isinstance(text, str) and _ID_RE.fullmatch(text) else None


def robot_of(key: str, *, run: str | None = None, kind: str | None = None) -> int | None:
    """The robot id of an ``up``/``down``/``alive`` key, or None for anything else.

    Strict: exactly ``dsd/<run>/<kind>/<id>``, ``kind`` one of up, down and alive (or the one
    given), the run the one given, the id ASCII decimal without leading zeros. So a key is
    read as robot ``i`` only if it *is* :func:`up` / :func:`down` / :func:`alive` of ``i``:
    ``alive/03`` or ``alive/٣`` is no robot.
    """
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) != 4 or parts[0] != ROOT or parts[2] not in _ROBOT_KINDS:
        return None
    if (run is not None and parts[1] != run) or (kind is not None and parts[2] != kind):
        return None
    return parse_robot_id(parts[3])
