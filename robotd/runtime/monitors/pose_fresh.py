"""Pose freshness: nothing moves before the first pose, nor on a pose older than the timeout."""

from __future__ import annotations

from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end, hold


class FirstPose:
    """Before the first accepted pose the wheels are held; none by the start-up timeout is a fault."""

    def __init__(self, startup_timeout_s: float):
        self.startup_timeout_s = startup_timeout_s

    def check(self, tick: Tick) -> Verdict | None:
        if tick.pose is not None:
            return None
        if tick.t > self.startup_timeout_s:
            return end(State.FAULTED, "fault", f"no pose within {self.startup_timeout_s:g} s of start")
        return hold("waiting for the first pose")


class StalePose:
    """A pose older than ``timeout_s`` holds the wheels until fresh poses return (or aborts)."""

    def __init__(self, timeout_s: float, resume: bool = True):
        self.timeout_s, self.resume = timeout_s, resume
        self.stale = False

    def check(self, tick: Tick) -> Verdict | None:
        age = tick.pose_age
        if age is None:
            return None
        if age > self.timeout_s:
            if not self.resume:
                return end(State.ABORTED, "aborted", f"stale pose ({age * 1000:.0f} ms old); resume_after_stale is off")
            if not self.stale:
                self.stale = True
                tick.note(f"stale pose ({age * 1000:.0f} ms old): wheels stopped, waiting for poses")
            return hold("stale pose")
        if self.stale:
            self.stale = False
            tick.note("pose stream resumed: mission continues")
        return None
