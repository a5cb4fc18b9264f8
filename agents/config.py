"""What an agent needs to run, and its wire form (the reply to the bootstrap query).

The reply carries the environment exactly (grid, VGVD, density as float64, edge masks,
weights), so an agent on another machine builds a bit-identical
:class:`~dsd.environment.Environment` and reads no file.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import msgpack
import numpy as np

from dsd.build import margin as scenario_margin
from dsd.clocks import clock_spec
from dsd.environment import Environment
from dsd.gvd import GvdResult
from dsd.limits import MAX_MAP_PIXELS
from dsd.maps import OccupancyMap
from dsd.scenario import DelaySpec, Scenario

from .messages import SCHEMA_VERSION, MessageError

__all__ = [
    "RunConfig",
    "decode_bootstrap",
    "decode_change",
    "encode_bootstrap",
    "encode_change",
    "mean_delay",
    "run_config",
]

MAX_BOOTSTRAP_BYTES = 512 << 20


@dataclass(frozen=True)
class RunConfig:
    """Run parameters shared by the world and every agent (times in the clock's unit)."""

    run: str
    scenario: str
    clock: str  # "lockstep" | "realtime" | "virtual"
    n_robots: int
    radius: float
    margin: float
    deadband: str
    seed: int
    agent_hz: float
    agent_jitter: float
    speed: float  # m/s (realtime)
    neighbour_timeout: float  # iterations (lockstep) or seconds (realtime)
    world_hz: float
    method: str = "gvd"
    gradient: str = "line17"  # dsd.dijkstra.GRADIENTS
    # the spread of the world's localisation (metres): a robot knows how good its fix is
    localization_sigma: float = 0.0
    # every robot's start cell [row, col]: what a robot knows of the others before it hears
    # from them (as poses from time 0, so they age like any other)
    starts: tuple[tuple[int, int], ...] = ()


def mean_delay(d: DelaySpec) -> float:
    """The mean of a link delay (clock units)."""
    return d.mean


def run_config(
    scenario: Scenario,
    env: Environment,
    *,
    run: str,
    clock: str,
    seed: int,
    starts: Sequence[tuple[int, int]] = (),
) -> RunConfig:
    rt = scenario.runtime
    speed = rt.speed if rt.speed is not None else 2.0 * env.cell_size
    if rt.neighbour_timeout is not None:
        timeout = rt.neighbour_timeout
    else:
        # long enough that loss alone rarely expires a neighbour (at 30 % loss, 20 copies
        # in a row are lost with probability 3e-11), plus three mean delays
        base = 20.0 if clock_spec(clock).stepped else 3.0
        timeout = base + 3.0 * mean_delay(scenario.faults.delay)
    return RunConfig(
        run=run,
        scenario=scenario.name,
        clock=clock,
        n_robots=scenario.n_robots,
        radius=scenario.robots.radius,
        margin=scenario_margin(scenario, env),
        deadband=scenario.run.deadband,
        seed=seed,
        agent_hz=rt.agent_hz,
        agent_jitter=rt.agent_jitter,
        speed=speed,
        neighbour_timeout=timeout,
        world_hz=rt.world_hz,
        method=scenario.method,
        gradient=scenario.run.gradient,
        localization_sigma=scenario.faults.localization_sigma,
        starts=tuple((int(r), int(c)) for r, c in starts),
    )


def _arr(a: np.ndarray) -> dict[str, Any]:
    return {
        "dtype": a.dtype.str,
        "shape": list(a.shape),
        "data": zlib.compress(np.ascontiguousarray(a).tobytes(), 1),
    }


def _unarr(d: Any, name: str, dtype: str, shape: tuple[int, int]) -> np.ndarray:
    if not isinstance(d, dict) or d.get("dtype") != dtype or tuple(d.get("shape", ())) != shape:
        raise MessageError(f"bootstrap field '{name}' must be a {dtype} array of shape {shape}")
    size = int(np.prod(shape)) * np.dtype(dtype).itemsize
    try:
        # at most what the shape holds (a payload that inflates beyond is refused below)
        raw = zlib.decompressobj().decompress(d["data"], size + 1)
    except (zlib.error, KeyError, TypeError) as err:
        raise MessageError(f"bootstrap field '{name}' is corrupt") from err
    if len(raw) != size:
        raise MessageError(
            f"bootstrap field '{name}' has {len(raw)} bytes, expected {size} for shape {shape}"
        )
    return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()


#: an observer's map query: the bootstrap and, under ``view``, the map's pixels and GVD
VIEW_QUERY = b"view"


def encode_bootstrap(env: Environment, cfg: RunConfig, *, view: Environment | None = None) -> bytes:
    """The run's map and parameters, as every robot gets them; with ``view`` (the world's
    true environment), also what an observer draws besides the cells: the map's free pixels
    and the GVD at image resolution (``dsd watch`` frames, Foxglove's ``/gvd``)."""
    d: dict[str, Any] = {
        "v": SCHEMA_VERSION,
        "t": "bootstrap",
        "config": asdict(cfg),
        "shape": list(env.shape),
        "w1": env.w1,
        "w2": env.w2,
        "cell_size": env.cell_size,
        "free": _arr(env.free),
        "vgvd": _arr(env.vgvd),
        "density": _arr(env.density),
        "edges": _arr(env.edges),
        "clearance": _arr(env.clearance.astype(np.float64)),
    }
    if view is not None and view.occupancy is not None and view.gvd is not None:
        d["view"] = {
            "free": _arr(view.occupancy.free),
            "gvd": _arr(view.gvd.mask),
            "resolution": view.occupancy.resolution,
            "cell_px": view.cell_px,
        }
    return msgpack.packb(d, use_bin_type=True)


def _view(d: Any, env: Environment) -> Environment:
    """``env`` with the pixels of a bootstrap's ``view`` (see :func:`encode_bootstrap`):
    a pixel map that the cells of ``env`` cut (ceil(H / p) x ceil(W / p) cells of p px)."""
    try:
        shape = (int(d["free"]["shape"][0]), int(d["free"]["shape"][1]))
        res, p = float(d["resolution"]), int(d["cell_px"])
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise MessageError(f"bootstrap field 'view' is missing or has bad fields ({err})") from err
    R, C = env.shape
    if not (0 < shape[0] and 0 < shape[1] and shape[0] * shape[1] <= MAX_MAP_PIXELS):
        raise MessageError(f"bootstrap field 'view' has a bad pixel shape {shape}")
    if not (math.isfinite(res) and res > 0 and 0 < p and -(-shape[0] // p) == R):
        raise MessageError("bootstrap field 'view' does not match the cells")
    if -(-shape[1] // p) != C or abs(p * res - env.cell_size) > 1e-9 * env.cell_size:
        raise MessageError("bootstrap field 'view' does not match the cells")
    free = _unarr(d["free"], "view.free", "|b1", shape)
    mask = _unarr(d.get("gvd"), "view.gvd", "|b1", shape)
    none = np.zeros((0, 0))
    gvd = GvdResult(mask, none.astype(np.float32), none.astype(bool), 0, 0, 0, 0)
    return dataclasses.replace(
        env, occupancy=OccupancyMap(free=free, resolution=res), gvd=gvd, cell_px=p
    )


def decode_bootstrap(payload: bytes) -> tuple[Environment, RunConfig]:
    """Rebuild the environment and run parameters; :class:`MessageError` if malformed."""
    if len(payload) > MAX_BOOTSTRAP_BYTES:
        raise MessageError("bootstrap reply too large")
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_array_len=1 << 16)
    except Exception as err:
        raise MessageError(f"bootstrap reply is not msgpack: {type(err).__name__}") from err
    if not isinstance(d, dict) or d.get("v") != SCHEMA_VERSION or d.get("t") != "bootstrap":
        raise MessageError("not a bootstrap reply of this schema version")
    try:
        shape = (int(d["shape"][0]), int(d["shape"][1]))
        cfgd = dict(d["config"])
        cfgd["starts"] = tuple((int(r), int(c)) for r, c in cfgd.get("starts", ()))
        cfg = RunConfig(**cfgd)
        w1, w2, cell = float(d["w1"]), float(d["w2"]), float(d["cell_size"])
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise MessageError(f"bootstrap reply is missing or has bad fields ({err})") from err
    if not (0 < shape[0] <= 1 << 15 and 0 < shape[1] <= 1 << 15) or not all(
        math.isfinite(v) for v in (w1, w2, cell)
    ):
        raise MessageError("bootstrap reply has a bad shape or weights")
    env = Environment(
        free=_unarr(d.get("free"), "free", "|b1", shape),
        vgvd=_unarr(d.get("vgvd"), "vgvd", "|b1", shape),
        density=_unarr(d.get("density"), "density", "<f8", shape),
        w1=w1,
        w2=w2,
        cell_size=cell,
        edges=_unarr(d.get("edges"), "edges", "|u1", shape),
        clearance=_unarr(d.get("clearance"), "clearance", "<f8", shape),
    )
    if "view" in d:
        env = _view(d["view"], env)
    return env, cfg


def encode_change(epoch: int, env: Environment, base: Environment) -> bytes:
    """Epoch ``epoch`` of a world that changes (:mod:`dsd.timeline`), as a robot asks for
    it: what differs from ``base``, the bootstrap's environment: the density, exactly, if
    it differs, and where the map changed, the window of cells that holds every change of
    the grid, the VGVD, the edges and the clearance."""
    d: dict[str, Any] = {"v": SCHEMA_VERSION, "t": "change", "epoch": int(epoch)}
    if env.density is not base.density and not np.array_equal(env.density, base.density):
        d["density"] = _arr(env.density)
    if env.free is not base.free:
        differ = np.zeros(env.shape, bool)
        for name in _MAP_LAYERS:
            differ |= getattr(env, name) != getattr(base, name)
        rows, cols = np.flatnonzero(differ.any(axis=1)), np.flatnonzero(differ.any(axis=0))
        if rows.size:
            r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
            d["window"] = [r0, r1, c0, c1]
            for name in _MAP_LAYERS:
                d[name] = _arr(np.ascontiguousarray(getattr(env, name)[r0:r1, c0:c1]))
    return msgpack.packb(d, use_bin_type=True)


#: the cell layers a change of the map rewrites (each a window onto the bootstrap's)
_MAP_LAYERS = ("free", "vgvd", "edges", "clearance")
_LAYER_DTYPES = {"free": "|b1", "vgvd": "|b1", "edges": "|u1", "clearance": "<f8"}


def decode_change(payload: bytes, base: Environment, epoch: int) -> Environment:
    """``base`` (the bootstrap's environment) as epoch ``epoch`` makes it;
    :class:`MessageError` if the payload is not that epoch's change of a grid of
    ``base``'s shape."""
    from dsd.errors import DsdError

    if len(payload) > MAX_BOOTSTRAP_BYTES:
        raise MessageError("change reply too large")
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_array_len=16)
    except Exception as err:
        raise MessageError(f"change reply is not msgpack: {type(err).__name__}") from err
    if not isinstance(d, dict) or d.get("v") != SCHEMA_VERSION or d.get("t") != "change":
        raise MessageError("not a change reply of this schema version")
    if d.get("epoch") != epoch:
        raise MessageError(f"change reply for epoch {d.get('epoch')!r:.20}, asked for {epoch}")
    layers: dict[str, Any] = {}
    if "density" in d:
        layers["density"] = _unarr(d["density"], "density", "<f8", base.shape)
    if "window" in d:
        w = d["window"]
        R, C = base.shape
        if (
            not isinstance(w, list)
            or len(w) != 4
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in w)
            or not (0 <= w[0] < w[1] <= R and 0 <= w[2] < w[3] <= C)
        ):
            raise MessageError(f"change reply has a bad window {w!r:.40}")
        r0, r1, c0, c1 = w
        for name in _MAP_LAYERS:
            full = getattr(base, name).copy()
            full[r0:r1, c0:c1] = _unarr(d.get(name), name, _LAYER_DTYPES[name], (r1 - r0, c1 - c0))
            layers[name] = full
    try:
        return dataclasses.replace(base, **layers)
    except DsdError as err:
        raise MessageError(f"change reply: {err}") from err
