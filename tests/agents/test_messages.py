from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.messages import (
    MESSAGES,
    Bye,
    Command,
    Decide,
    Decided,
    Deliver,
    Hello,
    MessageError,
    Pose,
    RobotId,
    State,
    Stop,
    Text,
    Tick,
    decode,
    encode,
    message,
    unregister,
)

ids = st.integers(0, 10_000)
ks = st.integers(0, 2**40)
fin = st.floats(-1e6, 1e6, allow_nan=False)
cells = st.tuples(st.integers(0, 5000), st.integers(0, 5000))
xys = st.tuples(fin, fin)

messages = st.one_of(
    st.builds(Hello, ids),
    st.builds(Pose, ids, ks, ks, fin, cells, xys),
    st.builds(Command, ids, ks, ks, cells, st.sampled_from(["gradient", "rest", "to_vgvd"])),
    st.builds(
        Decided,
        ids,
        ks,
        ks,
        fin,
        cells,
        xys,
        cells,
        st.sampled_from(["gradient", "rest", "yield"]),
        st.one_of(st.none(), ids),
    ),
    st.builds(Bye, ids, st.dictionaries(st.text(max_size=10), st.integers(0, 10**9), max_size=5)),
    st.builds(Tick, ks, fin, cells, xys),
    st.builds(
        Deliver, ks, fin, st.lists(st.tuples(ids, ks, ks, fin, cells, xys), max_size=20).map(tuple)
    ),
    st.builds(
        Decide,
        ks,
        fin,
        ks,
        st.builds(Tick, ks, fin, cells, xys),
        st.lists(st.tuples(ids, ks, ks, fin, cells, xys), max_size=5).map(tuple),
    ),
    st.builds(Stop, st.text(max_size=50)),
    st.integers(0, 8).flatmap(
        lambda n: st.builds(
            State,
            ks,
            fin,
            st.lists(cells, min_size=n, max_size=n).map(tuple),
            st.lists(xys, min_size=n, max_size=n).map(tuple),
            st.lists(st.booleans(), min_size=n, max_size=n).map(tuple),
            fin,
        )
    ),
)


@given(messages)
def test_round_trip(msg: object) -> None:
    assert decode(encode(msg)) == msg  # type: ignore[arg-type]


_any = st.one_of(
    st.integers(-3, 3),
    st.integers(2**20 - 1, 2**20),
    st.integers(2**62, 2**62 + 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.text(max_size=2),
)


_valid = st.tuples(ids, ks, ks, fin, st.integers(0, 5000), st.integers(0, 5000), fin, fin).map(list)
_copies = st.one_of(
    _valid,
    st.tuples(_valid, st.integers(0, 7), _any).map(
        lambda t: [*t[0][: t[1]], t[2], *t[0][t[1] + 1 :]]
    ),
    st.lists(_any, min_size=8, max_size=8),
)


@given(st.lists(_copies, min_size=1, max_size=3))
def test_pose_copies_take_the_fast_path_only_for_what_the_field_checks_take(
    copies: list[list[object]],
) -> None:
    """A decide or deliver's pose copies are checked without a call per field when they
    are what msgpack gives for a valid pose; the answer, or the error, is the checks'."""
    from agents import messages as M

    def checked(p: list) -> tuple:
        return (
            M._int_of(p[0], "s", 0, M._MAX_ID),
            M._int_of(p[1], "q"),
            M._int_of(p[2], "k"),
            M._float(p[3], "time_sent"),
            M._cell(p[4:6], "cell"),
            M._xy(p[6:8], "xy"),
        )

    try:
        want: object = tuple(checked(p) for p in copies)
    except MessageError as err:
        want = str(err)
    try:
        got: object = M._poses(copies, "due")
    except MessageError as err:
        got = str(err)
    assert got == want
    if isinstance(got, tuple):
        assert [type(x) for c in got for x in (*c[:4], *c[4], *c[5])] == [
            type(x)
            for c in want
            for x in (*c[:4], *c[4], *c[5])  # type: ignore[union-attr]
        ]


@given(st.binary(max_size=200))
def test_garbage_never_escapes_as_anything_but_message_error(data: bytes) -> None:
    try:
        decode(data)
    except MessageError:
        pass


@given(messages, st.integers(1, 40))
def test_truncated_messages_are_rejected(msg: object, cut: int) -> None:
    data = encode(msg)  # type: ignore[arg-type]
    if cut < len(data):
        with pytest.raises(MessageError):
            decode(data[: len(data) - cut])


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"v": 2, "t": "hello", "robot": 1}, "schema version"),
        ({"v": 1, "t": "nope"}, "unknown message type"),
        (
            {
                "v": 1,
                "t": "pose",
                "robot": 1,
                "seq": 1,
                "k": 1,
                "time": math.nan,
                "cell": [1, 1],
                "xy": [0, 0],
            },
            "finite",
        ),
        (
            {
                "v": 1,
                "t": "pose",
                "robot": 1,
                "seq": 1,
                "k": 1,
                "time": 0,
                "cell": [1, 1],
                "xy": [math.inf, 0],
            },
            "finite",
        ),
        (
            {
                "v": 1,
                "t": "pose",
                "robot": -1,
                "seq": 1,
                "k": 1,
                "time": 0,
                "cell": [1, 1],
                "xy": [0, 0],
            },
            "robot",
        ),
        ({"v": 1, "t": "cmd", "robot": 1, "seq": 1, "k": 1, "target": [1], "mode": "x"}, "target"),
        ({"v": 1, "t": "hello", "robot": True}, "robot"),
        ([1, 2, 3], "map"),
    ],
)
def test_invalid_fields_are_named(doc: object, match: str) -> None:
    with pytest.raises(MessageError, match=match):
        decode(msgpack.packb(doc))


def test_oversized_payload_rejected_before_parsing() -> None:
    with pytest.raises(MessageError, match="exceeds"):
        decode(b"\x00" * (2 << 20))


def test_a_new_message_type_is_one_declaration() -> None:
    # issue 11: a message type used to take four edits; now the dataclass is the declaration
    # (annotations are read in this module's namespace: Annotated, RobotId and Text are
    # imported at its top)
    @message("ping", "robot -> world")
    @dataclass(frozen=True)
    class Ping:
        robot: Annotated[int, RobotId]
        note: Annotated[str, Text(8)]

    try:
        assert MESSAGES["ping"].cls is Ping
        assert decode(encode(Ping(3, "hi"))) == Ping(3, "hi")
        wire = {"v": 1, "t": "ping", "robot": 3, "note": "hi"}
        assert msgpack.unpackb(encode(Ping(3, "hi"))) == wire
        with pytest.raises(MessageError, match="'note' must be a string of at most 8"):
            decode(msgpack.packb({"v": 1, "t": "ping", "robot": 3, "note": "far too long"}))
        with pytest.raises(MessageError, match="'robot' must be an integer"):
            decode(msgpack.packb({"v": 1, "t": "ping", "robot": -1, "note": ""}))
        with pytest.raises(ValueError, match="already registered"):
            message("ping", "robot -> world")(Ping)
    finally:
        unregister("ping")
    with pytest.raises(MessageError, match="unknown message type"):
        decode(msgpack.packb({"v": 1, "t": "ping", "robot": 3, "note": "hi"}))


def test_a_decided_is_the_pose_and_the_command_after_it() -> None:
    pose = Pose(3, 41, 7, 1.25, (4, 5), (2.25, 2.75))
    cmd = Command(3, 42, 7, (4, 6), "gradient", 1)
    both = Decided.of(pose, cmd)
    assert decode(encode(both)).parts() == (pose, cmd)
    for wrong in (
        Command(3, 41, 7, (4, 6), "gradient"),  # not the next sequence number
        Command(3, 42, 8, (4, 6), "gradient"),  # another step's
        Command(2, 42, 7, (4, 6), "gradient"),  # another robot's
    ):
        with pytest.raises(ValueError, match="does not follow"):
            Decided.of(pose, wrong)
