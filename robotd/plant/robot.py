"""A simulated robot — ground truth for the sim adapters, the mock firmware, the HIL demo and the
hardware-like plant of `robotd sim`: a unicycle plus what a real base does (command-to-wheel
latency, first-order actuator lag, turn-rate slip on skid turns)."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from robotd.plant.unicycle import unicycle_step
from robotd.runtime.clock import Clock

SUBSTEP = 0.001  # s of simulated time per integration step


@dataclass
class BaseModel:
    lag_s: float = 0.0  # first-order actuator time constant
    slip: float = 0.0  # fraction of commanded turn rate lost to skid (0..1)
    latency_s: float = 0.0  # a command reaches the wheels this long after it is given


class SimRobot:
    """Ground truth. Commands go in through :meth:`command`, poses come out of :meth:`pose`."""

    def __init__(self, clock: Clock, x: float, y: float, theta: float, model: BaseModel | None = None):
        self.clock = clock
        self.x, self.y, self.theta = x, y, theta
        self.model = model or BaseModel()
        self.cmd = (0.0, 0.0)
        self.actual = (0.0, 0.0)
        self.t = clock.now()
        self._delayed: collections.deque[tuple[float, float, float]] = collections.deque()

    def advance(self) -> None:
        self._integrate(self.clock.now())

    def _integrate(self, until: float) -> None:
        m = self.model
        while self.t < until:
            if self._delayed and self._delayed[0][0] <= self.t:
                _, *cmd = self._delayed.popleft()
                self.cmd = (cmd[0], cmd[1])
            end = min(until, self._delayed[0][0]) if self._delayed else until
            dt = min(SUBSTEP, end - self.t)
            if dt <= 0.0:
                continue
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
        while self._delayed and self._delayed[0][0] <= self.t:
            _, *cmd = self._delayed.popleft()
            self.cmd = (cmd[0], cmd[1])

    def command(self, v: float, w: float) -> None:
        self.advance()
        if self.model.latency_s > 0:
            self._delayed.append((self.t + self.model.latency_s, v, w))
            self._integrate(self.t)  # a zero latency could be due already
        else:
            self.cmd = (v, w)

    def pose(self) -> tuple[float, float, float]:
        self.advance()
        return self.x, self.y, self.theta

    def at_rest(self) -> tuple[float, float, float]:
        """Where the robot comes to rest under the commands it has (after a stop: once its wheels
        have spun down), without moving the clock: the true final pose of a run."""
        self.advance()
        ghost = SimRobot(SimulatedTime(self.t), self.x, self.y, self.theta, self.model)
        ghost.cmd, ghost.actual, ghost._delayed = self.cmd, self.actual, collections.deque(self._delayed)
        horizon = self.model.latency_s + 12.0 * self.model.lag_s  # e^−12: below a micrometre here
        ghost.clock.t = self.t + horizon
        return ghost.pose()


class SimulatedTime:
    """A clock that only moves when told to: the time base of `robotd sim`'s plant."""

    speed = 1.0

    def __init__(self, t: float = 0.0):
        self.t = t

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)
