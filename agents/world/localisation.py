"""Localisation: the pose the world tells each robot, what it may report back, and how a
command from a robot that does not know exactly where it is becomes a step.

Without localisation noise a robot is told its true cell and point. With noise
(``faults.localization_sigma``) it is told a point drawn around the truth, and the cell of
that point when it is free. The world remembers what it told each robot at recent ticks, so
it can refuse a pose the robot was never given (a compromised agent lying to its neighbours).
"""

from __future__ import annotations

import math

import numpy as np

from dsd.clocks import clock_spec
from dsd.decision import STAY_MODES
from dsd.environment import Environment

from ..config import RunConfig
from ..messages import Pose, Tick
from .arena import Arena, Cell

__all__ = ["Localiser", "hold_reach"]

# what the world told a robot at a tick: (cell given, xy given, true xy, the tick's time)
_Told = tuple[Cell, tuple[float, float], tuple[float, float], float]


class Localiser:
    """Localisation of every robot of ``arena`` (noise ``sigma`` metres, seeded by ``seed``)."""

    def __init__(
        self, env: Environment, arena: Arena, *, sigma: float, seed: int, clock: str, keep: int
    ) -> None:
        self.env = env
        self.arena = arena
        self.sigma = sigma
        self.clock = clock
        self.rng = np.random.default_rng([seed, 0x10CA1])
        self.corrected = 0  # commands to a cell that is no neighbour, turned into a step
        self._told: list[dict[int, _Told]] = [{} for _ in arena.cells]
        self._keep = keep  # ticks remembered per robot

    def tick(self, i: int, k: int, now: float) -> Tick:
        """Robot ``i``'s tick: its localisation, remembered to check what it reports."""
        cell, xy = self.localise(i)
        told = self._told[i]
        xi = self.arena.xy[i]
        told[k] = (cell, xy, (float(xi[0]), float(xi[1])), now)
        told.pop(k - self._keep, None)
        return Tick(k, now, cell, xy)

    def localise(self, i: int) -> tuple[Cell, tuple[float, float]]:
        """The pose the world gives robot ``i``: the truth, or a noisy estimate of it.

        The noisy cell is the cell of the noisy point when that cell is free, else the true
        cell (a robot knows it is not inside a wall)."""
        x, y = float(self.arena.xy[i][0]), float(self.arena.xy[i][1])
        if self.sigma <= 0:
            return self.arena.cells[i], (x, y)
        dx, dy = self.rng.normal(0.0, self.sigma, 2)
        q = (x + float(dx), y + float(dy))
        c = self.env.cell_of(q)  # clipped to the grid
        if self.env.free[c]:
            return c, q
        return self.arena.cells[i], q

    def plausible(self, rid: int, p: Pose) -> bool:
        """Whether robot ``rid`` reports the pose it was given at tick ``p.k``.

        A robot's position comes only from the world, so a robot that publishes another one
        (a compromised agent holding its own key) is lying to its neighbours, and the world
        does not route it. Without localisation noise the pose must be exactly the one given.
        With noise a robot may report the mean of its fixes (see ``agents.robot``): it must
        lie within 8 sigma of where the robot truly was (one step more under the realtime
        clock, where a robot can still be finishing an edge while it holds), and its cell
        must be the given one or the one of its point. Its time must be the tick's: a pose
        stamped in the future (1e300, say) would be kept by its neighbours for ever after its
        robot died. A tick too old to remember does not verify."""
        told = self._told[rid].get(p.k)
        if told is None:
            return False
        cell, xy, truth, when = told
        if p.time != when:
            return False
        if self.sigma <= 0:
            return p.cell == cell and p.xy == xy
        slack = 8.0 * self.sigma
        if not clock_spec(self.clock).stepped:
            slack += math.sqrt(2.0) * self.env.cell_size
        if math.hypot(p.xy[0] - truth[0], p.xy[1] - truth[1]) > slack:
            return False
        return p.cell == cell or p.cell == self.env.cell_of(p.xy)

    def resolve(self, here: Cell, target: Cell, mode: str = "gradient") -> Cell | None:
        """The step the world carries out for a command to ``target`` from ``here``.

        A robot that does not know exactly where it is (localisation noise) may ask for a
        cell that is not a neighbour of its true cell: it then drives one step toward that
        cell's centre. A robot that means to stay (``rest``, ``blocked``, ``stuck``) commands
        no motion and stays, wherever it believes it is: driving it to its believed cell
        would turn noise into motion. Without noise a command to a cell that is neither
        ``here`` nor a neighbour is invalid (None)."""
        if self.sigma > 0 and mode in STAY_MODES:
            return here
        if target == here or target in self.env.neighbours(here):
            return target
        if self.sigma <= 0:
            return None
        R, C = self.env.shape
        if not (0 <= target[0] < R and 0 <= target[1] < C):
            return None
        goal = self.env.centre(target)
        best, dbest = here, float(np.hypot(*(self.env.centre(here) - goal)))
        for nb in self.env.neighbours(here):
            d = float(np.hypot(*(self.env.centre(nb) - goal)))
            if d < dbest - 1e-12:
                best, dbest = nb, d
        self.corrected += 1
        return best


def hold_reach(cfg: RunConfig, cell_size: float, clock: str) -> float:
    """How far apart (metres, true positions) two robots can be when one is held back by
    the other (decision ``blocked`` or ``yield``), whatever the one knew.

    The collision rule and giving way look only at neighbours within ``2 r + margin`` of a
    step's end (:mod:`dsd.decision`), inflated by the neighbour's uncertainty: its age (at
    most ``neighbour_timeout``, after which it is forgotten) at one step per iteration or the
    speed limit, and the localisation noise of both. On top: both robots' steps, and under
    the clocks that run on, how far both can move between the decision and its check
    (a second at the speed limit)."""
    step = math.sqrt(2.0) * cell_size
    if clock_spec(clock).stepped:
        age = cfg.neighbour_timeout * step
        lag = 0.0
    else:
        age = cfg.neighbour_timeout * cfg.speed
        lag = 2.0 * cfg.speed * 1.0
    noise = 16.0 * cfg.localization_sigma
    return 2.0 * cfg.radius + cfg.margin + 4.0 * step + 2.0 * age + noise + lag
