"""The environment a robot plans in: grid graph, VGVD, density and the metric (eq. 9).

Conventions (everywhere in dsd): cells are ``(row, col)``, row 0 at the top; world points are
``(x, y)`` metres, x along columns, y up, origin at the grid's lower-left corner. The centre of
cell ``(r, c)`` is ``((c + 0.5) s, (rows - r - 0.5) s)`` with ``s`` the cell size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import DIR_DC, DIR_DR
from .errors import GraphError
from .grid import grid_edges

if TYPE_CHECKING:
    from .gvd import GvdResult
    from .maps import OccupancyMap

__all__ = ["Environment"]

_SQRT2 = math.sqrt(2.0)


def _edge_ticks(
    w1: float, w2: float, cell_size: float, n_vertices: int
) -> tuple[NDArray[np.int64], float]:
    """Integer edge costs and the cost of one tick.

    The smallest edge (W2 * s) is about 2**32 ticks unless the longest possible path would
    then overflow int64, in which case ticks get coarser.
    """
    costs = np.array(
        [w1 * cell_size, w1 * cell_size * _SQRT2, w2 * cell_size, w2 * cell_size * _SQRT2]
    )
    tick = max(costs.min() / 2.0**32, costs.max() * max(n_vertices, 1) / 2.0**61)
    return np.round(costs / tick).astype(np.int64), float(tick)


@dataclass(frozen=True, eq=False)
class Environment:
    """Grid graph with VGVD and density; everything a robot needs to decide.

    Attributes
    ----------
    free : ndarray of bool, shape (rows, cols)
        Vertices of the graph.
    vgvd : ndarray of bool, shape (rows, cols)
        Cells holding a piece of the GVD (subset of ``free``).
    density : ndarray of float64, shape (rows, cols)
        phi at the cell centres, non-negative.
    w1, w2 : float
        Edge weights off and on the VGVD (eq. 9), ``w1 >= w2 > 0``.
    cell_size : float
        Cell side ``s`` in metres.
    edges : ndarray of uint8, shape (rows, cols)
        Direction bit masks of the graph's edges.
    clearance : ndarray of float64, shape (rows, cols)
        Distance in metres from each cell centre to the nearest obstacle (``inf`` when the
        environment was built from arrays without a pixel map).
    frame_origin : tuple of float or None
        Under ``frame: map``, the map's ROS origin: what to add to an image-frame point to
        give it in the map frame. ``None``: the scenario uses the image frame. Inputs and
        outputs only.
    """

    free: NDArray[np.bool_]
    vgvd: NDArray[np.bool_]
    density: NDArray[np.float64]
    w1: float
    w2: float
    cell_size: float
    edges: NDArray[np.uint8]
    clearance: NDArray[np.float64]
    occupancy: OccupancyMap | None = None
    gvd: GvdResult | None = None
    cell_px: int | None = None
    # under `frame: map`, the ROS map frame's origin, added to an image-frame point to give
    # it in the map frame; None: the image frame. Planning never uses it.
    frame_origin: tuple[float, float] | None = None
    ticks: NDArray[np.int64] = field(init=False, repr=False)
    tick: float = field(init=False, repr=False)
    _shape: tuple[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        R, C = self.free.shape
        for name in ("vgvd", "density", "edges", "clearance"):
            arr = getattr(self, name)
            if arr.shape != (R, C):
                raise GraphError(f"`{name}` has shape {arr.shape}, expected {(R, C)}")
        if not (math.isfinite(self.w1) and math.isfinite(self.w2) and self.w1 >= self.w2 > 0):
            raise GraphError(f"need w1 >= w2 > 0, got w1={self.w1!r}, w2={self.w2!r}")
        if not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise GraphError(
                f"`cell_size` must be a positive number of metres, got {self.cell_size!r}"
            )
        if np.any(self.vgvd & ~self.free):
            raise GraphError("`vgvd` contains cells that are not free")
        if not np.all(np.isfinite(self.density)) or np.any(self.density < 0):
            raise GraphError("`density` must be finite and non-negative")
        ticks, tick = _edge_ticks(self.w1, self.w2, self.cell_size, R * C)
        object.__setattr__(self, "_shape", (int(R), int(C)))
        object.__setattr__(self, "ticks", ticks)
        object.__setattr__(self, "tick", tick)
        for name in ("free", "vgvd", "density", "edges", "clearance"):
            getattr(self, name).setflags(write=False)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_arrays(
        cls,
        free: ArrayLike,
        vgvd: ArrayLike,
        density: ArrayLike,
        *,
        w1: float,
        w2: float,
        cell_size: float,
    ) -> Environment:
        """Build an environment from cell arrays (no pixel map): edges join 8-neighbouring
        free cells, a diagonal only where both side cells are free."""
        free_a = np.array(free, dtype=bool)
        if free_a.ndim != 2:
            raise GraphError(f"`free` must be 2-D, got shape {free_a.shape}")
        vg = np.array(vgvd, dtype=bool)
        den = np.array(density, dtype=np.float64)
        if den.ndim == 0:
            den = np.full(free_a.shape, float(den))
        return cls(
            free=free_a,
            vgvd=vg,
            density=den,
            w1=float(w1),
            w2=float(w2),
            cell_size=float(cell_size),
            edges=grid_edges(free_a),
            clearance=np.full(free_a.shape, np.inf),
        )

    # -- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self._shape

    @property
    def cell_area(self) -> float:
        """w-bar of eq. 11: the area of one cell in m^2."""
        return self.cell_size * self.cell_size

    def centre(self, cell: tuple[int, int]) -> NDArray[np.float64]:
        """World point ``(x, y)`` of the centre of ``cell``."""
        r, c = cell
        return np.array([(c + 0.5) * self.cell_size, (self._shape[0] - r - 0.5) * self.cell_size])

    def centres(self, cells: ArrayLike) -> NDArray[np.float64]:
        """Centres of an ``(n, 2)`` array of cells, as ``(n, 2)`` world points."""
        if type(cells) is np.ndarray and cells.dtype == np.int64 and cells.size <= 64:
            # a few integer cells (a decision's crowd): the same arithmetic, without numpy's
            # calls (integers below 2**53 subtract exactly either way)
            s, R = self.cell_size, self._shape[0]
            pts = [((c + 0.5) * s, (R - r - 0.5) * s) for r, c in cells.reshape(-1, 2).tolist()]
            return np.array(pts, np.float64).reshape(-1, 2)
        a = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        out = np.empty_like(a)
        np.multiply(a[:, 1] + 0.5, self.cell_size, out=out[:, 0])
        np.multiply(self._shape[0] - a[:, 0] - 0.5, self.cell_size, out=out[:, 1])
        return out

    def to_frame(self, points: ArrayLike) -> NDArray[np.float64]:
        """Image-frame points ``(..., 2)`` in the scenario's frame (:attr:`frame_origin`)."""
        pts = np.asarray(points, dtype=np.float64)
        return pts if self.frame_origin is None else pts + np.asarray(self.frame_origin)

    @property
    def origin_xy(self) -> tuple[float, float]:
        """:attr:`frame_origin`, ``(0, 0)`` in the image frame."""
        return (0.0, 0.0) if self.frame_origin is None else self.frame_origin

    def cell_of(self, point: ArrayLike) -> tuple[int, int]:
        """The cell containing world point ``(x, y)`` (clipped to the grid)."""
        return self.cells_of(np.asarray(point, dtype=np.float64).reshape(1, 2))[0]

    def cells_of(self, points: ArrayLike) -> list[tuple[int, int]]:
        """:meth:`cell_of` of every point of ``points`` (shape ``(n, 2)``), in one pass."""
        R, C = self.shape
        s = self.cell_size
        floor = math.floor
        return [
            (min(max(R - 1 - floor(y / s), 0), R - 1), min(max(floor(x / s), 0), C - 1))
            for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2).tolist()
        ]

    def neighbours(self, cell: tuple[int, int]) -> list[tuple[int, int]]:
        """Graph neighbours of ``cell`` in direction order E, NE, N, NW, W, SW, S, SE."""
        r, c = cell
        e = int(self.edges[r, c])
        return [(r + int(DIR_DR[k]), c + int(DIR_DC[k])) for k in range(8) if (e >> k) & 1]

    def edge_ticks(self, a: tuple[int, int], b: tuple[int, int]) -> int:
        """The cost in ticks of the edge between neighbouring cells ``a`` and ``b`` (see
        :mod:`dsd._kernels`: W2 between two VGVD cells, else W1; diagonals longer)."""
        diag = a[0] != b[0] and a[1] != b[1]
        return int(self.ticks[int(diag) + (2 if self.vgvd[a] and self.vgvd[b] else 0)])

    def check_cell(self, cell: object, what: str = "cell") -> tuple[int, int]:
        """Validate a ``(row, col)`` pair inside the grid; returns it as ints."""
        try:
            r, c = (int(v) for v in cell)  # type: ignore[attr-defined]
        except (TypeError, ValueError) as err:
            raise GraphError(f"{what} must be a (row, col) pair, got {cell!r}") from err
        R, C = self.shape
        if not (0 <= r < R and 0 <= c < C):
            raise GraphError(f"{what} {(r, c)} is outside the {R} x {C} grid")
        return (r, c)

    def flat(self, cell: tuple[int, int]) -> int:
        """Flat vertex index ``row * cols + col``."""
        return cell[0] * self.shape[1] + cell[1]

    def unflat(self, v: int) -> tuple[int, int]:
        """Inverse of :meth:`flat`."""
        return (int(v) // self.shape[1], int(v) % self.shape[1])
