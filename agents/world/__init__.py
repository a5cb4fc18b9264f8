"""The world process: map, VGVD, true kinematics, the channel, metrics and results.

:class:`World` (in :mod:`.core`) wires one part per job: :mod:`.links` (authenticated links),
:mod:`.inbox` (what each message does),
:mod:`.roster` (who is in the run), :mod:`.localisation`, :mod:`.arena` (kinematics),
:mod:`.clocks` (lockstep, realtime) and :mod:`.results` (summary, checkpoints, state).
"""

from .core import World, WorldError
from .roster import BEAT_LEASE, Actuator

__all__ = ["BEAT_LEASE", "Actuator", "World", "WorldError"]
