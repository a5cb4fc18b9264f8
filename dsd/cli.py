"""The library's commands, and the one place a ``dsd`` command line is built.

A command is a :class:`Command`: its name, its help, a function that adds its arguments and
one that runs it. :func:`build_parser` makes the parser of a list of them; :func:`main`
parses, runs, and turns user errors into one line (exit status 2) and Ctrl-C or SIGTERM into
"results gathered so far were written" (exit status 130). The library's own commands
(:data:`LIBRARY_COMMANDS`: ``inspect``, ``run`` and ``compare`` on the reference engine) are
here; the ``dsd`` console script (:mod:`agents.cli`) lists them with the runtime's.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .clocks import clock_spec
from .errors import DsdError
from .progress import Progress

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from .compare import Runner
    from .environment import Environment
    from .record import Summary
    from .scenario import Scenario

__all__ = [
    "LIBRARY_COMMANDS",
    "Command",
    "add_set",
    "build_parser",
    "compare_command",
    "interrupt_flag",
    "main",
    "prepare_out",
    "reference_runner",
    "run_reference",
    "seed_arg",
    "summary_outcome_line",
    "usage",
]

_RESULT_FILES = ("summary.json", "trajectories.csv")
_RUN_EXTRAS = ("final_poses.yaml", "deployment.gif")  # (the GIF on request: --animate)


@contextlib.contextmanager
def interrupt_flag() -> Iterator[threading.Event]:
    """While inside, Ctrl-C (SIGINT) only sets the yielded flag: the run stops at the next
    iteration and writes what it has, instead of a KeyboardInterrupt landing anywhere
    (inside a compiled kernel's loader, say). A second Ctrl-C interrupts as usual."""
    flag = threading.Event()

    def handler(signum: int, frame: object) -> None:
        if flag.is_set():
            raise KeyboardInterrupt
        flag.set()

    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    old = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def _first_user_error(group: BaseExceptionGroup) -> DsdError | None:
    """The first :class:`DsdError` in a (nested) exception group whose other members are
    only cancellations (asyncio's ``CancelledError``, told by name: the library does not
    import asyncio) or more user errors; None if it holds anything else."""
    found: list[DsdError] = []

    def walk(e: BaseException) -> bool:
        if isinstance(e, BaseExceptionGroup):
            return all(walk(x) for x in e.exceptions)
        if isinstance(e, DsdError):
            found.append(e)
            return True
        return type(e).__name__ == "CancelledError"

    return found[0] if walk(group) and found else None


def seed_arg(text: str) -> int:
    """``--seed``: a whole number from 0 to 2**63 - 1 (what a scenario's ``seed`` takes)."""
    try:
        val = int(text)
    except ValueError:
        val = -1
    if not 0 <= val < 2**63:
        raise argparse.ArgumentTypeError(
            f"must be a whole number from 0 to 2**63 - 1, got {text!r}"
        )
    return val


def _terminate(signum: int, frame: object) -> None:
    # SIGTERM is handled as SIGINT, by whoever handles SIGINT at this moment (asyncio's
    # runner cancels its main task; the reference engine stops at the next iteration).
    # Where SIGINT is ignored (a background job of a script, some service managers) nobody
    # would: stop as the default Ctrl-C handler would, with a KeyboardInterrupt here.
    if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, signal.SIG_DFL, None):
        raise KeyboardInterrupt
    signal.raise_signal(signal.SIGINT)


def process_age() -> float | None:
    """Wall seconds since this process started (from ``/proc``), or None off Linux."""
    try:
        with open("/proc/self/stat", "rb") as f:
            start = int(f.read().rsplit(b")", 1)[1].split()[19])  # field 22, in clock ticks
        with open("/proc/uptime", "rb") as f:
            up = float(f.read().split()[0])
        tick = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return max(up - start / tick, 0.0)


def timing_line(parts: Sequence[tuple[str, float]], *, started: float | None) -> str:
    """``dsd: 12.4 s in all: 1.2 s to start, ...``: where a run's wall time went.
    ``started``: :func:`process_age` when the command began (what came before: imports)."""
    now = process_age()
    shown = [f"{s:.1f} s {what}" for what, s in parts]
    if now is None or started is None:
        return "dsd: wall time: " + ", ".join(shown)
    rest = now - started - sum(s for _, s in parts)
    return (
        f"dsd: {now:.1f} s in all: {started:.1f} s to start, "
        + ", ".join(shown)
        + f", {max(rest, 0.0):.1f} s the rest"
    )


def note_compiling() -> None:
    """One line on stderr when this run will compile search kernels (a fresh install, or a
    version whose kernels changed): otherwise a newcomer's first run sits silent for tens of
    seconds before it starts."""
    from ._kernels import uncached

    cold = uncached()
    if "dijkstra_grid" in cold:  # the search every run makes: a cache that has none of it
        print(
            f"dsd: compiling the search kernels into numba's cache ({len(cold)} of them; once "
            "per install and version, tens of seconds)",
            file=sys.stderr,
            flush=True,
        )


def prepare_out(out: Path, force: bool) -> None:
    """Create ``out``; refuse one that holds a previous run unless ``force``, which removes
    every file a previous run wrote there (its figures and GIF too: left beside a new
    summary, they told of another run), and nothing else."""
    from .results import RUN_FIGURES

    if out.exists() and not out.is_dir():
        raise DsdError(f"{out}: output path exists and is not a folder")
    old = [f for f in _RESULT_FILES if (out / f).exists()]
    if old and not force:
        raise DsdError(
            f"{out}: holds a previous run ({', '.join(old)}); choose another --out "
            "or pass --force to overwrite it"
        )
    if old:
        from .plotting import VECTOR_FORMATS

        vector = [str(Path(f).with_suffix(f".{e}")) for e in VECTOR_FORMATS for f in RUN_FIGURES]
        for name in (*_RESULT_FILES, "summary.json.tmp", *RUN_FIGURES, *vector, *_RUN_EXTRAS):
            try:
                (out / name).unlink(missing_ok=True)
            except OSError as err:
                raise DsdError(f"{out / name}: cannot remove it ({err.strerror})") from err
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".dsd-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise DsdError(f"{out}: cannot write results there ({err.strerror or err})") from err


def _inspect_changes(sc: Scenario, env: Environment, out: Path) -> None:
    """``dsd inspect`` of a map that changes: each map as a change leaves it
    (``inspect_map_<i>.png``), and a line per change."""
    from .plotting import plot_environment
    from .timeline import scenario_timeline

    if not sc.map.changes:
        return
    tl = scenario_timeline(sc, env)  # (a bad change fails here, naming its key)
    before = env
    for v, ch in enumerate(sc.map.changes, start=1):
        now = tl.map_env(v)
        png = out / f"inspect_map_{v}.png"
        plot_environment(
            now,
            png,
            radius=sc.robots.radius,
            title=f"{sc.name}: the map from iteration {ch.at} ({ch.kind} {list(ch.rect)})",
        )
        changed = int((now.free != before.free).sum())
        print(
            f"map change {v} at iteration {ch.at}: {ch.kind} {list(ch.rect)} {sc.units}, "
            f"{changed} free cells changed, its GVD and grid in {tl.map_seconds[v]:.2f} s; "
            f"wrote {png}"
        )
        before = now


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .build import build_environment, check_starts
    from .plotting import plot_environment
    from .reference import graph_stats
    from .scenario import load_scenario

    sc = load_scenario(args.scenario, getattr(args, "set", ()))
    env = build_environment(sc)
    placed, problems = check_starts(sc, env)
    bad_keys = {p.key for p in problems}
    key = "robots.cells" if sc.robots.starts[0][0] == "cell" else "robots.positions"
    cells = [c for i, c in enumerate(placed) if c is not None and f"{key}[{i}]" not in bad_keys]
    bad = [c for i, c in enumerate(placed) if c is not None and f"{key}[{i}]" in bad_keys]
    out = Path(args.out) if args.out else Path("runs") / sc.name
    out.mkdir(parents=True, exist_ok=True)
    png = out / "inspect.png"
    plot_environment(
        env,
        png,
        cells=cells,
        bad=bad,
        radius=sc.robots.radius,
        title=f"{sc.name}: the map, its roadmap and the robots' starts",
    )
    stats = graph_stats(env)
    stats["robots"] = len(placed)
    stats["robots_on_vgvd"] = int(sum(bool(env.vgvd[c]) for c in cells))
    print(json.dumps(stats, indent=2))
    print(f"wrote {png}")
    _inspect_changes(sc, env, out)
    for p in problems:
        print(f"dsd: error: {p}", file=sys.stderr)
    if problems:
        print(
            f"dsd: {len(problems)} bad start(s), marked with a red cross in {png}",
            file=sys.stderr,
        )
        return 2
    return 0


def run_reference(args: argparse.Namespace) -> int:
    """``dsd run --engine reference``."""
    from .reference import run_scenario_reference
    from .results import write_figures
    from .scenario import load_scenario

    sc = load_scenario(args.scenario, getattr(args, "set", ()))
    out = Path(args.out) if args.out else Path("runs") / sc.name
    prepare_out(out, args.force)
    note_compiling()
    print(
        f"dsd: running {sc.name} ({sc.n_robots} robots) with the {args.engine} engine into {out}/",
        flush=True,
    )
    started = time.time()
    bar = Progress("dsd: running")
    try:
        with interrupt_flag() as stop:
            summary, run, env = run_scenario_reference(
                sc, out, should_stop=stop.is_set, progress=run_progress(bar, "lockstep")
            )
    finally:
        bar.done()
    positions = [env.centres(c) for c in run.cells]
    # the environment in force at each iteration, where the world changes
    in_force = run.world.at if run.world is not None and run.world.changes else None
    write_figures(
        env,
        out,
        summary,
        positions,
        sc.robots.radius,
        sc.method,
        getattr(args, "figures", ()),
        final=run.env,
    )
    if getattr(args, "animate", False):
        from .animate import write_gif

        write_gif(
            env,
            out / "deployment.gif",
            positions,
            sc.robots.radius,
            method=sc.method,
            H=summary.H,
            name=sc.name,
            progress=Progress("dsd: drawing deployment.gif"),
            world=in_force,
        )
    write_recording(
        getattr(args, "mcap", None),
        env,
        positions,
        summary,
        sc.robots.radius,
        sc.method,
        started=started,
        scenario=sc.file,
        modes=[None] + [[d.mode for d in ds] for ds in run.decisions],
        world=in_force,
    )
    if not summary.finished:
        print(
            f"dsd: interrupted after {summary.iterations} iterations; results so far in {out}/",
            file=sys.stderr,
        )
        return 130
    state = (
        f"at rest after {summary.iterations_to_converge} iterations"
        if summary.converged
        else f"not at rest after {summary.iterations} iterations"
    )
    print(
        f"dsd: {state}; H* {summary.H[0]:.4g} -> {summary.H_final:.4g}; "
        f"collisions {summary.collisions}; min clearance {summary.min_clearance_m:.3f} m"
    )
    print(
        f"dsd: results in {out}/ (summary.json, trajectories.csv, cost.png, "
        "tessellation_initial.png, tessellation_final.png, trajectories.png)"
    )
    print(f"dsd: outcome: {summary_outcome_line(summary)}")
    return 0


def run_progress(bar: Progress, clock: str) -> Callable[[int, float, float], None]:
    """A recorder's progress callback that updates ``bar``: the iteration (or the run's
    time off lockstep) and H*."""

    def show(k: int, t: float, H: float) -> None:
        when = f"iteration {k}" if clock_spec(clock).stepped else f"t = {t:.1f} s"
        bar.update(f"{when}, H* {H:.4g}")

    return show


def summary_outcome_line(summary: Summary) -> str:
    """The run's outcome in one line (the CLI's last line), from its summary."""
    from .methods import METHODS
    from .outcome import outcome_line

    spec = METHODS.get(summary.extra.get("method", "gvd"))
    roadmap = spec is None or spec.roadmap
    return outcome_line(
        summary.outcome or summary.stop_reason, summary.extra.get("final", []), roadmap=roadmap
    )


def reference_runner(force: bool) -> Runner:
    """A :data:`dsd.compare.Runner` on the reference engine (results and figures per run)."""
    from .reference import run_scenario_reference
    from .results import write_figures

    def run(sc: Scenario, out: Path) -> tuple[Summary, list[NDArray[np.float64]], Environment]:
        prepare_out(out, force)
        summary, ref, env = run_scenario_reference(sc, out)
        positions = [env.centres(c) for c in ref.cells]
        write_figures(env, out, summary, positions, sc.robots.radius, sc.method, final=ref.env)
        return summary, positions, env

    return run


def compare_command(args: argparse.Namespace, runner: Runner, unit: str) -> int:
    """``dsd compare``: run the three methods, print and write the table."""
    from .compare import compare_methods, write_compare
    from .scenario import load_scenario

    sc = load_scenario(args.scenario, getattr(args, "set", ()))
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-compare"
    prepare_out(out, True)
    if (out / "compare.csv").exists() and not args.force:
        raise DsdError(f"{out}: holds a previous comparison; pass --force to overwrite it")
    from .methods import METHODS

    print(f"dsd: comparing {', '.join(METHODS)} on {sc.name} into {out}/", flush=True)
    names = list(METHODS)

    def told(
        sc_m: Scenario, where: Path
    ) -> tuple[Summary, Sequence[NDArray[np.float64]], Environment]:
        m = sc_m.method
        print(f"dsd: {m} ({names.index(m) + 1} of {len(names)}) ...", flush=True)
        began = time.perf_counter()
        got = runner(sc_m, where)
        took = time.perf_counter() - began
        print(f"dsd: {m}: {summary_outcome_line(got[0])} ({took:.1f} s)", flush=True)
        return got

    rows = compare_methods(sc, out, told)
    print(write_compare(out, sc, rows, unit))
    print(
        f"dsd: table in {out}/compare.md and compare.csv, figure {out}/compare.png; each "
        f"method's run in {out}/<method>/"
    )
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    return compare_command(args, reference_runner(args.force), "iterations")


@dataclass(frozen=True)
class Command:
    """One ``dsd`` command: ``add(parser)`` declares its arguments, ``run(args)`` carries it
    out and returns the exit status."""

    name: str
    help: str
    add: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def build_parser(commands: Sequence[Command]) -> argparse.ArgumentParser:
    """The parser of ``commands`` (the only place a ``dsd`` parser is made)."""
    p = argparse.ArgumentParser(
        prog="dsd",
        description="Distributed safe deployment of robot "
        "networks on the Generalized Voronoi Diagram.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for c in commands:
        sp = sub.add_parser(c.name, help=c.help, description=c.help)
        c.add(sp)
        sp.set_defaults(func=c.run)
    return p


def usage(commands: Sequence[Command]) -> str:
    """One usage line per command, as each command's ``--help`` prints it."""
    lines = []
    for c in commands:
        p = argparse.ArgumentParser(prog=f"dsd {c.name}")
        c.add(p)
        lines.append(" ".join(p.format_usage().split()).removeprefix("usage: "))
    return "\n".join(lines)


def add_set(p: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): change a scenario key (:mod:`dsd.overrides`)."""
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a scenario key, e.g. --set faults.loss=0.2 (dotted key, YAML value; "
        "repeatable)",
    )


def add_inspect(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--out", help="folder for inspect.png (default runs/NAME)")
    add_set(p)


def add_run(p: argparse.ArgumentParser, engines: Sequence[str] = ("reference",)) -> None:
    """``run``'s arguments; ``engines``: the engines on offer, the first the default."""
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument(
        "--engine",
        choices=list(engines),
        default=engines[0],
        help="reference: synchronous rounds, perfect information"
        + ("; zenoh: world and agents over Zenoh" if "zenoh" in engines else "")
        + f" (default: {engines[0]})",
    )
    p.add_argument("--out", help="results folder (default runs/NAME)")
    p.add_argument(
        "--force", action="store_true", help="overwrite a results folder that holds a previous run"
    )
    p.add_argument(
        "--animate", action="store_true", help="also write deployment.gif (after the run)"
    )
    add_figures(p)
    p.add_argument(
        "--mcap",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write an MCAP recording for Foxglove (map, GVD, robots, cells, H*)",
    )
    add_set(p)


def write_recording(
    path: Path | None,
    env: Environment,
    positions: list[NDArray[np.float64]],
    summary: Summary,
    radius: float,
    method: str,
    *,
    started: float,
    scenario: Path | None = None,
    **samples: object,
) -> None:
    """``--mcap FILE``: the run's MCAP recording (after the run: recording never slows it).
    Its log times start at ``started`` (the Unix time the run was started), and a metadata
    record ``dsd`` says what ran: scenario, seed, engine, method, outcome, dsd's version."""
    if path is None:
        return
    from importlib.metadata import PackageNotFoundError, version

    from .recording import write_mcap

    try:
        dsd_version = version("dsd")
    except PackageNotFoundError:  # run from a source tree that was never installed
        dsd_version = "unknown"
    meta = {
        "scenario": summary.scenario,
        "scenario_file": str(scenario) if scenario is not None else "",
        "seed": str(summary.seed),
        "engine": summary.engine,
        "method": method,
        "robots": str(summary.robots),
        "outcome": summary.outcome or summary.stop_reason,
        "dsd_version": dsd_version,
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
    }
    counts = write_mcap(
        path,
        env,
        positions,
        summary.H,
        radius,
        method=method,
        epoch=started,
        metadata=meta,
        **samples,  # type: ignore[arg-type]
    )
    print(
        f"dsd: recording in {path} ({sum(counts.values())} messages; open it in Foxglove: "
        "Open local file)"
    )


def figure_formats(text: str) -> tuple[str, ...]:
    """``--figures``: ``png`` (always written), ``pdf``, ``svg``, comma-separated; the
    formats to write besides PNG."""
    from .plotting import VECTOR_FORMATS

    asked = [f.strip().lower() for f in text.split(",") if f.strip()]
    bad = [f for f in asked if f != "png" and f not in VECTOR_FORMATS]
    if bad or not asked:
        raise argparse.ArgumentTypeError(
            f"formats are png, {', '.join(VECTOR_FORMATS)} (comma-separated), got {text!r}"
        )
    return tuple(f for f in VECTOR_FORMATS if f in asked)


def add_figures(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--figures",
        type=figure_formats,
        default=(),
        metavar="FORMATS",
        help="the run's figures also as pdf and/or svg, e.g. png,pdf (PNG is always written)",
    )


def add_compare(p: argparse.ArgumentParser, engines: Sequence[str] = ("reference",)) -> None:
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--out", help="folder (default runs/NAME-compare)")
    p.add_argument(
        "--engine", choices=list(engines), default=engines[0], help=f"default: {engines[0]}"
    )
    p.add_argument("--force", action="store_true", help="overwrite a previous comparison")
    add_set(p)


#: the library's commands (the reference engine only)
LIBRARY_COMMANDS: tuple[Command, ...] = (
    Command(
        "inspect",
        "draw a scenario's map, GVD, VGVD, density and robots",
        add_inspect,
        _cmd_inspect,
    ),
    Command("run", "run a scenario and write its results folder", add_run, run_reference),
    Command(
        "compare",
        "run every deployment method on a scenario and tabulate them",
        add_compare,
        _cmd_compare,
    ),
)


def main(argv: Sequence[str] | None = None, *, commands: Sequence[Command] | None = None) -> int:
    """Entry point: parse, run, and turn user errors into one line and exit status 2."""
    args = build_parser(LIBRARY_COMMANDS if commands is None else commands).parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (a scheduler, `kill`) stops a run like Ctrl-C: results flushed, exit 130
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args))
    except DsdError as err:
        print(f"dsd: error: {err}", file=sys.stderr)
        return 2
    except BaseExceptionGroup as group:
        # a task group (the runtime's world and agents) failed: a user error in it is still
        # one line; anything else is a bug and keeps its traceback
        first = _first_user_error(group)
        if first is None:
            raise
        print(f"dsd: error: {first}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dsd: interrupted; results gathered so far were written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
