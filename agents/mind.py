"""A robot's mind: what it knows and what it decides from that, with no I/O.

:class:`Mind` is the synchronous half of a robot agent (:class:`agents.robot.RobotAgent`
is the other: the link, the bootstrap, the loops). It takes the world's messages as values
(a ``tick``: its own pose, its localisation; a ``deliver``: its neighbours' poses) and
returns the messages it would send (its ``pose``, its ``cmd``, or a ``widen``), so a test or
another runtime can drive it without a network. It learns its own position only from the
world's ticks and its neighbours' only from deliveries; a neighbour not heard from for
``neighbour_timeout`` (iterations or seconds, :mod:`dsd.clocks`) is forgotten.
"""

from __future__ import annotations

import math

from dsd.clocks import clock_spec
from dsd.decision import Deadband, DecisionRule, PlanCache, RobotView, decide
from dsd.environment import Environment

from .belief import Fix, Track
from .config import RunConfig
from .messages import Command, Pose, Tick, Widen
from .neighbours import Neighbours
from .scope import read_from

__all__ = ["MAX_WIDENS", "Mind", "rule_of"]

#: scoped delivery: wider scopes a robot asks for before it takes a decision from the one it
#: has
MAX_WIDENS = 4


def rule_of(cfg: RunConfig) -> DecisionRule:
    """The run's decision rule, from its parameters (as the bootstrap carries them)."""
    deadband: Deadband = "repartition"
    if cfg.deadband in ("descent", "none"):
        deadband = "none" if cfg.deadband == "none" else "descent"
    return DecisionRule(
        radius=cfg.radius,
        margin=cfg.margin,
        deadband=deadband,
        method=cfg.method,
        gradient="eq12" if cfg.gradient == "eq12" else "line17",
    )


class Mind:
    """Robot ``robot``'s knowledge and decisions in the environment ``env`` of a run with
    parameters ``cfg``; it counts into ``stats`` (shared with the agent)."""

    def __init__(self, robot: int, env: Environment, cfg: RunConfig, stats: dict[str, int]) -> None:
        self.robot = int(robot)
        self.base = env  # the bootstrap's: a change of the world is sent against it
        self.env = env
        self.epoch = 0  # the world's epoch env is of (dsd.timeline)
        self.cfg = cfg
        self.spec = clock_spec(cfg.clock)
        self.stats = stats
        self.neighbours = Neighbours(self.robot, env, cfg, stats)
        sigma = cfg.localization_sigma
        # under localisation noise: Fix (a stepped clock) or Track (the timed ones)
        self.belief: Fix | Track | None = None
        if sigma > 0:
            self.belief = Fix(env) if self.spec.stepped else Track(env, sigma, cfg.speed)
        self.rule = rule_of(cfg)  # once: the run's parameters do not change
        self.plans = PlanCache()
        self.k = 0
        self.now = 0.0
        self.cell: tuple[int, int] | None = None
        self.xy: tuple[float, float] | None = None
        self.seq = 0
        self._widens = 0  # widen requests for the decision under way

    def on_tick(self, msg: Tick) -> bool:
        """Take the world's pose for us; False for an old tick (a replay), which is ignored."""
        if msg.k < self.k:
            self.stats["replayed"] += 1  # our position has moved on since
            return False
        # Sequence numbers grow with the world's clock, so a restarted agent's poses are
        # newer than anything its earlier incarnation sent (at most 2**16 per world tick).
        self.seq = max(self.seq, msg.k << 16)
        self.k = msg.k
        self.now = msg.time
        self.cell, self.xy = (
            (msg.cell, msg.xy)
            if self.belief is None
            else self.belief.update(msg.cell, msg.xy, msg.time)
        )
        return True

    def pose(self) -> Pose:
        """The pose this robot sends now (the next sequence number)."""
        assert self.cell is not None and self.xy is not None
        self.seq += 1
        return Pose(self.robot, self.seq, self.k, self.now, self.cell, self.xy)

    def enter(self, env: Environment, epoch: int) -> None:
        """Decide from now on in the world's epoch ``epoch``, whose environment is ``env``
        (on a new map, what it knows of the others is read on that map too)."""
        self.env, self.epoch = env, epoch
        self.neighbours.env = env
        if self.belief is not None:
            self.belief.env = env
        self.plans = PlanCache()  # a plan is exact in the world it was made in
        self.stats["epochs"] = self.stats.get("epochs", 0) + 1

    def views(self) -> tuple[RobotView, list[RobotView]]:
        """This robot and its neighbours as the decision rule sees them. Under localisation
        noise every position, this robot's own and each neighbour's (what it believes), may
        be off by the noise: each gets ``sigma`` of uncertainty on top of its age, which also
        turns off the right-of-way rule that needs exact positions (:mod:`dsd.decision`).
        (``2 sigma`` each measured safe too, but kept half-a-cell noise from coming to rest
        in the simple room: slack of four sigma is wider than a robot there.)"""
        assert self.cell is not None and self.xy is not None
        loc = self.cfg.localization_sigma
        me = RobotView(self.robot, self.cell, position=self.xy, uncertainty=loc)
        return me, self.neighbours.views(self.k, self.now, extra=loc)

    def round(self) -> int:
        """The round that decides the right of way (:func:`dsd.decision.has_way`): the
        iteration of a stepped clock; on the others, the time one step takes at the speed
        limit, counted from the start (every robot counts it alike from world time)."""
        if self.spec.stepped:
            return self.k
        return self.spec.round_of(self.now, self.cfg.speed, self.env.cell_size)

    def decide(self, *, widen: bool = False) -> Command | Widen:
        """This robot's decision from what it knows. With scoped delivery, a decision that
        read farther than the scope it knows every robot in is not taken where ``widen``
        (lockstep, virtual): the request for a wider scope is returned instead, and the
        robot decides again once it is answered (:mod:`agents.scope`)."""
        me, nbs = self.views()
        scope = self.neighbours.scope
        d = decide(
            self.env, me, nbs, self.rule, self.plans, round=self.round(), partial=scope is not None
        )
        if scope is not None:
            radius, centre = scope
            assert self.xy is not None
            far = read_from(d.reach, self.xy, centre, self.env.cell_size)
            if not far < radius:
                if widen and self._widens < MAX_WIDENS:
                    self._widens += 1
                    self.stats["widened"] = self.stats.get("widened", 0) + 1
                    ask = far * (1 + 1e-6) + self.env.cell_size
                    return Widen(self.robot, self.k, ask if math.isfinite(ask) else 1e12)
                self.stats["scope_short"] = self.stats.get("scope_short", 0) + 1
        self._widens = 0
        self.stats["decisions"] += 1
        self.stats["moves"] += int(d.moves)
        self.seq += 1
        reach = d.reach if math.isfinite(d.reach) else None
        return Command(self.robot, self.seq, self.k, d.target, d.mode, d.blocked_by, reach)
