"""The world of one run: it wires its parts together and runs the clock.

Robots never talk to each other directly. Each sends its pose up to the world, which applies
the channel model (:mod:`agents.channel`) per directed link and delivers the surviving copies
down to each neighbour; the world also tells each robot where it is (its localisation).

The parts, one job each:

- :mod:`.links` — the authenticated links: up messages checked on the transport thread,
  down messages sealed, the map query answered;
- :mod:`.inbox` — what each message does to the run (checked, or dropped by reason);
- :mod:`.roster` — who is in the run: states, liveliness tokens, heartbeats, crashes,
  scheduled faults;
- :mod:`.localisation` — the pose each robot is told, and what it may report back;
- :mod:`.arena` — true positions and the kinematics (no two discs ever overlap);
- :mod:`.clocks` — lockstep and realtime, the loops that advance the run;
- :mod:`.results` — the summary, its checkpoints and the ``state`` stream.

This module keeps what joins them: the inbox loop (:meth:`World.pump`), the start (every
agent joins) and the end of a run (``stop``, then every agent's ``bye``, before the results
are final: "closed" is not "flushed").
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time
from pathlib import Path
from typing import Any

from dsd.build import build_environment, start_cells, start_warnings
from dsd.clocks import CLOCK_SPECS
from dsd.environment import Environment
from dsd.errors import DsdError
from dsd.methods import decision_environment
from dsd.outcome import HELD_MODES, format_ids
from dsd.record import RunRecorder, Summary
from dsd.scenario import Scenario
from dsd.timeline import scenario_timeline

from .. import keys
from ..bus import Bus
from ..channel import Channel
from ..config import encode_bootstrap, encode_change, run_config
from ..mailbox import Mailbox
from ..messages import Command, Deliver, Pose, Stop, Tick, Widen
from ..scope import Fates, Scoped, lossy_scopable, scopable
from . import inbox, results
from .arena import Arena
from .clocks import CLOCKS
from .links import DropLog, Links
from .localisation import Localiser, hold_reach
from .roster import ARENA, BEAT_CHECK, BEAT_LEASE, WAITED_BEAT_LEASE, Actuator, Roster

__all__ = ["World", "WorldError"]

log = logging.getLogger("dsd.world")


class WorldError(DsdError):
    """The run cannot proceed (agents did not join, ...)."""


class World:
    """One run's world. Create, then ``await run()``; it returns the summary.

    Parameters
    ----------
    scenario
        The scenario (map, robots, runtime, faults).
    bus
        The world's bus (a router-mode Zenoh session in production).
    run
        Run id; every key is namespaced by it.
    clock
        A name in :data:`agents.world.clocks.CLOCKS` (``"lockstep"``, ``"realtime"``,
        ``"virtual"``).
    out
        Results folder, or None.
    seed
        Seed of the channel (and of anything stochastic the world does).
    agents_mode
        How the agents run (``tasks``, ``processes``, ``external``), for the summary.
    actuator
        Starts and kills agents the launcher owns (scheduled crashes, restarts, late joins).
    secret
        The run's secret (:mod:`agents.auth`); None: no authentication (in-memory tests).
    """

    def __init__(
        self,
        scenario: Scenario,
        bus: Bus,
        *,
        run: str,
        clock: str,
        out: Path | None,
        seed: int,
        agents_mode: str = "tasks",
        actuator: Actuator | None = None,
        secret: bytes | None = None,
        inline: bool = False,
    ) -> None:
        if clock not in CLOCKS or clock not in CLOCK_SPECS:
            names = ", ".join(c for c in CLOCKS if c in CLOCK_SPECS)
            raise WorldError(f"clock must be one of {names}, got {clock!r}")
        #: what differs between clocks (dsd.clocks)
        self.spec = CLOCK_SPECS[clock]
        spec = self.spec
        self.sc = scenario
        self.bus = bus
        self.run_id = keys.check_run_id(run)
        self.clock = clock
        self.out = out
        self.seed = int(seed)
        self.agents_mode = agents_mode
        #: whether every agent publishes in this process on the world's session (agents as
        #: tasks): then what they send is taken on the sender's thread, not Zenoh's
        self.inline = inline
        self.env = build_environment(scenario)
        starts = start_cells(scenario, self.env)
        self.warnings = start_warnings(self.env, starts)
        for w in self.warnings:
            log.warning("%s: %s", scenario.name, w)
        self.n = len(starts)
        self.cfg = run_config(
            scenario, self.env, run=run, clock=clock, seed=self.seed, starts=starts
        )
        self.method = scenario.method
        # the robots decide on the method's environment; the world measures on the true one
        self.env_m = decision_environment(self.env, self.method)
        self.boot = encode_bootstrap(self.env_m, self.cfg)
        #: the world's epochs (dsd.timeline): the truth's and the decisions' environments
        self.world = scenario_timeline(scenario, self.env)
        self.world_m = self.world.on(self.env_m, lambda e: decision_environment(e, self.method))
        self.env_now = self.env  # the truth in force (self.env: the scenario's, epoch 0)
        self._changes: dict[int, bytes] = {}  # each epoch's answer, once asked for
        self.change_asks: dict[int, int] = {}  # how many times each epoch was asked for
        self._view_boot: bytes | None = None
        self.faults = scenario.faults
        self.drop = DropLog()
        self.links = Links(bus, self.run_id, self.n, secret, self.drop)
        self.channel = Channel(
            scenario.faults, lockstep=spec.stepped, seed=self.seed, n=self.n, env=self.env
        )
        self.arena = Arena(self.env, [(int(r), int(c)) for r, c in starts], scenario.robots.radius)
        #: scoped delivery (:mod:`agents.scope`), where the links allow it; else every copy is the
        #: channel's
        self.scoped: Scoped | None = None
        # auto: on links without faults; scoped: on lossy links too, where it is exact
        mode = scenario.runtime.delivery
        perfect = scopable(self.channel)
        lossy = mode == "scoped" and not perfect and lossy_scopable(scenario.faults, clock)
        if (perfect and mode != "all") or lossy:
            em = self.env_m
            known: list[tuple[tuple[int, int], tuple[float, float]] | None] = []
            for r, c in starts:
                cell = (int(r), int(c))
                x, y = em.centre(cell)
                known.append((cell, (float(x), float(y))) if em.free[cell] else None)
            fates = None
            if lossy:
                fates = Fates(
                    self.channel.arrivals,
                    window=self.cfg.neighbour_timeout,
                    motion=(math.sqrt(2.0) * em.cell_size if spec.stepped else self.cfg.speed),
                    lockstep=spec.stepped,
                    tick=1.0 / scenario.runtime.world_hz,
                )
            self.scoped = Scoped(known, em.cell_size, fates)
        self.roster = Roster(
            self.n,
            scenario.faults,
            join_timeout=scenario.runtime.join_timeout,
            actuator=actuator,
            channel=self.channel,
            beat_lease=BEAT_LEASE if spec.wall else WAITED_BEAT_LEASE,
        )
        keep = 4 if spec.stepped else max(64, int(5 * scenario.runtime.world_hz))
        self.localiser = Localiser(
            self.env,
            self.arena,
            sigma=scenario.faults.localization_sigma,
            seed=self.seed,
            clock=clock,
            keep=keep,
        )
        self.recorder = RunRecorder(
            self.env,
            scenario_name=scenario.name,
            engine=f"zenoh-{clock}",
            radius=scenario.robots.radius,
            ids=list(range(self.n)),
            out=out,
            seed=self.seed,
        )
        if not spec.stepped:  # times in seconds; a grid step takes a cell at the speed
            self.recorder.time_unit = "s"
            self.recorder.step_time = self.env.cell_size / self.cfg.speed
        self.invalid_commands = 0
        self.timeouts = 0
        self.missed: dict[int, int] = {}  # step timeouts each robot missed in a row
        self.decisions = 0  # virtual clock: decisions asked for
        self.k = 0
        self.now = 0.0
        self.converged_at: float | None = None  # realtime: when the robots came to rest
        self.poses: dict[int, Pose] = {}
        self.cmds: dict[int, Command] = {}
        self._last_seq: dict[int, int] = {}  # newest pose/cmd sequence number per robot
        self.last: dict[int, tuple[str | None, int | None]] = {}  # each robot's last decision
        self._hold_reach = hold_reach(self.cfg, self.env.cell_size, clock)
        self.tick_lag: list[float] = []
        self.ready = asyncio.Event()  # set once the world listens (agents may query)
        self.endpoint: list[str] = []
        self.cpus: list[int] | None = None  # the CPUs the run was kept to (agents.placement)
        # the virtual clock: when each robot was last asked to decide (a widen answers as of
        # then)
        self.asked_at: dict[int, float] = {}
        # wall seconds of what a run does around its loop, by part (the launcher fills it)
        self.timing: dict[str, float] = {}
        self.processes: list[Any] = []  # the agent processes the launcher started, if any
        self._decls: list[Any] = []
        self.summary: Summary | None = None
        self.stopping = False
        self.loop_s = 0.0  # seconds in the clock loop (start-up and shutdown excluded)
        self._last_ckpt = 0.0

    # -- the parts' state, as observers and tests read it ---------------------------------
    @property
    def cells(self) -> list[tuple[int, int]]:
        return self.arena.cells

    @property
    def xy(self) -> Any:
        return self.arena.xy

    @property
    def state(self) -> list[str]:
        return self.roster.state

    @property
    def alive(self) -> list[bool]:
        return self.roster.alive

    @property
    def crash_snapshots(self) -> list[dict[str, Any]]:
        return self.roster.crash_snapshots

    @property
    def keys(self) -> list[bytes] | None:
        return self.links.keys

    def initial_robots(self) -> list[int]:
        """Robots whose agents start with the run (not those that join late)."""
        return self.roster.initial()

    # -- inbox ----------------------------------------------------------------------------
    def declare(self) -> None:
        """Declare queryable, subscriptions and token (call from the running loop)."""
        box: Mailbox[tuple[Any, ...]] = Mailbox(asyncio.get_running_loop(), maxlen=1 << 18)
        self.links.box = box
        self._decls = [
            self.bus.serve(keys.env(self.run_id), self.links.on_query),
            self.bus.subscribe(keys.up_all(self.run_id), self.links.on_up, inline=self.inline),
            self.bus.watch_tokens(
                keys.alive_all(self.run_id),
                lambda k: box.put(("join", k)),
                lambda k: box.put(("leave", k)),
            ),
            self.bus.token(keys.world_alive(self.run_id)),
        ]
        self.ready.set()

    async def pump(self, timeout: float | None) -> None:
        """Handle what has arrived (waiting up to ``timeout`` s for something), then look at
        the heartbeats."""
        box = self.links.box
        assert box is not None
        if timeout is not None:
            timeout = min(timeout, BEAT_CHECK)  # wake to look at the heartbeats
        for item in await box.get_all(timeout):
            inbox.handle(self, item)
        if not self.stopping:
            for i in self.roster.lost_tokens():
                self.crash(i, cause="liveliness lost")
            for i in self.roster.lost_heartbeats():
                self.crash(i, cause="heartbeat lost")

    # -- what the clocks use --------------------------------------------------------------
    def crash(self, rid: int, *, cause: str) -> None:
        self.roster.crash(
            rid,
            cause=cause,
            k=self.k,
            now=self.now,
            cells=self.arena.cells_now(lockstep=self.spec.stepped),
        )

    def apply_events(self) -> None:
        """Carry out the scheduled robot faults due now."""
        self.roster.apply_events(self.now, self.arena, self.k, self.crash)

    def route(self, i: int, pose: Pose, now: float) -> None:
        """Robot ``i``'s pose, sent at ``now``, on its way to the robots that hear it."""
        if self.scoped is not None:
            self.scoped.post(pose, now, self.channel.count(i))
        else:
            self.channel.send(i, pose, now, self.roster.live(), self.arena.xy)

    def copies_due(self, j: int, now: float, radius: float | None = None) -> Deliver:
        """Every pose copy for robot ``j`` due by ``now``, as a ``deliver`` (or a ``decide``)
        carries them: from the channel, or cut to the robot's scope (or ``radius``) with
        scoped delivery."""
        sc = self.scoped
        if sc is None:
            due: list[Pose] = self.channel.due(j, now)  # type: ignore[assignment]
            return Deliver(
                self.k, now, tuple((p.robot, p.seq, p.k, p.time, p.cell, p.xy) for p in due)
            )
        xy = self.arena.xy[j]
        centre = sc.centre(j, (float(xy[0]), float(xy[1])))
        poses, scope, gone = sc.cut(j, centre, radius, k=self.k, now=now)
        sc.told[j] = (scope, centre if scope is not None else None)
        st = self.channel.stats
        st.copies += len(poses)
        st.delivered += len(poses)
        return Deliver(self.k, now, poses, scope, centre if scope is not None else None, gone)

    def deliver(self, j: int, k: int, now: float, *, always: bool) -> None:
        """Send robot ``j`` every pose copy due by ``now`` (an empty one too if ``always``)."""
        sc = self.scoped
        told = None if sc is None else sc.told[j]
        d = self.copies_due(j, now)
        # (scoped: also when only the scope it is cut to changed)
        if d.poses or always or (sc is not None and (d.gone or told != sc.told[j])):
            self.links.send(j, Deliver(k, now, d.poses, d.scope, d.centre, d.gone))

    def deliver_all(self, k: int, now: float, live: list[int]) -> None:
        """The realtime clock's world tick ``k``: send every robot of ``live`` its pose
        copies due (a deliver when there is something to tell, or with scoped delivery when
        its scope changed: :meth:`agents.scope.Scoped.cut_all`), then its localisation."""
        sc = self.scoped
        if sc is None:
            for j in live:
                self.deliver(j, k, now, always=False)
                self.links.send(j, self.tick_for(j, k, now))
            return
        xy = self.arena.xy
        told = {j: sc.told[j] for j in live}
        centres = {j: sc.centre(j, (float(xy[j][0]), float(xy[j][1]))) for j in live}
        cuts = sc.cut_all(live, centres)
        st = self.channel.stats
        for j in live:
            poses, scope, gone = cuts[j]
            st.copies += len(poses)
            st.delivered += len(poses)
            if poses or gone or told[j] != sc.told[j]:
                centre = centres[j] if scope is not None else None
                self.links.send(j, Deliver(k, now, poses, scope, centre, gone))
            self.links.send(j, self.tick_for(j, k, now))

    def widen(self, i: int, msg: Widen) -> None:
        """Robot ``i`` decided from too narrow a scope: send it every pose within its
        ``radius``, now (scoped delivery; counted and dropped otherwise, or for a tick that
        is not the present)."""
        if self.scoped is None or msg.k != self.k:
            self.drop("unexpected", f"robot {i}: widen for tick {msg.k} (now {self.k})")
            return
        self.scoped.widened += 1
        # as of the moment it was asked to decide (the virtual clock asks a batch of robots
        # at their own times; a copy due after its time had not reached it then)
        at = self.asked_at.get(i, self.now)
        d = self.copies_due(i, at, radius=max(msg.radius, self.scoped.scope(i)))
        self.links.send(i, Deliver(msg.k, at, d.poses, d.scope, d.centre, d.gone))

    def H(self) -> float:
        return results.true_cost(self)

    def enter(self, iteration: int) -> bool:
        """Put the world in the epoch due at ``iteration`` (a round, under the realtime and
        virtual clocks), where the robots in the arena let it (:meth:`Timeline.advance`: no
        wall drops on a robot); True if that changed it. A new map is the truth from here
        on: moves are checked, and safety measured, against it."""
        cells = self.arena.cells_now(lockstep=self.spec.stepped)
        held = [cells[i] for i in self.roster.in_arena()]
        if not self.spec.stepped and self.arena.goal:
            # a disc on its way between two cells covers some of both
            held += [self.arena.goal[i] for i in self.roster.in_arena()]
        if not self.world.advance(iteration, held):
            return False
        e = self.world.epoch
        before = self.env_now
        self.env_now = self.world.env(e)
        self.env_m = self.world_m.env(e)
        if self.env_now.free is not before.free:  # the map changed
            self.arena.env = self.env_now
            self.localiser.env = self.env_now
            self.channel.on_map(self.env_now)
        self.recorder.world(self.env_now)
        return True

    @property
    def epoch(self) -> int:
        """The world's epoch in force (:mod:`dsd.timeline`)."""
        return self.world.epoch

    def round_of(self, t: float) -> int:
        """The round (the iteration a world that changes counts in) at clock time ``t``:
        the iteration itself under lockstep, else as a robot counts it
        (:meth:`agents.mind.Mind.round`)."""
        return self.spec.round_of(t, self.cfg.speed, self.env.cell_size)

    def truth_at(self, t: float) -> Environment:
        """The true environment in force at clock time ``t`` (a recorded sample's)."""
        return self.world.at(self.round_of(t))

    def tick_for(self, i: int, k: int, t: float) -> Tick:
        """Robot ``i``'s tick ``k`` at ``t``: its localisation, and the epoch in force in a
        world that changes (the world enters an epoch before it tells anyone of its time)."""
        tick = self.localiser.tick(i, k, t)
        if self.world.changes:
            tick = dataclasses.replace(tick, epoch=self.epoch)
        return tick

    def change(self, epoch: int) -> bytes | None:
        """The answer to a robot asking for ``epoch`` (None for one not yet reached)."""
        if not 0 < epoch <= self.epoch:
            return None
        self.change_asks[epoch] = self.change_asks.get(epoch, 0) + 1
        got = self._changes.get(epoch)
        if got is None:
            got = self._changes[epoch] = encode_change(
                epoch, self.world_m.env(epoch), self.world_m.base
            )
            while len(self._changes) > 4:
                del self._changes[next(iter(self._changes))]
        return got

    def view_boot(self) -> bytes:
        """The bootstrap with the map's pixels and GVD, for observers (made once, when the
        first asks: no robot needs it)."""
        if self._view_boot is None:
            self._view_boot = encode_bootstrap(self.env_m, self.cfg, view=self.env)
        return self._view_boot

    def modes(self) -> list[str | None]:
        """Each robot's last decision mode (None: none yet)."""
        return [self.last.get(i, (None, None))[0] for i in range(self.n)]

    def decided(self, i: int, cmd: Command) -> None:
        """Record robot ``i``'s decision (its mode, and who held it back). A robot's word
        that another held it back (``blocked``, ``yield``) is checked against the truth: the
        robot it names must be near enough (where it is or, crashed, where it was last) to
        hold it back with what the robot may have known
        (:func:`.localisation.hold_reach`). A claim that cannot be true is dropped
        (``misreported``) and the robot counts as held back by nobody, so that a compromised
        robot can neither end a run as ``deadlocked`` nor blame a robot far from it; one
        that names a robot close by cannot be told from the truth."""
        mode: str | None = cmd.mode
        by = cmd.by
        if self.scoped is not None:
            self.scoped.decided(i, cmd.reach)
        if mode in HELD_MODES:
            xy = self.arena.xy
            # (the robot named may have crashed: its last pose holds others back until it
            # expires, and the world keeps where it was)
            near = (
                by is not None
                and by != i
                and 0 <= by < self.n
                and math.dist(xy[i], xy[by]) <= self._hold_reach
            )
            if not near:
                self.drop("misreported", f"robot {i} says {mode} by {by}, which is not near it")
                mode, by = None, None
        self.last[i] = (mode, by)

    def held(self) -> bool:
        """Whether a robot in the arena last decided to stay for another robot's sake."""
        return any(self.last.get(i, (None, None))[0] in HELD_MODES for i in self.roster.in_arena())

    def publish_state(self, H: float) -> None:
        results.publish_state(self, H)

    def checkpoint(self, force: bool = False) -> None:
        """Every 2 s, ``summary.json`` as it stands (``finished: false``): if the world is
        killed, what is on disk is readable and says the run did not finish."""
        now = time.monotonic()
        if not force and now - self._last_ckpt < 2.0:
            return
        self._last_ckpt = now
        self.recorder.checkpoint(results.checkpoint_fields(self))

    # -- a run, start to end --------------------------------------------------------------
    async def _wait_join(self) -> None:
        needs_hands = {e.action for e in self.faults.events} & {"crash", "restart", "join"}
        if needs_hands and self.roster.actuator is None:
            raise WorldError(
                f"faults.robots: {', '.join(sorted(needs_hands))} need agents that the launcher "
                "owns (dsd run with --agents tasks or processes), not external agents"
            )
        roster = self.roster
        first = roster.initial()
        deadline = time.monotonic() + self.sc.runtime.join_timeout
        while not all(i in roster.hello and i in roster.tokens for i in first):
            left = deadline - time.monotonic()
            if left <= 0:
                raise WorldError(self._join_failure(first))
            await self.pump(min(left, 0.5))

    def _join_failure(self, first: list[int]) -> str:
        """Why the robots in ``first`` that did not join did not: the one line of the join
        timeout, with what each missing robot got to and what to change."""
        roster = self.roster
        missing = [i for i in first if not (i in roster.hello and i in roster.tokens)]
        t = self.sc.runtime.join_timeout
        why = []
        never = [i for i in missing if i not in self.links.asked]
        warming = [i for i in missing if i in self.links.asked and i not in roster.hello]
        tokenless = [i for i in missing if i in roster.hello]
        if warming:
            why.append(
                f"{format_ids(warming, 10)} got the map but had not said hello: an agent takes "
                "its warm-up first (loading, on a fresh install compiling, the search "
                "kernels), which a busy machine slows; give it longer with --set "
                f"runtime.join_timeout={max(4 * t, 300):g}"
            )
        if never:
            why.append(
                f"{format_ids(never, 10)} never asked for the map: not started, or not "
                f"reaching the world (its --connect endpoint, its --run id {self.run_id})"
            )
        if tokenless:
            why.append(
                f"{format_ids(tokenless, 10)} said hello but its liveliness token never "
                "reached the world (a Zenoh configuration that denies it?)"
            )
        return (
            f"only {len(first) - len(missing)} of {len(first)} agents joined within {t:g} s "
            f"(runtime.join_timeout): " + "; ".join(why)
        )

    async def run(self) -> Summary:
        """Wait for the agents, run the clock, stop the agents, write the results."""
        if self.links.box is None:
            self.declare()
        t_start = time.perf_counter()
        finished = False
        reason = "interrupted"
        converged = False
        itc: int | None = None
        try:
            await self._wait_join()
            H0 = self.H()
            self.recorder.sample(0, self.arena.xy, H0)
            self.publish_state(H0)
            self.checkpoint(force=True)
            t_start = time.perf_counter()
            converged, itc, reason = await CLOCKS[self.clock](self)
            self.loop_s = time.perf_counter() - t_start
            finished = True
        except WorldError as err:
            reason = f"error: {err}"
            raise
        finally:
            # The end of a run is acknowledged (stop, then every bye) even while this task
            # is being cancelled, more than once if need be: _stop_agents gives up by itself
            # after 5 s, so this cannot hang.
            stopping = asyncio.ensure_future(self._stop_agents(reason))
            while not stopping.done():
                try:
                    await asyncio.shield(stopping)
                except asyncio.CancelledError:
                    continue
                except BaseException:
                    break
            self.summary = results.summarise(
                self, converged, itc, finished, reason, time.perf_counter() - t_start
            )
            for d in reversed(self._decls):
                d.undeclare()
            self._decls = []
        return self.summary

    async def _stop_agents(self, reason: str) -> None:
        self.stopping = True
        roster = self.roster
        live = roster.in_arena() + [i for i in roster.joining if i in roster.hello]
        for i in live:
            self.links.send(i, Stop(reason[:200]))
        deadline = time.monotonic() + 5.0
        while any(i not in roster.byes and roster.state[i] in ARENA for i in live):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            await self.pump(min(left, 0.2))
