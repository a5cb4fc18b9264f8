"""Somewhere for numba to cache the compiled kernels, always.

numba caches a ``cache=True`` kernel next to its source (``__pycache__``), else in
``$NUMBA_CACHE_DIR``, else in the user's cache folder; where none of them is writable (a
package installed by another user, a home folder that is not writable) every decorator
raised ``RuntimeError: cannot cache function ...`` and dsd could not even be imported.
:func:`ensure_cache` finds that out once, before any kernel is decorated, and then points
numba (and the agent processes a run spawns, through the environment) at a private folder
of this user's under the temporary folder, saying so in one line. Importing this module
does it (``dsd/__init__.py`` imports it first).
"""

from __future__ import annotations

import logging
import os
import stat
import tempfile

__all__ = ["ensure_cache"]

log = logging.getLogger("dsd")


def _probe() -> int:  # decorated only: where numba would cache it is the question
    return 0


def _private_folder() -> str:
    """``<tmp>/dsd-numba-<uid>``, made 0700 and ours; a fresh one if that name is taken by
    something else (numba loads what it finds there, so nobody else may have written it)."""
    path = os.path.join(tempfile.gettempdir(), f"dsd-numba-{os.getuid()}")
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError:
        return tempfile.mkdtemp(prefix="dsd-numba-")
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        return tempfile.mkdtemp(prefix="dsd-numba-")
    return path


def ensure_cache() -> None:
    """Make sure numba has a writable cache for dsd's kernels (module doc)."""
    from numba import config, njit

    try:
        njit(cache=True)(_probe)
    except RuntimeError as err:
        if "cannot cache" not in str(err):
            raise
        folder = _private_folder()
        config.CACHE_DIR = folder  # type: ignore[attr-defined]
        os.environ["NUMBA_CACHE_DIR"] = folder  # the agent processes of a run, too
        log.warning(
            "dsd: numba cannot write its cache beside dsd nor in the user's cache folder; "
            "the compiled kernels are cached in %s instead (set NUMBA_CACHE_DIR to choose)",
            folder,
        )


ensure_cache()
