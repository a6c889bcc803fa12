"""A pose outside free space ends the mission; the smallest clearance seen is kept for the summary."""

from __future__ import annotations

import math

from robotd.control.world import World
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end


class FreeSpace:
    def __init__(self, world: World):
        self.world = world
        self.min_clearance = math.inf

    def check(self, tick: Tick) -> Verdict | None:
        p = tick.pose
        if p is None:  # FirstPose holds the wheels until there is one
            return None
        clear = self.world.clearance(p.x, p.y)
        self.min_clearance = min(self.min_clearance, clear)
        if clear <= 0.0:
            return end(State.FAULTED, "fault", f"pose ({p.x:.3f}, {p.y:.3f}) is outside free space")
        return None
