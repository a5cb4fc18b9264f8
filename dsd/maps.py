"""Occupancy maps: PNG/PGM images and ROS ``map_server`` YAML files.

Conventions
-----------
A map is a boolean image ``free`` of shape ``(rows, cols)``, row 0 at the *top* as
the image is stored. World points are ``(x, y)`` metres with x along columns, y up
and the origin at the image's lower-left corner, so pixel ``(r, c)`` covers
``x in [c, c+1) * resolution`` and ``y in [rows-r-1, rows-r) * resolution``.
The ROS ``origin`` (pose of the lower-left pixel in the ROS map frame) is kept in
:attr:`OccupancyMap.origin` for export only.

Pixel classification follows ``map_server``: the occupancy probability of a pixel
is ``(255 - v) / 255`` (``v / 255`` with ``negate``), ``v`` the grey value (the mean
of the colour channels); it is occupied above ``occupied_thresh``, free below
``free_thresh`` and unknown in between. Unknown and transparent pixels are **not
free**: a robot never plans through space nobody has seen.

One deliberate deviation: in ``trinary`` mode a grey value of exactly 205 — what
``map_saver`` writes for unknown cells — is unknown whatever the thresholds. Nav2's own
``depot.yaml`` sets ``free_thresh: 0.25``, under which ``map_server`` would read 205
(occupancy 0.196) as free and let robots plan through the unseen space outside the walls.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from ._yaml import did_you_mean, load_yaml
from .errors import MapError, file_problem
from .limits import MAX_IMAGE_BYTES, MAX_MAP_PIXELS, MIN_RESOLUTION, regular_file

if TYPE_CHECKING:
    from PIL.Image import Image as PILImage

__all__ = [
    "DEFAULT_SPECKLE_PX",
    "OccupancyMap",
    "classify_pixels",
    "load_image",
    "load_map",
    "load_ros_map",
    "open_image",
    "remove_speckles",
]

#: Default largest area, in pixels, of a non-free blob removed as a speckle: none. Small
#: occupied blobs are often real (table legs, posts), and a robot's disc may touch one.
DEFAULT_SPECKLE_PX = 0

MapMode = Literal["trinary", "scale", "raw"]
_ROS_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
_SAVER_UNKNOWN = 205.0  # grey value map_saver writes for unknown cells


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A classified occupancy image.

    Attributes
    ----------
    free : ndarray of bool, shape (rows, cols)
        True where a pixel is known free (after speckle removal).
    resolution : float
        Metres per pixel.
    origin : tuple of float
        ROS origin ``(x, y, yaw)`` of the lower-left pixel, metres and radians.
    source : Path or None
        File the map came from.
    speckles_removed : int
        Number of pixels turned free by speckle removal.
    speckle_blobs : int
        Number of blobs removed.
    raw_free : ndarray of bool or None
        ``free`` as loaded, before speckle removal (``None`` when nothing was removed):
        clearance is always measured against it.
    occupied : ndarray of bool or None
        Occupied pixels; a pixel neither free nor occupied is unknown.
    """

    free: NDArray[np.bool_]
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: Path | None = None
    speckles_removed: int = 0
    speckle_blobs: int = 0
    raw_free: NDArray[np.bool_] | None = None
    occupied: NDArray[np.bool_] | None = None  # occupied pixels (the rest of ~free: unknown)

    @property
    def loaded_free(self) -> NDArray[np.bool_]:
        """Free pixels as loaded (before any cleaning)."""
        return self.free if self.raw_free is None else self.raw_free

    def what_is(self, x: float, y: float) -> str:
        """``free``, ``occupied``, ``unknown`` or ``outside`` at image-frame point (x, y) m."""
        H, W = self.free.shape
        r, c = int(H - y / self.resolution), int(x / self.resolution)
        if not (0 <= r < H and 0 <= c < W):
            return "outside"
        if self.free[r, c]:
            return "free"
        if self.occupied is None or self.occupied[r, c]:
            return "occupied"
        return "unknown"

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` in pixels."""
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    @property
    def size_m(self) -> tuple[float, float]:
        """``(width, height)`` in metres."""
        return (self.free.shape[1] * self.resolution, self.free.shape[0] * self.resolution)


@contextlib.contextmanager
def open_image(path: Path, what: str = "image") -> Iterator[PILImage]:
    """An image file opened for decoding, its size checked first: a regular file of at
    most :data:`~dsd.limits.MAX_IMAGE_BYTES` whose header (read, not yet decoded) gives at
    most :data:`~dsd.limits.MAX_MAP_PIXELS` pixels. Pillow's own bomb check, which warns
    and then raises past its larger limit, never comes into it."""
    from PIL import Image, UnidentifiedImageError

    if not Path(path).exists():
        raise MapError(f"{path}: no such {what} file")
    regular_file(path, max_bytes=MAX_IMAGE_BYTES, error=MapError)
    too_big = f"{path}: {what} has more than the {MAX_MAP_PIXELS} pixels allowed (dsd.limits)"
    with warnings.catch_warnings():
        # Pillow's limit is above ours: past it, ours says so in one line
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            src = Image.open(path)
        except Image.DecompressionBombError as err:
            raise MapError(too_big) from err
        except UnidentifiedImageError as err:
            raise MapError(f"{path}: not an image Pillow can read (PNG, PGM, ...)") from err
        except (OSError, SyntaxError, ValueError) as err:
            raise MapError(f"{path}: cannot read {what} ({err})") from err
    with src:
        if src.width * src.height > MAX_MAP_PIXELS:
            raise MapError(
                f"{path}: {what} of {src.width} x {src.height} pixels is more than the "
                f"{MAX_MAP_PIXELS} allowed (dsd.limits)"
            )
        yield src


def _read_pixels(path: Path) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
    """Grey values in [0, 255] and an alpha mask (True = transparent) or None."""
    try:
        with open_image(path) as src:
            img: PILImage = src
            img.load()
            mode = img.mode
            if mode in ("I", "I;16", "I;16B", "I;16L", "F"):
                arr = np.asarray(img, dtype=np.float64)
                top = 65535.0 if arr.max(initial=0) > 255 else 255.0
                return arr * (255.0 / top), None
            if mode == "P":
                img = img.convert("RGBA")
                mode = "RGBA"
            if mode == "1":
                img = img.convert("L")
                mode = "L"
            arr = np.asarray(img, dtype=np.float64)
    except (OSError, SyntaxError, ValueError) as err:
        raise MapError(f"{path}: cannot read image ({err})") from err
    if arr.ndim == 2:
        return arr, None
    alpha = None
    if mode in ("LA", "RGBA", "La", "RGBa"):
        alpha = arr[..., -1] < 128
        arr = arr[..., :-1]
    return arr.mean(axis=-1), alpha


def classify_pixels(
    grey: NDArray[np.floating],
    *,
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    mode: MapMode = "trinary",
    transparent: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Classify grey values (0-255) the way ROS ``map_server`` does.

    Returns
    -------
    (free, occupied) : ndarrays of bool
        Pixels neither free nor occupied are unknown.
    """
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(f"`mode` must be 'trinary', 'scale' or 'raw', got {mode!r}")
    unknown = None
    if mode == "trinary" and not negate:
        unknown = grey == _SAVER_UNKNOWN
    if mode == "raw":
        # Raw maps store occupancy 0..100 directly; anything above 100 is unknown.
        free = grey <= free_thresh * 100.0
        occupied = (grey >= occupied_thresh * 100.0) & (grey <= 100.0)
    else:
        occ = grey / 255.0 if negate else (255.0 - grey) / 255.0
        free = occ < free_thresh
        occupied = occ > occupied_thresh
    if unknown is not None:
        free &= ~unknown
    if transparent is not None:
        free &= ~transparent
        occupied &= ~transparent
    return np.asarray(free, dtype=bool), np.asarray(occupied, dtype=bool)


def remove_speckles(
    free: NDArray[np.bool_], max_px: int, occupied: NDArray[np.bool_] | None = None
) -> tuple[NDArray[np.bool_], int, int]:
    """Turn isolated occupied blobs of at most ``max_px`` pixels into free space.

    A blob is an 8-connected component of non-free pixels that does not touch the
    image border (the border stands for the map's outer wall) and, when ``occupied``
    is given, holds only occupied pixels (unknown space is never made free). Scan noise
    in real maps leaves such specks in the middle of rooms; each would grow its own GVD
    loop and a cell-sized hole in the graph.

    Off by default (``speckle_px: 0``): such a blob may be a real post, and nothing in a map
    tells the two apart.

    Returns
    -------
    (free, removed, blobs)
        The cleaned mask (a copy), how many pixels were freed, in how many blobs.
    """
    if max_px <= 0:
        return free.copy(), 0, 0
    labels, n = ndi.label(~free, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return free.copy(), 0, 0
    sizes = np.bincount(labels.ravel())
    small = sizes <= max_px
    small[0] = False
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small[border] = False
    if occupied is not None:
        has_unknown = np.bincount(labels[~free & ~occupied], minlength=n + 1) > 0
        small &= ~has_unknown
    kill = small[labels]
    out = free | kill
    return out, int(kill.sum()), int(small.sum())


def _check_resolution(resolution: float, where: str) -> float:
    try:
        res = float(resolution)
    except (TypeError, ValueError) as err:
        raise MapError(f"{where}: `resolution` must be a number, got {resolution!r}") from err
    if not math.isfinite(res) or res < MIN_RESOLUTION:
        raise MapError(
            f"{where}: `resolution` must be a positive number of metres per pixel, at least "
            f"{MIN_RESOLUTION:g}, got {res!r}"
        )
    return res


def load_image(
    path: str | Path,
    *,
    resolution: float,
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    mode: MapMode = "trinary",
    speckle_px: int = DEFAULT_SPECKLE_PX,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> OccupancyMap:
    """Load a PNG/PGM occupancy image.

    Parameters
    ----------
    path
        Image file; dark is occupied unless ``negate``.
    resolution
        Metres per pixel.
    negate, occupied_thresh, free_thresh, mode
        As in ROS ``map_server``.
    speckle_px
        Non-free blobs up to this many pixels are removed (see :func:`remove_speckles`).
    """
    path = Path(path)
    res = _check_resolution(resolution, str(path))
    for name, val in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not (isinstance(val, int | float) and 0.0 <= float(val) <= 1.0):
            raise MapError(f"{path}: `{name}` must be a number in [0, 1], got {val!r}")
    if free_thresh > occupied_thresh:
        raise MapError(
            f"{path}: `free_thresh` ({free_thresh}) must not exceed "
            f"`occupied_thresh` ({occupied_thresh})"
        )
    grey, transparent = _read_pixels(path)
    if grey.size == 0 or grey.shape[0] < 2 or grey.shape[1] < 2:
        raise MapError(f"{path}: image is empty ({grey.shape[1]} x {grey.shape[0]} pixels)")
    free, occupied = classify_pixels(
        grey,
        negate=negate,
        occupied_thresh=occupied_thresh,
        free_thresh=free_thresh,
        mode=mode,
        transparent=transparent,
    )
    cleaned, removed, blobs = remove_speckles(free, int(speckle_px), occupied)
    if not cleaned.any():
        raise MapError(f"{path}: no free pixel in the map (all occupied or unknown)")
    return OccupancyMap(
        free=cleaned,
        resolution=res,
        origin=origin,
        source=path,
        speckles_removed=removed,
        speckle_blobs=blobs,
        raw_free=free if removed else None,
        occupied=occupied & ~cleaned,
    )


def load_ros_map(path: str | Path, *, speckle_px: int = DEFAULT_SPECKLE_PX) -> OccupancyMap:
    """Load a ROS ``map_server`` YAML file and the image it names (relative to it)."""
    path = Path(path)
    doc = load_yaml(path, MapError)
    if not isinstance(doc, dict):
        raise MapError(f"{path}: a ROS map file must be a mapping, got {type(doc).__name__}")
    for key in doc:
        if key not in _ROS_KEYS:
            raise MapError(f"{path}: unknown key '{key}'{did_you_mean(str(key), _ROS_KEYS)}")
    for key in ("image", "resolution"):
        if key not in doc:
            raise MapError(f"{path}: missing key '{key}'")
    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise MapError(f"{path}: key 'image' must be a file name, got {image!r}")
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    if (
        not isinstance(origin, list | tuple)
        or len(origin) != 3
        or not all(isinstance(v, int | float) and math.isfinite(v) for v in origin)
    ):
        raise MapError(f"{path}: key 'origin' must be [x, y, yaw] numbers, got {origin!r}")
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"{path}: key 'negate' must be 0 or 1, got {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(f"{path}: key 'mode' must be trinary, scale or raw, got {mode!r}")
    image_path = (path.parent / image).resolve()
    bad = file_problem(image_path)
    if bad:
        raise MapError(f"{path}: key 'image' names {image_path}, which {bad}")
    try:
        return load_image(
            image_path,
            resolution=_check_resolution(doc["resolution"], f"{path}: key 'resolution'"),
            negate=bool(negate),
            occupied_thresh=doc.get("occupied_thresh", 0.65),
            free_thresh=doc.get("free_thresh", 0.25),
            mode=mode,
            speckle_px=speckle_px,
            origin=(float(origin[0]), float(origin[1]), float(origin[2])),
        )
    except MapError as err:
        if str(path) in str(err):
            raise
        raise MapError(f"{path}: {err}") from err


def load_map(
    path: str | Path, *, resolution: float | None = None, **kwargs: object
) -> OccupancyMap:
    """Load ``path`` as a ROS YAML map (``.yaml``/``.yml``) or as a plain image.

    A plain image needs ``resolution``; a ROS YAML file carries its own.
    """
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        speckle = kwargs.get("speckle_px", DEFAULT_SPECKLE_PX)
        return load_ros_map(path, speckle_px=int(speckle))  # type: ignore[call-overload]
    if resolution is None:
        raise MapError(f"{path}: a plain image needs a `resolution` (metres per pixel)")
    return load_image(path, resolution=resolution, **kwargs)  # type: ignore[arg-type]
