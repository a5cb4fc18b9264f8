"""The ``dsd`` command line: the library's commands plus the distributed runtime's.

Every command is in :data:`COMMANDS`; ``python -m agents.cli`` with no arguments, or
:func:`dsd.cli.usage` of that list, prints one usage line for each (the README's list is
checked against it by a test). ``dsd run`` uses the Zenoh engine unless ``--engine
reference``; ``dsd compare`` uses the reference engine unless ``--engine zenoh``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
import time
from collections.abc import Coroutine, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from dsd import cli as core_cli
from dsd.clocks import clock_spec
from dsd.errors import DsdError
from dsd.limits import MAX_ROBOTS, check_count
from dsd.record import Summary

from .world.clocks import CLOCKS

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from dsd.environment import Environment
    from dsd.scenario import Scenario

    from .world import World

__all__ = ["COMMANDS", "main"]


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        help="a Zenoh JSON5 configuration to start from (TLS, auth, ACL, ...)",
    )


T = TypeVar("T")


def _run_async(coro: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(coro)``, with SIGTERM cancelling it as Ctrl-C does (results written,
    then KeyboardInterrupt, exit 130), whether or not SIGINT is ignored (a background job
    of a script ignores it, and then asyncio does not handle it at all)."""

    async def main() -> T:
        task = asyncio.current_task()
        assert task is not None
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, task.cancel)
        return await coro

    try:
        return asyncio.run(main())
    except asyncio.CancelledError:
        raise KeyboardInterrupt from None


def _endpoint(text: str) -> str:
    """``--listen`` / ``--connect``: checked before anything runs or is written."""
    from .transport import endpoint_problem

    bad = endpoint_problem(text)
    if bad:
        raise argparse.ArgumentTypeError(bad)
    return text


def _print_result(summary: Summary, out: Path) -> None:
    state = (
        f"at rest after {summary.iterations_to_converge} iterations"
        if summary.converged and summary.iterations_to_converge is not None
        else ("at rest" if summary.converged else f"not at rest ({summary.stop_reason})")
    )
    msgs = summary.extra.get("messages", {})
    print(
        f"dsd: {state}; H* {summary.H[0]:.4g} -> {summary.H_final:.4g}; collisions "
        f"{summary.collisions}; interferences {summary.interferences}; messages sent "
        f"{msgs.get('sent', 0)}, delivered {msgs.get('delivered', 0)}, lost "
        f"{msgs.get('lost', 0)}"
    )
    late = summary.extra.get("timeouts", 0)
    if late:  # a robot that did not answer in time stayed where it was that iteration
        print(
            f"dsd: {late} robot message{'s' if late != 1 else ''} missed the step timeout "
            "(runtime.step_timeout): "
            "those robots stayed where they were, so this run is not the one its clock "
            "reproduces (under lockstep, the reference run)"
        )
    print(f"dsd: results in {out}/")
    print(f"dsd: outcome: {core_cli.summary_outcome_line(summary)}")


def _distributed(
    args: argparse.Namespace, agents: str, on_ready: object = None, secret: bytes | None = None
) -> int:
    """Load, run over Zenoh, write figures, print the outcome (``dsd run`` and ``dsd world``)."""
    from dsd.results import write_figures
    from dsd.scenario import load_scenario

    from .launch import agent_configs, run_distributed
    from .placement import parse_cpus

    began = core_cli.process_age()
    cpus = parse_cpus(getattr(args, "cpus", "auto"))  # a bad --cpus fails before anything runs
    sc = load_scenario(args.scenario, getattr(args, "set", ()))
    if agents != "external":
        agent_configs(args.zenoh_config, sc.n_robots)  # a file the agents cannot use fails here
    out = Path(args.out) if args.out else Path("runs") / sc.name
    core_cli.prepare_out(out, args.force)
    if agents != "external":  # the agents decide here
        core_cli.note_compiling()
    clock = args.clock or sc.runtime.clock
    if agents != "external":
        print(
            f"dsd: running {sc.name} ({sc.n_robots} robots) over Zenoh, {clock} clock, "
            f"agents as {agents}, into {out}/",
            flush=True,
        )
    worlds: list[World] = []

    bar = core_cli.Progress("dsd: running")

    def ready(world: World) -> None:
        worlds.append(world)
        world.recorder.progress = core_cli.run_progress(bar, clock)
        if callable(on_ready):
            on_ready(world)

    started = time.time()
    try:
        summary, world = _run_async(
            run_distributed(
                sc,
                out=out,
                clock=clock,
                agents=agents,
                seed=args.seed,
                listen=args.listen,
                zenoh_config=args.zenoh_config,
                run_id=args.run_id,
                on_ready=ready,
                secret=secret,
                cpus=cpus,
                hosts=getattr(args, "hosts", None),
            )
        )
        bar.done()
    except KeyboardInterrupt:
        bar.done()
        # the world wrote summary.json and trajectories.csv as they stand; the figures of
        # the run so far go beside them (not the GIF or the recording: a Ctrl-C asks to stop)
        w = worlds[0] if worlds else None
        if w is not None and w.summary is not None and w.recorder.positions:
            print(
                f"dsd: interrupted; writing the figures of the run so far into {out}/",
                file=sys.stderr,
                flush=True,
            )
            write_figures(
                w.env,
                out,
                w.summary,
                w.recorder.positions,
                sc.robots.radius,
                sc.method,
                getattr(args, "figures", ()),
                final=w.env_now,
            )
        raise
    rec = world.recorder
    # the environment in force at each recorded sample, where the world changes
    in_force = (lambda k: world.truth_at(rec.times[k])) if world.world.changes else None
    drawn = time.perf_counter()
    write_figures(
        world.env,
        out,
        summary,
        rec.positions,
        sc.robots.radius,
        sc.method,
        getattr(args, "figures", ()),
        final=world.env_now,
    )
    drawn = time.perf_counter() - drawn
    extra: list[tuple[str, float]] = []
    if getattr(args, "animate", False) and rec.positions:
        gif = time.perf_counter()
        from dsd.animate import write_gif

        write_gif(
            world.env,
            out / "deployment.gif",
            rec.positions,
            sc.robots.radius,
            method=sc.method,
            times=None if clock_spec(clock).stepped else rec.times,
            alive=rec.alive,
            H=summary.H,
            name=sc.name,
            progress=core_cli.Progress("dsd: drawing deployment.gif"),
            world=in_force,
        )
        extra.append(("deployment.gif", time.perf_counter() - gif))
    recorded = time.perf_counter()
    core_cli.write_recording(
        getattr(args, "mcap", None),
        world.env,
        rec.positions,
        summary,
        sc.robots.radius,
        sc.method,
        started=started,
        scenario=sc.file,
        times=None if clock_spec(clock).stepped else rec.times,
        alive=rec.alive,
        modes=rec.modes,
        world=in_force,
    )
    if getattr(args, "mcap", None):
        extra.append(("the recording", time.perf_counter() - recorded))
    _print_result(summary, out)
    if agents != "external":
        print(core_cli.timing_line(_parts(world, summary, drawn) + extra, started=began))
    return 0 if summary.finished else 1


def _parts(world: World, summary: Summary, figures: float) -> list[tuple[str, float]]:
    """The parts of a run's wall time the timing line names."""
    loop = float(summary.extra.get("loop_s", 0.0))
    what = "the run"
    ht = summary.extra.get("H_t") or ()
    if not world.spec.stepped and ht and loop > 0:
        what = f"the run ({ht[-1]:.1f} s simulated, {ht[-1] / loop:.1f} per wall second)"
    parts = [("the map and world", world.timing.get("map", 0.0))]
    if "kernels" in world.timing:
        parts.append(("loading kernels", world.timing["kernels"]))
    return [*parts, (what, loop), ("figures", figures)]


def _cmd_run(args: argparse.Namespace) -> int:
    if args.engine == "reference":
        return core_cli.run_reference(args)

    def ready(world: World) -> None:
        # where an observer finds the run: the endpoint actually bound (port 0 picks one)
        eps = [e for e in world.endpoint if not e.startswith("unixsock")] or world.endpoint
        print(
            f"dsd: world of run {world.run_id} listening on {' '.join(eps)} "
            f"(dsd watch --connect {eps[0]} --run {world.run_id})",
            flush=True,
        )

    return _distributed(args, args.agents, ready)


_AGENT_LINES = 20  # `dsd world` prints one line per agent up to this many


def _cmd_world(args: argparse.Namespace) -> int:
    from dsd.scenario import load_scenario

    from .auth import new_secret
    from .launch import span, split_hosts, write_agent_keys

    sc = load_scenario(args.scenario, getattr(args, "set", ()))
    out = Path(args.out) if args.out else Path("runs") / sc.name
    core_cli.prepare_out(out, args.force)
    secret = new_secret()
    key_files = write_agent_keys(out / "keys", secret, sc.n_robots)

    def ready(world: World) -> None:
        ep = f"--connect {world.endpoint[0]} --run {world.run_id}"
        print(
            f"dsd: world of run {world.run_id} listening on {' '.join(world.endpoint)}; "
            f"waiting for {world.n} agents (hand each its key file):",
            flush=True,
        )
        for i in range(min(world.n, _AGENT_LINES)):
            print(f"  dsd agent {ep} --robot {i} --key-file {key_files[i]}", flush=True)
        if world.n > _AGENT_LINES:
            print(
                f"  ... and so on to --robot {world.n - 1} (--key-file {key_files[0].parent}/"
                "robot_I.key)",
                flush=True,
            )
        if world.n > 1:
            print("or many agents per host, for instance on two hosts:", flush=True)
            for share in split_hosts(range(world.n), 2):
                print(
                    f"  dsd agent {ep} --robots {span(share)} --keys {key_files[0].parent}",
                    flush=True,
                )

    return _distributed(args, "external", ready, secret=secret)


def _cmd_agent(args: argparse.Namespace) -> int:
    from .launch import KEY_ENV, agent_main, host_main, read_agent_key, read_agent_keys, span
    from .placement import parse_ranges

    if not args.run:
        raise DsdError("--run RUN_ID is required (the world prints it when it starts)")
    if (args.robot is None) == (args.robots is None):
        raise DsdError("give --robot I (one agent) or --robots LIST (many, e.g. 0-49 or 0,3,5-9)")
    if args.robots is not None:
        try:
            robots = parse_ranges(args.robots, below=MAX_ROBOTS)
        except ValueError:
            raise DsdError(
                f"--robots must be robot numbers below {MAX_ROBOTS} (dsd.limits) such as "
                f"'0-49' or '0,3,5-9', got {args.robots!r}"
            ) from None
        if args.key_file is not None:
            raise DsdError("--key-file holds one robot's key; with --robots give --keys FOLDER")
        keys = read_agent_keys(robots, args.keys)
        core_cli.note_compiling()
        res = _run_async(
            host_main(
                connect=args.connect,
                run=args.run,
                robot_keys=keys,
                zenoh_config=args.zenoh_config,
                bootstrap_timeout=args.timeout,
            )
        )
        failed = [i for i, r in res.items() if isinstance(r, BaseException)]
        done = [i for i in robots if i not in failed]
        total: dict[str, int] = {}
        for i in done:
            for k, v in res[i].items():  # type: ignore[union-attr]
                total[k] = total.get(k, 0) + int(v)
        print(f"dsd: agents {span(done) or '(none)'} done: {total}", flush=True)
        if failed:
            print(f"dsd: agents {span(failed)} failed (see above)", flush=True)
        return 1 if failed else 0
    if args.keys is not None:
        path = args.keys / f"robot_{args.robot}.key"
        key = read_agent_key(path)
    else:
        key = read_agent_key(args.key_file)
    if key is None:
        # a world always authenticates its robots: without a key an agent would take any
        # answer to its map query (a stranger's, say) and then wait for ever
        raise DsdError(
            "--key-file: required (dsd world writes one per robot into OUT/keys/ and prints "
            f"it; or set ${KEY_ENV} to the key's hex)"
        )
    core_cli.note_compiling()
    stats = _run_async(
        agent_main(
            connect=args.connect,
            run=args.run,
            robot=args.robot,
            zenoh_config=args.zenoh_config,
            bootstrap_timeout=args.timeout,
            key=key,
        )
    )
    print(f"dsd: agent {args.robot} done: {stats}", flush=True)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    if args.engine == "reference":
        return core_cli.compare_command(args, core_cli.reference_runner(args.force), "iterations")
    from dsd.results import write_figures

    from .launch import run_distributed

    clock = args.clock

    def run(sc: Scenario, out: Path) -> tuple[Summary, list[NDArray[np.float64]], Environment]:
        core_cli.prepare_out(out, args.force)
        summary, world = _run_async(
            run_distributed(sc, out=out, clock=clock or sc.runtime.clock, agents=args.agents)
        )
        pos = world.recorder.positions
        write_figures(
            world.env, out, summary, pos, sc.robots.radius, sc.method, final=world.env_now
        )
        return summary, pos, world.env

    return core_cli.compare_command(args, run, clock_spec(clock).unit if clock else "s")


def _cmd_watch(args: argparse.Namespace) -> int:
    from .watch import watch

    out = Path(args.out) if args.out else None
    res = watch(
        connect=args.connect,
        run=args.run,
        out=out,
        fps=args.fps,
        seconds=args.seconds,
        gif=not args.no_gif,
        zenoh_config=args.zenoh_config,
        on_ready=lambda run, n: print(f"dsd: watching run {run} ({n} robots)", flush=True),
        wait=args.wait,
        foxglove_port=args.foxglove,
        on_waiting=lambda what: print(f"dsd: {what}", flush=True),
        on_serving=lambda port: print(
            f"dsd: Foxglove live view on ws://127.0.0.1:{port} (in Foxglove: Open connection, "
            "Foxglove WebSocket)",
            flush=True,
        ),
    )
    where = f"; {res['gif']}" if res["gif"] else ""
    print(
        f"dsd: watched run {res['run']}: {res['states']} states, {res['frames']} frames"
        f"{', the run ended' if res['ended'] else ''}{where}"
    )
    return 0


def _cmd_secure(args: argparse.Namespace) -> int:
    from dsd.scenario import load_scenario

    from .secure import write_secure_configs

    n = load_scenario(args.scenario).n_robots if args.scenario else args.robots
    if n is None or n < 1:
        raise DsdError("give a SCENARIO or --robots N")
    check_count(n, most=MAX_ROBOTS, what="--robots")  # before a file is written
    files = write_secure_configs(Path(args.out), n)
    print(f"dsd: wrote {len(files)} files into {args.out}/ for {n} robots:")
    print(f"  dsd world ... --zenoh-config {files['world']}")
    print(f"  dsd agent ... --robot I --zenoh-config {Path(args.out) / 'robot_I.json5'}")
    print(f"  dsd watch ... --zenoh-config {files['observer']}")
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    from dsd.sweep import load_sweep

    from .experiment import run_sweep

    sweep = load_sweep(args.sweep, args.set)
    out = Path(args.out)
    n = len(sweep.runs) + len(sweep.baselines)
    print(
        f"dsd: sweep {sweep.name}: {len(sweep.runs)} runs ({len(sweep.runs) // sweep.repetitions}"
        f" points x {sweep.repetitions} seeds) + {len(sweep.baselines)} fault-free baselines = "
        f"{n}, {f'on the cluster {args.cluster}' if args.cluster else f'{args.jobs} at a time'}"
        f", into {out}/",
        flush=True,
    )
    res = run_sweep(sweep, out, jobs=args.jobs, force=args.force, cluster=args.cluster)
    print(
        f"dsd: {res['finished']} of {res['runs']} runs finished, {len(res['failed'])} failed; "
        f"tables in {out}/ (runs.csv, summary.md, sweep_*.png)"
    )
    return 1 if res["failed"] else 0


def _add_run(p: argparse.ArgumentParser) -> None:
    core_cli.add_run(p, engines=("zenoh", "reference"))
    p.add_argument(
        "--clock",
        choices=list(CLOCKS),
        default=None,
        help="default: the scenario's runtime.clock (lockstep)",
    )
    p.add_argument(
        "--agents",
        choices=["tasks", "processes", "hosts"],
        default="tasks",
        help="agents as asyncio tasks in this process, one OS process each, or tasks of "
        "--hosts processes",
    )
    p.add_argument(
        "--hosts",
        type=int,
        default=None,
        metavar="N",
        help="with --agents hosts: how many agent processes (default: one per CPU but one)",
    )
    p.add_argument(
        "--seed", type=core_cli.seed_arg, default=None, help="default: the scenario's seed"
    )
    p.add_argument(
        "--listen",
        type=_endpoint,
        default="tcp/127.0.0.1:0",
        help="the world's endpoint (default: loopback, any free port)",
    )
    p.add_argument("--run-id", default=None, help="default: a random id")
    p.add_argument(
        "--cpus",
        default="auto",
        help="CPUs this run's process keeps to: auto (default: one CPU for a lockstep run "
        "with agents as tasks, which is sequential; else no change), all, or e.g. 0,2 or 0-3",
    )
    _zenoh_args(p)


def _add_world(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario")
    p.add_argument("--listen", type=_endpoint, required=True, help="e.g. tcp/10.0.0.1:7447")
    p.add_argument("--clock", choices=list(CLOCKS), default=None)
    p.add_argument("--seed", type=core_cli.seed_arg, default=None)
    p.add_argument("--run-id", default=None)
    p.add_argument("--out", default=None)
    p.add_argument("--force", action="store_true")
    p.add_argument("--animate", action="store_true", help="also write deployment.gif")
    core_cli.add_figures(p)
    p.add_argument("--mcap", type=Path, default=None, metavar="FILE", help="MCAP recording")
    core_cli.add_set(p)
    _zenoh_args(p)


def _add_agent(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect", type=_endpoint, action="append", required=True, help="the world's endpoint"
    )
    p.add_argument("--robot", type=int, default=None, help="this agent's robot")
    p.add_argument(
        "--robots",
        default=None,
        metavar="LIST",
        help="many agents in this process, e.g. 0-49 or 0,3,5-9 (one session, one map)",
    )
    p.add_argument("--run", default=None, help="the run id the world printed")
    p.add_argument(
        "--timeout", type=float, default=60.0, help="seconds to wait for the world to answer"
    )
    p.add_argument(
        "--key-file",
        type=Path,
        default=None,
        help="this robot's key, as written by dsd world (default: $DSD_AGENT_KEY)",
    )
    p.add_argument(
        "--keys",
        type=Path,
        default=None,
        metavar="FOLDER",
        help="the folder of robot_<i>.key files dsd world writes (OUT/keys); default for "
        "--robots: $DSD_AGENT_KEYS",
    )
    _zenoh_args(p)


def _add_compare(p: argparse.ArgumentParser) -> None:
    core_cli.add_compare(p, engines=("reference", "zenoh"))
    p.add_argument("--clock", choices=list(CLOCKS), default=None)
    p.add_argument("--agents", choices=["tasks", "processes"], default="tasks")


def _add_watch(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect", type=_endpoint, action="append", required=True, help="the world's endpoint"
    )
    p.add_argument("--run", default=None, help="run id (default: the only run there)")
    p.add_argument("--out", default=None, help="write PNG frames and watch.gif here")
    p.add_argument("--fps", type=float, default=4.0, help="frames per second at most")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long")
    p.add_argument("--no-gif", action="store_true", help="PNG frames only")
    p.add_argument(
        "--wait", type=float, default=30.0, help="seconds to wait for a run to appear (30)"
    )
    p.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="serve the run to Foxglove over WebSocket on 127.0.0.1:PORT (8765; 0: any free)",
    )
    _zenoh_args(p)


def _add_new(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help="scenario name: writes NAME.yaml")
    p.add_argument("--map", type=Path, default=None, help="a ROS map YAML or an image")
    p.add_argument("--resolution", type=float, default=None, help="m/px, for an image map")
    p.add_argument("--robots", type=int, default=4, help="how many robots (4)")
    p.add_argument("--out", default=".", help="folder to write into (the current one)")


def _cmd_new(args: argparse.Namespace) -> int:
    from dsd.template import write_new

    path = write_new(
        args.name,
        Path(args.out),
        map_file=args.map,
        resolution=args.resolution,
        robots=args.robots,
    )
    print(f"dsd: wrote {path}; run it with: dsd run {path}")
    return 0


def _add_schema(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None, help="write it to this file (default: print)")


def _cmd_schema(args: argparse.Namespace) -> int:
    import json

    from dsd.scenario_schema import scenario_schema

    text = json.dumps(scenario_schema(), indent=2)
    if args.out is None:
        print(text)
    else:
        args.out.write_text(text + "\n", encoding="utf-8")
        print(f"dsd: wrote {args.out} (yaml-language-server: $schema={args.out})")
    return 0


def _add_secure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario (for its robot count)")
    p.add_argument("--robots", type=int, default=None, help="robot count, without a scenario")
    p.add_argument("--out", required=True, help="folder for the configs and credentials")


def _add_experiment(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep YAML file")
    p.add_argument("--out", required=True, help="results folder (resumed if it holds this sweep)")
    p.add_argument("--jobs", type=int, default=1, help="runs at a time (processes)")
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run on a Dask distributed cluster: a scheduler's address (tcp://host:8786) or "
        "local:N (N workers started here); needs pip install 'dsd[cluster]'",
    )
    p.add_argument(
        "--force", action="store_true", help="start over a folder that holds a different sweep"
    )
    core_cli.add_set(p)


_INSPECT, _RUN, _COMPARE = core_cli.LIBRARY_COMMANDS
Command = core_cli.Command

#: every ``dsd`` command, in the order ``--help`` lists them (the one list; the parser is
#: built from it by :func:`dsd.cli.build_parser`)
COMMANDS: tuple[core_cli.Command, ...] = (
    Command("new", "write a commented scenario that runs as it is", _add_new, _cmd_new),
    Command("schema", "print the JSON Schema of scenario files", _add_schema, _cmd_schema),
    _INSPECT,
    Command(_RUN.name, _RUN.help, _add_run, _cmd_run),
    Command("world", "run the world alone; agents join from elsewhere", _add_world, _cmd_world),
    Command("agent", "run one robot agent against a world", _add_agent, _cmd_agent),
    Command(_COMPARE.name, _COMPARE.help, _add_compare, _cmd_compare),
    Command(
        "experiment",
        "run a sweep of scenarios (faults, robots, weights, seeds)",
        _add_experiment,
        _cmd_experiment,
    ),
    Command("watch", "draw a running deployment live (a pure observer)", _add_watch, _cmd_watch),
    Command(
        "secure",
        "write Zenoh configs with user/password auth and access control",
        _add_secure,
        _cmd_secure,
    ),
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dsd`` console script."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return core_cli.main(argv, commands=COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
