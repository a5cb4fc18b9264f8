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
    "alive",
    "alive_all",
    "check_run_id",
    "down",
    "env",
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


def robot_of(key: str) -> int | None:
    """The robot id at the end of an ``up``/``down``/``alive`` key, or None."""
    tail = key.rsplit("/", 1)[-1]
    if tail.isdigit() and len(tail) <= 9:
        return int(tail)
    return None
