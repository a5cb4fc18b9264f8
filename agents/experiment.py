"""``dsd experiment``: run a sweep (:mod:`dsd.sweep`) in parallel processes, resumably.

Layout of ``--out DIR``::

    sweep.json           the sweep's identity (a resumed sweep must be the same sweep)
    runs/<run_id>/       scenario.yaml (exactly what ran), summary.json, trajectories.csv
    baselines/<run_id>/  the fault-free twin of each point and seed (for the H ratio)
    runs.csv  summary.md  sweep_*.png

Every run is one task for a pool of ``--jobs`` worker processes (spawned, never forked: a
forked Zenoh session hangs), or for the workers of a Dask distributed cluster
(``--cluster ADDRESS`` or ``local:N``, :class:`_Cluster`). A run whose ``summary.json`` says
``finished`` is never redone; one that was interrupted or failed is redone from scratch on
the next invocation. Ctrl-C stops handing out runs, lets the workers write what they have,
and writes the tables from every finished run.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import json
import logging
import multiprocessing
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import yaml

from dsd.clocks import clock_spec
from dsd.errors import DsdError
from dsd.limits import read_limited
from dsd.record import write_summary
from dsd.sweep import Sweep, SweepRun
from dsd.sweep_results import plot_sweep, result_row, write_runs_csv, write_summary_md

__all__ = ["local_cluster", "run_sweep"]

log = logging.getLogger("dsd.experiment")

_MAX_SUMMARY_BYTES = 64 << 20  # a summary holds H* per sample: 64 MiB is millions of them


def _json(path: Path) -> Any:
    """A JSON file of a sweep's folder, read as every input is (:mod:`dsd.limits`: a
    regular file of bounded size), or None if it is missing, not one or not JSON."""
    try:
        return json.loads(read_limited(path, max_bytes=_MAX_SUMMARY_BYTES))
    except (DsdError, ValueError):
        return None


def _finished(folder: Path) -> dict[str, Any] | None:
    s = _json(folder / "summary.json")
    return s if isinstance(s, dict) and s.get("finished") else None


_SLOT: int | None = None  # this worker's place among the pool's workers (None: one worker)
_STOP: Any = None  # set by the sweep on Ctrl-C: a run handed to this worker must not start


def _init_worker(counter: Any, jobs: int, stop: Any = None) -> None:
    """Pool initializer: number the workers, so that with several of them each lockstep run
    keeps to a CPU of its own (:mod:`agents.placement`) instead of all picking the same one;
    and keep the sweep's stop flag."""
    global _SLOT, _STOP
    _STOP = stop
    if jobs > 1:
        with counter.get_lock():
            _SLOT = int(counter.value)
            counter.value += 1


def _run_one(
    doc: dict[str, Any],
    folder: str,
    engine: str,
    clock: str,
    agents: str,
    seed: int,
    survivor_reference: bool,
) -> dict[str, Any]:
    """Worker: run one scenario into ``folder``; returns its summary (as in summary.json)."""
    if _STOP is not None and _STOP.is_set():
        # Ctrl-C came after the pool had already handed this run over: do not start it
        raise KeyboardInterrupt
    logging.basicConfig(level=logging.ERROR)
    from dsd.scenario import load_scenario

    out = Path(folder)
    if out.exists():
        shutil.rmtree(out)  # an interrupted or failed attempt: start clean
    out.mkdir(parents=True)
    doc = {**doc, "seed": seed}
    (out / "scenario.yaml").write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    sc = load_scenario(out / "scenario.yaml")
    if engine == "reference":
        from dsd.reference import run_scenario_reference

        run_scenario_reference(sc, out)
        return json.loads((out / "summary.json").read_text())
    from .launch import run_distributed

    _summary, world = asyncio.run(
        run_distributed(sc, out=out, clock=clock, agents=agents, seed=seed, cpu_slot=_SLOT)
    )
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    restarts = any(e.action in ("restart", "join") for e in sc.faults.events)
    if survivor_reference and world.crash_snapshots and not restarts:
        from dsd.reference import survivors_reference

        snap = world.crash_snapshots[-1]
        ids = [i for i, up in enumerate(snap["alive"]) if up]
        ref = survivors_reference(sc, world.env, [snap["cells"][i] for i in ids], ids)
        ref["crash"] = {k: snap[k] for k in ("robot", "iteration", "time")}
        data["survivor_reference"] = ref
        write_summary(out, data)
    return data


def _run_packed(
    doc: dict[str, Any],
    engine: str,
    clock: str,
    agents: str,
    seed: int,
    survivor_reference: bool,
) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Cluster worker: :func:`_run_one` into a folder of the worker's own, returned whole
    (the summary and every file's bytes): a worker on another machine shares no disk."""
    with tempfile.TemporaryDirectory(prefix="dsd-run-") as tmp:
        folder = Path(tmp) / "run"
        summary = _run_one(doc, str(folder), engine, clock, agents, seed, survivor_reference)
        files = {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}
    return summary, files


def _unpack(folder: Path, files: dict[str, bytes]) -> None:
    """Write a cluster run's files into ``folder``, ``summary.json`` last: a folder cut off
    halfway never looks finished."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for name in sorted(files, key=lambda n: n == "summary.json"):
        if "/" in name or name.startswith("."):
            continue  # only plain file names come back
        (folder / name).write_bytes(files[name])


def local_cluster(n: int) -> Any:
    """A Dask cluster of ``n`` worker processes on this machine, one thread each (a run's
    agents are tasks of one process: two runs in one would share its GIL), loopback only,
    no dashboard."""
    import distributed

    # The scheduler and the nannies live in this process, and their loggers (distributed.*)
    # logged their start, every worker and connection, and their close at INFO: 33 of the
    # 38 lines of a two-run sweep on local:2. LocalCluster's silence_logs holds only while
    # the cluster is being made; this holds for the process.
    logging.getLogger("distributed").setLevel(logging.ERROR)
    return distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )


class _Cluster:
    """A Dask distributed cluster as the sweep's pool: ``ADDRESS`` is a running scheduler
    (``tcp://host:8786``; its workers need this package installed), ``local:N`` starts N
    worker processes here (one thread each; loopback only). Each run is one task; Dask
    retries a task whose worker died (up to its ``allowed-failures``, 3 by default), so a
    worker lost mid-run loses only that run, which is done again elsewhere."""

    def __init__(self, spec: str) -> None:
        try:
            import distributed
        except ImportError:
            raise DsdError("--cluster needs Dask distributed: pip install 'dsd[cluster]'") from None
        self._dist = distributed
        self.cluster: Any = None
        if spec.startswith("local:"):
            try:
                n = int(spec.split(":", 1)[1])
                if n < 1:
                    raise ValueError
            except ValueError:
                raise DsdError(f"--cluster {spec}: local:N needs N >= 1 workers") from None
            self.cluster = local_cluster(n)
            address: Any = self.cluster
        else:
            address = spec
        try:
            self.client = distributed.Client(address, timeout=30)
        except (OSError, TimeoutError) as err:
            if self.cluster is not None:
                self.cluster.close()
            raise DsdError(f"--cluster {spec}: cannot reach the scheduler ({err})") from err
        self.workers = len(self.client.scheduler_info().get("workers", {}))

    def submit(self, fn: Callable[..., Any], doc: Any, folder: str, *args: Any) -> Any:
        """As the process pool is asked: ``fn`` is :func:`_run_one`, into ``folder``; on the
        cluster it runs as :func:`_run_packed`, whose files the caller writes there."""
        assert fn is _run_one
        return self.client.submit(_run_packed, doc, *args, pure=False)

    def as_completed(self, futs: Iterable[Any]) -> Iterator[Any]:
        return iter(self._dist.as_completed(list(futs)))

    def shutdown(self, wait: bool = True, cancel_futures: bool = True) -> None:
        """Close the client (its pending tasks go) and a cluster started here."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _history(summary: dict[str, Any], clock: str) -> tuple[list[float], list[float]]:
    H = [float(h) for h in summary.get("H", [])]
    t = summary.get("H_t") if not clock_spec(clock).stepped else None
    if not t or len(t) != len(H):
        t = list(range(len(H)))
    return [float(x) for x in t], H


class _Progress:
    def __init__(self, total: int, done: int) -> None:
        self.total, self.done, self.failed = total, done, 0
        self.already = done  # finished before this invocation (a resumed sweep)
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()

    def eta(self) -> str:
        """Time left at the pace of the runs finished in this invocation."""
        ran = self.done - self.already
        left = self.total - self.done
        if ran <= 0 or left <= 0:
            return ""
        s = (time.monotonic() - self.t0) / ran * left
        return f", about {s / 60:.0f} min left" if s >= 90 else f", about {s:.0f} s left"

    def show(self, last: str) -> None:
        w = 30
        k = int(w * self.done / max(self.total, 1))
        bar = "#" * k + "-" * (w - k)
        msg = (
            f"[{bar}] {self.done}/{self.total} runs, {self.failed} failed, "
            f"{time.monotonic() - self.t0:.0f} s{self.eta()}; last: {last}"
        )
        if self.tty:
            sys.stderr.write("\r" + msg[:150].ljust(150))
            if self.done == self.total:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()


def run_sweep(
    sweep: Sweep,
    out: Path,
    *,
    jobs: int = 1,
    force: bool = False,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) ``sweep`` into ``out``; returns counts. Writes the tables at the end,
    and on Ctrl-C from what has finished (then re-raises KeyboardInterrupt). ``cluster``: a
    Dask scheduler's address or ``local:N`` (:class:`_Cluster`) instead of ``jobs``
    processes."""
    if jobs < 1:
        raise DsdError(f"--jobs must be at least 1, got {jobs}")
    out.mkdir(parents=True, exist_ok=True)
    ident = out / "sweep.json"
    if ident.exists():
        old = _json(ident)
        if not isinstance(old, dict):
            old = {}
        if old.get("digest") != sweep.digest and not force:
            raise DsdError(
                f"{out}: holds a different sweep ({old.get('name')!r}); choose another --out "
                "or pass --force to start it over"
            )
        if old.get("digest") != sweep.digest:
            for sub in ("runs", "baselines"):
                shutil.rmtree(out / sub, ignore_errors=True)
    ident.write_text(
        json.dumps(
            {
                "name": sweep.name,
                "digest": sweep.digest,
                "file": str(sweep.file),
                "runs": len(sweep.runs),
            },
            indent=2,
        )
        + "\n"
    )
    todo: list[tuple[SweepRun, Path]] = [
        (b, out / "baselines" / b.run_id) for b in sweep.baselines.values()
    ]
    todo += [(r, out / "runs" / r.run_id) for r in sweep.runs]
    results: dict[str, dict[str, Any]] = {}
    failures: dict[str, str] = {}
    pending: list[tuple[SweepRun, Path]] = []
    for spec, folder in todo:
        got = _finished(folder)
        if got is not None:
            results[spec.run_id] = got
        else:
            pending.append((spec, folder))
    prog = _Progress(len(todo), len(results))
    if results:
        prog.show(f"resumed: {len(results)} finished before")
    interrupted = False
    pool: Any
    if cluster is not None:
        pool = _Cluster(cluster)
        done_as: Callable[[Iterable[Any]], Iterator[Any]] = pool.as_completed
    else:
        ctx = multiprocessing.get_context("spawn")
        stop = ctx.Event()
        pool = cf.ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(ctx.Value("i", 0), jobs, stop),
        )
        done_as = cf.as_completed
    folders = {spec.run_id: folder for spec, folder in pending}
    try:
        futs = {
            pool.submit(
                _run_one,
                spec.doc,
                str(folder),
                spec.engine,
                spec.clock,
                spec.agents,
                spec.seed,
                sweep.survivor_reference,
            ): spec
            for spec, folder in pending
        }
        for fut in done_as(futs):
            spec = futs[fut]
            try:
                got = fut.result()
                if cluster is not None:
                    got, files = got
                    _unpack(folders[spec.run_id], files)
                results[spec.run_id] = got
                prog.done += 1
                prog.show(spec.run_id)
            except Exception as err:  # one broken run must not sink the sweep
                failures[spec.run_id] = f"{type(err).__name__}: {err}"
                prog.done += 1
                prog.failed += 1
                prog.show(f"{spec.run_id} FAILED ({failures[spec.run_id][:80]})")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if interrupted and cluster is None:
            # The pool has already handed the next run to a worker (it queues one beyond
            # those running), and cancel_futures does not reach it: without the flag a
            # Ctrl-C waited for that whole run too.
            stop.set()
        pool.shutdown(wait=True, cancel_futures=True)
        # a run may have finished on disk without its result reaching us (interrupted in
        # between): what is on disk counts
        for spec, folder in pending:
            if spec.run_id not in results and spec.run_id not in failures:
                got = _finished(folder)
                if got is not None:
                    results[spec.run_id] = got
        _write_tables(sweep, out, results, failures)
    if interrupted:
        raise KeyboardInterrupt
    return {
        "runs": len(sweep.runs),
        "baselines": len(sweep.baselines),
        "finished": sum(1 for r in sweep.runs if r.run_id in results),
        "failed": failures,
    }


def _write_tables(
    sweep: Sweep, out: Path, results: dict[str, dict[str, Any]], failures: dict[str, str]
) -> None:
    rows = []
    histories = {}
    for run in sweep.runs:
        s = results.get(run.run_id)
        b = sweep.baseline_for(run)
        free = results.get(b.run_id) if b is not None else (s if not run.has_faults else None)
        row = result_row(run, s, free)
        if run.run_id in failures:
            row["status"] = "failed"
        rows.append(row)
        if s is not None:
            histories[run.run_id] = _history(s, run.clock)
    write_runs_csv(out / "runs.csv", rows, sweep.axes)
    write_summary_md(out / "summary.md", sweep, rows)
    if failures:
        (out / "failures.json").write_text(json.dumps(failures, indent=2) + "\n")
    try:
        plot_sweep(out, sweep, rows, histories)
    except Exception as err:  # a figure must not lose the tables
        log.warning("could not draw the sweep's figures: %s", err)
