"""``dsd watch``: a live view of a running deployment, as a pure observer.

It uses only the documented key expressions: ``dsd/*/world/alive`` to find runs,
``dsd/<run>/world/env`` (one query) for the map, ``dsd/<run>/state`` for the positions and
H*. It publishes nothing and declares no token, so it cannot change the run; drawing happens
in the watcher's own process, off the world's and the agents' loops.

Where there is a display it opens a window; otherwise (or with ``--out``) it writes PNG frames
and, at the end, ``watch.gif``. It ends when the world's liveliness token goes (the run is
over), on Ctrl-C, or after ``--seconds``.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dsd.errors import DsdError

from . import keys
from .config import decode_bootstrap
from .messages import MessageError, State, decode
from .transport import open_bus

__all__ = ["find_runs", "watch"]


def find_runs(bus: Any, wait: float = 2.0) -> list[str]:
    """Ids of the runs whose world is alive on this network."""
    found: set[str] = set()
    lock = threading.Lock()

    def join(k: str) -> None:
        parts = k.split("/")
        if len(parts) >= 3:
            with lock:
                found.add(parts[1])

    h = bus.watch_tokens(keys.world_alive_any(), join, lambda k: None)
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and not found:
        time.sleep(0.05)
    h.undeclare()
    return sorted(found)


def watch(
    *,
    connect: list[str],
    run: str | None,
    out: Path | None,
    fps: float = 4.0,
    seconds: float | None = None,
    gif: bool = True,
    zenoh_config: Path | None = None,
    on_ready: Callable[[str, int], None] | None = None,
) -> dict[str, Any]:
    """Attach to a run and draw it until it ends; returns counts (frames, states seen).

    ``on_ready(run, n_robots)`` is called once subscribed."""
    bus = open_bus(mode="client", connect=connect, config_file=zenoh_config)
    try:
        if run is None:
            runs = find_runs(bus)
            if not runs:
                raise DsdError(f"no run found at {', '.join(connect)} (no world token)")
            if len(runs) > 1:
                raise DsdError(f"several runs at {', '.join(connect)}: {runs}; pick one with --run")
            run = runs[0]
        keys.check_run_id(run)
        replies = bus.query(keys.env(run), timeout=5.0)
        if not replies:
            raise DsdError(f"run {run}: no world answered on {keys.env(run)}")
        try:
            env, cfg = decode_bootstrap(replies[0])
        except MessageError as err:
            raise DsdError(f"run {run}: bad answer on {keys.env(run)}: {err}") from err
        latest: list[State | None] = [None]
        seen = [0, 0]  # states, malformed
        ended = threading.Event()
        lock = threading.Lock()

        def on_state(_k: str, data: bytes) -> None:
            try:
                msg = decode(data)
            except MessageError:
                seen[1] += 1
                return
            if isinstance(msg, State):
                with lock:
                    latest[0] = msg
                    seen[0] += 1

        sub = bus.subscribe(keys.state(run), on_state)
        tok = bus.watch_tokens(keys.world_alive(run), lambda k: None, lambda k: ended.set())
        # Ready only once the world's router knows of the subscription: the world publishes
        # states only while someone subscribes, and a declaration travels asynchronously (on a
        # loaded machine a short run could end before it arrived, and the view saw 0 states).
        # A query goes on the same link after the declaration, so its answer means the router
        # has taken the declaration in.
        bus.query(keys.env(run), timeout=10.0)
        if on_ready is not None:
            on_ready(run, cfg.n_robots)
        try:
            return _draw(env, cfg, run, latest, lock, ended, seen, out, fps, seconds, gif)
        finally:
            sub.undeclare()
            tok.undeclare()
    finally:
        bus.close()


def _draw(
    env: Any,
    cfg: Any,
    run: str,
    latest: list[State | None],
    lock: threading.Lock,
    ended: threading.Event,
    seen: list[int],
    out: Path | None,
    fps: float,
    seconds: float | None,
    gif: bool,
) -> dict[str, Any]:
    import matplotlib

    window = out is None and bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if window:
        try:
            matplotlib.use("TkAgg")
            import dsd.plotting

            dsd.plotting.INTERACTIVE = True
            import matplotlib.pyplot as plt

            plt.ion()
        except Exception:  # no usable GUI toolkit: fall back to files
            window = False
    if not window:
        matplotlib.use("Agg")
        if out is None:
            out = Path("watch") / run
    from dsd.animate import FrameRenderer

    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    r = FrameRenderer(env, cfg.n_robots, cfg.radius, getattr(cfg, "method", "gvd"))
    frames: list[Any] = []
    trail: list[Any] = []
    last_k = -1
    n_frames = 0
    t_end = None if seconds is None else time.monotonic() + seconds
    try:
        while not ended.is_set() and (t_end is None or time.monotonic() < t_end):
            time.sleep(1.0 / fps)
            with lock:
                st = latest[0]
            if st is None or st.k == last_k:
                continue
            last_k = st.k
            pts = np.asarray(st.xy, dtype=np.float64)
            trail.append(pts)
            label = f"{run}: k = {st.k}, t = {st.time:.1f}, H* = {st.H:.4g}"
            img = r.frame(pts, np.asarray(trail), st.alive, label)
            n_frames += 1
            if window:
                r.plt.pause(0.001)
            if out is not None:
                img.save(out / f"frame_{n_frames:05d}.png")
                if gif:
                    frames.append(img)
    except KeyboardInterrupt:
        pass
    finally:
        r.close()
    gif_path = None
    if out is not None and gif and frames:
        gif_path = out / "watch.gif"
        frames[0].save(
            gif_path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0
        )
    return {
        "run": run,
        "frames": n_frames,
        "states": seen[0],
        "malformed": seen[1],
        "ended": ended.is_set(),
        "gif": str(gif_path) if gif_path else None,
    }
