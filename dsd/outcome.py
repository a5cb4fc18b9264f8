"""How a run ended: one word for the run and one record per robot.

"No robot moved for a while" is not "deployed". A run is ``converged`` only when every robot
is at rest *on the VGVD* and none is held back by another robot; the other outcomes say
what went wrong:

``converged``
    every live robot rests on the VGVD by its own choice (decision mode ``rest``, or a
    gradient step it no longer wants);
``deadlocked``
    positions stopped changing while some robot's next move was blocked by another robot
    (``blocked_by`` names it);
``stuck``
    positions stopped changing with some robot off the VGVD (typically decision mode
    ``stuck``: no free VGVD cell it can reach). A robot on the VGVD with no VGVD step at all
    (an isolated VGVD cell) is at rest, not stuck: it is on the roadmap and cannot move
    along it;
``max_iterations``, ``max_time``
    the run was still moving (or held back) when it reached its iteration (or, under the
    realtime clock, time) limit;
``interrupted``
    Ctrl-C, SIGTERM or an error stopped it;
``no_robots``
    every robot crashed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .decision import Decision
from .environment import Environment

__all__ = [
    "HELD_MODES",
    "OUTCOMES",
    "MotionTest",
    "Outcome",
    "RestTest",
    "RobotRecord",
    "format_ids",
    "last_of",
    "motion_threshold",
    "outcome_line",
    "robot_records",
    "run_outcome",
    "stop_test",
]

OutcomeName = Literal[
    "converged", "deadlocked", "stuck", "max_iterations", "max_time", "interrupted", "no_robots"
]
OUTCOMES: tuple[str, ...] = (
    "converged",
    "deadlocked",
    "stuck",
    "max_iterations",
    "max_time",
    "interrupted",
    "no_robots",
)


HELD_MODES: frozenset[str] = frozenset({"blocked", "yield"})  # moves decided by others


class RestTest:
    """When a run has come to an end, iteration by iteration (or tick by tick).

    At rest: nothing moved for ``window`` iterations and no robot is held back (decision
    ``blocked`` or ``yield``). Positions that stand still while a robot is held back are not
    rest: the robot may be waiting for a neighbour's last pose to expire (a crashed robot's,
    or one it has stopped hearing from), so the run goes on, and only after ``patience``
    still iterations does it end as deadlocked.

    ``update`` returns ``"rest"``, ``"deadlock"`` or ``None`` (go on).
    """

    def __init__(self, window: float, patience: float) -> None:
        self.window = window
        self.patience = max(patience, window)
        self.still = 0.0
        self.last_move = 0

    def reset(self) -> None:
        self.still = 0.0

    def changed(self, k: int) -> None:
        """The world changed at ``k`` (:mod:`dsd.timeline`), or will change later: nothing
        before counts, as if every robot had moved."""
        self.still = 0.0
        self.last_move = k

    def update(
        self, k: int, *, moved: bool, held: bool, step: float = 1.0, xy: ArrayLike | None = None
    ) -> str | None:
        """``xy``: the robots' positions (read by :class:`MotionTest` only)."""
        if moved:
            self.still = 0.0
            self.last_move = k
            return None
        return self._still_for(step, held)

    def _still_for(self, step: float, held: bool) -> str | None:
        """Still for ``step`` more: at rest, deadlocked, or neither yet."""
        self.still += step
        if not held and self.still >= self.window:
            return "rest"
        if held and self.still >= self.patience:
            return "deadlock"
        return None


class MotionTest(RestTest):
    """The paper's stopping test (``run.stop.kind: motion``): the run has come to an end
    once, for ``window`` iterations (or seconds), no robot has moved farther than
    ``threshold`` metres from where it was when the window began. Robots that step to and
    fro between two neighbouring cells (the paper's restless rule at its optimum) stay
    within a threshold of 1.5 cell sizes; a robot held back still makes it a deadlock, after
    ``patience``. ``update`` takes the robots' positions (``xy``) too."""

    def __init__(self, window: float, patience: float, threshold: float) -> None:
        super().__init__(window, patience)
        self.threshold = threshold
        self._anchor: np.ndarray | None = None

    def changed(self, k: int) -> None:
        super().changed(k)
        self._anchor = None  # the window begins after the change

    def update(
        self, k: int, *, moved: bool, held: bool, step: float = 1.0, xy: ArrayLike | None = None
    ) -> str | None:
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        a = self._anchor
        if (
            a is None
            or a.shape != p.shape
            or float(np.hypot(*(p - a).T).max(initial=0.0)) > self.threshold
        ):
            self._anchor = p.copy()
            self.still = 0.0
            self.last_move = k  # the motion settled from here
            return None
        return self._still_for(step, held)


def motion_threshold(stop: Any, cell_size: float) -> float | None:
    """Metres a robot may move and still count as still under ``run.stop`` (a
    :class:`dsd.scenario.StopSpec`): its ``threshold``, 1.5 cell sizes by default, for the
    paper's test (``kind: motion``); None for the rest test (any move counts)."""
    if stop.kind != "motion":
        return None
    return 1.5 * cell_size if stop.threshold is None else float(stop.threshold)


def stop_test(stop: Any, window: float, patience: float, cell_size: float) -> RestTest:
    """The run's end test of ``run.stop`` (a :class:`dsd.scenario.StopSpec`) over its
    ``window``, or ``window`` where it gives none."""
    w = window if stop.window is None else stop.window
    threshold = motion_threshold(stop, cell_size)
    return RestTest(w, patience) if threshold is None else MotionTest(w, patience, threshold)


@dataclass(frozen=True)
class RobotRecord:
    """Where one robot ended and what it last decided."""

    robot: int
    cell: tuple[int, int]
    xy: tuple[float, float]
    on_vgvd: bool
    mode: str | None
    blocked_by: int | None
    alive: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "cell": list(self.cell),
            "xy": [round(self.xy[0], 6), round(self.xy[1], 6)],
            "on_vgvd": self.on_vgvd,
            "mode": self.mode,
            "blocked_by": self.blocked_by,
            "alive": self.alive,
        }


@dataclass(frozen=True)
class Outcome:
    """The run's outcome and its per-robot records."""

    name: OutcomeName
    robots: tuple[RobotRecord, ...]
    roadmap: bool = True  # robots were to end on the VGVD (not for Lloyd's method)

    @property
    def blocked(self) -> list[int]:
        return [r.robot for r in self.robots if r.alive and r.blocked_by is not None]

    @property
    def off_vgvd(self) -> list[int]:
        return [r.robot for r in self.robots if r.alive and not r.on_vgvd]

    def line(self) -> str:
        """One line for the CLI: the outcome and, when it is not ``converged``, who is why."""
        return outcome_line(self.name, [r.as_dict() for r in self.robots], roadmap=self.roadmap)


def outcome_line(name: str, records: Sequence[dict[str, Any]], *, roadmap: bool = True) -> str:
    """``converged: ...`` or, for any other outcome, which robots are held back by whom,
    which are off the VGVD and which have nowhere to go (from ``summary.json``'s
    ``outcome`` and ``final``)."""
    if name == "converged":  # (a method without a roadmap, Lloyd's, asks only for rest)
        return "converged: every robot at rest" + (" on the VGVD" if roadmap else "")
    live = [r for r in records if r.get("alive", True)]
    parts = []
    held = [r for r in live if r.get("blocked_by") is not None]
    if held:
        parts.append(
            "held back: "
            + ", ".join(f"{r['robot']} by {r['blocked_by']}" for r in held[:8])
            + (f" and {len(held) - 8} more" if len(held) > 8 else "")
        )
    off = [r["robot"] for r in live if not r.get("on_vgvd", True)]
    if off and roadmap:
        parts.append(f"off the VGVD: {format_ids(off)}")
    stuck = [r["robot"] for r in live if r.get("mode") == "stuck" and not r.get("on_vgvd")]
    if stuck:
        parts.append(f"nowhere to go: {format_ids(stuck)}")
    return name + (" (" + "; ".join(parts) + ")" if parts else "")


def format_ids(ids: Sequence[int], most: int = 8) -> str:
    """Robot ids for a message: at most ``most`` of them, then how many more."""
    s = ", ".join(str(i) for i in ids[:most])
    return s + (f" and {len(ids) - most} more" if len(ids) > most else "")


Last = tuple[str | None, int | None]  # a robot's last decision mode and who held it back


def last_of(decisions: Sequence[Decision]) -> list[Last]:
    """``(mode, blocked_by)`` of each decision."""
    return [(d.mode, d.blocked_by) for d in decisions]


def robot_records(
    env: Environment,
    cells: Sequence[tuple[int, int]],
    last: Sequence[Last | None],
    *,
    ids: Sequence[int] | None = None,
    xy: ArrayLike | None = None,
    alive: Sequence[bool] | None = None,
) -> tuple[RobotRecord, ...]:
    """One :class:`RobotRecord` per robot from its final cell and last decision."""
    ids = list(range(len(cells))) if ids is None else list(ids)
    pts = env.centres(list(cells)) if xy is None else np.asarray(xy, dtype=np.float64)
    out = []
    for k, (i, c) in enumerate(zip(ids, cells, strict=True)):
        mode, by = (last[k] if k < len(last) else None) or (None, None)
        cell = (int(c[0]), int(c[1]))
        out.append(
            RobotRecord(
                robot=int(i),
                cell=cell,
                xy=(float(pts[k][0]), float(pts[k][1])),
                on_vgvd=bool(env.vgvd[cell]),
                mode=mode,
                blocked_by=by if mode in HELD_MODES else None,
                alive=True if alive is None else bool(alive[k]),
            )
        )
    return tuple(out)


def classify(
    records: Sequence[RobotRecord], *, at_rest: bool, interrupted: bool, roadmap: bool = True
) -> OutcomeName:
    """The outcome's name from the records and how the run stopped (see module doc).

    ``roadmap=False`` (Lloyd's method, which has none) does not ask robots to be on the VGVD.
    """
    if interrupted:
        return "interrupted"
    live = [r for r in records if r.alive]
    if not live:
        return "no_robots"
    if not at_rest:
        return "max_iterations"
    if any(r.blocked_by is not None or r.mode in HELD_MODES for r in live):
        return "deadlocked"
    if roadmap and any(not r.on_vgvd for r in live):
        return "stuck"
    return "converged"


def run_outcome(
    env: Environment,
    cells: Sequence[tuple[int, int]],
    last: Sequence[Last | None],
    *,
    converged: bool,
    interrupted: bool = False,
    ids: Sequence[int] | None = None,
    xy: ArrayLike | None = None,
    alive: Sequence[bool] | None = None,
    roadmap: bool = True,
) -> Outcome:
    """:class:`Outcome` of a run that stopped in ``cells`` after the decisions ``last``.

    ``converged`` says the run's rest test fired (positions unchanged long enough).
    """
    recs = robot_records(env, cells, last, ids=ids, xy=xy, alive=alive)
    name = classify(recs, at_rest=converged, interrupted=interrupted, roadmap=roadmap)
    return Outcome(name, recs, roadmap)
