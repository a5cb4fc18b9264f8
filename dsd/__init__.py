"""dsd: distributed safe deployment of robot networks (the algorithm library).

This package imports neither asyncio nor zenoh; the runtime lives in :mod:`agents`.

Conventions: cells are ``(row, col)`` with row 0 at the top; world points are ``(x, y)``
metres, x along columns, y up, origin at the map's lower-left corner; the centre of cell
``(r, c)`` is ``((c + 0.5) s, (rows - r - 0.5) s)``.
"""

from __future__ import annotations

# first: numba must have a writable cache before any kernel is decorated (dsd._jit)
from . import _jit  # noqa: F401
from .api import Result, run
from .build import build_environment, load_occupancy, start_cells
from .cost import Tessellation, cell_costs, deployment_cost, tessellate
from .decision import Decision, DecisionRule, PlanCache, RobotView, decide, default_margin
from .density import Gaussian, ImageDensity, Mixture, Uniform, density_grid
from .dijkstra import DijkstraResult, modified_dijkstra
from .environment import Environment
from .errors import DsdError, GraphError, MapError, ScenarioError
from .gvd import GvdResult, compute_gvd
from .maps import OccupancyMap, load_image, load_map, load_ros_map
from .record import RunRecorder, Summary
from .reference import ReferenceRun, run_reference, run_scenario_reference
from .scenario import Scenario, load_scenario, parse_scenario

__all__ = [
    "Decision",
    "DecisionRule",
    "DijkstraResult",
    "DsdError",
    "Environment",
    "Gaussian",
    "GraphError",
    "GvdResult",
    "ImageDensity",
    "MapError",
    "Mixture",
    "OccupancyMap",
    "PlanCache",
    "ReferenceRun",
    "Result",
    "RobotView",
    "RunRecorder",
    "Scenario",
    "ScenarioError",
    "Summary",
    "Tessellation",
    "Uniform",
    "build_environment",
    "cell_costs",
    "compute_gvd",
    "decide",
    "default_margin",
    "density_grid",
    "deployment_cost",
    "load_image",
    "load_map",
    "load_occupancy",
    "load_ros_map",
    "load_scenario",
    "modified_dijkstra",
    "parse_scenario",
    "run",
    "run_reference",
    "run_scenario_reference",
    "start_cells",
    "tessellate",
]

__version__ = "0.1.0"
