"""MCAP recordings of a run, for Foxglove (https://foxglove.dev), written with the official
``foxglove-sdk`` (the ``dsd[foxglove]`` extra).

Topics, all in frame ``map`` (metres, the image frame: origin at the map's lower-left corner;
under ``frame: map`` the ROS map frame's origin is in the channel metadata):

==================  =====================  ==================================================
topic               schema                 what
==================  =====================  ==================================================
``/map``            foxglove.Grid          at the start and at every change of the world
                                           (dsd.timeline): per cell ``occupied`` (uint8
                                           0/1), ``vgvd`` (uint8 0/1), ``density``
                                           (float32, phi in force)
``/gvd``            foxglove.Grid          at the start and at every change of the map: the
                                           GVD at image resolution (uint8 0/1)
``/robots``         foxglove.SceneUpdate   per sample: each robot's disc (a cylinder of its
                                           radius) and its id; a crashed robot is deleted
``/robots/poses``   foxglove.PosesInFrame  per sample: every robot in the run, in id order
``/tessellation``   foxglove.Grid          when it changes: each cell's owner (int16, -1 none)
``/metrics``        JSON                   per sample: ``iteration``, ``time``, ``H``
``/decisions``      JSON                   per sample, if known: each robot's decision mode
==================  =====================  ==================================================

Timestamps are simulated time: the iteration number as seconds under the lockstep clock and
the reference engine, seconds since the start under the realtime clock.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .environment import Environment
from .errors import DsdError

__all__ = ["TOPICS", "FoxgloveScene", "write_mcap"]

TOPICS = ("/map", "/gvd", "/robots", "/robots/poses", "/tessellation", "/metrics", "/decisions")
_FRAME = "map"

_METRICS_SCHEMA = {
    "type": "object",
    "properties": {
        "iteration": {"type": "integer"},
        "time": {"type": "number"},
        "H": {"type": "number", "description": "the deployment cost H* (eq. 11)"},
    },
}
_DECISIONS_SCHEMA = {
    "type": "object",
    "properties": {
        "iteration": {"type": "integer"},
        "modes": {"type": "array", "items": {"type": ["string", "null"]}},
    },
}


def _sdk() -> Any:
    try:
        import foxglove
    except ImportError as err:  # an optional extra
        raise DsdError(
            "MCAP recordings need the foxglove extra: pip install 'dsd[foxglove]'"
        ) from err
    return foxglove


def _ns(t: float) -> int:
    return round(t * 1e9)


def _grid(m: Any, t: float, cell: float, layers: list[tuple[str, NDArray[Any]]]) -> Any:
    """A foxglove Grid of ``layers`` (name, 2D array in image orientation: row 0 on top)."""
    R, C = layers[0][1].shape
    types = {
        np.dtype(np.uint8): m.PackedElementFieldNumericType.Uint8,
        np.dtype(np.int16): m.PackedElementFieldNumericType.Int16,
        np.dtype(np.float32): m.PackedElementFieldNumericType.Float32,
    }
    fields, offset = [], 0
    for name, arr in layers:
        fields.append(m.PackedElementField(name=name, offset=offset, type=types[arr.dtype]))
        offset += arr.dtype.itemsize
    # Foxglove's grid rows grow along +y: the image's bottom row first
    packed = np.zeros((R, C), dtype=[(n, a.dtype) for n, a in layers])
    for name, arr in layers:
        packed[name] = arr[::-1]
    sec, nsec = divmod(_ns(t), 1_000_000_000)
    return m.Grid(
        timestamp=m.Timestamp(sec=sec, nsec=nsec),
        frame_id=_FRAME,
        pose=m.Pose(
            position=m.Vector3(x=0.0, y=0.0, z=0.0),
            orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        column_count=C,
        cell_size=m.Vector2(x=cell, y=cell),
        row_stride=C * offset,
        cell_stride=offset,
        fields=fields,
        data=packed.tobytes(),
    )


def _pose(m: Any, x: float, y: float, z: float = 0.0) -> Any:
    return m.Pose(
        position=m.Vector3(x=x, y=y, z=z), orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    )


class FoxgloveScene:
    """A run's Foxglove channels (the topics above) on one ``foxglove.Context``: the MCAP
    file and the live server (``dsd watch --foxglove``) log through the same scene."""

    def __init__(
        self,
        ctx: Any,
        env: Environment,
        radius: float,
        *,
        method: str = "gvd",
        ids: Sequence[int],
        epoch: float = 0.0,
    ) -> None:
        fg = _sdk()
        #: wall-clock seconds (Unix time) of the run's time 0: every log time and stamp is
        #: ``epoch + t`` (with 0, a recording's timeline starts at 1970-01-01)
        self.epoch = float(epoch)
        from foxglove import messages

        from .methods import decision_environment

        self.m = messages
        self.env = env
        self.env_m = decision_environment(env, method)
        self.method = method
        self.radius = radius
        self.ids = list(ids)
        self.counts = dict.fromkeys(TOPICS, 0)
        self._last_owner: NDArray[Any] | None = None
        meta = {"frame": _FRAME, "method": method}
        if env.frame_origin is not None:
            meta["map_frame_origin"] = json.dumps(list(env.frame_origin))

        def js(topic: str, name: str, schema: dict[str, Any]) -> Any:
            return fg.Channel(
                topic,
                schema=fg.Schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                ),
                message_encoding="json",
                context=ctx,
                metadata=meta,
            )

        c = fg.channels
        self.ch = {
            "/map": c.GridChannel("/map", context=ctx, metadata=meta),
            "/gvd": c.GridChannel("/gvd", context=ctx, metadata=meta),
            "/robots": c.SceneUpdateChannel("/robots", context=ctx, metadata=meta),
            "/robots/poses": c.PosesInFrameChannel("/robots/poses", context=ctx, metadata=meta),
            "/tessellation": c.GridChannel("/tessellation", context=ctx, metadata=meta),
            "/metrics": js("/metrics", "dsd.Metrics", _METRICS_SCHEMA),
            "/decisions": js("/decisions", "dsd.Decisions", _DECISIONS_SCHEMA),
        }

    def _log(self, topic: str, msg: Any, t: float) -> None:
        self.ch[topic].log(msg, log_time=_ns(self.epoch + t))
        self.counts[topic] += 1

    def environment(self, t: float, *, gvd: bool = True) -> None:
        """The map (occupancy, VGVD, density) and (``gvd``) the GVD, at time ``t``."""
        env, m = self.env, self.m
        layers: list[tuple[str, NDArray[Any]]] = [
            ("occupied", (~env.free).astype(np.uint8)),
            ("vgvd", env.vgvd.astype(np.uint8)),
            ("density", env.density.astype(np.float32)),
        ]
        self._log("/map", _grid(m, self.epoch + t, env.cell_size, layers), t)
        if gvd and env.gvd is not None and env.occupancy is not None:
            mask = [("gvd", env.gvd.mask.astype(np.uint8))]
            self._log("/gvd", _grid(m, self.epoch + t, env.occupancy.resolution, mask), t)

    def sample(
        self,
        k: int,
        t: float,
        points: NDArray[np.float64],
        H: float,
        *,
        alive: Sequence[bool] | NDArray[np.bool_] | None = None,
        modes: Sequence[str | None] | None = None,
    ) -> None:
        """The robots, their cells (when they changed), H* and the decision modes at ``t``."""
        m, env, idv, radius = self.m, self.env, self.ids, self.radius
        pts = np.asarray(points, dtype=np.float64)
        n = pts.shape[0]
        live = np.ones(n, bool) if alive is None else np.asarray(alive, bool)
        sec, nsec = divmod(_ns(self.epoch + t), 1_000_000_000)
        stamp = m.Timestamp(sec=sec, nsec=nsec)
        entities = []
        for i in range(n):
            if not live[i]:
                continue
            x, y = float(pts[i, 0]), float(pts[i, 1])
            entities.append(
                m.SceneEntity(
                    timestamp=stamp,
                    frame_id=_FRAME,
                    id=f"robot/{idv[i]}",
                    cylinders=[
                        m.CylinderPrimitive(
                            pose=_pose(m, x, y, 0.05),
                            size=m.Vector3(x=2 * radius, y=2 * radius, z=0.1),
                            bottom_scale=1.0,
                            top_scale=1.0,
                            color=m.Color(r=0.1, g=0.1, b=0.1, a=0.9),
                        )
                    ],
                    texts=[
                        m.TextPrimitive(
                            pose=_pose(m, x + radius, y + radius, 0.2),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=str(idv[i]),
                        )
                    ],
                )
            )
        gone = [
            m.SceneEntityDeletion(
                timestamp=stamp, type=m.SceneEntityDeletionType.MatchingId, id=f"robot/{idv[i]}"
            )
            for i in range(n)
            if not live[i]
        ]
        self._log("/robots", m.SceneUpdate(deletions=gone, entities=entities), t)
        poses = [_pose(m, float(pts[i, 0]), float(pts[i, 1])) for i in range(n) if live[i]]
        self._log("/robots/poses", m.PosesInFrame(timestamp=stamp, frame_id=_FRAME, poses=poses), t)
        in_run = [i for i in range(n) if live[i]]
        if in_run:
            from .methods import method_owner

            owner, _ = method_owner(self.env_m, [env.cell_of(pts[i]) for i in in_run], self.method)
            robot_of = np.array([idv[i] for i in in_run], dtype=np.int64)
            owner = np.where(owner >= 0, robot_of[np.maximum(owner, 0)], -1)
            if self._last_owner is None or not np.array_equal(owner, self._last_owner):
                grid = _grid(m, self.epoch + t, env.cell_size, [("owner", owner.astype(np.int16))])
                self._log("/tessellation", grid, t)
                self._last_owner = owner
        self._log("/metrics", {"iteration": int(k), "time": float(t), "H": float(H)}, t)
        if modes is not None:
            self._log("/decisions", {"iteration": int(k), "modes": list(modes)}, t)


def write_mcap(
    path: Path,
    env: Environment,
    positions: Sequence[NDArray[np.float64]],
    H: Sequence[float],
    radius: float,
    *,
    times: Sequence[float] | None = None,
    alive: Sequence[NDArray[np.bool_]] | None = None,
    modes: Sequence[Sequence[str | None] | None] | None = None,
    method: str = "gvd",
    ids: Sequence[int] | None = None,
    epoch: float = 0.0,
    metadata: Mapping[str, str] | None = None,
    world: Callable[[int], Environment] | None = None,
) -> dict[str, int]:
    """Write the run (one sample per entry of ``positions``) to ``path``; returns the number
    of messages per topic. ``epoch``: the Unix time of the run's time 0 (log times are
    ``epoch + t``); ``metadata``: written as one metadata record named ``dsd`` (scenario,
    seed, version, ...); ``world(k)``: the environment in force at sample ``k`` where the
    world changes (:mod:`dsd.timeline`): ``/map`` is written again at each change."""
    fg = _sdk()
    n_samples = len(positions)
    if n_samples == 0:
        raise DsdError(f"{path}: nothing to record (the run has no samples)")
    ts = [float(k) for k in range(n_samples)] if times is None else [float(t) for t in times]
    n = positions[0].shape[0]
    ctx = fg.Context()  # its own: nothing else logs into this file
    scene = FoxgloveScene(
        ctx, env, radius, method=method, ids=list(range(n)) if ids is None else ids, epoch=epoch
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    with fg.open_mcap(str(path), allow_overwrite=True, context=ctx) as writer:
        if metadata:
            writer.write_metadata("dsd", {str(k): str(v) for k, v in metadata.items()})
        scene.environment(ts[0])
        for k in range(n_samples):
            now = None if world is None else world(k)
            if now is not None and (
                now.density is not scene.env.density or now.free is not scene.env.free
            ):
                new_map = now.free is not scene.env.free
                scene.env = now
                scene.environment(ts[k], gvd=new_map)
            scene.sample(
                k,
                ts[k],
                positions[k],
                float(H[k]),
                alive=None if alive is None else alive[k],
                modes=None if modes is None else modes[k],
            )
    return scene.counts


#: the layout shipped for these topics (``docs/foxglove/dsd.json``), made by :func:`layout_json`
LAYOUT_FILE = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "dsd.json"


def layout_json() -> str:
    """A Foxglove layout for a run's topics, made with foxglove-sdk's layout types: the map
    in a 3D panel (cells, GVD, robots and cells as they change, seen from above in frame
    ``map``), H\\* over time, and the newest decision modes. Import it in Foxglove with
    Layouts > Import from file."""
    _sdk()
    import foxglove.layouts as fl

    grid = fl.BaseRendererGridTopicSettings
    scene = fl.ThreeDeePanel(
        title="map, GVD, robots and their cells",
        config=fl.ThreeDeeConfig(
            follow_tf=_FRAME,
            topics={
                "/map": grid(visible=True, color_field="occupied", color_mode="gradient"),
                "/gvd": grid(visible=True, color_field="gvd", color_mode="gradient"),
                "/tessellation": grid(
                    visible=True, color_field="owner", color_mode="colormap", color_map="turbo"
                ),
                "/robots": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    cost = fl.PlotPanel(
        title="deployment cost H*",
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value="/metrics.H", label="H*", enabled=True)],
            show_legend=True,
            x_axis_val="timestamp",
        ),
    )
    modes = fl.RawMessagesPanel(
        title="decision modes", config=fl.RawMessagesConfig(topic_path="/decisions.modes")
    )
    side = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=1, content=cost), fl.SplitItem(proportion=1, content=modes)],
    )
    content = fl.SplitContainer(
        direction="row",
        items=[fl.SplitItem(proportion=2, content=scene), fl.SplitItem(proportion=1, content=side)],
    )
    return json.dumps(json.loads(fl.Layout(content=content).to_json()), indent=2) + "\n"
