"""A mission that has not arrived by its deadline ends, wheels stopped."""

from __future__ import annotations

from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end


class MissionTimeout:
    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s

    def check(self, tick: Tick) -> Verdict | None:
        if tick.t > self.timeout_s:
            return end(State.ABORTED, "timeout", f"mission timeout {self.timeout_s:g} s")
        return None
