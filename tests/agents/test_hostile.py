"""A hostile peer on a run's key expressions changes nothing.

It publishes, where the world listens (``up/*``) and where the robots listen (``down/*``):
garbage bytes, truncated msgpack, a wrong schema version, NaN and out-of-map poses, an
oversized payload, well-formed messages with another robot's id, forged ticks and deliveries
and a flood of 10^5 messages. It has no keys; one part of the test also holds robot 1's key
(a compromised agent) and tries to speak as robot 2. The run must end exactly as without
the attack, with the drops counted.
"""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import msgpack
import pytest

from agents import keys
from agents.auth import seal_counted
from agents.launch import run_distributed
from agents.messages import MAX_MESSAGE_BYTES, Decided, Deliver, Pose, Stop, Tick, encode
from agents.transport import open_bus
from agents.world import World
from dsd import load_scenario, run_scenario_reference
from tests.agents.helpers import until_iteration
from tests.agents.test_virtual import _behaviour
from tests.conftest import SCENARIOS

FLOOD = 100_000
REPLAYS = 100_000


def payloads(n: int) -> list[bytes]:
    good = encode(Pose(0, 1, 1, 1.0, (3, 3), (1.0, 1.0)))
    nan_pose = msgpack.packb(
        {
            "v": 1,
            "t": "pose",
            "robot": 0,
            "seq": 9,
            "k": 1,
            "time": 1.0,
            "cell": [3, 3],
            "xy": [float("nan"), 1.0],
        }
    )
    return [
        b"",
        b"\x00\xffgarbage",
        good[: len(good) // 2],  # truncated msgpack
        msgpack.packb({"v": 99, "t": "pose", "robot": 0}),  # a schema from the future
        nan_pose,
        encode(Pose(0, 10**6, 1, 1.0, (10**5, 10**5), (1e9, -1e9))),  # out of the map
        b"\x00" * (MAX_MESSAGE_BYTES + 1),  # oversized
        encode(Tick(10**6, 1e6, (1, 1), (0.1, 0.1))),  # "you are in a corner now"
        encode(Deliver(1, 1.0, tuple((j, 10**9, 1, 1.0, (1, 1), (0.1, 0.1)) for j in range(n)))),
        encode(Stop("a stranger says stop")),
    ]


def _pace(i: int) -> None:
    """At most about 50 000 messages a second. At full speed, on a 2-core machine, a flood
    can starve agent processes past their 1 s liveliness lease (seen once in four runs):
    an attack on the CPU, not on the protocol this test is about."""
    if i % 1000 == 999:
        time.sleep(0.02)


def attack(world: World, done: threading.Event) -> None:
    """A client session with no keys (and, first, robot 1's key)."""
    bus = open_bus(mode="client", connect=world.endpoint)
    try:
        run, n = world.run_id, world.n
        # liveliness tokens that spell a robot's id another way: declared, then withdrawn,
        # they used to make the world mark the real robots crashed
        fakes = [f"dsd/{run}/alive/0{i}" for i in range(n)]
        fakes += [f"dsd/{run}/alive/{chr(0x0660 + i)}" for i in range(n)]  # Arabic-Indic
        fakes += [f"dsd/{run}/alive/{i}/x" for i in range(n)]
        tokens = []
        for k in fakes:
            try:
                tokens.append(bus.token(k))
            except Exception:  # a key Zenoh itself refuses is no attack vector
                pass
        until_iteration(world, 3)
        for t in tokens:
            t.undeclare()
        for data in payloads(n):
            for i in range(n):
                bus.publish(keys.up(run, i), data)
                bus.publish(keys.down(run, i), data)
        # a compromised robot 1 tries to speak as robot 2, and for the world to robot 2
        assert world.keys is not None
        k1 = world.keys[1]
        as2 = encode(Pose(2, 2**40, 1, 1.0, (5, 5), (2.0, 2.0)))
        bus.publish(keys.up(run, 2), seal_counted(k1, keys.up(run, 2), 2**40, as2))
        bus.publish(
            keys.down(run, 2), seal_counted(k1, keys.down(run, 2), 2**40, encode(Stop("bye")))
        )
        # claims id 2 inside, with a counter that would shut robot 1 out were it taken
        bus.publish(keys.up(run, 1), seal_counted(k1, keys.up(run, 1), 2**40, as2))
        # ... and, as itself, that it stands elsewhere, with a sequence number so high that
        # it would also shut out robot 1's real poses as replays if it were taken
        until_iteration(world, 5)
        k = world.k
        lie = encode(Pose(1, 2**41, k, float(k), (5, 5), (2.0, 2.0)))
        bus.publish(keys.up(run, 1), seal_counted(k1, keys.up(run, 1), 2**41, lie))
        junk = encode(Pose(1, 2**40, 1, 1.0, (5, 5), (2.0, 2.0)))
        for i in range(FLOOD // 2):
            bus.publish(keys.down(run, 0), junk)
            bus.publish(keys.up(run, 0), junk)
            _pace(i)
        # replays: genuine, correctly tagged messages captured off the wire and sent again
        # and again (they used to be queued before being found old, and a flood of them
        # pushed real ticks out of the agents' mailboxes)
        captured: list[tuple[str, bytes]] = []
        lock = threading.Lock()

        def grab(k: str, data: bytes) -> None:
            with lock:
                if len(captured) < 64:
                    captured.append((k, data))

        sub_d = bus.subscribe(f"dsd/{run}/down/*", grab)
        sub_u = bus.subscribe(f"dsd/{run}/up/*", grab)
        deadline = time.monotonic() + 30
        while len(captured) < 64 and time.monotonic() < deadline:
            time.sleep(0.01)
        sub_d.undeclare()
        sub_u.undeclare()
        with lock:
            replays = list(captured)
        assert replays
        for i in range(REPLAYS):
            k, data = replays[i % len(replays)]
            bus.publish(k, data)
            _pace(i)
    finally:
        bus.close()
        done.set()


@pytest.mark.slow
@pytest.mark.asyncio
@pytest.mark.parametrize("agents", ["tasks", "processes"])
async def test_a_hostile_peer_changes_nothing(agents: str) -> None:
    sc = load_scenario(SCENARIOS / "paper_office.yaml")
    ref, run, env = run_scenario_reference(sc, None)
    done = threading.Event()
    threads: list[threading.Thread] = []

    def start(world: World) -> None:
        t = threading.Thread(target=attack, args=(world, done), daemon=True)
        threads.append(t)
        t.start()

    summary, world = await run_distributed(
        sc, out=None, clock="lockstep", on_ready=start, agents=agents
    )
    await asyncio.to_thread(done.wait, 120)
    assert done.is_set()
    assert summary.H == ref.H  # the deployment is exactly the one without the attack
    assert [[env.cell_of(p) for p in pts] for pts in world.recorder.positions] == run.cells
    m = summary.extra["messages"]
    assert summary.finished and sorted(summary.extra["byes"]) == list(range(world.n))
    assert m["world_unauthenticated"] > 0 and m["agent_unauthenticated"] > 0
    assert m["world_dropped"].get("spoofed", 0) >= 1
    assert m["world_dropped"].get("misreported", 0) >= 1
    assert summary.extra["crashes"] == []
    # replays never reached a mailbox, and no mailbox lost anything
    assert m["world_replayed_before_queue"] + m["agent_replayed_before_queue"] > 0
    assert m["agent_mailbox_dropped"] == 0 and m["world_mailbox_dropped"] == 0
    assert m["world_dropped"].get("bad_key", 0) >= world.n  # the fake tokens, counted
    assert summary.collisions == 0 and summary.interferences == 0


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_held_token_does_not_hide_a_real_crash() -> None:
    # issue 16, item 2: a keyless peer holds the exact token dsd/<run>/alive/3 while robot
    # 3's agent process is SIGKILLed. The world used to keep waiting for it (two step
    # timeouts per iteration, crashes: []); its heartbeat is what counts now.
    import os
    import signal

    sc = load_scenario(SCENARIOS / "maze.yaml")
    done = threading.Event()
    killed: list[float] = []

    def attack(world: World) -> None:
        bus = open_bus(mode="client", connect=world.endpoint)
        try:
            tok = bus.token(keys.alive(world.run_id, 3))
            until_iteration(world, 5, poll=0.005)
            procs = world.processes  # type: ignore[attr-defined]
            os.kill(procs[3].pid, signal.SIGKILL)
            killed.append(time.monotonic())
            while world.state[3] == "up" and not done.wait(0.005):
                pass
            # how long the masked crash took to find (printed, not asserted: a figure for
            # the README, which a loaded machine stretches)
            print(f"masked crash found after {time.monotonic() - killed[0]:.2f} s")
            while not done.wait(0.05):
                pass
            tok.undeclare()
        finally:
            bus.close()

    def start(world: World) -> None:
        threading.Thread(target=attack, args=(world,), daemon=True).start()

    try:
        summary, _world = await run_distributed(
            sc, out=None, clock="lockstep", agents="processes", on_ready=start
        )
    finally:
        done.set()
    crashes = summary.extra["crashes"]
    assert [c["robot"] for c in crashes] == [3] and crashes[0]["cause"] == "heartbeat lost"
    assert summary.extra["timeouts"] == 0  # found dead before any 10 s step timeout
    assert summary.outcome == "converged" and summary.collisions == 0
    assert [r["robot"] for r in summary.extra["final"] if not r["alive"]] == [3]


def test_the_lockstep_and_virtual_clocks_give_a_slow_agent_a_longer_lease() -> None:
    from agents.channel import Channel
    from agents.world.roster import BEAT_LEASE, WAITED_BEAT_LEASE, Roster

    sc = load_scenario(SCENARIOS / "maze.yaml")
    for lease in (BEAT_LEASE, WAITED_BEAT_LEASE):
        ch = Channel(sc.faults, lockstep=True, seed=0, n=sc.n_robots)
        r = Roster(
            sc.n_robots, sc.faults, join_timeout=1, actuator=None, channel=ch, beat_lease=lease
        )
        r.hello.update(range(sc.n_robots))
        quiet = time.monotonic() - 1.5  # robot 0 silent for 1.5 s, the others just heard
        for i in range(sc.n_robots):
            r.heard[i] = quiet if i == 0 else time.monotonic()
        r._beat_checked = time.monotonic()  # the world's loop was not held up
        assert r.lost_heartbeats() == ([0] if lease == BEAT_LEASE else [])


@pytest.mark.slow
@pytest.mark.asyncio
async def test_a_decided_whose_pose_lies_is_dropped_command_and_all(tmp_path: Path) -> None:
    """Under the virtual clock a robot answers ``decide`` with its pose and its command in
    one message. A compromised robot 1 sends one whose pose is not what it was told, with a
    link counter and sequence numbers so high that, were its command taken, robot 1's real
    messages would all be refused as replays: the run is the one without it (the virtual
    clock replays bit for bit), the drop counted."""
    sc = load_scenario(
        SCENARIOS / "paper_simple_room.yaml", ["runtime.settle_time=2.0", "runtime.max_time=300"]
    )
    await run_distributed(sc, out=tmp_path / "clean", clock="virtual")
    sent = threading.Event()

    def start(world: World) -> None:
        def lie() -> None:
            bus = open_bus(mode="client", connect=world.endpoint)
            try:
                until_iteration(world, 20)
                assert world.keys is not None
                key, k = keys.up(world.run_id, 1), world.k
                msg = Decided(1, 2**41, k, float(k), (5, 5), (2.0, 2.0), (5, 6), "gradient")
                bus.publish(key, seal_counted(world.keys[1], key, 2**41, encode(msg)))
                sent.set()
            finally:
                bus.close()

        threading.Thread(target=lie, daemon=True).start()

    s, _ = await run_distributed(sc, out=tmp_path / "attacked", clock="virtual", on_ready=start)
    assert sent.is_set()
    assert s.extra["messages"]["world_dropped"].get("misreported", 0) == 1
    clean, attacked = _behaviour(tmp_path / "clean"), _behaviour(tmp_path / "attacked")
    assert attacked[0] == clean[0]  # the trajectories, byte for byte
    for summary in (clean[1], attacked[1]):
        summary["messages"].pop("world_dropped")
    assert attacked[1] == clean[1]
