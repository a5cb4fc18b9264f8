"""Event densities phi (Sect. 3.2): Gaussian, mixtures, uniform and images.

All parameters are in metres in the world frame (x along columns, y up, origin lower-left).
The scenario loader converts positions given in cells (as the paper gives them) to metres.
Densities are evaluated at cell centres by :func:`density_grid`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import MapError
from .maps import open_image
from .schema import num

__all__ = [
    "Density",
    "Gaussian",
    "ImageDensity",
    "Mixture",
    "Uniform",
    "density_grid",
    "peak_of",
    "scaled",
    "shifted",
]


@dataclass(frozen=True)
class Gaussian:
    """``amplitude * exp(-((x-x0)^2 / (2 sx^2) + (y-y0)^2 / (2 sy^2)))`` (paper, Fig. 1b)."""

    amplitude: float = field(metadata=num(lo=0.0))  # default 1.0 in a scenario file
    x0: float
    y0: float
    sigma_x: float
    sigma_y: float

    def __call__(self, x: NDArray[np.floating], y: NDArray[np.floating]) -> NDArray[np.float64]:
        return self.amplitude * np.exp(
            -((x - self.x0) ** 2) / (2 * self.sigma_x**2)
            - (y - self.y0) ** 2 / (2 * self.sigma_y**2)
        )


@dataclass(frozen=True)
class Uniform:
    """A constant density."""

    value: float = field(default=1.0, metadata=num(lo=0.0))

    def __call__(self, x: NDArray[np.floating], y: NDArray[np.floating]) -> NDArray[np.float64]:
        return np.full(np.broadcast(x, y).shape, float(self.value))


@dataclass(frozen=True)
class Mixture:
    """Sum of densities (e.g. several Gaussians, or a Gaussian over a uniform floor)."""

    components: tuple[Gaussian | Uniform, ...]

    def __call__(self, x: NDArray[np.floating], y: NDArray[np.floating]) -> NDArray[np.float64]:
        out = np.zeros(np.broadcast(x, y).shape)
        for comp in self.components:
            out = out + comp(x, y)
        return out


@dataclass(frozen=True)
class ImageDensity:
    """A grey image read as density: ``scale * value / 255`` (white is dense).

    The image must have the map image's size (averaged over each cell) or exactly one pixel
    per cell. Its lower-left corner is the map's.
    """

    path: Path
    scale: float = field(default=1.0, metadata=num(lo=0.0))


Density = Gaussian | Uniform | Mixture | ImageDensity


def _image_grid(
    spec: ImageDensity, rows: int, cols: int, cell_px: int | None, map_shape: tuple[int, int] | None
) -> NDArray[np.float64]:
    try:
        with open_image(spec.path, "density image") as img:
            arr = np.asarray(img.convert("L"), dtype=np.float64)
    except (OSError, ValueError) as err:
        raise MapError(f"{spec.path}: cannot read density image ({err})") from err
    if arr.shape == (rows, cols):
        grid = arr
    elif map_shape is not None and cell_px is not None and arr.shape == map_shape:
        p = cell_px
        padded = np.zeros((rows * p, cols * p))
        padded[rows * p - arr.shape[0] :, : arr.shape[1]] = arr
        counts = np.zeros_like(padded)
        counts[rows * p - arr.shape[0] :, : arr.shape[1]] = 1.0
        s = padded.reshape(rows, p, cols, p).sum(axis=(1, 3))
        n = counts.reshape(rows, p, cols, p).sum(axis=(1, 3))
        grid = np.divide(s, n, out=np.zeros_like(s), where=n > 0)
    else:
        want = f"{cols} x {rows} (one pixel per cell)"
        if map_shape is not None:
            want += f" or {map_shape[1]} x {map_shape[0]} (the map's size)"
        raise MapError(
            f"{spec.path}: density image is {arr.shape[1]} x {arr.shape[0]} pixels, expected {want}"
        )
    return grid * (spec.scale / 255.0)


def density_grid(
    spec: Density,
    rows: int,
    cols: int,
    cell_size: float,
    *,
    cell_px: int | None = None,
    map_shape: tuple[int, int] | None = None,
) -> NDArray[np.float64]:
    """Evaluate ``spec`` at every cell centre; returns a ``(rows, cols)`` float64 array."""
    if isinstance(spec, ImageDensity):
        out = _image_grid(spec, rows, cols, cell_px, map_shape)
    else:
        x = (np.arange(cols) + 0.5) * cell_size
        y = (rows - np.arange(rows) - 0.5) * cell_size
        out = np.asarray(spec(x[None, :], y[:, None]), dtype=np.float64)
        out = np.broadcast_to(out, (rows, cols)).copy()
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise MapError("density must be finite and non-negative everywhere")
    return out


def scaled(d: Density, f: float) -> Density:
    """``d`` with every length (centres, sigmas) times ``f`` (cells to metres)."""
    if isinstance(d, Gaussian):
        return Gaussian(d.amplitude, d.x0 * f, d.y0 * f, d.sigma_x * f, d.sigma_y * f)
    if isinstance(d, Mixture):
        return Mixture(tuple(scaled(c, f) for c in d.components))  # type: ignore[misc]
    return d


def peak_of(d: Density) -> float:
    """The largest value a Gaussian or uniform density (or a mixture of them) takes
    anywhere; 0 where that is not known (an image)."""
    if isinstance(d, Gaussian):
        return float(d.amplitude)
    if isinstance(d, Mixture):
        return max((peak_of(c) for c in d.components), default=0.0)
    return float(getattr(d, "value", 0.0))


def shifted(d: Density, dx: float, dy: float) -> Density:
    """``d`` moved by ``(dx, dy)`` (into another frame)."""
    if isinstance(d, Gaussian):
        return Gaussian(d.amplitude, d.x0 + dx, d.y0 + dy, d.sigma_x, d.sigma_y)
    if isinstance(d, Mixture):
        return Mixture(tuple(shifted(c, dx, dy) for c in d.components))  # type: ignore[misc]
    return d
