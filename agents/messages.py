"""Typed messages of the runtime and their msgpack encoding.

Every payload is a msgpack map with ``"v"`` (schema version) and ``"t"`` (type). Decoding is
defensive: a message from the network is untrusted input, so :func:`decode` enforces a size
limit, checks every field's type and range, and raises :class:`MessageError` (which callers
count and drop) instead of anything else.

=========  =============  ===========================================================
type       direction      fields
=========  =============  ===========================================================
hello      robot -> world robot
beat       robot -> world robot (a heartbeat, after 0.1 s with nothing else sent)
pose       robot -> world robot, seq, k, time, cell [r, c], xy [x, y]
cmd        robot -> world robot, seq, k, target [r, c], mode, by (optional robot id)
bye        robot -> world robot, stats {str: int}
tick       world -> robot k, time, cell, xy (the robot's true pose: its localisation)
deliver    world -> robot k, time, poses [[src, seq, k_sent, time_sent, r, c, x, y], ...]
stop       world -> robot reason
state      world -> all   k, time, cells [[r, c], ...], xy [[x, y], ...], alive [bool], H
=========  =============  ===========================================================

``k`` is the iteration (lockstep clock) or the world tick (realtime clock); ``time`` is
seconds since the run started (the iteration number under lockstep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack

from dsd.errors import DsdError

__all__ = [
    "MAX_MESSAGE_BYTES",
    "SCHEMA_VERSION",
    "Beat",
    "Bye",
    "Command",
    "Deliver",
    "Hello",
    "Message",
    "MessageError",
    "Pose",
    "State",
    "Stop",
    "Tick",
    "decode",
    "encode",
]

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB; the environment reply has its own, larger limit
_MAX_ID = 1_000_000
_MAX_ITEMS = 100_000


class MessageError(DsdError):
    """A payload that is not a valid message of this schema."""


@dataclass(frozen=True)
class Hello:
    robot: int


@dataclass(frozen=True)
class Beat:
    """An agent's heartbeat: authenticated evidence that it lives (a liveliness token is
    not: anyone may hold one with its name)."""

    robot: int


@dataclass(frozen=True)
class Pose:
    robot: int
    seq: int
    k: int
    time: float
    cell: tuple[int, int]
    xy: tuple[float, float]


@dataclass(frozen=True)
class Command:
    robot: int
    seq: int
    k: int
    target: tuple[int, int]
    mode: str
    by: int | None = None  # the robot that blocks this one, or that it gives way to


@dataclass(frozen=True)
class Bye:
    robot: int
    stats: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Tick:
    k: int
    time: float
    cell: tuple[int, int]
    xy: tuple[float, float]


@dataclass(frozen=True)
class Deliver:
    """Poses delivered to one robot: ``(src, seq, k_sent, time_sent, cell, xy)`` each."""

    k: int
    time: float
    poses: tuple[tuple[int, int, int, float, tuple[int, int], tuple[float, float]], ...]


@dataclass(frozen=True)
class Stop:
    reason: str


@dataclass(frozen=True)
class State:
    k: int
    time: float
    cells: tuple[tuple[int, int], ...]
    xy: tuple[tuple[float, float], ...]
    alive: tuple[bool, ...]
    H: float


Message = Hello | Beat | Pose | Command | Bye | Tick | Deliver | Stop | State

_TYPE = {
    Hello: "hello",
    Beat: "beat",
    Pose: "pose",
    Command: "cmd",
    Bye: "bye",
    Tick: "tick",
    Deliver: "deliver",
    Stop: "stop",
    State: "state",
}


def encode(msg: Message) -> bytes:
    """msgpack bytes of ``msg``."""
    d: dict[str, Any] = {"v": SCHEMA_VERSION, "t": _TYPE[type(msg)]}
    if isinstance(msg, Hello | Beat):
        d["robot"] = msg.robot
    elif isinstance(msg, Pose):
        d.update(
            robot=msg.robot,
            seq=msg.seq,
            k=msg.k,
            time=msg.time,
            cell=list(msg.cell),
            xy=list(msg.xy),
        )
    elif isinstance(msg, Command):
        d.update(robot=msg.robot, seq=msg.seq, k=msg.k, target=list(msg.target), mode=msg.mode)
        if msg.by is not None:
            d["by"] = msg.by
    elif isinstance(msg, Bye):
        d.update(robot=msg.robot, stats=dict(msg.stats))
    elif isinstance(msg, Tick):
        d.update(k=msg.k, time=msg.time, cell=list(msg.cell), xy=list(msg.xy))
    elif isinstance(msg, Deliver):
        d.update(
            k=msg.k,
            time=msg.time,
            poses=[[s, q, k, t, c[0], c[1], p[0], p[1]] for s, q, k, t, c, p in msg.poses],
        )
    elif isinstance(msg, Stop):
        d["reason"] = msg.reason
    else:
        d.update(
            k=msg.k,
            time=msg.time,
            cells=[list(c) for c in msg.cells],
            xy=[list(p) for p in msg.xy],
            alive=list(msg.alive),
            H=msg.H,
        )
    return msgpack.packb(d, use_bin_type=True)


def _int(d: dict, k: str, lo: int = 0, hi: int = 2**62) -> int:
    v = d.get(k)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise MessageError(f"field '{k}' must be an integer in [{lo}, {hi}], got {v!r:.40}")
    return v


def _float(v: Any, k: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MessageError(f"field '{k}' must be a finite number, got {v!r:.40}")
    return float(v)


def _cell(v: Any, k: str) -> tuple[int, int]:
    if (
        not isinstance(v, list | tuple)
        or len(v) != 2
        or any(isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < 1 << 20 for x in v)
    ):
        raise MessageError(f"field '{k}' must be a [row, col] pair, got {v!r:.40}")
    return (int(v[0]), int(v[1]))


def _xy(v: Any, k: str) -> tuple[float, float]:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise MessageError(f"field '{k}' must be an [x, y] pair, got {v!r:.40}")
    return (_float(v[0], k), _float(v[1], k))


def _str(d: dict, k: str, max_len: int = 64) -> str:
    v = d.get(k)
    if not isinstance(v, str) or len(v) > max_len:
        raise MessageError(f"field '{k}' must be a string of at most {max_len} characters")
    return v


def _list(d: dict, k: str) -> list:
    v = d.get(k)
    if not isinstance(v, list) or len(v) > _MAX_ITEMS:
        raise MessageError(f"field '{k}' must be a list of at most {_MAX_ITEMS} items")
    return v


def decode(payload: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> Message:
    """Parse and validate one message; raises :class:`MessageError` on anything wrong."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError("payload must be bytes")
    if len(payload) > max_bytes:
        raise MessageError(f"payload of {len(payload)} bytes exceeds {max_bytes}")
    try:
        d = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            max_str_len=4096,
            max_bin_len=max_bytes,
            max_array_len=_MAX_ITEMS,
            max_map_len=256,
            max_ext_len=0,
        )
    except Exception as err:  # msgpack raises several unrelated exception types
        raise MessageError(f"not msgpack: {type(err).__name__}") from err
    if not isinstance(d, dict):
        raise MessageError("a message must be a msgpack map")
    if d.get("v") != SCHEMA_VERSION:
        raise MessageError(f"schema version {d.get('v')!r:.20} is not {SCHEMA_VERSION}")
    t = d.get("t")
    if t == "hello":
        return Hello(_int(d, "robot", 0, _MAX_ID))
    if t == "beat":
        return Beat(_int(d, "robot", 0, _MAX_ID))
    if t == "pose":
        return Pose(
            _int(d, "robot", 0, _MAX_ID),
            _int(d, "seq"),
            _int(d, "k"),
            _float(d.get("time"), "time"),
            _cell(d.get("cell"), "cell"),
            _xy(d.get("xy"), "xy"),
        )
    if t == "cmd":
        return Command(
            _int(d, "robot", 0, _MAX_ID),
            _int(d, "seq"),
            _int(d, "k"),
            _cell(d.get("target"), "target"),
            _str(d, "mode"),
            None if d.get("by") is None else _int(d, "by", 0, _MAX_ID),
        )
    if t == "bye":
        stats = d.get("stats", {})
        if (
            not isinstance(stats, dict)
            or len(stats) > 64
            or not all(
                isinstance(a, str) and isinstance(b, int) and not isinstance(b, bool)
                for a, b in stats.items()
            )
        ):
            raise MessageError("field 'stats' must map names to integers")
        return Bye(_int(d, "robot", 0, _MAX_ID), dict(stats))
    if t == "tick":
        return Tick(
            _int(d, "k"),
            _float(d.get("time"), "time"),
            _cell(d.get("cell"), "cell"),
            _xy(d.get("xy"), "xy"),
        )
    if t == "deliver":
        poses = []
        for i, p in enumerate(_list(d, "poses")):
            if not isinstance(p, list) or len(p) != 8:
                raise MessageError(f"poses[{i}] must have 8 fields")
            poses.append(
                (
                    _int({"s": p[0]}, "s", 0, _MAX_ID),
                    _int({"q": p[1]}, "q"),
                    _int({"k": p[2]}, "k"),
                    _float(p[3], "time_sent"),
                    _cell(p[4:6], "cell"),
                    _xy(p[6:8], "xy"),
                )
            )
        return Deliver(_int(d, "k"), _float(d.get("time"), "time"), tuple(poses))
    if t == "stop":
        return Stop(_str(d, "reason", 200))
    if t == "state":
        cells = tuple(_cell(c, "cells") for c in _list(d, "cells"))
        xy = tuple(_xy(p, "xy") for p in _list(d, "xy"))
        alive = _list(d, "alive")
        if not (len(cells) == len(xy) == len(alive)) or not all(isinstance(a, bool) for a in alive):
            raise MessageError("cells, xy and alive must have the same length")
        return State(
            _int(d, "k"),
            _float(d.get("time"), "time"),
            cells,
            xy,
            tuple(alive),
            _float(d.get("H"), "H"),
        )
    raise MessageError(f"unknown message type {t!r:.20}")
