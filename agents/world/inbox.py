"""The world's inbox: what each message a robot sends does to the run.

Every item of the world's mailbox is a map query, a liveliness token that came or went, or a
robot's message whose tag and link counter :class:`~agents.world.links.Links` has already
checked. A message must name its sender, decode, be newer than the last one taken, and (a
pose) be what the world told that robot; what fails is dropped and counted by reason
(``world_dropped`` in the summary). A token that goes, of a robot that said hello, is a crash
if the robot then stays silent (:meth:`.roster.Roster.lost_tokens`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .. import keys
from ..config import VIEW_QUERY
from ..messages import Beat, Bye, Command, Decided, Hello, MessageError, Pose, Widen, decode
from .roster import ARENA

if TYPE_CHECKING:
    from .core import World

__all__ = ["handle"]


def handle(w: World, item: tuple[Any, ...]) -> None:
    """One item of the world's mailbox: a map query, a token that came or went, or a
    robot's message (already authenticated by :class:`.links.Links`)."""
    kind = item[0]
    if kind == "query":
        if item[2] is not None and bytes(item[2]) == VIEW_QUERY:
            item[1](w.view_boot())  # an observer's: the map as drawn, GVD and all
        else:
            w.links.answer(item[1], item[2], w.boot, w.change)
    elif kind in ("join", "leave"):
        _token(w, kind, item[1])
    else:
        _up(w, *item[1:])


def _token(w: World, kind: str, key: str) -> None:
    roster = w.roster
    rid = keys.robot_of(key, run=w.run_id, kind="alive")
    if rid is None or not 0 <= rid < w.n:
        w.drop("bad_key", f"liveliness token {key!r} is no robot of this run")
        return
    if kind == "join":
        roster.tokens.add(rid)
    else:
        roster.tokens.discard(rid)
        if roster.state[rid] in ARENA and rid in roster.hello and not w.stopping:
            roster.token_gone(rid)  # a hint: crashed only if it stays silent (roster)


def _up(w: World, key: str, payload: bytes, ctr: int) -> None:
    roster = w.roster
    rid = keys.robot_of(key, run=w.run_id, kind="up")
    try:
        msg = decode(payload)
    except MessageError as err:
        w.drop("malformed", f"{key}: {err}")
        return
    robot = getattr(msg, "robot", None)
    if rid is None or robot != rid or not 0 <= rid < w.n:
        w.drop("spoofed", f"{key}: message claims robot {robot!r}")
        return
    # a decided is the pose and the command the robot sent in one (virtual clock); a pose
    # that lies makes the whole message a lie, its command included
    parts = msg.parts() if isinstance(msg, Decided) else (msg,)
    lie = isinstance(parts[0], Pose) and not w.localiser.plausible(rid, parts[0])
    if not w.links.take(rid, ctr):
        w.drop("replayed", f"robot {rid}: link counter {ctr} already taken")
        return
    if not lie:
        # a lie is not taken: its counter, however high, does not shut out the robot's
        # real messages, nor does it count as a sign of life
        w.links.taken(rid, ctr)
        roster.heard_from(rid)
    for m in parts[:1] if lie else parts:
        _one(w, rid, key, m, lie)


def _one(w: World, rid: int, key: str, msg: Any, lie: bool) -> None:
    """What robot ``rid``'s message ``msg`` does, its link checks passed (``lie``: a pose
    that is not what the world told the robot)."""
    roster = w.roster
    state = roster.state[rid]
    if isinstance(msg, Beat):
        return
    if isinstance(msg, Hello):
        roster.hello.add(rid)
        if w.scoped is not None:  # a robot that (re)joins knows the starts only
            w.scoped.reset(rid)
    elif isinstance(msg, Bye):
        roster.byes[rid] = msg
    elif state == "frozen":
        w.drop("from_frozen", f"robot {rid} is frozen (a scheduled fault)")
    elif state not in ARENA:
        w.drop("from_dead", f"robot {rid} is not in the run ({state})")
    elif isinstance(msg, Widen):
        w.widen(rid, msg)
    elif isinstance(msg, Pose | Command) and msg.seq <= w._last_seq.get(rid, -1):
        w.drop("replayed", f"robot {rid}: seq {msg.seq} is not newer than the last")
    elif lie and isinstance(msg, Pose):
        w.drop(
            "misreported",
            f"robot {rid}: pose {msg.cell} {msg.xy} for tick {msg.k} is not what it was told",
        )
    elif isinstance(msg, Pose):
        w._last_seq[rid] = msg.seq
        if w.spec.wall:  # routed at once, sent now
            w.route(rid, msg, w.now)
        else:
            w.poses[rid] = msg
    elif isinstance(msg, Command):
        w._last_seq[rid] = msg.seq
        w.cmds[rid] = msg
    else:
        w.drop("unexpected", f"{key}: {type(msg).__name__} is not for the world")
