"""The clocks a run advances on, as every engine, the world and the agents read them.

A clock's name (``runtime.clock``, ``--clock``) is looked up here, once; what differs between
clocks is asked of its :class:`ClockSpec`, not of its name:

============  =======  =====  ====  ========  ==============================================
clock         stepped  waits  wall  an agent  what it is
                                    decides
============  =======  =====  ====  ========  ==============================================
lockstep      yes      yes    no    deliver   synchronous iterations: the reference, exactly
virtual       no       yes    no    decide    the realtime world on a clock of its own
realtime      no       no     yes   timer     the wall clock: nothing waits for a decision
============  =======  =====  ====  ========  ==============================================

*Stepped*: time is the iteration (ages, timeouts and results count iterations); else
seconds. *Waits*: the world waits for each decision it asks for, so a robot may ask for a
wider scope before it decides, and one that does not answer misses a step. *Wall*: it runs
on the wall clock. A *round* (:meth:`ClockSpec.round_of`) is the iteration of a stepped
clock and, on the others, the time one step takes at the speed limit counted from the start:
what the right of way (:func:`dsd.decision.has_way`) and a changing world
(:mod:`dsd.timeline`) count in. A new clock is a spec here and a loop in
:data:`agents.world.clocks.CLOCKS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .errors import DsdError

__all__ = ["CLOCK_SPECS", "ClockSpec", "clock_spec"]


@dataclass(frozen=True)
class ClockSpec:
    """One clock; see the module docstring."""

    name: str
    stepped: bool
    waits: bool
    wall: bool
    #: what makes an agent decide: the world's ``deliver`` of an iteration, its ``decide``
    #: request, or the agent's own timer
    decides_on: Literal["deliver", "decide", "timer"]

    @property
    def unit(self) -> str:
        """What the clock's time counts: ``"iterations"`` or ``"s"``."""
        return "iterations" if self.stepped else "s"

    def round_of(self, t: float, speed: float, cell_size: float) -> int:
        """The round at clock time ``t`` (``speed`` in m/s, ``cell_size`` in m)."""
        return int(t) if self.stepped else int(t * speed / cell_size)


#: every clock, by name
CLOCK_SPECS: dict[str, ClockSpec] = {
    "lockstep": ClockSpec("lockstep", stepped=True, waits=True, wall=False, decides_on="deliver"),
    "realtime": ClockSpec("realtime", stepped=False, waits=False, wall=True, decides_on="timer"),
    "virtual": ClockSpec("virtual", stepped=False, waits=True, wall=False, decides_on="decide"),
}


def clock_spec(name: str) -> ClockSpec:
    """The clock called ``name``.

    Raises
    ------
    DsdError
        For a name no clock has, listing those there are.
    """
    spec = CLOCK_SPECS.get(name)
    if spec is None:
        raise DsdError(f"clock must be one of {', '.join(CLOCK_SPECS)}, got {name!r}")
    return spec
