"""The upper bounds on what a user gives dsd, and the one way dsd reads a file.

Every file the project reads (scenarios, sweeps, maps and their images, density images,
keys, Zenoh configurations) goes through :func:`read_limited`: it must be a regular file
(a FIFO would hang the reader, ``/dev/zero`` would fill memory) no larger than the limit
for its kind, and what is read stops at that limit whatever the file claims. Every image is
checked for its pixel count from its header, before it is decoded; every grid for its cell
count before it is built; every count of robots against :data:`MAX_ROBOTS`. A breach is one
line naming the file, key or flag (a :class:`~dsd.errors.DsdError`), and nothing is
written.

The bounds, and why:

=====================  ============  =======================================================
bound                  value         reason
=====================  ============  =======================================================
``MAX_ROBOTS``         10 000        the largest fleet the runtime is designed for
                                     (``docs/scaling.md``); a robot costs the world a few
                                     kB of state and an agent some MB
``MAX_MAP_PIXELS``     64 000 000    the GVD is computed at image resolution: about 45 bytes
                                     a pixel at its peak (3 GiB for the largest)
``MAX_CELLS``          25 000 000    the grid graph, the VGVD and the search scratch: about
                                     270 bytes a cell at their peak (6.3 GiB)
``MAX_TEXT_BYTES``     4 MiB         a scenario, sweep or map YAML, or a Zenoh configuration
``MAX_IMAGE_BYTES``    1 GiB         an image file (compressed; its pixels are bounded too)
``MAX_KEY_BYTES``      4 KiB         a key file holds 64 hex digits
``MIN_RESOLUTION``     1e-6 m/px     below it, sizes in pixels overflow (real maps: 0.005
                                     to 0.1 m/px)
=====================  ============  =======================================================
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from .errors import DsdError

__all__ = [
    "MAX_CELLS",
    "MAX_IMAGE_BYTES",
    "MAX_KEY_BYTES",
    "MAX_MAP_PIXELS",
    "MAX_ROBOTS",
    "MAX_TEXT_BYTES",
    "MIN_RESOLUTION",
    "check_count",
    "read_limited",
    "regular_file",
]

MAX_ROBOTS = 10_000
MAX_MAP_PIXELS = 64_000_000
MAX_CELLS = 25_000_000
CELL_BYTES = 270  # measured peak of build_environment per cell at 1-pixel cells
MAX_TEXT_BYTES = 4 << 20
MAX_IMAGE_BYTES = 1 << 30
MAX_KEY_BYTES = 4 << 10
MIN_RESOLUTION = 1e-6  # m/px: a micrometre a pixel (real maps: 0.005 to 0.1)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if stat.S_ISFIFO(mode):
        return "is a FIFO (named pipe), not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a regular file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a regular file"
    return "is not a regular file"


def regular_file(
    path: Path, *, max_bytes: int, error: type[DsdError] = DsdError, what: str | None = None
) -> int:
    """Check that ``path`` (links followed) is a regular file of at most ``max_bytes``;
    return its size. ``what`` names it in the message (default: the path)."""
    where = what or str(path)
    try:
        st = os.stat(path)
    except FileNotFoundError as err:
        raise error(f"{where}: no such file") from err
    except OSError as err:
        raise error(f"{where}: cannot read it ({err.strerror or err})") from err
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{where}: {_kind(st.st_mode)}")
    if st.st_size > max_bytes:
        raise error(f"{where}: file is {st.st_size} bytes, more than the {max_bytes} allowed")
    return st.st_size


def read_limited(
    path: Path, *, max_bytes: int, error: type[DsdError] = DsdError, what: str | None = None
) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes`` (see module doc).

    The file is opened without blocking and checked again once open (so that a file
    swapped for a FIFO between the two looks does not hang), and at most ``max_bytes + 1``
    bytes are read."""
    where = what or str(path)
    regular_file(path, max_bytes=max_bytes, error=error, what=what)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as err:
        if err.errno == errno.ENOENT:
            raise error(f"{where}: no such file") from err
        raise error(f"{where}: cannot read it ({err.strerror or err})") from err
    with os.fdopen(fd, "rb") as f:
        mode = os.fstat(f.fileno()).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"{where}: {_kind(mode)}")
        try:
            data = f.read(max_bytes + 1)
        except OSError as err:
            raise error(f"{where}: cannot read it ({err.strerror or err})") from err
    if len(data) > max_bytes:
        raise error(f"{where}: file is more than the {max_bytes} bytes allowed")
    return data


def check_count(n: int, *, most: int, what: str, error: type[DsdError] = DsdError) -> int:
    """``n`` if it is at most ``most``, else one line naming ``what`` and the bound."""
    if n > most:
        raise error(f"{what}: {n} is more than the {most} allowed")
    return n
