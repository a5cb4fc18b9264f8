"""Launching a distributed run: the world plus its agents, as tasks or processes.

``run_distributed`` opens the world's router-mode session (loopback, an OS-chosen port, unless
told otherwise), reads back the endpoint it listens on, starts the world and then the agents —
as asyncio tasks, or as OS processes spawned (never forked) with ``python -m agents.cli
agent`` — and returns the summary once the world has finished, every agent has said bye, and
every session is closed.

Agents as tasks publish and subscribe on the world's own session: Zenoh delivers between the
declarations of one session without a link, so each message skips a socket and two of
Zenoh's network threads (the virtual office ran about 15 % faster, lockstep over Zenoh about
20 %). Their subscriptions, and the world's when every agent is such a task, are *inline*
(Zenoh's ``indirect=False``): a message is handed to its subscriber in the thread that
publishes it, not through zenoh-python's callback thread and a wake-up of the loop (about 36
us a message on one CPU, against 2 us). Each agent still declares its own subscriptions,
liveliness token and publishers, and seals what it sends with its own key, so the world sees
and trusts it exactly as it does a remote one. With a Zenoh configuration file naming a user
per robot (``dsd secure``), each task opens its own client session with its own credentials
instead.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from dsd.errors import DsdError
from dsd.limits import MAX_KEY_BYTES, read_limited
from dsd.outcome import format_ids
from dsd.record import Summary
from dsd.scenario import Scenario

from . import keys
from .auth import new_secret, robot_key, write_private
from .placement import CpuSpec, choose_cpus, confined
from .robot import BootCache, RobotAgent, warm_up
from .transport import ZenohBus, open_bus, sets_identity
from .world import World

__all__ = [
    "agent_main",
    "host_main",
    "new_run_id",
    "read_agent_key",
    "read_agent_keys",
    "run_distributed",
    "span",
    "write_agent_keys",
]

log = logging.getLogger("dsd.launch")


KEY_ENV = "DSD_AGENT_KEY"
KEYS_ENV = "DSD_AGENT_KEYS"  # a host's: "ROBOT=HEX" pairs separated by commas


def write_agent_keys(folder: Path, secret: bytes, n: int) -> list[Path]:
    """One key file per robot (hex, mode 0600) for agents started elsewhere."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    out = []
    for i in range(n):
        out.append(write_private(folder / f"robot_{i}.key", robot_key(secret, i).hex() + "\n"))
    return out


def read_agent_key(path: Path | None) -> bytes | None:
    """The key from ``--key-file``, else from $DSD_AGENT_KEY, else None."""
    if path is not None:
        text = _key_text(path, f"--key-file {path}")
    else:
        text = os.environ.get(KEY_ENV, "").strip()
    if not text:
        return None
    return _key_of(text, str(path) if path is not None else f"${KEY_ENV}")


def _key_text(path: Path, where: str) -> str:
    """A key file's text: a regular file of at most ``MAX_KEY_BYTES`` (a FIFO or a link to
    /dev/zero is refused in one line, not read)."""
    data = read_limited(path, max_bytes=MAX_KEY_BYTES, what=where)
    try:
        return data.decode("ascii").strip()
    except UnicodeDecodeError:
        raise DsdError(f"{where}: not a hex key") from None


def _key_of(text: str, where: str) -> bytes:
    try:
        key = bytes.fromhex(text.strip())
    except ValueError as err:
        raise DsdError(f"{where}: not a hex key") from err
    if len(key) != 32:
        raise DsdError(f"{where}: a key is 32 bytes (64 hex digits), got {len(key)}")
    return key


def read_agent_keys(robots: Sequence[int], folder: Path | None) -> dict[int, bytes]:
    """Each robot's key for a host of many agents: ``robot_<i>.key`` in ``folder`` (as
    ``dsd world`` writes them), else from $DSD_AGENT_KEYS (``i=hex,...``, as a launcher
    hands them over). A robot without one is an error that names it."""
    if folder is not None:
        out = {}
        for i in robots:
            path = folder / f"robot_{i}.key"
            out[i] = _key_of(_key_text(path, f"--keys {folder}: {path.name}"), str(path))
        return out
    given: dict[int, bytes] = {}
    for part in filter(None, os.environ.get(KEYS_ENV, "").split(",")):
        robot, sep, text = part.partition("=")
        if not sep or not robot.strip().isdigit():
            raise DsdError(f"${KEYS_ENV}: expected ROBOT=HEX pairs separated by commas")
        given[int(robot)] = _key_of(text, f"${KEYS_ENV} (robot {robot.strip()})")
    missing = [i for i in robots if i not in given]
    if missing:
        raise DsdError(
            f"--keys: required for robots {format_ids(missing)} (dsd world writes one per robot "
            f"into OUT/keys/; give that folder, or set ${KEYS_ENV})"
        )
    return {i: given[i] for i in robots}


def span(robots: Sequence[int]) -> str:
    """Robot ids as ``--robots`` takes them: ``0-24,30``."""
    ids = sorted(set(robots))
    parts: list[str] = []
    k = 0
    while k < len(ids):
        j = k
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        parts.append(str(ids[k]) if j == k else f"{ids[k]}-{ids[j]}")
        k = j + 1
    return ",".join(parts)


def split_hosts(robots: Sequence[int], hosts: int) -> list[list[int]]:
    """``robots`` in ``hosts`` contiguous runs of nearly equal size (no empty one)."""
    ids = list(robots)
    n = max(1, min(int(hosts), len(ids)))
    return [ids[len(ids) * h // n : len(ids) * (h + 1) // n] for h in range(n)]


_OWNER = "owner.pid"


def private_folder(base: Path | None = None) -> Path:
    """A new folder only this user can enter (mode 0700) for the run's Unix socket, with the
    pid of the process that owns it; folders left behind by a dead owner (SIGKILL skips every
    clean-up) are removed first."""
    root = Path(base or tempfile.gettempdir())
    remove_orphans(root)
    folder = Path(tempfile.mkdtemp(prefix="dsd-", dir=root))
    (folder / _OWNER).write_text(f"{os.getpid()}\n")
    return folder


def remove_orphans(root: Path) -> list[Path]:
    """Remove this user's ``dsd-*`` socket folders in ``root`` whose owner process is gone."""
    gone = []
    for folder in root.glob("dsd-*"):
        try:
            if folder.stat().st_uid != os.getuid():
                continue
            pid = int((folder / _OWNER).read_text().strip())
        except (OSError, ValueError):
            continue  # not ours, or not one of these folders
        try:
            os.kill(pid, 0)
            continue  # its owner still runs
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # a live process of another user
        shutil.rmtree(folder, ignore_errors=True)
        gone.append(folder)
    return gone


def new_run_id() -> str:
    return "r" + secrets.token_hex(6)


async def agent_main(
    *,
    connect: list[str],
    run: str,
    robot: int,
    zenoh_config: Path | None = None,
    bootstrap_timeout: float = 60.0,
    key: bytes | None = None,
    boots: BootCache | None = None,
    bus: ZenohBus | None = None,
) -> dict:
    """One agent with its own client session, which is always closed; or on ``bus``, a
    session of this process that it shares and leaves open."""
    own = None
    if bus is None:
        bus = own = await asyncio.to_thread(
            open_bus, mode="client", connect=connect, config_file=zenoh_config
        )
    try:
        return await RobotAgent(
            bus,
            run=run,
            robot=robot,
            bootstrap_timeout=bootstrap_timeout,
            key=key,
            boots=boots,
            inline=own is None,  # on the world's session: only the world talks to it
        ).run()
    finally:
        if own is not None:
            await asyncio.to_thread(own.close)


async def host_main(
    *,
    connect: list[str],
    run: str,
    robot_keys: Mapping[int, bytes],
    zenoh_config: Path | None = None,
    bootstrap_timeout: float = 60.0,
) -> dict[int, dict | BaseException]:
    """Many agents in one process (``dsd agent --robots``): each robot its own coroutine,
    state and key, all on one client session, which is always closed.

    One session, not one each: every session is a link to the world with its own threads
    and its own copy of each subscription's routing, so fifty of them in one process cost
    fifty of each for nothing; a shared session carries every agent's own subscriptions,
    tokens and publishers, and each agent declares and undeclares its own. The agents
    share the decoded map (:class:`~agents.robot.BootCache`) and the process's decision
    thread. One agent that fails does not stop the others: its entry is the error.
    """
    bus = await asyncio.to_thread(
        open_bus, mode="client", connect=connect, config_file=zenoh_config
    )
    boots = BootCache()
    out: dict[int, dict | BaseException] = {}

    async def one(robot: int) -> None:
        try:
            out[robot] = await RobotAgent(
                bus,
                run=run,
                robot=robot,
                bootstrap_timeout=bootstrap_timeout,
                key=robot_keys[robot],
                boots=boots,
            ).run()
        except asyncio.CancelledError:
            raise
        except Exception as err:  # the world sees this robot leave; the others go on
            out[robot] = err
            if isinstance(err, DsdError):
                log.error("agent %d failed: %s", robot, err)
            else:
                log.exception("agent %d failed", robot)

    try:
        async with asyncio.TaskGroup() as tg:
            for robot in sorted(robot_keys):
                tg.create_task(one(robot))
    finally:
        await asyncio.to_thread(bus.close)
    return out


_SHOWN_FAILURES = 3  # agent failures logged per run; the world's own error names the rest


async def _agent_task(
    connect: list[str],
    run: str,
    robot: int,
    cfg: Path | None,
    key: bytes | None,
    failures: list[int],
    boots: BootCache,
    bus: ZenohBus | None,
) -> None:
    try:
        await agent_main(
            connect=connect, run=run, robot=robot, zenoh_config=cfg, key=key, boots=boots, bus=bus
        )
    except asyncio.CancelledError:
        raise
    except Exception as err:  # one broken agent must not take the run down: the world sees
        failures.append(robot)  # it leave
        if len(failures) <= _SHOWN_FAILURES:
            if isinstance(err, DsdError):  # a user's problem (no route, ...): one line
                log.error("agent %d failed: %s", robot, err)
            else:
                log.exception("agent %d failed", robot)
        if len(failures) == _SHOWN_FAILURES + 1:
            log.error("more agents failed; not shown")


def agent_configs(world_config: Path | None, n: int) -> list[Path | None]:
    """The Zenoh configuration file of each agent started beside a world run with
    ``world_config``. A file that names a user or sets access control (``dsd secure``'s
    ``world.json5``) is the world's own: the agents take the ``robot_<i>.json5`` beside it,
    and without those the run is refused (they would connect as the world's user and be
    denied everything). Any other file (TLS settings, say) serves every agent."""
    if world_config is None:
        return [None] * n
    if not sets_identity(world_config):
        return [world_config] * n
    mine = [world_config.parent / f"robot_{i}.json5" for i in range(n)]
    missing = [p.name for p in mine if not p.is_file()]
    if missing:
        raise DsdError(
            f"--zenoh-config {world_config}: it gives a user or access control, which the "
            f"agents started here must not share; {missing[0]} is not beside it (dsd secure "
            "writes one per robot), or start the world with dsd world and each agent with "
            "its own file"
        )
    return list(mine)


class _Agents:
    """Starts and kills the agents of one run (the world's :class:`~agents.world.Actuator`).

    Tasks: one asyncio task per agent (kill = cancel, which undeclares its subscriptions
    and liveliness token, or closes its own session when it has one); they share one
    decoded map. Processes: one ``python -m agents.cli agent`` per agent, spawned, never
    forked (kill = SIGKILL of its process group). Hosts: ``hosts`` such processes, each
    running a contiguous share of the robots as tasks (``dsd agent --robots``); a robot of
    a host cannot be killed or started alone, so the faults that need that are refused
    before the run (:func:`run_distributed`)."""

    def __init__(
        self,
        mode: str,
        run: str,
        endpoint: list[str],
        cfgs: list[Path | None],
        secret: bytes,
        hosts: int = 1,
        shared: ZenohBus | None = None,
    ) -> None:
        self.secret = secret
        self.shared = shared  # the world's session, for agents as tasks without a config
        self.mode = mode
        self.run = run
        self.endpoint = endpoint
        self.cfgs = cfgs  # each agent's Zenoh configuration file (agent_configs)
        self.hosts = hosts
        self.failures: list[int] = []  # robots whose agent task failed
        self.tg: asyncio.TaskGroup | None = None
        self.tasks: dict[int, asyncio.Task[None]] = {}
        self.procs: dict[int, asyncio.subprocess.Process] = {}
        self.all_procs: list[asyncio.subprocess.Process] = []
        self.boots = BootCache()

    def _args(self, robots: Sequence[int]) -> list[str]:
        args = [sys.executable, "-m", "agents.cli", "agent", "--run", self.run]
        args += ["--robot", str(robots[0])] if len(robots) == 1 else ["--robots", span(robots)]
        for ep in self.endpoint:
            args += ["--connect", ep]
        cfg = self.cfgs[robots[0]]
        if cfg is not None:
            args += ["--zenoh-config", str(cfg)]
        return args

    async def _spawn(self, robots: Sequence[int]) -> None:
        # keys go by the environment, not the command line (which anyone can list)
        env = dict(os.environ)
        if len(robots) == 1:
            env[KEY_ENV] = robot_key(self.secret, robots[0]).hex()
        else:
            env[KEYS_ENV] = ",".join(f"{i}={robot_key(self.secret, i).hex()}" for i in robots)
        p = await asyncio.create_subprocess_exec(
            *self._args(robots), stdin=asyncio.subprocess.DEVNULL, start_new_session=True, env=env
        )
        for i in robots:
            self.procs[i] = p
        self.all_procs.append(p)

    async def start_all(self, robots: Sequence[int]) -> None:
        """The first agents, in robot order."""
        if self.mode == "hosts":
            for share in split_hosts(robots, self.hosts):
                await self._spawn(share)
        elif self.mode == "processes":
            for i in robots:
                await self._spawn([i])
        else:
            for i in robots:
                self.start(i)

    def start(self, robot: int) -> None:
        assert self.tg is not None
        if self.mode == "tasks":
            self.tasks[robot] = self.tg.create_task(
                _agent_task(
                    self.endpoint,
                    self.run,
                    robot,
                    self.cfgs[robot],
                    robot_key(self.secret, robot),
                    self.failures,
                    self.boots,
                    self.shared if self.cfgs[robot] is None else None,
                )
            )
        elif self.mode == "processes":
            self.tg.create_task(self._spawn([robot]))  # the task group keeps the task
        else:
            raise DsdError(f"robot {robot}: a host's agent cannot be started alone")

    def kill(self, robot: int) -> None:
        if self.mode == "tasks":
            t = self.tasks.pop(robot, None)
            if t is not None:
                t.cancel()
            return
        if self.mode == "hosts":
            raise DsdError(f"robot {robot}: a host's agent cannot be killed alone")
        p = self.procs.pop(robot, None)
        if p is not None and p.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)


async def run_distributed(
    scenario: Scenario,
    *,
    out: Path | None,
    clock: str,
    agents: str = "tasks",
    seed: int | None = None,
    listen: str = "tcp/127.0.0.1:0",
    zenoh_config: Path | None = None,
    run_id: str | None = None,
    on_ready: object = None,
    world_connect: list[str] | None = None,
    secret: bytes | None = None,
    cpus: CpuSpec = "auto",
    cpu_slot: int | None = None,
    hosts: int | None = None,
) -> tuple[Summary, World]:
    """Run ``scenario`` over Zenoh; returns the summary and the world (for its recorder).

    ``world_connect`` joins the world's router to an existing Zenoh network (other routers),
    e.g. to put several runs on one network or to let observers elsewhere watch.
    ``secret`` is the run's secret (:mod:`agents.auth`; default: a fresh random one): the
    agents started here get their keys from it; external agents need theirs handed over
    (:func:`write_agent_keys`).

    ``cpus`` (:mod:`agents.placement`): ``auto`` keeps a lockstep run with agents as tasks
    on one CPU (the ``cpu_slot``-th if given), ``all`` leaves the threads where they are, a
    collection of CPU numbers confines the run to those.

    ``agents``: ``tasks`` (in this process), ``processes`` (one each), ``hosts`` (``hosts``
    processes, default one per CPU this process may use but one, each running its share of
    the robots as tasks) or ``external`` (started by someone else, e.g. ``dsd agent``).

    Agents started here as processes or hosts reach the world through a Unix socket in a
    private folder (mode 0700) when no Zenoh configuration file is given; agents as tasks
    share the world's session (module docstring); ``listen`` stays open for observers and
    agents elsewhere.
    """
    if agents not in ("tasks", "processes", "hosts", "external"):
        raise ValueError(
            f"`agents` must be 'tasks', 'processes', 'hosts' or 'external', got {agents!r}"
        )
    if agents == "hosts":
        hosts = host_count(scenario, hosts, zenoh_config)
    chosen = choose_cpus(cpus, clock=clock, agents=agents, slot=cpu_slot)
    with confined(chosen):
        return await _run_distributed(
            scenario,
            out=out,
            clock=clock,
            agents=agents,
            seed=seed,
            listen=listen,
            zenoh_config=zenoh_config,
            run_id=run_id,
            on_ready=on_ready,
            world_connect=world_connect,
            secret=secret,
            cpus=chosen,
            hosts=hosts or 1,
        )


def host_count(scenario: Scenario, hosts: int | None, zenoh_config: Path | None) -> int:
    """How many agent hosts a run with ``agents="hosts"`` starts; the faults and Zenoh
    files a host cannot serve are refused here, each in one line."""
    needs = sorted({e.action for e in scenario.faults.events} & {"crash", "restart", "join"})
    if needs:
        raise DsdError(
            f"faults.robots: {', '.join(needs)} kill or start one robot's agent, which a host "
            "of many cannot do; run with --agents tasks or processes"
        )
    if zenoh_config is not None and sets_identity(zenoh_config):
        raise DsdError(
            f"--zenoh-config {zenoh_config}: it gives a user or access control, one per robot; "
            "a host of many agents has one session: run with --agents processes"
        )
    if hosts is None:
        # one CPU stays the world's: with a host on every CPU the hosts' decisions starve the
        # world's session, whose sends then wait for agents that cannot read (measured on 2
        # CPUs, 100 agents: p99 tick lag 0.56-0.66 s with 2 hosts, 3.4 ms with 1)
        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cpus = os.cpu_count() or 1
        hosts = max(1, cpus - 1)
    if hosts < 1:
        raise DsdError(f"--hosts must be at least 1, got {hosts}")
    return min(hosts, max(scenario.n_robots, 1))


def _run_on_network(bus: ZenohBus, run: str, settle: float = 1.0) -> bool:
    """Whether a world of ``run`` already holds its token on the network ``bus`` reaches.
    A session that connects elsewhere learns the network's tokens a moment after its link
    comes up (routers exchange their link state first): it keeps asking for ``settle`` s."""
    if not bus.wait_linked(5.0):
        return False  # nobody there (yet): nothing to clash with
    deadline = time.monotonic() + (settle if bus.connects else 0.0)
    while True:
        if bus.tokens(keys.world_alive(run), timeout=2.0):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def _fill_kernel_cache(world: World) -> None:
    """Take an agent's warm-up here, before any agent starts and before the world's join
    timeout runs: agent processes then load the compiled kernels from numba's cache instead
    of each compiling them, and agents that are tasks of this process find them loaded. On
    a fresh install, six agent processes compiling at once on 2 CPUs took over a minute, and
    none had joined when the world's join timeout (60 s) ran out; with agents as tasks, the
    README's first command failed so on a machine busy with four other processes (3 min)."""
    from dsd.build import decision_rule

    n, env = world.n, world.env_m  # the map the agents decide on (their bootstrap's)
    warm_up(env, decision_rule(world.sc, env), (n, n + 1))


async def _run_distributed(
    scenario: Scenario,
    *,
    out: Path | None,
    clock: str,
    agents: str,
    seed: int | None,
    listen: str,
    zenoh_config: Path | None,
    run_id: str | None,
    on_ready: object,
    world_connect: list[str] | None,
    secret: bytes | None,
    cpus: frozenset[int] | None,
    hosts: int,
) -> tuple[Summary, World]:
    run = run_id or new_run_id()
    cfgs = agent_configs(zenoh_config, scenario.n_robots) if agents != "external" else []
    sd = scenario.seed if seed is None else int(seed)
    # Same-host agents: a Unix socket is cheaper than TCP loopback per message, and only
    # this user can reach it.
    local: Path | None = None
    listens = [listen]
    if agents != "external" and zenoh_config is None and sys.platform != "win32":
        local = private_folder()
        listens.insert(0, f"unixsock-stream/{local / 'world.sock'}")
    try:
        wbus = await asyncio.to_thread(
            open_bus, mode="router", listen=listens, connect=world_connect, config_file=zenoh_config
        )
    except BaseException:
        if local is not None:
            shutil.rmtree(local, ignore_errors=True)
        raise
    hands: _Agents | None = None
    secret = new_secret() if secret is None else secret
    try:
        if await asyncio.to_thread(_run_on_network, wbus, run):
            # two worlds of one run would each take the other's robots for their own
            raise DsdError(
                f"--run-id {run}: a world of that run is already on this network; give "
                "another id (or none, for a random one)"
            )
        endpoint: list[str] = [listens[0]] if local is not None else []
        if agents != "external":
            hands = _Agents(
                agents,
                run,
                endpoint,
                cfgs,
                secret,
                hosts,
                shared=wbus if agents == "tasks" else None,
            )
        made = time.perf_counter()
        world = World(
            scenario,
            wbus,
            run=run,
            clock=clock,
            out=out,
            seed=sd,
            agents_mode=agents,
            actuator=hands,
            secret=secret,
            # every agent a task on this session: all the world hears is published here
            inline=agents == "tasks" and all(c is None for c in cfgs),
        )
        world.declare()
        world.endpoint = await asyncio.to_thread(wbus.locators)
        world.cpus = sorted(cpus) if cpus else None
        if local is None:
            endpoint.extend(world.endpoint)
        world.timing["map"] = time.perf_counter() - made
        if agents != "external":
            warm = time.perf_counter()
            await asyncio.to_thread(_fill_kernel_cache, world)
            world.timing["kernels"] = time.perf_counter() - warm
        if callable(on_ready):
            on_ready(world)
        async with asyncio.TaskGroup() as tg:
            wt = tg.create_task(world.run())
            if hands is not None:
                hands.tg = tg
                world.processes = hands.all_procs
                await hands.start_all(world.initial_robots())
        summary = wt.result()
        for p in hands.all_procs if hands is not None else []:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(p.wait(), 10.0)
        return summary, world
    finally:
        for p in hands.all_procs if hands is not None else []:
            if p.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(p.wait(), 5.0)
        await asyncio.to_thread(wbus.close)
        if local is not None:
            shutil.rmtree(local, ignore_errors=True)
