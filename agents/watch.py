"""``dsd watch``: a live view of a running deployment, as a pure observer.

It uses only the documented key expressions: ``dsd/*/world/alive`` to find runs,
``dsd/<run>/world/env`` (one query) for the map, ``dsd/<run>/state`` for the positions and
H*. It publishes nothing and declares no token, so it cannot change the run; drawing happens
in the watcher's own process, off the world's and the agents' loops.

Where there is a display it opens a window; otherwise (or with ``--out``) it writes PNG frames
and, at the end, ``watch.gif``. With ``--foxglove [PORT]`` it serves the run instead over
Foxglove's WebSocket protocol on 127.0.0.1 (the topics of :mod:`dsd.recording`), for the
Foxglove app to connect to. It waits up to ``--wait`` seconds for a run to appear, and ends
when the world's liveliness token goes (the run is over), on Ctrl-C, or after ``--seconds``.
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
from .config import VIEW_QUERY, decode_bootstrap
from .messages import MessageError, State, decode
from .transport import TransportError, open_bus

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


def _bootstrap(bus: Any, run: str) -> tuple[Any, Any]:
    """The run's public map, as drawn (cells, pixels and GVD: the world answers an
    observer's ``view`` query so): the first reply on its environment key that decodes. Every
    reply is read (a stranger's queryable may answer too, before or after the world's); an
    observer has no key, so a stranger's well-formed map would be believed (README,
    security)."""
    key = keys.env(run)
    found: list[tuple[Any, Any]] = []
    errors: list[str] = []

    def decodes(data: bytes) -> bool:
        try:
            found.append(decode_bootstrap(data))
        except MessageError as err:
            errors.append(str(err))
        return bool(found)

    bus.query(key, timeout=5.0, payload=VIEW_QUERY, accept=decodes)
    if found:
        return found[0]
    if not errors:
        raise DsdError(f"run {run}: no world answered on {key}")
    raise DsdError(f"run {run}: bad answer on {key}: {errors[-1]}")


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
    wait: float = 30.0,
    foxglove_port: int | None = None,
    on_waiting: Callable[[str], None] | None = None,
    on_serving: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Attach to a run and draw it (or serve it to Foxglove) until it ends; returns counts
    (frames, states seen).

    ``on_waiting(what)`` is called while no run is there yet, ``on_ready(run, n_robots)`` once
    subscribed, ``on_serving(port)`` once the Foxglove server listens."""
    where = ", ".join(connect)
    deadline = time.monotonic() + wait
    try:  # a world already there: at once
        bus = open_bus(
            mode="client", connect=connect, config_file=zenoh_config, connect_timeout_ms=1000
        )
    except TransportError:
        if on_waiting is not None:
            on_waiting(f"waiting up to {wait:g} s for a run on {where}")
        left = max(deadline - time.monotonic(), 0.1)
        try:
            bus = open_bus(
                mode="client",
                connect=connect,
                config_file=zenoh_config,
                connect_timeout_ms=int(left * 1000),
            )
        except TransportError as err:
            raise DsdError(
                f"no world listening on {where} within {wait:g} s; start one with dsd run "
                "--listen or dsd world, or give --wait"
            ) from err
    try:
        if run is None:
            runs = find_runs(bus, wait=min(2.0, wait))
            if not runs and on_waiting is not None:
                on_waiting(f"waiting up to {wait:g} s for a run on {where}")
            while not runs and time.monotonic() < deadline:
                runs = find_runs(bus, wait=min(1.0, max(deadline - time.monotonic(), 0.05)))
            if not runs:
                raise DsdError(
                    f"no run appeared on {where} within {wait:g} s (waited for a world's "
                    f"token on {keys.world_alive_any()}); start one with dsd run --listen "
                    "or dsd world, or give --wait"
                )
            if len(runs) > 1:
                raise DsdError(f"several runs on {where}: {runs}; pick one with --run")
            run = runs[0]
        keys.check_run_id(run)
        env, cfg = _bootstrap(bus, run)
        feed = _Feed(env, cfg, run)
        sub = bus.subscribe(keys.state(run), feed.on_state)
        tok = bus.watch_tokens(keys.world_alive(run), lambda k: None, lambda k: feed.ended.set())
        # Ready only once the world's router knows of the subscription: the world publishes
        # states only while someone subscribes, and a declaration travels asynchronously (on a
        # loaded machine a short run could end before it arrived, and the view saw 0 states).
        # A query goes on the same link after the declaration, so its answer means the router
        # has taken the declaration in.
        bus.query(keys.env(run), timeout=10.0, accept=lambda data: True)
        if on_ready is not None:
            on_ready(run, cfg.n_robots)
        try:
            if foxglove_port is not None:
                return _serve(feed, fps, seconds, foxglove_port, on_serving)
            return _draw(feed, out, fps, seconds, gif)
        finally:
            sub.undeclare()
            tok.undeclare()
    finally:
        bus.close()


class _Feed:
    """What the observer has heard of run ``run``: the newest state (on Zenoh's thread),
    how many states and malformed messages, and whether the world's token went."""

    def __init__(self, env: Any, cfg: Any, run: str) -> None:
        self.env, self.cfg, self.run = env, cfg, run
        self.latest: State | None = None
        self.seen = [0, 0]  # states, malformed
        self.ended = threading.Event()
        self.lock = threading.Lock()

    def on_state(self, _k: str, data: bytes) -> None:
        try:
            msg = decode(data)
        except MessageError:
            self.seen[1] += 1
            return
        if isinstance(msg, State):
            with self.lock:
                self.latest = msg
                self.seen[0] += 1

    def newest(self) -> State | None:
        with self.lock:
            return self.latest

    def counts(self, frames: int) -> dict[str, Any]:
        return {
            "run": self.run,
            "frames": frames,
            "states": self.seen[0],
            "malformed": self.seen[1],
            "ended": self.ended.is_set(),
        }


def _draw(
    feed: _Feed,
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
            out = Path("watch") / feed.run
    from dsd.animate import FrameRenderer

    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    env, cfg, run = feed.env, feed.cfg, feed.run
    r = FrameRenderer(env, cfg.n_robots, cfg.radius, getattr(cfg, "method", "gvd"))
    frames: list[Any] = []
    trail: list[Any] = []
    last_k = -1
    n_frames = 0
    t_end = None if seconds is None else time.monotonic() + seconds
    try:
        while not feed.ended.is_set() and (t_end is None or time.monotonic() < t_end):
            time.sleep(1.0 / fps)
            st = feed.newest()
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
    return {**feed.counts(n_frames), "gif": str(gif_path) if gif_path else None}


def _serve(
    feed: _Feed,
    fps: float,
    seconds: float | None,
    port: int,
    on_serving: Callable[[int], None] | None,
) -> dict[str, Any]:
    """Serve the run over Foxglove's WebSocket protocol until it ends (loopback only)."""
    env, cfg, run = feed.env, feed.cfg, feed.run
    from dsd.recording import FoxgloveScene, _sdk

    fg = _sdk()
    ctx = fg.Context()
    want_env = threading.Event()
    want_env.set()

    class _Listener(fg.ServerListener):  # type: ignore[name-defined]
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if channel.topic in ("/map", "/gvd"):
                want_env.set()  # a new viewer: send the map again (a server does not latch)

    try:
        server = fg.start_server(
            name=f"dsd {run}", host="127.0.0.1", port=port, context=ctx, server_listener=_Listener()
        )
    except Exception as err:  # the port is taken, say
        raise DsdError(f"--foxglove {port}: cannot serve there ({err})") from err
    scene = FoxgloveScene(
        ctx,
        env,
        cfg.radius,
        method=getattr(cfg, "method", "gvd"),
        ids=range(cfg.n_robots),
        epoch=time.time(),  # re-anchored at the first state: its time is the run's
    )
    anchored = False
    if on_serving is not None:
        on_serving(server.port)
    last_k = -1
    t_end = None if seconds is None else time.monotonic() + seconds
    sent = 0
    try:
        while not feed.ended.is_set() and (t_end is None or time.monotonic() < t_end):
            time.sleep(1.0 / fps)
            st = feed.newest()
            if st is not None and not anchored:
                scene.epoch, anchored = time.time() - st.time, True  # log times: wall clock
            if want_env.is_set():
                want_env.clear()
                scene.environment(st.time if st is not None else 0.0)
            if st is None or st.k == last_k:
                continue
            last_k = st.k
            xy = np.asarray(st.xy, dtype=np.float64)
            modes = None if st.modes is None else [m or None for m in st.modes]
            scene.sample(st.k, st.time, xy, st.H, alive=st.alive, modes=modes)
            sent += 1
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return {**feed.counts(sent), "gif": None, "port": server.port}
