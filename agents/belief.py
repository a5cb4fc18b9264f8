"""What a robot believes about its own position under localisation noise.

The world tells each robot a noisy fix of where it is (``faults.localization.sigma``); a
robot knows its sigma (it is in the bootstrap) and filters the fixes: :class:`Fix` under the
lockstep clock (the mean of the fixes while it holds its cell), :class:`Track` under the
realtime clock (a Kalman filter that also follows its own commands). Without noise neither
is used: a robot takes the world's fix as it is.
"""

from __future__ import annotations

import math

from dsd.decision import STAY_MODES
from dsd.environment import Environment

from .messages import Command

__all__ = ["Fix", "Track"]


def _believed(
    env: Environment, est: tuple[float, float], cell: tuple[int, int]
) -> tuple[tuple[int, int], tuple[float, float]]:
    """A belief's cell and point: the point's cell when that is free, else ``cell`` (the
    world's, which is never inside a wall)."""
    c = env.cell_of(est)
    return (c if env.free[c] else cell), est


class Fix:
    """Lockstep: where a robot believes it is, from the world's localisation fixes.

    While the robot holds its cell (its last command meant "stay", which the world carries
    out as no motion) every fix is a noisy sample of one true position, so the belief is
    their mean: its error shrinks as ``sigma / sqrt(n)`` instead of jumping between cells
    with every fix. A command to move ends the average; while moving each fix stands alone.
    Used only where the localisation is noisy; the believed cell is the mean's cell when
    that is free, else the world's.
    """

    def __init__(self, env: Environment) -> None:
        self.env = env
        self.holding = False
        self._n = 0
        self._first = (0.0, 0.0)
        self._sum = [0.0, 0.0]  # offsets from the first fix: exact when the fixes agree

    def command(self, cmd: Command) -> None:
        """The robot's new command: one that means stay starts an average with the next fix."""
        holding = cmd.mode in STAY_MODES
        if holding and not self.holding:
            self._n = 0
        self.holding = holding

    def update(
        self, cell: tuple[int, int], xy: tuple[float, float], t: float
    ) -> tuple[tuple[int, int], tuple[float, float]]:
        if not self.holding or self._n == 0:
            self._n, self._first, self._sum = 1, xy, [0.0, 0.0]
            return cell, xy
        self._n += 1
        self._sum[0] += xy[0] - self._first[0]
        self._sum[1] += xy[1] - self._first[1]
        est = (self._first[0] + self._sum[0] / self._n, self._first[1] + self._sum[1] / self._n)
        return _believed(self.env, est, cell)


class Track:
    """Realtime: where a robot believes it is, from its fixes and its own motion.

    Under the realtime clock a robot is mostly on the move, so averaging fixes only while it
    holds its cell is not enough. This is a Kalman filter with one variance for both axes:
    between fixes the belief moves toward the commanded cell's centre at the world's speed
    limit (the robot knows its command and its speed), with a variance that grows by a
    quarter of that step squared (the world may have blocked it, or stepped it elsewhere);
    each fix then pulls the belief by the Kalman gain ``P / (P + sigma^2)``. At rest the gain
    falls like ``1 / n``, as for the average, down to 0.05 (a small variance added per fix
    keeps the belief listening); while moving it settles near ``step / (2 sigma)``.
    """

    def __init__(self, env: Environment, sigma: float, speed: float) -> None:
        self.env = env
        self.r = sigma * sigma
        self.q = (0.05 * sigma) ** 2  # per fix: the belief never stops listening altogether
        self.speed = speed
        self.est: tuple[float, float] | None = None
        self.p = 0.0
        self.t = 0.0
        self.goal: tuple[int, int] | None = None  # None: holding

    def command(self, cmd: Command) -> None:
        self.goal = None if cmd.mode in STAY_MODES else cmd.target

    def update(
        self, cell: tuple[int, int], xy: tuple[float, float], t: float
    ) -> tuple[tuple[int, int], tuple[float, float]]:
        if self.est is None:
            self.est, self.p, self.t = xy, self.r, t
            return cell, xy
        ex, ey = self.est
        if self.goal is not None:
            g = self.env.centre(self.goal)
            dx, dy = float(g[0]) - ex, float(g[1]) - ey
            dist = math.hypot(dx, dy)
            step = min(self.speed * max(t - self.t, 0.0), dist)
            if dist > 0:
                ex, ey = ex + dx / dist * step, ey + dy / dist * step
            self.p += 0.25 * step * step
        self.p += self.q
        self.t = t
        k = self.p / (self.p + self.r)
        ex, ey = ex + k * (xy[0] - ex), ey + k * (xy[1] - ey)
        self.p *= 1.0 - k
        self.est = (ex, ey)
        return _believed(self.env, self.est, cell)
