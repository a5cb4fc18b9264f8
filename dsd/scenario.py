"""Scenario files: a strict YAML loader into frozen dataclasses.

Every error is a :class:`~dsd.errors.ScenarioError` naming the file and the dotted key at
fault; unknown keys are errors with a did-you-mean suggestion; numbers are range-checked
(NaN and infinities refused); file paths resolve relative to the scenario file.

See ``scenarios/README.md`` (and the project README) for the schema.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ._yaml import load_yaml
from .clocks import CLOCK_SPECS
from .density import Density, Gaussian, ImageDensity, Mixture, Uniform
from .errors import ScenarioError
from .jitter import JITTERS
from .limits import MAX_ROBOTS, MIN_RESOLUTION
from .loss import LOSS_MODELS
from .maps import DEFAULT_SPECKLE_PX
from .methods import METHODS, load_rules
from .schema import REQUIRED as _REQUIRED
from .schema import Section, flag, num, number, one_of, read_field, read_spec, short, whole

__all__ = [
    "MAP_CHANGES",
    "DelaySpec",
    "DensityMoves",
    "DensitySpec",
    "DensityStep",
    "FaultsSpec",
    "GridSpec",
    "GvdSpec",
    "LossSpec",
    "MapChange",
    "MapSpec",
    "MetricSpec",
    "PartitionSpec",
    "RobotEvent",
    "RobotsSpec",
    "RunSpec",
    "RuntimeSpec",
    "Scenario",
    "StopSpec",
    "fault_keys",
    "load_scenario",
    "parse_scenario",
]

Units = Literal["cells", "m"]


@dataclass(frozen=True)
class MapChange:
    """One entry of ``map.changes:`` — from iteration ``at`` on, the rectangle ``rect``
    (``[x0, y0, x1, y1]`` in the scenario's ``units`` and ``frame``) is occupied
    (``occupy``), free (``clear``) or as the map was loaded (``restore``: a door that opens
    again): the pixels whose centres lie in it (:mod:`dsd.timeline`)."""

    at: int = field(metadata=whole(lo=1, hi=10**7, help="iteration"))
    kind: Literal["occupy", "clear", "restore"]
    rect: tuple[float, float, float, float]


@dataclass(frozen=True)
class MapSpec:
    """``map:`` — the occupancy image (``image``) or a ROS map YAML (``ros``); ``changes``:
    how it changes while the robots run."""

    path: Path
    ros: bool
    resolution: float | None = field(
        default=None, metadata=num(lo=MIN_RESOLUTION, hi=100.0, help="m/px (plain images)")
    )
    negate: bool = field(default=False, metadata=flag(help="dark is free (as map_server)"))
    occupied_thresh: float = field(default=0.65, metadata=num(lo=0.0, hi=1.0))
    free_thresh: float = field(default=0.25, metadata=num(lo=0.0, hi=1.0))
    mode: Literal["trinary", "scale", "raw"] = field(
        default="trinary", metadata=one_of("trinary", "scale", "raw")
    )
    speckle_px: int = field(
        default=DEFAULT_SPECKLE_PX,
        metadata=whole(lo=0, help="> 0 removes obstacle blobs that small (off)"),
    )
    changes: tuple[MapChange, ...] = ()


@dataclass(frozen=True)
class GridSpec:
    """``grid:`` — ``cell_px`` image pixels per cell (the paper: 10)."""

    cell_px: int = field(default=10, metadata=whole(lo=1, hi=1000, help="image pixels per cell"))


@dataclass(frozen=True)
class GvdSpec:
    """``gvd:`` — separation rule and spur pruning (metres)."""

    min_separation_px: float | None = field(
        default=None,
        metadata=num(
            lo=1.0, hi=1e6, none=True, help="default: the robot diameter in pixels, at least 3"
        ),
    )
    prune_length: float | None = field(
        default=None, metadata=num(lo=0.0, none=True, help="metres; default 4 cells")
    )
    # ``gvd.roadmap``: an image of the user's roadmap on the map's pixels, in place of the
    # GVD (:mod:`dsd.roadmap`); read as a path, after the keys above
    roadmap: Path | None = None


@dataclass(frozen=True)
class MetricSpec:
    """``metric:`` — eq. 9 weights, ``w1 >= w2 > 0``."""

    w1: float = field(
        default=10.0, metadata=num(lo=0.0, lo_open=True, hi=1e9, help="off the VGVD, >= w2")
    )
    w2: float = field(default=1.0, metadata=num(lo=0.0, lo_open=True, hi=1e9, help="on the VGVD"))


@dataclass(frozen=True)
class DensityMoves:
    """``density.moves:`` — a gaussian's centre follows a path (:mod:`dsd.timeline`), in the
    scenario's ``units``: from ``center`` through every point of ``path`` at ``speed`` per
    iteration, from iteration ``start``; the density in force changes every ``every``
    iterations (default: the iterations the centre takes to cross one cell)."""

    path: tuple[tuple[float, float], ...]
    speed: float = field(metadata=num(lo=0.0, lo_open=True, hi=1e6, help="units per iteration"))
    start: int = field(default=0, metadata=whole(lo=0, hi=10**7, help="iteration"))
    every: int | None = field(
        default=None, metadata=whole(lo=1, hi=10**7, none=True, help="iterations")
    )


@dataclass(frozen=True)
class DensityStep:
    """One entry of ``density.schedule:``: from iteration ``at`` on, ``density`` is in force."""

    at: int = field(metadata=whole(lo=1, hi=10**7, help="iteration"))
    density: Density


@dataclass(frozen=True)
class DensitySpec:
    """``density:`` — phi, in the scenario's ``units`` (converted when the environment is
    built); with ``moves`` or ``schedule``, the density changes while the robots run."""

    density: Density
    moves: DensityMoves | None = None
    schedule: tuple[DensityStep, ...] = ()

    @property
    def changes(self) -> bool:
        """Whether the density in force changes during a run."""
        return self.moves is not None or bool(self.schedule)


@dataclass(frozen=True)
class RobotsSpec:
    """``robots:`` — radius and margin in metres; starts as cells or points in ``units``."""

    radius: float = field(metadata=num(lo=0.0, lo_open=True, hi=100.0, help="metres"))
    margin: float | None = field(
        metadata=num(lo=0.0, none=True, help="metres beyond 2 r; default 2 sqrt(2) cell sizes")
    )
    starts: tuple[tuple[Literal["cell", "point"], tuple[float, float]], ...]


@dataclass(frozen=True)
class StopSpec:
    """``run.stop:`` — when a run has come to an end (:mod:`dsd.outcome`)."""

    kind: Literal["rest", "motion"] = field(
        default="rest",
        metadata=one_of(
            "rest",
            "motion",
            help="rest: no robot moved for the window; motion: the paper's test, no robot "
            "moved farther than threshold from where it was when the window began",
        ),
    )
    threshold: float | None = field(
        default=None,
        metadata=num(
            lo=0.0,
            lo_open=True,
            hi=1e6,
            none=True,
            help="motion: metres; default 1.5 cell sizes (a robot stepping to and fro between "
            "two neighbouring cells stays within it)",
        ),
    )
    window: float | None = field(
        default=None,
        metadata=num(
            lo=0.0,
            lo_open=True,
            hi=1e6,
            none=True,
            help="motion: iterations (lockstep) or seconds; default run.convergence_window "
            "or runtime.settle_time",
        ),
    )


@dataclass(frozen=True)
class RunSpec:
    """``run:`` — iteration limits, convergence test and dead-band."""

    max_iterations: int = field(default=500, metadata=whole(lo=1, hi=1_000_000))
    convergence_window: int = field(
        default=3, metadata=whole(lo=1, hi=10_000, help="iterations without a move = at rest")
    )
    deadband: Literal["repartition", "descent", "none"] = field(
        default="repartition",
        metadata=one_of(
            "repartition",
            "descent",
            "none",
            help="repartition: rest once no step lowers H*; descent: once none lowers the own"
            " cell's cost; none: the paper's rule",
        ),
    )
    gradient: Literal["line17", "eq12"] = field(
        default="line17",
        metadata=one_of(
            "line17", "eq12", help="line17: Algorithm 2 as written; eq12: the gradient of eq. 12"
        ),
    )
    # read as its own section (``run.stop``), after the keys above
    stop: StopSpec = field(default_factory=StopSpec)


@dataclass(frozen=True)
class RuntimeSpec:
    """``runtime:`` — the distributed runtime (``dsd run --engine zenoh``).

    Times are iterations under the lockstep clock and seconds under the realtime and
    virtual clocks.
    """

    clock: Literal["lockstep", "realtime", "virtual"] = field(
        default="lockstep",
        metadata=one_of(*CLOCK_SPECS, help="--clock overrides"),
    )
    world_hz: float = field(
        default=20.0, metadata=num(lo=1.0, hi=1000.0, help="realtime: kinematics rate")
    )
    agent_hz: float = field(
        default=10.0, metadata=num(lo=0.1, hi=1000.0, help="realtime: each agent's decision rate")
    )
    agent_jitter: float = field(
        default=0.2,
        metadata=num(lo=0.0, hi=0.9, help="realtime: +- this fraction of the period, uniform"),
    )
    speed: float | None = field(
        default=None,
        metadata=num(
            lo=0.0, lo_open=True, hi=100.0, none=True, help="m/s; default two cells per second"
        ),
    )
    neighbour_timeout: float | None = field(
        default=None,
        metadata=num(
            lo=0.0,
            lo_open=True,
            hi=1e6,
            none=True,
            help="forget a neighbour not heard for this long (iterations | seconds)",
        ),
    )
    settle_time: float = field(
        default=3.0,
        metadata=num(lo=0.0, lo_open=True, hi=1e5, help="realtime: at rest this long = converged"),
    )
    max_time: float = field(
        default=600.0, metadata=num(lo=0.0, lo_open=True, hi=1e6, help="realtime: seconds")
    )
    step_timeout: float = field(
        default=10.0,
        metadata=num(lo=0.0, lo_open=True, hi=3600.0, help="s to wait for a robot's message"),
    )
    join_timeout: float = field(
        default=60.0,
        metadata=num(lo=0.0, lo_open=True, hi=3600.0, help="s to wait for every agent to join"),
    )
    delivery: Literal["auto", "scoped", "all"] = field(
        default="auto",
        metadata=one_of(
            "auto",
            "scoped",
            "all",
            help="scoped: each robot hears the robots within its decision's reach, on links "
            "without faults and on lossy links whose copies' fates are their own (exact "
            "either way); auto: scoped on links without faults only (on a few lossy robots "
            "scoping costs the world more than it saves); all: every robot hears every robot",
        ),
    )


@dataclass(frozen=True)
class DelaySpec:
    """Per-message link delay: ``fixed`` plus a jitter draw (in the clock's unit)."""

    fixed: float = 0.0
    jitter: str = "none"  # a name in dsd.jitter.JITTERS
    params: tuple[tuple[str, float], ...] = ()  # the jitter model's parameters

    @classmethod
    def of(cls, fixed: float = 0.0, jitter: str = "none", **params: float) -> DelaySpec:
        """``DelaySpec.of(fixed=0.2, jitter="uniform", low=0.0, high=0.4)``."""
        return cls(float(fixed), jitter, tuple(sorted((k, float(v)) for k, v in params.items())))

    @property
    def p(self) -> dict[str, float]:
        """The jitter model's parameters by name."""
        return dict(self.params)

    def draw(self, rng: Any, n: int) -> Any:
        """``n`` jitter draws (clock units), from ``rng``."""
        return JITTERS[self.jitter].draw(rng, self.p, n)

    @property
    def mean(self) -> float:
        """The mean delay, ``fixed`` plus the jitter's mean."""
        return self.fixed + JITTERS[self.jitter].mean(self.p)

    @property
    def low(self) -> float:
        """The smallest delay a message can have, ``fixed`` plus the jitter's least draw."""
        return self.fixed + JITTERS[self.jitter].low(self.p)


@dataclass(frozen=True)
class LossSpec:
    """Per-message loss on every directed link: a model of :data:`dsd.loss.LOSS_MODELS`
    (``bernoulli``, ``gilbert_elliott``) and its parameters by name."""

    model: str = "bernoulli"
    params: tuple[tuple[str, float], ...] = (("p", 0.0),)

    @classmethod
    def of(cls, model: str = "bernoulli", **params: float) -> LossSpec:
        """``LossSpec.of(p=0.2)``, ``LossSpec.of("gilbert_elliott", p_good_bad=0.05, ...)``
        (a parameter left out takes the model's default)."""
        m = LOSS_MODELS[model]
        full = {k: o["default"] for k, o in m.params.items() if "default" in o}
        full.update(params)
        if model == "bernoulli":
            full.setdefault("p", 0.0)
        return cls(model, tuple(sorted((k, float(v)) for k, v in full.items())))

    @property
    def param(self) -> dict[str, float]:
        return dict(self.params)

    @property
    def mean(self) -> float:
        """The long-run share of copies lost."""
        return LOSS_MODELS[self.model].mean(self.param)

    @property
    def any(self) -> bool:
        return LOSS_MODELS[self.model].lossy(self.param)

    @property
    def perfect(self) -> bool:
        """No copy is ever lost, and nothing needs drawing to know it."""
        return LOSS_MODELS[self.model].perfect(self.param)


@dataclass(frozen=True)
class PartitionSpec:
    """From ``start`` to ``end`` (clock units), robots of different ``groups`` hear nothing
    of each other. Robots in no group keep hearing everyone."""

    groups: tuple[tuple[int, ...], ...]
    start: float
    end: float | None  # None: never heals

    def active(self, t: float) -> bool:
        return self.start <= t and (self.end is None or t < self.end)


ROBOT_ACTIONS = ("crash", "restart", "freeze", "unfreeze", "join")

#: The robot lifecycle, one table for the loader (which checks that a scenario's events make
#: sense in time order) and the world (which carries them out): for each scheduled action,
#: the states a robot may be in for it, the state it leaves the robot in, and why not.
#: States: ``up`` (running), ``frozen``, ``absent`` (not joined yet), ``down`` (crashed).
LIFECYCLE: dict[str, tuple[tuple[str, ...], str, str]] = {
    "join": (("absent",), "up", "a late join must be the robot's first event"),
    "crash": (("up", "frozen"), "down", "only a running or frozen robot can crash"),
    "restart": (("down",), "up", "only a crashed robot can restart"),
    "freeze": (("up",), "frozen", "only a running robot can freeze"),
    "unfreeze": (("frozen",), "up", "only a frozen robot can unfreeze"),
}


@dataclass(frozen=True)
class RobotEvent:
    """A scheduled robot fault, at time ``at`` (clock units).

    ``crash``: the agent stops (a task is cancelled, a process gets SIGKILL).
    ``restart``: a crashed robot's agent starts again where the robot stopped.
    ``freeze``: the agent stays alive (its liveliness token too) but nothing it sends gets
    through and it gets nothing: it neither publishes nor moves. ``unfreeze`` ends that.
    ``join``: the robot is not in the run until ``at`` (a late join).
    """

    at: float
    robot: int
    action: Literal["crash", "restart", "freeze", "unfreeze", "join"]


@dataclass(frozen=True)
class FaultsSpec:
    """``faults:`` — the channel model applied by the world to every directed link, plus
    scheduled robot faults and localisation noise (all seeded)."""

    delay: DelaySpec = field(default_factory=DelaySpec)
    loss: LossSpec = field(default_factory=LossSpec)
    # probability that a delivered copy arrives a second time
    duplicate: float = field(default=0.0, metadata=num(lo=0.0, hi=1.0))
    # metres; robots farther apart do not hear each other
    range: float | None = field(default=None, metadata=num(lo=0.0, lo_open=True, hi=1e6, none=True))
    line_of_sight: bool = field(default=False, metadata=flag(help="no talking through walls"))
    partitions: tuple[PartitionSpec, ...] = ()
    events: tuple[RobotEvent, ...] = ()
    # metres, Gaussian noise on the pose the world gives (faults.localization.sigma)
    localization_sigma: float = field(default=0.0, metadata=num(lo=0.0, hi=100.0))

    @property
    def channel_faults(self) -> bool:
        d = self.delay
        return bool(
            self.loss.any
            or self.duplicate > 0
            or self.range is not None
            or self.line_of_sight
            or self.partitions
            or d.fixed > 0
            or d.jitter != "none"
        )

    @property
    def any(self) -> bool:
        return self.channel_faults or bool(self.events) or self.localization_sigma > 0

    def events_of(self, robot: int) -> list[RobotEvent]:
        return [e for e in self.events if e.robot == robot]


def fault_keys(f: FaultsSpec) -> list[str]:
    """The ``faults`` keys a scenario sets to a fault (empty for a fault-free run)."""
    d = f.delay
    named = {
        "faults.loss": f.loss.any,
        "faults.delay": d.fixed > 0 or d.jitter != "none",
        "faults.duplicate": f.duplicate > 0,
        "faults.range": f.range is not None,
        "faults.line_of_sight": f.line_of_sight,
        "faults.partitions": bool(f.partitions),
        "faults.robots": bool(f.events),
        "faults.localization.sigma": f.localization_sigma > 0,
    }
    return [k for k, on in named.items() if on]


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario. ``file`` is None for one parsed from memory."""

    name: str
    file: Path | None
    seed: int
    units: Units
    map: MapSpec
    grid: GridSpec
    gvd: GvdSpec
    metric: MetricSpec
    density: DensitySpec
    robots: RobotsSpec
    run: RunSpec
    runtime: RuntimeSpec = field(default_factory=RuntimeSpec)
    faults: FaultsSpec = field(default_factory=FaultsSpec)
    description: str = ""
    method: str = "gvd"  # a name in dsd.methods.METHODS
    # "image": metres from the image's lower-left corner; "map": the ROS map frame (the
    # map's origin added), for positions, density centres and every output
    frame: Literal["image", "map"] = "image"
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_robots(self) -> int:
        return len(self.robots.starts)


def _read_density_spec(sec: Section) -> DensitySpec:
    """``density:``: the density, and how it changes (``moves``, ``schedule``)."""
    moves, steps = sec.raw("moves", None), sec.raw("schedule", None)
    if moves is not None and steps is not None:
        raise sec.err("schedule", "give `moves` or `schedule`, not both")
    spec = DensitySpec(_read_density(sec, done=False))
    if moves is not None:
        if not isinstance(spec.density, Gaussian):
            raise sec.err("moves", "only a gaussian density moves (kind: gaussian)")
        ms = sec.section("moves")
        path = ms.raw("path")
        if not isinstance(path, list) or not path:
            raise ms.err("path", "must be a non-empty list of [x, y] points (units)")
        pts = tuple(ms.pair(p, f"{ms._k('path')}[{i}]") for i, p in enumerate(path))
        mv = DensityMoves(
            pts, *(read_field(ms, DensityMoves, k) for k in ("speed", "start", "every"))
        )
        ms.done()
        spec = dataclasses.replace(spec, moves=mv)
    if steps is not None:
        out = [
            DensityStep(at, _read_density(st.section("density")))
            for st, at in _timed(sec, "schedule", DensityStep, "{at, density}", strictly=True)
        ]
        spec = dataclasses.replace(spec, schedule=tuple(out))
    sec.done()
    return spec


def _read_density(sec: Section, *, done: bool = True) -> Density:
    kind = sec.choice("kind", ("gaussian", "uniform", "mixture", "image"))
    if kind == "uniform":
        d: Density = Uniform(read_field(sec, Uniform, "value"))
    elif kind == "gaussian":
        d = _read_gaussian(sec)
    elif kind == "mixture":
        comps = sec.raw("components")
        if not isinstance(comps, list) or not comps:
            raise sec.err("components", "must be a non-empty list of gaussian/uniform entries")
        parts: list[Gaussian | Uniform] = []
        for i, c in enumerate(comps):
            sub = Section(c, sec.file, f"{sec._k('components')}[{i}]")
            k = sub.choice("kind", ("gaussian", "uniform"))
            parts.append(
                _read_gaussian(sub)
                if k == "gaussian"
                else Uniform(read_field(sub, Uniform, "value"))
            )
            sub.done()
        d = Mixture(tuple(parts))
    else:
        d = ImageDensity(sec.path("image"), read_field(sec, ImageDensity, "scale"))
    if done:
        sec.done()
    return d


def _read_gaussian(sec: Section) -> Gaussian:
    amp = read_field(sec, Gaussian, "amplitude", default=1.0)
    x0, y0 = sec.pair(sec.raw("center"), sec._k("center"))
    has_sigma, has_var = sec.has("sigma"), sec.has("variance")
    if has_sigma and has_var:
        raise sec.err("variance", "give either `sigma` or `variance`, not both")
    if has_var:
        sx = sy = math.sqrt(sec.number("variance", lo=0.0, lo_open=True))
    else:
        val = sec.raw("sigma")
        if isinstance(val, list):
            sx, sy = sec.pair(val, sec._k("sigma"))
            if sx <= 0 or sy <= 0:
                raise sec.err("sigma", f"must be positive, got {val!r}")
        else:
            sx = sy = sec.number("sigma", lo=0.0, lo_open=True)
    return Gaussian(amp, x0, y0, sx, sy)


#: what a map change does to its rectangle
MAP_CHANGES = ("occupy", "clear", "restore")


def _timed(
    sec: Section, name: str, cls: type, what: str, *, strictly: bool
) -> Iterator[tuple[Section, int]]:
    """Each entry of the list ``name`` (of ``what`` entries), as a section and its ``at``
    (``cls``'s field), in order of ``at`` (``strictly``: none at the same iteration); each
    section is checked for unknown keys once the caller has read it."""
    items = sec.raw(name)
    if not isinstance(items, list) or not items:
        raise sec.err(name, f"must be a non-empty list of {what} entries")
    last = None
    for i, item in enumerate(items):
        st = Section(item, sec.file, f"{sec._k(name)}[{i}]")
        at = read_field(st, cls, "at")
        if last is not None and (at <= last if strictly else at < last):
            order = "come after" if strictly else "not come before"
            raise st.err("at", f"must {order} the entry before ({last}), got {at}")
        last = at
        yield st, at
        st.done()


def _read_map_changes(sec: Section) -> tuple[MapChange, ...]:
    if sec.raw("changes", None) is None:
        return ()
    out: list[MapChange] = []
    for st, at in _timed(
        sec, "changes", MapChange, "{at, occupy | clear | restore}", strictly=False
    ):
        given = [k for k in MAP_CHANGES if st.has(k)]
        if len(given) != 1:
            raise ScenarioError(
                "give exactly one of `occupy`, `clear` or `restore` (a rectangle [x0, y0, x1, y1])",
                file=st.file,
                key=st.key,
            )
        kind: Literal["occupy", "clear", "restore"] = given[0]  # type: ignore[assignment]
        val = st.raw(kind)
        key = st._k(kind)
        if not isinstance(val, list) or len(val) != 4:
            raise st.err(kind, f"must be a rectangle [x0, y0, x1, y1], got {short(val)}")
        x0, y0 = st.pair(val[:2], key)
        x1, y1 = st.pair(val[2:], key)
        if not (x0 < x1 and y0 < y1):
            raise st.err(kind, f"needs x0 < x1 and y0 < y1, got {short(val)}")
        out.append(MapChange(at, kind, (x0, y0, x1, y1)))
    return tuple(out)


def _read_map(sec: Section) -> MapSpec:
    if sec.has("image") == sec.has("ros"):
        raise ScenarioError(
            "give exactly one of `image` (a PNG/PGM) or `ros` (a map_server YAML)",
            file=sec.file,
            key=sec.key,
        )
    if sec.has("ros"):
        ros = sec.path("ros")
        if ros.suffix.lower() in (".pgm", ".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"):
            yaml_twin = ros.with_suffix(".yaml")
            hint = f" ({yaml_twin.name} is beside it)" if yaml_twin.exists() else ""
            raise sec.err(
                "ros",
                f"names an image ({ros.name}); point it at the map's ROS YAML file{hint}, "
                "or give a plain image as `map.image` with its `resolution`",
            )
        spec = MapSpec(
            path=ros,
            ros=True,
            speckle_px=read_field(sec, MapSpec, "speckle_px"),
            changes=_read_map_changes(sec),
        )
        for k in ("resolution", "negate", "occupied_thresh", "free_thresh", "mode"):
            if sec.has(k):
                raise sec.err(k, "comes from the ROS map file; do not set it here")
    else:
        occ = read_field(sec, MapSpec, "occupied_thresh")
        fre = read_field(sec, MapSpec, "free_thresh")
        if fre > occ:
            raise sec.err("free_thresh", f"must not exceed occupied_thresh ({occ}), got {fre}")
        spec = MapSpec(
            path=sec.path("image"),
            ros=False,
            resolution=read_field(sec, MapSpec, "resolution", default=_REQUIRED),
            negate=read_field(sec, MapSpec, "negate"),
            occupied_thresh=occ,
            free_thresh=fre,
            mode=read_field(sec, MapSpec, "mode"),
            speckle_px=read_field(sec, MapSpec, "speckle_px"),
            changes=_read_map_changes(sec),
        )
    sec.done()
    return spec


def _read_robots(sec: Section) -> RobotsSpec:
    radius = read_field(sec, RobotsSpec, "radius")
    margin = read_field(sec, RobotsSpec, "margin", default=None)
    if sec.has("positions") == sec.has("cells"):
        raise ScenarioError(
            "give exactly one of `positions` ([x, y] in `units`) or `cells` ([row, col])",
            file=sec.file,
            key=sec.key,
        )
    name = "positions" if sec.has("positions") else "cells"
    items = sec.raw(name)
    if not isinstance(items, list) or not items:
        raise sec.err(name, "must be a non-empty list of pairs")
    if len(items) > MAX_ROBOTS:
        raise sec.err(name, f"at most {MAX_ROBOTS} robots (dsd.limits), got {len(items)}")
    starts: list[tuple[Literal["cell", "point"], tuple[float, float]]] = []
    for i, it in enumerate(items):
        key = f"{sec._k(name)}[{i}]"
        if name == "cells":
            r, c = sec.pair(it, key, integer=True)
            if r < 0 or c < 0:
                raise ScenarioError(f"must be non-negative, got {it!r}", file=sec.file, key=key)
            starts.append(("cell", (r, c)))
        else:
            starts.append(("point", sec.pair(it, key)))
    sec.done()
    return RobotsSpec(radius=radius, margin=margin, starts=tuple(starts))


_TOP = (
    "name",
    "method",
    "description",
    "seed",
    "units",
    "frame",
    "map",
    "grid",
    "gvd",
    "metric",
    "density",
    "robots",
    "run",
    "runtime",
    "faults",
)


def _read_faults(sec: Section) -> FaultsSpec:
    ds = sec.section("delay", required=False)
    jitter = ds.choice("jitter", tuple(JITTERS), "none")  # dsd.jitter's registry
    model = JITTERS[jitter]
    fixed = ds.number("fixed", 0.0, lo=0.0, hi=1e6)
    params = {}
    for pname, opts in model.params.items():
        o = dict(opts)
        params[pname] = ds.number(pname, o.pop("default", _REQUIRED), **o)
    bad = model.check(params)
    if bad:
        raise ds.err(*bad)
    delay = DelaySpec.of(fixed, jitter, **params)
    ds.done()
    spec = FaultsSpec(
        delay=delay,
        loss=_read_loss(sec),
        duplicate=read_field(sec, FaultsSpec, "duplicate"),
        range=read_field(sec, FaultsSpec, "range"),
        line_of_sight=read_field(sec, FaultsSpec, "line_of_sight"),
        partitions=_read_partitions(sec),
        events=_read_events(sec),
        localization_sigma=_read_localization(sec),
    )
    sec.done()
    return spec


def _read_loss(sec: Section) -> LossSpec:
    raw = sec.raw("loss", 0.0)
    if not isinstance(raw, dict):  # `loss: 0.2`: Bernoulli
        return LossSpec.of(p=sec.number("loss", 0.0, **LOSS_MODELS["bernoulli"].params["p"]))
    ls = sec.section("loss")
    model = ls.choice("model", tuple(LOSS_MODELS), "bernoulli")  # dsd.loss's registry
    params = {}
    for pname, opts in LOSS_MODELS[model].params.items():
        o = dict(opts)
        params[pname] = ls.number(pname, o.pop("default", _REQUIRED), **o)
    ls.done()
    return LossSpec.of(model, **params)


def _robot_id(sec: Section, val: Any, key: str) -> int:
    v = number(val, sec.file, key, lo=0, hi=9_999, integer=True)
    return int(v)


def _read_partitions(sec: Section) -> tuple[PartitionSpec, ...]:
    items = sec.raw("partitions", [])
    if not isinstance(items, list):
        raise sec.err("partitions", f"must be a list of {{groups, start, end}}, got {short(items)}")
    out = []
    for i, it in enumerate(items):
        ps = Section(it, sec.file, f"{sec._k('partitions')}[{i}]")
        groups_raw = ps.raw("groups")
        if not isinstance(groups_raw, list) or len(groups_raw) < 2:
            raise ps.err("groups", "must be a list of at least two lists of robot ids")
        groups: list[tuple[int, ...]] = []
        seen: set[int] = set()
        for g, grp in enumerate(groups_raw):
            key = f"{ps._k('groups')}[{g}]"
            if not isinstance(grp, list) or not grp:
                raise ScenarioError("must be a non-empty list of robot ids", file=sec.file, key=key)
            ids = tuple(_robot_id(ps, v, f"{key}[{j}]") for j, v in enumerate(grp))
            dup = seen.intersection(ids)
            if dup:
                raise ScenarioError(f"robot {min(dup)} is in two groups", file=sec.file, key=key)
            seen.update(ids)
            groups.append(ids)
        start = ps.number("start", lo=0.0, hi=1e9)
        end = ps.number("end", None, lo=0.0, hi=1e9, allow_none=True)
        if end is not None and end <= start:
            raise ps.err("end", f"must be after start ({start}), got {end}")
        ps.done()
        out.append(PartitionSpec(tuple(groups), float(start), None if end is None else float(end)))
    return tuple(out)


def _read_events(sec: Section) -> tuple[RobotEvent, ...]:
    items = sec.raw("robots", [])
    if not isinstance(items, list):
        raise sec.err("robots", f"must be a list of {{robot, at, do}}, got {short(items)}")
    out: list[RobotEvent] = []
    for i, it in enumerate(items):
        es = Section(it, sec.file, f"{sec._k('robots')}[{i}]")
        ev = RobotEvent(
            at=float(es.number("at", lo=0.0, hi=1e9)),
            robot=_robot_id(es, es.raw("robot"), es._k("robot")),
            action=es.choice("do", ROBOT_ACTIONS),  # type: ignore[arg-type]
        )
        es.done()
        out.append(ev)
    # Each robot's events must make sense in time order.
    by_robot: dict[int, list[tuple[int, RobotEvent]]] = {}
    for i, ev in enumerate(out):
        by_robot.setdefault(ev.robot, []).append((i, ev))
    for evs in by_robot.values():
        evs.sort(key=lambda t: (t[1].at, t[0]))
        state = "absent" if evs[0][1].action == "join" else "up"
        for n_ev, (i, ev) in enumerate(evs):
            key = f"{sec._k('robots')}[{i}].do"
            before, after, why = LIFECYCLE[ev.action]
            if state not in before or (ev.action == "join" and n_ev != 0):
                raise ScenarioError(
                    f"robot {ev.robot} cannot {ev.action} at {ev.at:g}: it is {state} then ({why})",
                    file=sec.file,
                    key=key,
                )
            state = after
    return tuple(sorted(out, key=lambda e: e.at))


def _read_localization(sec: Section) -> float:
    ls = sec.section("localization", required=False)
    sigma = read_field(ls, FaultsSpec, "localization_sigma", key="sigma")
    ls.done()
    return float(sigma)


def _check_fault_robots(f: FaultsSpec, n: int, file: Path | None) -> None:
    for ev in f.events:
        if ev.robot >= n:
            raise ScenarioError(
                f"robot {ev.robot} does not exist (the scenario has {n} robots: 0..{n - 1})",
                file=file,
                key="faults.robots",
            )
    for i, part in enumerate(f.partitions):
        for grp in part.groups:
            for r in grp:
                if r >= n:
                    raise ScenarioError(
                        f"robot {r} does not exist (the scenario has {n} robots: 0..{n - 1})",
                        file=file,
                        key=f"faults.partitions[{i}].groups",
                    )


def parse_scenario(doc: Any, file: Path | None = None) -> Scenario:
    """Validate a scenario document (already parsed from YAML)."""
    top = Section(doc, file, "")
    name = top.string("name", file.stem if file is not None else "scenario")
    description = top.raw("description", "")
    if not isinstance(description, str):
        raise top.err("description", "must be a string")
    seed = top.number("seed", 0, lo=0, hi=2**63 - 1, integer=True)
    load_rules()  # rules of one's own (dsd.rules), named in DSD_RULES
    method = top.choice("method", tuple(METHODS), "gvd")  # dsd.methods' registry
    units: Units = top.choice("units", ("cells", "m"))  # type: ignore[assignment]
    frame = top.choice("frame", ("image", "map"), "image")
    map_spec = _read_map(top.section("map"))
    if frame == "map" and (units != "m" or not map_spec.ros):
        raise top.err(
            "frame",
            "`frame: map` (the ROS map frame) needs `units: m` and a ROS map (`map.ros`), "
            f"got units {units!r} and {'a ROS map' if map_spec.ros else 'a plain image'}",
        )
    grid = read_spec(top.section("grid", required=False), GridSpec)
    gs = top.section("gvd", required=False)
    gvd = read_spec(gs, GvdSpec, done=False)
    if gs.raw("roadmap", None) is not None:
        gvd = dataclasses.replace(gvd, roadmap=gs.path("roadmap"))
    gs.done()
    ms = top.section("metric", required=False)
    metric = read_spec(ms, MetricSpec, done=False)
    w1, w2 = metric.w1, metric.w2
    if w1 < w2:
        raise ms.err("w1", f"must be at least w2 ({w2}), the paper takes W1 >> W2; got {w1}")
    ms.done()
    density = _read_density_spec(top.section("density"))
    robots = _read_robots(top.section("robots"))
    rs = top.section("run", required=False)
    run = read_spec(rs, RunSpec, done=False)
    run = dataclasses.replace(run, stop=read_spec(rs.section("stop", required=False), StopSpec))
    rs.done()
    runtime = read_spec(top.section("runtime", required=False), RuntimeSpec)
    faults = _read_faults(top.section("faults", required=False))
    _check_fault_robots(faults, len(robots.starts), file)
    top.done()
    return Scenario(
        name=name,
        file=file,
        seed=seed,
        units=units,
        map=map_spec,
        grid=grid,
        gvd=gvd,
        metric=metric,
        density=density,
        robots=robots,
        run=run,
        runtime=runtime,
        faults=faults,
        description=description,
        method=method,
        frame=frame,  # type: ignore[arg-type]
    )


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load and validate a scenario YAML file, with ``--set KEY=VALUE`` ``overrides``
    (:mod:`dsd.overrides`) applied first.

    Raises
    ------
    ScenarioError
        On any problem, naming the file and the key (and the ``--set`` it came from).
    """
    p = Path(path)
    doc = load_yaml(p, ScenarioError)
    if not overrides:
        return parse_scenario(doc, p)
    from .overrides import apply_overrides

    changed = apply_overrides(doc, overrides)
    try:
        return parse_scenario(doc, p)
    except ScenarioError as err:
        k = err.key or ""
        src = next((c for c in changed if k == c or k.startswith((c + ".", c + "["))), None)
        if src is None:
            raise
        raise ScenarioError(err.message, file=f"{p} with --set {src}", key=err.key) from None
