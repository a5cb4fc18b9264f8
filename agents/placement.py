"""Which CPUs a run's threads use: a lockstep run with its agents as tasks keeps to one.

Under the lockstep clock a run is sequential by construction: in every phase one party works
(the world, or one agent deciding) while every other thread waits for a message. With the
world and its agents as tasks of one process, each message still crosses several threads:
the sender, Zenoh's transmit and receive threads, the subscriber's callback thread and the
event loop. Spread over CPUs, every one of those hand-offs is a cross-CPU wake-up, which
under a hypervisor is an inter-processor interrupt and a VM exit; on one CPU the same
hand-offs are plain context switches. On the 2-vCPU KVM machines this project is tested on,
a world-to-five-agents round trip took 0.25-0.30 ms on one CPU against 0.47-0.66 ms spread
over two, and lockstep ``paper_simple_room`` ran 1.3-1.5x faster (``bench/bench_runtime.py``
prints both placements). The lockstep clock runs nothing in parallel that this gives up.

Realtime runs, and agents as processes, are left where the OS puts them: their agents do
work in parallel.

:func:`confined` changes every thread of the calling process for the duration of a run
(threads started meanwhile inherit the set) and gives each thread its own set back
afterwards. Where the OS refuses (no ``sched_setaffinity``, a container's CPU set), nothing
changes and the run goes on.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Collection, Iterator
from typing import Literal

from dsd.clocks import clock_spec
from dsd.errors import DsdError

__all__ = ["CpuSpec", "choose_cpus", "confined", "parse_cpus", "parse_ranges"]

CpuSpec = Literal["auto", "all"] | Collection[int]


def parse_ranges(text: str, *, below: int = 1 << 16) -> list[int]:
    """Numbers such as ``0``, ``0,2`` or ``0-3,7`` (ranges inclusive), sorted and distinct,
    each below ``below`` (checked before a range is expanded: ``0-999999999`` is refused,
    not listed); ValueError for anything else."""
    out: set[int] = set()
    for part in text.strip().split(","):
        lo, sep, hi = part.strip().partition("-")
        a = int(lo)
        b = int(hi) if sep else a
        if a < 0 or b < a or b >= below:
            raise ValueError(part)
        out.update(range(a, b + 1))
    return sorted(out)


def parse_cpus(text: str) -> CpuSpec:
    """``--cpus``: ``auto``, ``all``, or a list such as ``0``, ``0,2`` or ``0-3``."""
    t = text.strip().lower()
    if t in ("auto", "all"):
        return t  # type: ignore[return-value]
    try:
        return parse_ranges(t)
    except ValueError:
        raise DsdError(
            f"--cpus must be 'auto', 'all' or CPU numbers such as '0', '0,2' or '0-3', got {text!r}"
        ) from None


def _allowed() -> list[int] | None:
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return None


def _current_cpu() -> int | None:
    """The CPU the calling thread runs on now (field 39 of ``/proc/thread-self/stat``)."""
    try:
        with open("/proc/thread-self/stat", encoding="ascii") as f:
            stat = f.read()
        return int(stat.rsplit(")", 1)[1].split()[36])
    except (OSError, ValueError, IndexError):
        return None


def choose_cpus(
    spec: CpuSpec, *, clock: str, agents: str, slot: int | None = None
) -> frozenset[int] | None:
    """The CPUs to confine a run to, or None to leave it where it is.

    ``auto``: one CPU for a lockstep run with agents as tasks — the ``slot``-th allowed CPU
    (modulo their number) if a slot is given (parallel sweeps give each worker its own),
    else the one the caller runs on now; otherwise None. ``all``: None. A collection: those
    CPUs, which must be among the ones this process may use.
    """
    allowed = _allowed()
    if allowed is None or spec == "all":
        return None
    if spec == "auto":
        if not clock_spec(clock).waits or agents != "tasks":
            return None
        if slot is not None:
            return frozenset({allowed[slot % len(allowed)]})
        cur = _current_cpu()
        return frozenset({cur if cur in allowed else allowed[0]})
    if isinstance(spec, str):
        raise DsdError(f"`cpus` must be 'auto', 'all' or CPU numbers, got {spec!r}")
    want = {int(c) for c in spec}
    bad = sorted(want - set(allowed))
    if not want or bad:
        raise DsdError(
            f"--cpus {','.join(map(str, sorted(want))) or '(none)'}: this process may use CPUs "
            f"{','.join(map(str, allowed))} only"
        )
    return frozenset(want)


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


@contextlib.contextmanager
def confined(cpus: frozenset[int] | None) -> Iterator[None]:
    """Keep every thread of this process on ``cpus`` inside the block (None: no change)."""
    if not cpus:
        yield
        return
    base = os.sched_getaffinity(0)
    before: dict[int, set[int]] = {}
    for tid in _threads():
        with contextlib.suppress(OSError):  # a thread may end meanwhile; a container may refuse
            before[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, cpus)
    try:
        yield
    finally:
        for tid in _threads():  # threads started inside inherited the set: give them the base
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, before.get(tid, base))
