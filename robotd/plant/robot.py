"""A simulated robot — ground truth for the sim adapters, the mock firmware and the HIL demo:
a unicycle plus what a real base does (first-order actuator lag, turn-rate slip on skid turns)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robotd.plant.unicycle import unicycle_step
from robotd.runtime.clock import Clock

SUBSTEP = 0.001  # s of simulated time per integration step


@dataclass
class BaseModel:
    lag_s: float = 0.0  # first-order actuator time constant
    slip: float = 0.0  # fraction of commanded turn rate lost to skid (0..1)


class SimRobot:
    """Ground truth. Commands go in through :meth:`command`, poses come out of :meth:`pose`."""

    def __init__(self, clock: Clock, x: float, y: float, theta: float, model: BaseModel | None = None):
        self.clock = clock
        self.x, self.y, self.theta = x, y, theta
        self.model = model or BaseModel()
        self.cmd = (0.0, 0.0)
        self.actual = (0.0, 0.0)
        self.t = clock.now()

    def advance(self) -> None:
        now = self.clock.now()
        m = self.model
        while self.t < now:
            dt = min(SUBSTEP, now - self.t)
            v, w = self.actual
            if m.lag_s > 0:
                k = 1.0 - math.exp(-dt / m.lag_s)
                v += k * (self.cmd[0] - v)
                w += k * (self.cmd[1] - w)
            else:
                v, w = self.cmd
            self.actual = (v, w)
            self.x, self.y, self.theta = unicycle_step(self.x, self.y, self.theta, v, w * (1.0 - m.slip), dt)
            self.t += dt

    def command(self, v: float, w: float) -> None:
        self.advance()
        self.cmd = (v, w)

    def pose(self) -> tuple[float, float, float]:
        self.advance()
        return self.x, self.y, self.theta
