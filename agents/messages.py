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
cmd        robot -> world robot, seq, k, target [r, c], mode, by (optional robot id), reach
                          (optional metres: how far from the robot its decision read)
widen      robot -> world robot, k, radius: send me every pose within radius (its decision
                          read farther than the last deliver's scope)
bye        robot -> world robot, stats {str: int}
tick       world -> robot k, time, cell, xy (the robot's true pose: its localisation),
                          epoch (optional: the world's epoch in force, dsd.timeline; a
                          robot that does not have it asks the world for it)
deliver    world -> robot k, time, poses [[src, seq, k_sent, time_sent, r, c, x, y], ...],
                          and with scoped delivery scope (metres), centre [x, y] and gone
                          [src, ...]: the robot now knows the newest pose of every robot
                          within scope of centre, and forgets the robots of gone
decide     world -> robot k, time, n, tick (a tick), poses, scope, centre, gone (as
                          deliver's), epoch (as a tick's): virtual clock, decide now from
                          these and what arrived before
stop       world -> robot reason
state      world -> all   k, time, cells [[r, c], ...], xy [[x, y], ...], alive [bool], H,
                          modes (optional: each robot's last decision mode, "" for none)
=========  =============  ===========================================================

``k`` is the iteration (lockstep clock) or the world tick (realtime clock); ``time`` is
seconds since the run started (the iteration number under lockstep).

**Adding a message type** is one declaration: a frozen dataclass decorated with
:func:`message`, each field annotated with its codec (``Annotated[int, RobotId]``, or a
:class:`Field` of its own)::

    @message("ping", "robot -> world")
    @dataclass(frozen=True)
    class Ping:
        robot: Annotated[int, RobotId]
        note: Annotated[str, Text(32)]

gives :func:`encode` and :func:`decode` for it, every field's type and range checked (declare
it at module level: its annotations are read in its module's namespace).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from typing import Annotated, Any, TypeVar, get_type_hints

import msgpack

from dsd.errors import DsdError

__all__ = [
    "MAX_MESSAGE_BYTES",
    "MESSAGES",
    "SCHEMA_VERSION",
    "Beat",
    "Bye",
    "Command",
    "Count",
    "Decide",
    "Decided",
    "Deliver",
    "Field",
    "Hello",
    "Int",
    "Message",
    "MessageError",
    "Number",
    "Pose",
    "RobotId",
    "State",
    "Stop",
    "Text",
    "Tick",
    "Widen",
    "decode",
    "encode",
    "message",
    "unregister",
]

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB; the environment reply has its own, larger limit
_MAX_ID = 1_000_000
_MAX_ITEMS = 100_000


class MessageError(DsdError):
    """A payload that is not a valid message of this schema."""


# -- field codecs -------------------------------------------------------------------------
def _int_of(v: Any, k: str, lo: int = 0, hi: int = 2**62) -> int:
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


def _list_of(v: Any, k: str) -> list:
    if not isinstance(v, list) or len(v) > _MAX_ITEMS:
        raise MessageError(f"field '{k}' must be a list of at most {_MAX_ITEMS} items")
    return v


@dataclass(frozen=True)
class Field:
    """How one field goes on the wire: ``dec(value, name)`` checks what arrives (raising
    :class:`MessageError`), ``enc`` makes it msgpack-able; ``optional``: None is left out."""

    dec: Callable[[Any, str], Any]
    enc: Callable[[Any], Any] = lambda v: v
    optional: bool = False


def Int(lo: int = 0, hi: int = 2**62) -> Field:
    return Field(lambda v, k: _int_of(v, k, lo, hi))


def Text(max_len: int) -> Field:
    def dec(v: Any, k: str) -> str:
        if not isinstance(v, str) or len(v) > max_len:
            raise MessageError(f"field '{k}' must be a string of at most {max_len} characters")
        return v

    return Field(dec)


def _stats(v: Any, k: str) -> dict[str, int]:
    if (
        not isinstance(v, dict)
        or len(v) > 64
        or not all(
            isinstance(a, str) and isinstance(b, int) and not isinstance(b, bool)
            for a, b in v.items()
        )
    ):
        raise MessageError(f"field '{k}' must map names to integers")
    return dict(v)


def _poses(v: Any, k: str) -> tuple:
    poses = []
    isfinite = math.isfinite
    for i, p in enumerate(_list_of(v, k)):
        if not isinstance(p, list) or len(p) != 8:
            raise MessageError(f"{k}[{i}] must have 8 fields")
        s, q, n, t, r, c, x, y = p
        # the hot path of a run (every pose copy): what msgpack gives for a valid pose,
        # checked without a call per field; anything else gets the field checks below
        if (
            type(s) is int and 0 <= s <= _MAX_ID
            and type(q) is int and 0 <= q <= 2**62
            and type(n) is int and 0 <= n <= 2**62
            and type(t) is float and isfinite(t)
            and type(r) is int and 0 <= r < 1 << 20
            and type(c) is int and 0 <= c < 1 << 20
            and type(x) is float and isfinite(x)
            and type(y) is float and isfinite(y)
        ):  # fmt: skip
            poses.append((s, q, n, t, (r, c), (x, y)))
            continue
        poses.append(
            (
                _int_of(p[0], "s", 0, _MAX_ID),
                _int_of(p[1], "q"),
                _int_of(p[2], "k"),
                _float(p[3], "time_sent"),
                _cell(p[4:6], "cell"),
                _xy(p[6:8], "xy"),
            )
        )
    return tuple(poses)


RobotId = Int(0, _MAX_ID)
Count = Int()
Number = Field(_float)
CellF = Field(_cell, list)
XY = Field(_xy, list)
Stats = Field(_stats, dict)
Poses = Field(_poses, lambda ps: [[s, q, k, t, c[0], c[1], p[0], p[1]] for s, q, k, t, c, p in ps])
Cells = Field(
    lambda v, k: tuple(_cell(c, k) for c in _list_of(v, k)), lambda v: [list(c) for c in v]
)
XYs = Field(lambda v, k: tuple(_xy(p, k) for p in _list_of(v, k)), lambda v: [list(p) for p in v])
Flags = Field(lambda v, k: tuple(_list_of(v, k)), list)
Modes = Field(lambda v, k: tuple(Text(64).dec(m, k) for m in _list_of(v, k)), list, optional=True)
MaybeRobot = Field(RobotId.dec, optional=True)


def _metres(v: Any, k: str) -> float:
    x = _float(v, k)
    if x < 0.0:
        raise MessageError(f"field '{k}' must be a non-negative number of metres, got {v!r:.40}")
    return x


#: metres, or None (left out): unbounded
Metres = Field(_metres, optional=True)
MaybeXY = Field(_xy, list, optional=True)
#: the epoch of the world in force (:mod:`dsd.timeline`); left out while it is the first
Epoch = Field(lambda v, k: _int_of(v, k, 0, 2**31), optional=True)
Robots = Field(
    lambda v, k: tuple(_int_of(i, k, 0, _MAX_ID) for i in _list_of(v, k)), list, optional=True
)


# -- the registry -------------------------------------------------------------------------
@dataclass(frozen=True)
class _Kind:
    name: str  # the "t" field
    cls: type
    direction: str
    fields: tuple[tuple[str, Field], ...]
    check: Callable[[Any], None] | None  # a check across fields, after each field's own
    defaults: frozenset[str]  # fields with a default, which may be left out


#: every message type, by its ``t``
MESSAGES: dict[str, _Kind] = {}
_BY_CLASS: dict[type, _Kind] = {}
T = TypeVar("T")


def message(
    name: str, direction: str, *, check: Callable[[Any], None] | None = None
) -> Callable[[type[T]], type[T]]:
    """Register a frozen dataclass as message type ``name`` (see the module docstring)."""

    def register(cls: type[T]) -> type[T]:
        if name in MESSAGES:
            raise ValueError(f"message type {name!r} is already registered")
        hints = get_type_hints(cls, include_extras=True)
        codecs = []
        for f in fields(cls):  # type: ignore[arg-type]
            meta = [m for m in getattr(hints[f.name], "__metadata__", ()) if isinstance(m, Field)]
            if len(meta) != 1:
                raise TypeError(f"{cls.__name__}.{f.name}: annotate it as Annotated[type, Field]")
            codecs.append((f.name, meta[0]))
        has_default = frozenset(
            f.name
            for f in fields(cls)  # type: ignore[arg-type]
            if f.default is not MISSING or f.default_factory is not MISSING
        )
        kind = _Kind(name, cls, direction, tuple(codecs), check, has_default)
        MESSAGES[name] = kind
        _BY_CLASS[cls] = kind
        return cls

    return register


def unregister(name: str) -> None:
    """Remove message type ``name`` (for tests that declare a toy one)."""
    kind = MESSAGES.pop(name)
    del _BY_CLASS[kind.cls]


# -- the messages -------------------------------------------------------------------------
@message("hello", "robot -> world")
@dataclass(frozen=True)
class Hello:
    robot: Annotated[int, RobotId]


@message("beat", "robot -> world")
@dataclass(frozen=True)
class Beat:
    """An agent's heartbeat: authenticated evidence that it lives (a liveliness token is
    not: anyone may hold one with its name)."""

    robot: Annotated[int, RobotId]


@message("pose", "robot -> world")
@dataclass(frozen=True)
class Pose:
    robot: Annotated[int, RobotId]
    seq: Annotated[int, Count]
    k: Annotated[int, Count]
    time: Annotated[float, Number]
    cell: Annotated[tuple[int, int], CellF]
    xy: Annotated[tuple[float, float], XY]


@message("cmd", "robot -> world")
@dataclass(frozen=True)
class Command:
    robot: Annotated[int, RobotId]
    seq: Annotated[int, Count]
    k: Annotated[int, Count]
    target: Annotated[tuple[int, int], CellF]
    mode: Annotated[str, Text(64)]
    # the robot that blocks this one, or that it gives way to
    by: Annotated[int | None, MaybeRobot] = None
    # metres from the robot beyond which nothing it knew changed this decision (None: no
    # bound); the world delivers it the robots within that and the motion to come
    reach: Annotated[float | None, Metres] = None


@message("decided", "robot -> world")
@dataclass(frozen=True)
class Decided:
    """Virtual clock: a robot's answer to ``decide``, its :class:`Pose` (``seq``) and the
    :class:`Command` it decided (``seq + 1``, the same ``k``) in one message, where the
    realtime clock's robot sends the two. The world takes it as the two, in that order."""

    robot: Annotated[int, RobotId]
    seq: Annotated[int, Count]
    k: Annotated[int, Count]
    time: Annotated[float, Number]
    cell: Annotated[tuple[int, int], CellF]
    xy: Annotated[tuple[float, float], XY]
    target: Annotated[tuple[int, int], CellF]
    mode: Annotated[str, Text(64)]
    by: Annotated[int | None, MaybeRobot] = None
    reach: Annotated[float | None, Metres] = None

    @classmethod
    def of(cls, pose: Pose, cmd: Command) -> Decided:
        """The one message for ``pose`` and the command sent right after it."""
        if (cmd.robot, cmd.seq, cmd.k) != (pose.robot, pose.seq + 1, pose.k):
            raise ValueError(f"{cmd} does not follow {pose}")
        return cls(
            pose.robot, pose.seq, pose.k, pose.time, pose.cell, pose.xy, cmd.target, cmd.mode,
            cmd.by, cmd.reach,
        )  # fmt: skip

    def parts(self) -> tuple[Pose, Command]:
        """The pose and the command, as if sent one after the other."""
        pose = Pose(self.robot, self.seq, self.k, self.time, self.cell, self.xy)
        cmd = Command(self.robot, self.seq + 1, self.k, self.target, self.mode, self.by, self.reach)
        return pose, cmd


@message("widen", "robot -> world")
@dataclass(frozen=True)
class Widen:
    """Scoped delivery: robot ``robot``'s decision of tick ``k`` read farther than the scope
    it was told; the world answers with a ``deliver`` of every pose within ``radius``."""

    robot: Annotated[int, RobotId]
    k: Annotated[int, Count]
    radius: Annotated[float, Field(_metres)]


@message("bye", "robot -> world")
@dataclass(frozen=True)
class Bye:
    robot: Annotated[int, RobotId]
    stats: Annotated[dict[str, int], Stats] = field(default_factory=dict)


@message("tick", "world -> robot")
@dataclass(frozen=True)
class Tick:
    k: Annotated[int, Count]
    time: Annotated[float, Number]
    cell: Annotated[tuple[int, int], CellF]
    xy: Annotated[tuple[float, float], XY]
    # the world's epoch in force (None: the first), in a world that changes
    epoch: Annotated[int | None, Epoch] = None


PoseCopy = tuple[int, int, int, float, tuple[int, int], tuple[float, float]]


@message("deliver", "world -> robot")
@dataclass(frozen=True)
class Deliver:
    """Poses delivered to one robot: ``(src, seq, k_sent, time_sent, cell, xy)`` each.

    With scoped delivery (``scope`` set), the robot knows from then on the newest pose of
    every robot within ``scope`` metres of ``centre`` (what it was told before and these),
    and nothing of the robots of ``gone``: they left the scope."""

    k: Annotated[int, Count]
    time: Annotated[float, Number]
    poses: Annotated[tuple[PoseCopy, ...], Poses]
    scope: Annotated[float | None, Metres] = None
    centre: Annotated[tuple[float, float] | None, MaybeXY] = None
    gone: Annotated[tuple[int, ...] | None, Robots] = None


def _tick(v: Any, k: str) -> Tick:
    if not isinstance(v, list) or len(v) != 5:
        raise MessageError(f"field '{k}' must be [k, time, row, col, [x, y]]")
    return Tick(_int_of(v[0], "k"), _float(v[1], "time"), _cell(v[2:4], "cell"), _xy(v[4], "xy"))


TickF = Field(_tick, lambda t: [t.k, t.time, t.cell[0], t.cell[1], list(t.xy)])


@message("decide", "world -> robot")
@dataclass(frozen=True)
class Decide:
    """Virtual clock: decide now, at virtual time ``time`` after world tick ``k``, from the
    robot's localisation of that tick (``tick``), the pose copies due by now (``poses``) and
    what arrived before; ``n`` counts the world's requests. One message where the realtime
    clock sends a tick and a deliver: it is the whole of what a robot hears at the moment."""

    k: Annotated[int, Count]
    time: Annotated[float, Number]
    n: Annotated[int, Count]
    tick: Annotated[Tick, TickF]
    poses: Annotated[tuple[PoseCopy, ...], Poses]
    scope: Annotated[float | None, Metres] = None
    centre: Annotated[tuple[float, float] | None, MaybeXY] = None
    gone: Annotated[tuple[int, ...] | None, Robots] = None
    epoch: Annotated[int | None, Epoch] = None  # the world's epoch at ``time``, as a tick's

    def deliver(self) -> Deliver:
        """The pose copies as the ``deliver`` they stand for."""
        return Deliver(self.k, self.time, self.poses, self.scope, self.centre, self.gone)


@message("stop", "world -> robot")
@dataclass(frozen=True)
class Stop:
    reason: Annotated[str, Text(200)]


def _same_lengths(st: State) -> None:
    if not (len(st.cells) == len(st.xy) == len(st.alive)) or not all(
        isinstance(a, bool) for a in st.alive
    ):
        raise MessageError("cells, xy and alive must have the same length")
    if st.modes is not None and len(st.modes) != len(st.cells):
        raise MessageError("modes must have one entry per robot")


@message("state", "world -> all", check=_same_lengths)
@dataclass(frozen=True)
class State:
    k: Annotated[int, Count]
    time: Annotated[float, Number]
    cells: Annotated[tuple[tuple[int, int], ...], Cells]
    xy: Annotated[tuple[tuple[float, float], ...], XYs]
    alive: Annotated[tuple[bool, ...], Flags]
    H: Annotated[float, Number]
    # each robot's last decision mode ("": none yet), for observers (Foxglove's /decisions)
    modes: Annotated[tuple[str, ...] | None, Modes] = None


Message = (
    Hello | Beat | Pose | Command | Decided | Widen | Bye | Tick | Deliver | Decide | Stop | State
)


def encode(msg: Any) -> bytes:
    """msgpack bytes of ``msg`` (an instance of a registered message type)."""
    kind = _BY_CLASS[type(msg)]
    d: dict[str, Any] = {"v": SCHEMA_VERSION, "t": kind.name}
    for name, f in kind.fields:
        v = getattr(msg, name)
        if v is None and f.optional:
            continue
        d[name] = f.enc(v)
    return msgpack.packb(d, use_bin_type=True)


def decode(payload: bytes, *, max_bytes: int = MAX_MESSAGE_BYTES) -> Any:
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
    kind = MESSAGES.get(t) if isinstance(t, str) else None
    if kind is None:
        raise MessageError(f"unknown message type {t!r:.20}")
    values: dict[str, Any] = {}
    for name, f in kind.fields:
        if name not in d and name in kind.defaults:
            continue  # left out: the dataclass's default
        v = d.get(name)
        values[name] = None if v is None and f.optional else f.dec(v, name)
    msg = kind.cls(**values)
    if kind.check is not None:
        kind.check(msg)
    return msg
