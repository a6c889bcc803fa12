"""Pose freshness: nothing moves before the first pose, nor on a pose older than the timeout."""

from __future__ import annotations

from collections.abc import Callable

from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end, hold


class FirstPose:
    """Before the first accepted pose the wheels are held; none by the start-up timeout is a fault.

    ``explain`` (a pose source's optional ``diagnose_no_pose()``) says why, in the fault's detail:
    the address listened on, the object asked for, what was seen instead.
    """

    def __init__(self, startup_timeout_s: float, explain: Callable[[], str] | None = None):
        self.startup_timeout_s = startup_timeout_s
        self.explain = explain

    def check(self, tick: Tick) -> Verdict | None:
        if tick.pose is not None:
            return None
        if tick.t > self.startup_timeout_s:
            detail = f"no pose within {self.startup_timeout_s:g} s of start"
            if self.explain is not None:
                try:
                    detail += f": {self.explain()}"
                except Exception as e:  # noqa: BLE001 — a diagnosis must never hide the fault itself
                    detail += f" (the source could not say why: {type(e).__name__})"
            return end(State.FAULTED, "fault", detail)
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
