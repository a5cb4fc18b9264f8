"""From a scenario to an :class:`~dsd.environment.Environment` and the robots' start cells."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .decision import DecisionRule, default_margin
from .density import Density, density_grid, peak_of, scaled, shifted
from .distance import Distance, obstacle_distance
from .environment import Environment
from .errors import DsdError, MapError, ScenarioError
from .grid import centre_clearance, discretise
from .gvd import compute_gvd
from .limits import CELL_BYTES, MAX_CELLS
from .maps import OccupancyMap, load_image, load_ros_map
from .passages import lost_passages, passage_splits
from .roadmap import user_roadmap
from .scenario import Scenario

__all__ = [
    "build_environment",
    "check_starts",
    "components",
    "deadlock_patience",
    "decision_rule",
    "default_min_separation_px",
    "density_cells",
    "environment_on",
    "frame_origin",
    "load_occupancy",
    "margin",
    "start_cells",
    "start_warnings",
]


def default_min_separation_px(radius_px: float) -> float:
    """The GVD's default ``min_separation_px``: the robot's diameter in pixels, at least 3.

    Two sides of a passage a robot can use are at least a diameter apart, so no usable
    passage loses its bisector; the steps of a digitised slanted wall or a noisy scan edge
    are closer together than that, so their bisectors (combs of parallel spurs) vanish.
    Measured on the shipped real maps: end points 26 -> 10 (playpen), 11 -> 5 (depot),
    empty cycles 7 -> 0, 5 -> 0 (with the empty-cycle fill), no component count changed.
    """
    return max(3.0, 2.0 * radius_px)


def load_occupancy(scenario: Scenario) -> OccupancyMap:
    """Read the scenario's map; errors name the scenario file and the ``map`` key."""
    spec = scenario.map
    try:
        if spec.ros:
            return load_ros_map(spec.path, speckle_px=spec.speckle_px)
        assert spec.resolution is not None  # guaranteed by the loader
        return load_image(
            spec.path,
            resolution=spec.resolution,
            negate=spec.negate,
            occupied_thresh=spec.occupied_thresh,
            free_thresh=spec.free_thresh,
            mode=spec.mode,
            speckle_px=spec.speckle_px,
        )
    except MapError as err:
        raise ScenarioError(
            str(err), file=scenario.file, key="map.ros" if spec.ros else "map.image"
        ) from err


def frame_origin(scenario: Scenario, occ: OccupancyMap) -> tuple[float, float] | None:
    """Where the scenario's frame puts the image's lower-left corner: the map's ROS origin
    under ``frame: map``, else ``None`` (the image frame).

    Raises
    ------
    ScenarioError
        If the map's origin has a yaw (``frame`` names the key): a rotated map frame is not
        supported.
    """
    if scenario.frame != "map":
        return None
    ox, oy, yaw = occ.origin
    if abs(yaw) > 1e-9:
        raise ScenarioError(
            f"the map's origin has a yaw of {yaw:g} rad; `frame: map` supports only an "
            "unrotated map frame (yaw 0); use `frame: image` (metres from the image's "
            "lower-left corner)",
            file=scenario.file,
            key="frame",
        )
    return (float(ox), float(oy))


def density_cells(
    scenario: Scenario,
    dens: Density,
    free: NDArray[np.bool_],
    cell: float,
    *,
    cell_px: int | None,
    map_shape: tuple[int, int] | None,
    origin: tuple[float, float] | None,
    key: str,
) -> NDArray[np.float64]:
    """``dens`` (in the scenario's units and frame) at every cell centre of a grid whose
    free cells are ``free``.

    Raises
    ------
    ScenarioError
        Naming ``key``, if it cannot be evaluated, is zero on every free cell, or has
        (almost) no mass on the map.
    """
    R, C = free.shape
    if scenario.units == "cells":
        dens = scaled(dens, cell)
    if origin is not None:
        dens = shifted(dens, -origin[0], -origin[1])
    try:
        phi = density_grid(dens, R, C, cell, cell_px=cell_px, map_shape=map_shape)
    except MapError as err:
        raise ScenarioError(str(err), file=scenario.file, key=key) from err
    if not np.any(phi[free] > 0):
        raise ScenarioError(
            "the density is zero on every free cell: nothing to cover",
            file=scenario.file,
            key=key,
        )
    peak = peak_of(dens)
    on_map = float(phi[free].max())
    if peak > 0 and on_map < 1e-6 * peak:
        raise ScenarioError(
            f"the density has (almost) no mass on the map: its largest value on a free cell "
            f"is {on_map:.3g}, {on_map / peak:.1e} of its peak {peak:g}; is a centre outside "
            f"the map ({C * cell:.2f} x {R * cell:.2f} m)?",
            file=scenario.file,
            key=key,
        )
    return phi


def build_environment(scenario: Scenario) -> Environment:
    """Map -> GVD (image resolution) -> grid graph and VGVD -> density -> Environment.

    Raises
    ------
    ScenarioError
        If the map cannot be read or holds no space for a robot, naming file and key.
    """
    return environment_on(scenario, load_occupancy(scenario))


def environment_on(
    scenario: Scenario, occ: OccupancyMap, *, distance: Distance | None = None
) -> Environment:
    """:func:`build_environment` on the occupancy ``occ`` (the scenario's map as loaded, or
    as a change of the world left it: :mod:`dsd.timeline`); ``distance``: the transforms of
    ``occ.free``, made already (:func:`dsd.distance.updated_distance`).

    Raises
    ------
    ScenarioError
        If the map holds no space for a robot, naming file and key.
    """
    res = occ.resolution
    p = scenario.grid.cell_px
    cell = p * res
    radius_px = scenario.robots.radius / res
    H, W = occ.shape
    cells = -(-H // p) * -(-W // p)
    if cells > MAX_CELLS:
        raise ScenarioError(
            f"the map's {W} x {H} pixels in cells of {p} px make {cells} cells, more than the "
            f"{MAX_CELLS} allowed (dsd.limits: about {CELL_BYTES} bytes each while the grid is "
            "built); use larger cells",
            file=scenario.file,
            key="grid.cell_px",
        )
    if not radius_px < max(H, W):
        raise ScenarioError(
            f"a robot of radius {scenario.robots.radius} m is {radius_px:.3g} pixels at "
            f"{res:g} m/px, larger than the map ({W} x {H} px)",
            file=scenario.file,
            key="robots.radius",
        )
    prune_m = scenario.gvd.prune_length if scenario.gvd.prune_length is not None else 4 * cell
    sep = scenario.gvd.min_separation_px
    if sep is None:
        sep = default_min_separation_px(radius_px)
    gvd = compute_gvd(
        occ.free,
        robot_radius_px=radius_px,
        min_separation_px=sep,
        prune_px=prune_m / res,
        distance=distance,
    )
    if scenario.gvd.roadmap is not None:
        try:
            gvd = user_roadmap(scenario.gvd.roadmap, gvd, res)
        except MapError as err:
            raise ScenarioError(str(err), file=scenario.file, key="gvd.roadmap") from err
    if not gvd.safe.any():
        raise ScenarioError(
            f"no free space in the map can hold a robot of radius {scenario.robots.radius} m "
            f"(largest clearance {float(gvd.edt.max()) * res:.3f} m)",
            file=scenario.file,
            key="robots.radius",
        )
    cg = discretise(occ.free, gvd.safe, gvd.mask, gvd.edt, p)
    if not cg.free.any():
        raise ScenarioError(
            f"no grid cell is free for a robot of radius {scenario.robots.radius} m with "
            f"cells of {cell:.3f} m; use smaller cells or a smaller robot",
            file=scenario.file,
            key="grid.cell_px",
        )
    clearance_px = cg.clearance_px
    if occ.raw_free is not None:
        # cleaning freed pixels: clearance is measured against the map as loaded
        edt_raw, _ = obstacle_distance(occ.raw_free)
        clearance_px = centre_clearance(edt_raw[1:-1, 1:-1], p)
    origin = frame_origin(scenario, occ)
    phi = density_cells(
        scenario,
        scenario.density.density,
        cg.free,
        cell,
        cell_px=p,
        map_shape=occ.shape,
        origin=origin,
        key="density",
    )
    try:
        return Environment(
            free=cg.free,
            vgvd=cg.vgvd,
            density=phi,
            w1=scenario.metric.w1,
            w2=scenario.metric.w2,
            cell_size=cell,
            edges=cg.edges,
            clearance=clearance_px * res,
            occupancy=occ,
            gvd=gvd,
            cell_px=p,
            frame_origin=origin,
        )
    except DsdError as err:
        raise ScenarioError(str(err), file=scenario.file, key="metric") from err


def start_cells(scenario: Scenario, env: Environment) -> list[tuple[int, int]]:
    """The robots' start cells, checked: free, distinct and discs not overlapping.

    Raises
    ------
    ScenarioError
        The first problem, naming ``robots.positions[i]`` (or ``robots.cells[i]``).
    """
    cells, problems = check_starts(scenario, env)
    if problems:
        raise problems[0]
    return cells  # type: ignore[return-value]


def check_starts(
    scenario: Scenario, env: Environment
) -> tuple[list[tuple[int, int] | None], list[ScenarioError]]:
    """Every start's cell (``None`` outside the grid) and every problem with the starts, in
    order (for :func:`start_cells`, and for ``dsd inspect``, which draws bad starts)."""
    key = "robots.cells" if scenario.robots.starts[0][0] == "cell" else "robots.positions"
    R, C = env.shape
    cells: list[tuple[int, int] | None] = []
    problems: list[ScenarioError] = []
    f = env.cell_size if scenario.units == "cells" else 1.0
    for i, (kind, val) in enumerate(scenario.robots.starts):
        k = f"{key}[{i}]"
        if kind == "cell":
            r, c = int(val[0]), int(val[1])
            if not (0 <= r < R and 0 <= c < C):
                problems.append(
                    ScenarioError(
                        f"cell {(r, c)} is outside the {R} x {C} grid", file=scenario.file, key=k
                    )
                )
                cells.append(None)
                continue
        else:
            ox, oy = env.origin_xy
            x, y = val[0] * f - ox, val[1] * f - oy
            if not (0 <= x < C * env.cell_size and 0 <= y < R * env.cell_size):
                where = (
                    f"x in [{ox:.2f}, {ox + C * env.cell_size:.2f}), y in [{oy:.2f}, "
                    f"{oy + R * env.cell_size:.2f}) m in the map frame"
                    if scenario.frame == "map"
                    else f"{C * env.cell_size:.2f} x {R * env.cell_size:.2f} m"
                )
                problems.append(
                    ScenarioError(
                        f"point ({val[0]}, {val[1]}) {scenario.units} is outside the map "
                        f"({C} x {R} cells, {where})",
                        file=scenario.file,
                        key=k,
                    )
                )
                cells.append(None)
                continue
            r, c = env.cell_of((x, y))
        if not env.free[r, c]:
            problems.append(
                ScenarioError(
                    f"start cell {(r, c)} is not free "
                    f"({_why_not_free(scenario, env, (r, c), val)})",
                    file=scenario.file,
                    key=k,
                )
            )
        cells.append((r, c))
    placed = [i for i, c in enumerate(cells) if c is not None]
    if len(placed) >= 2:
        from scipy.spatial import cKDTree

        two_r = 2 * scenario.robots.radius
        centres = env.centres([c for c in cells if c is not None])
        pairs = sorted(
            (max(a, b), min(a, b)) for a, b in cKDTree(centres).query_pairs(two_r, eps=0.0)
        )
        for a, b in pairs:
            d = float(np.hypot(*(centres[a] - centres[b])))
            if d >= two_r:
                continue
            i, j = placed[a], placed[b]
            problems.append(
                ScenarioError(
                    f"robot {i} at {cells[i]} overlaps robot {j} at {cells[j]} "
                    f"({d:.3f} m apart, discs need {two_r:.3f} m)",
                    file=scenario.file,
                    key=f"{key}[{i}]",
                )
            )
    return cells, problems


def _why_not_free(
    scenario: Scenario, env: Environment, cell: tuple[int, int], val: tuple[float, float]
) -> str:
    """Why a start is not a free cell, in a newcomer's words."""
    kind = scenario.robots.starts[0][0]
    if kind == "cell":
        x, y = (float(v) for v in env.centre(cell))
    else:
        f = env.cell_size if scenario.units == "cells" else 1.0
        x, y = val[0] * f - env.origin_xy[0], val[1] * f - env.origin_xy[1]
    what = env.occupancy.what_is(x, y) if env.occupancy is not None else "occupied"
    if what == "unknown":
        return "in unknown space: the map has not seen it (grey in the image)"
    if what == "occupied" or env.clearance[cell] <= 0:
        return "inside an obstacle"
    if not env.free[cell] and env.clearance[cell] > scenario.robots.radius:
        return "its cell overlaps an obstacle or unknown space"
    return f"too close to an obstacle for a robot of radius {scenario.robots.radius} m"


def margin(scenario: Scenario, env: Environment) -> float:
    """The collision-rule margin: the scenario's, or twice the longest step."""
    m = scenario.robots.margin
    return default_margin(env.cell_size) if m is None else m


def deadlock_patience(scenario: Scenario) -> int:
    """Iterations positions may stand still with a robot held back before a lockstep run
    ends as deadlocked: the convergence window plus the neighbour timeout (default 20
    iterations), so that a crashed or unheard neighbour's last pose has expired first."""
    nt = scenario.runtime.neighbour_timeout
    return scenario.run.convergence_window + (20 if nt is None else math.ceil(nt))


def decision_rule(scenario: Scenario, env: Environment) -> DecisionRule:
    """The scenario's decision rule: radius, margin, dead-band, method and gradient."""
    return DecisionRule(
        radius=scenario.robots.radius,
        margin=margin(scenario, env),
        deadband=scenario.run.deadband,
        method=scenario.method,
        gradient=scenario.run.gradient,
    )


def components(env: Environment) -> tuple[int, NDArray[np.int64]]:
    """Connected components of the grid graph: ``(count, label per cell)``, -1 off it."""
    from .grid import _graph_components

    R, C = env.shape
    lab = _graph_components(R, C, env.edges.ravel(), env.free.ravel())
    return int(lab.max()) + 1, lab.reshape(R, C)


SHOWN_PASSAGES = 8  # lost passages described one by one; the rest are counted


def start_warnings(env: Environment, starts: list[tuple[int, int]]) -> list[str]:
    """What the run will do that the user may not expect (the run still makes sense).

    - speckle removal freed occupied pixels (robots may cross what was an obstacle);
    - a passage the robot can use at pixel resolution is lost in the cell graph
      (:mod:`dsd.passages`: where, and which cell size keeps it);
    - a robot in a free component with no VGVD cell cannot reach the roadmap: it stays;
    - free components that hold no robot are never covered (they still count in H*).
    """
    n, lab = components(env)
    out = []
    occ = env.occupancy
    if occ is not None and occ.speckles_removed:
        out.append(
            f"speckle removal (map.speckle_px) turned {occ.speckles_removed} pixels in "
            f"{occ.speckle_blobs} blob(s) free: robots may plan through them; clearance is "
            "measured against the map as loaded"
        )
    if occ is not None and env.cell_px is not None:
        splits = passage_splits(env)
        shown = lost_passages(env, most=SHOWN_PASSAGES, splits=splits)
        out += [lp.message(env.cell_px, occ.resolution) for lp in shown]
        if len(splits) > len(shown):
            out.append(
                f"... and {len(splits) - len(shown)} more passages lost ({len(splits)} in all; "
                f"the first {len(shown)} are listed above)"
            )
    for i, c in enumerate(starts):
        comp = lab[c]
        if not env.vgvd[lab == comp].any():
            out.append(
                f"robot {i} starts in a free component of {int((lab == comp).sum())} cells "
                "with no GVD: it cannot reach the roadmap and will stay where it is"
            )
    held = {int(lab[c]) for c in starts}
    empty = [k for k in range(n) if k not in held]
    if empty:
        cells = int(np.isin(lab, empty).sum())
        out.append(
            f"{len(empty)} free component(s) of {cells} cells in all hold no robot and will "
            "not be covered (their density still counts in H*)"
        )
    return out
