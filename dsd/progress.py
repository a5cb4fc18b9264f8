"""A line now and then on stderr while something long runs (a run, a comparison, a GIF).

On a terminal the line is rewritten in place, at most 4 times a second, and cleared when the
work ends; anywhere else (a log file, a CI job, a test's captured stderr) nothing is written
unless ``DSD_PROGRESS=lines``, which writes a new line at most every 10 s. ``DSD_PROGRESS=0``
turns it off on a terminal too.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """``update(text)`` as often as convenient; ``done()`` at the end (also on error).

    Parameters
    ----------
    what
        What is going on, the line's start (``"dsd: running"``).
    stream
        Where to write (default: ``sys.stderr`` at the time of the call).
    """

    def __init__(self, what: str, *, stream: TextIO | None = None) -> None:
        self.what = what
        self.stream = sys.stderr if stream is None else stream
        mode = os.environ.get("DSD_PROGRESS", "")
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.inplace = tty and mode not in ("0", "lines")
        self.lines = mode == "lines"
        self.every = 0.25 if self.inplace else 10.0
        self._next = time.monotonic() + (0.0 if self.inplace else self.every)
        self._shown = 0  # characters of the line on screen

    @property
    def on(self) -> bool:
        return self.inplace or self.lines

    def update(self, text: str) -> None:
        if not self.on:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.every
        line = f"{self.what}: {text}"
        if self.inplace:
            pad = " " * max(self._shown - len(line), 0)
            self.stream.write("\r" + line + pad)
            self._shown = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self) -> None:
        """Clear an in-place line (what follows is printed where it stood)."""
        if self.inplace and self._shown:
            self.stream.write("\r" + " " * self._shown + "\r")
            self.stream.flush()
            self._shown = 0
