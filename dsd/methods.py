"""The deployment method: the paper's GVD method and the two it extends, as baselines.

``gvd`` (default)
    The paper: edges on the VGVD cost W2 times their length, elsewhere W1 >> W2; a robot
    off the VGVD first drives to it.
``geodesic``
    Geodesic Voronoi coverage without the GVD (Bhattacharya et al. 2014; Pimenta et al.
    2008): one weight everywhere (W1 = W2) and no VGVD constraint — every free cell counts
    as roadmap, so the same modified Dijkstra gives the geodesic cells and gradient.
``euclidean``
    Lloyd-style coverage (Cortes et al. 2004): Euclidean Voronoi cells (through walls),
    each robot stepping to the free neighbouring cell that most lowers its cell's cost
    ``sum phi |q - p|^2``, i.e. toward its cell's centroid, and kept in free cells.

The metric each method optimises differs, so :func:`plain_geodesic_cost` (shortest path in
metres through free cells, W1 = W2 = 1) puts them on one scale.

**One registry**, :data:`METHODS`: a :class:`MethodSpec` says everything a method is — the
environment its robots decide on (its metric), its cost and cells, its step rule, whether
its robots rest on the VGVD. To add one, register a spec (``register_method``); the scenario
loader (``method:``), the decision rule, both engines, the outcome and the figures read it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .cost import tessellate, tessellation_cost
from .environment import Environment
from .errors import DsdError

__all__ = [
    "METHODS",
    "Method",
    "MethodSpec",
    "decision_environment",
    "euclidean_cells",
    "free_centres",
    "load_rules",
    "method_cost",
    "method_owner",
    "plain_geodesic_cost",
    "register_method",
    "spec_of",
]

Method = Literal["gvd", "geodesic", "euclidean"]  # the shipped ones (METHODS may hold more)
Cells = Sequence[tuple[int, int]]


@dataclass(frozen=True)
class MethodSpec:
    """What a deployment method is.

    name
        Its name (``method:`` in a scenario).
    summary
        One line for ``--help`` and the docs.
    decision_env
        The environment its robots decide on, from the true one (its metric: weights and
        roadmap).
    partition
        ``"graph"``: the modified-Dijkstra cells and cost of :mod:`dsd.cost` on that
        environment; ``"euclidean"``: Euclidean Voronoi cells, cost ``sum phi |q - p|^2``.
    step
        ``"roadmap"``: the paper's step (to the VGVD, then the gradient of H* along it);
        ``"lloyd"``: to the free neighbouring cell that most lowers the own cell's cost.
        The step rules themselves live in :mod:`dsd.decision` (``STEPS``).
    roadmap
        Whether its robots come to rest on the VGVD (what "converged" asks of them).
    cells_label
        How its cells are named in figure titles.
    """

    name: str
    summary: str
    decision_env: Callable[[Environment], Environment]
    partition: Literal["graph", "euclidean"] = "graph"
    step: str = "roadmap"
    roadmap: bool = True
    cells_label: str = ""


#: every deployment method, by name
METHODS: dict[str, MethodSpec] = {}


_LOADED: set[str] = set()


def load_rules() -> None:
    """Import the rule files named in ``DSD_RULES`` (paths separated by ``os.pathsep``), once
    each: each registers its rules (:func:`dsd.rules.register_rule`). The scenario loader and
    the decision rule call it before they look a method up, so that every process (a
    launcher's agents inherit the variable) knows the same rules.

    Raises
    ------
    DsdError
        Naming the file, if one cannot be read or fails as it is imported.
    """
    for part in os.environ.get("DSD_RULES", "").split(os.pathsep):
        if not part.strip() or part in _LOADED:
            continue
        _LOADED.add(part)
        path = os.path.abspath(part)
        if not os.path.isfile(path):
            raise DsdError(f"DSD_RULES: {part}: no such file")
        name = "dsd_rule_" + os.path.splitext(os.path.basename(path))[0]
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise DsdError(f"DSD_RULES: {part}: not a Python file")
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except Exception as err:  # a user's file: whatever it raises, say where
            raise DsdError(f"DSD_RULES: {part}: {type(err).__name__}: {err}") from err


def register_method(spec: MethodSpec) -> MethodSpec:
    """Add ``spec`` to :data:`METHODS` (a name may be registered once)."""
    if spec.name in METHODS:
        raise ValueError(f"method {spec.name!r} is already registered")
    if spec.partition not in ("graph", "euclidean"):
        raise ValueError(f"method {spec.name!r}: partition must be graph or euclidean")
    METHODS[spec.name] = spec
    return spec


def spec_of(method: str) -> MethodSpec:
    """The spec of ``method``; ``KeyError`` naming the choices for an unknown one."""
    if method not in METHODS:
        load_rules()
    try:
        return METHODS[method]
    except KeyError:
        raise KeyError(f"unknown method {method!r}; one of {', '.join(METHODS)}") from None


def _geodesic_env(env: Environment) -> Environment:
    return dataclasses.replace(env, vgvd=env.free.copy(), w1=env.w2)


register_method(
    MethodSpec(
        "gvd",
        "the paper: W2 on the VGVD, W1 >> W2 elsewhere; robots first drive to the VGVD",
        lambda env: env,
        cells_label="each robot's cell on the GVD metric (GGVD*)",
    )
)
register_method(
    MethodSpec(
        "geodesic",
        "geodesic Voronoi coverage: one weight everywhere, every free cell is roadmap",
        _geodesic_env,
        cells_label="each robot's geodesic Voronoi cell",
    )
)
register_method(
    MethodSpec(
        "euclidean",
        "Lloyd's coverage: Euclidean Voronoi cells (through walls), steps to the centroid",
        lambda env: env,
        partition="euclidean",
        step="lloyd",
        roadmap=False,
        cells_label="each robot's Euclidean Voronoi cell",
    )
)


def decision_environment(env: Environment, method: str) -> Environment:
    """The environment the method's robots decide on (the true one for ``gvd``)."""
    return spec_of(method).decision_env(env)


def free_centres(env: Environment) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Flat indices of the free cells and their centres ``(x, y)`` in metres (cached)."""
    cache = env.__dict__.setdefault("_cache", {})
    got = cache.get("free_centres")
    if got is None:
        idx = np.flatnonzero(env.free.ravel())
        R, C = env.shape
        s = env.cell_size
        xy = np.stack([((idx % C) + 0.5) * s, (R - idx // C - 0.5) * s], axis=1)
        got = (idx, xy)
        cache["free_centres"] = got
    return got


def euclidean_cells(
    env: Environment,
    points: NDArray[np.float64],
    ids: Sequence[int],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """Euclidean Voronoi cells of ``points`` over the free cells (ties: smaller id).

    Returns ``(flat free-cell indices, squared distance to the owner, owner index)``."""
    idx, xy = free_centres(env)
    order = np.argsort(np.asarray(ids), kind="stable")  # argmin keeps the first: smaller id
    pts = np.asarray(points, dtype=np.float64)[order]
    best = np.full(idx.size, np.inf)
    owner = np.full(idx.size, -1, dtype=np.int64)
    for k, (px, py) in enumerate(pts):  # n passes over F cells: no F x n matrix in memory
        d2 = (xy[:, 0] - px) ** 2 + (xy[:, 1] - py) ** 2
        better = d2 < best
        best[better] = d2[better]
        owner[better] = order[k]
    return idx, best, owner


def method_cost(
    env: Environment, cells: Sequence[tuple[int, int]], ids: Sequence[int] | None, method: str
) -> float:
    """H under the method's own metric (``env``: its decision environment)."""
    if not cells:
        return 0.0
    if spec_of(method).partition == "euclidean":
        idv = list(range(len(cells))) if ids is None else list(ids)
        idx, d2, _ = euclidean_cells(env, env.centres(cells), idv)
        return float(np.dot(d2, env.density.ravel()[idx]) * env.cell_area)
    return tessellation_cost(env, cells, ids)


def method_owner(
    env: Environment, cells: Sequence[tuple[int, int]], method: str
) -> tuple[NDArray[np.int64], float]:
    """Each cell's owner (index into ``cells``, -1 where none) and H, for the figures."""
    if spec_of(method).partition == "euclidean":
        idx, d2, own = euclidean_cells(env, env.centres(cells), list(range(len(cells))))
        owner = np.full(env.shape[0] * env.shape[1], -1, dtype=np.int64)
        owner[idx] = own
        H = float(np.dot(d2, env.density.ravel()[idx]) * env.cell_area)
        return owner.reshape(env.shape), H
    t = tessellate(env, cells)
    return t.owner.astype(np.int64), t.cost


def plain_geodesic_cost(env: Environment, cells: Sequence[tuple[int, int]]) -> float:
    """H with plain shortest-path distances in metres through free cells (W1 = W2 = 1)."""
    plain = dataclasses.replace(env, vgvd=env.free.copy(), w1=1.0, w2=1.0)
    return tessellate(plain, cells).cost
