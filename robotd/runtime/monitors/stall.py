"""No silent stalls: a running mission that stops getting closer ends ``stalled``, saying why.

Progress is the best distance to the goal, or the best heading error, improving by at least
``progress_m`` / ``progress_deg``; ``window_s`` without either ends the mission (wheels stopped),
instead of a robot standing still until the mission timeout. The detail names the likely cause
from what the window saw: every tick held by a stale pose, or every command below what one drive
tick can express (a drive without sub-tick commands rounds those to 0), or neither.
"""

from __future__ import annotations

import math

from robotd.control.angles import wrap
from robotd.control.world import Pose
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end


class Stall:
    def __init__(self, goal: Pose, window_s: float = 3.0, progress_m: float = 0.002, progress_deg: float = 0.5,
                 pose_timeout_s: float = 0.1):
        self.goal = goal
        self.window_s, self.progress_m, self.progress = window_s, progress_m, math.radians(progress_deg)
        self.pose_timeout_s = pose_timeout_s
        self.resolution: tuple[float, float] | None = None  # the drive's (m/s, rad/s) per tick, set by the loop
        self._ref: tuple[float, float, float] | None = None  # (t, best distance, best heading error)
        self._ticks = self._stale = self._fine = 0

    def _below_resolution(self, v: float, w: float) -> bool:
        """Would both wheels round to 0 ticks? (|left|, |right| < ½ tick)."""
        vr, wr = self.resolution
        return abs(v) / vr + abs(w) / (2.0 * wr) < 0.5

    def check(self, tick: Tick) -> Verdict | None:
        p = tick.pose
        if p is None or self.window_s <= 0:
            return None
        d = math.hypot(p.x - self.goal.x, p.y - self.goal.y)
        h = abs(wrap(p.theta - self.goal.theta))
        ref = self._ref
        if ref is None or d <= ref[1] - self.progress_m or h <= ref[2] - self.progress:
            self._ref = (tick.t, min(d, ref[1]) if ref else d, min(h, ref[2]) if ref else h)
            self._ticks = self._stale = self._fine = 0
            return None
        self._ticks += 1
        age = tick.pose_age
        if age is not None and age > self.pose_timeout_s:
            self._stale += 1
        elif self.resolution is not None and self._below_resolution(*tick.prev_command):
            self._fine += 1
        span = tick.t - ref[0]
        if span < self.window_s:
            return None
        if self._stale == self._ticks:
            why = f"held by a stale pose for {span:.1f} s"
        elif self._stale + self._fine == self._ticks and self._fine:
            vr, wr = self.resolution
            why = (f"commands below the drive's resolution ({vr:.4f} m/s, {wr:.4f} rad/s per tick) for {span:.1f} s"
                   + (f" (held by a stale pose {self._stale} ticks of it)" if self._stale else ""))
        else:
            why = f"no progress for {span:.1f} s"
        return end(State.ABORTED, "stalled",
                   f"{why}: {d * 100:.1f} cm and {math.degrees(h):.1f}° from the goal "
                   f"(best {ref[1] * 100:.1f} cm, {math.degrees(ref[2]):.1f}°; progress needed "
                   f"{self.progress_m * 100:.1f} cm or {math.degrees(self.progress):.1f}° per {self.window_s:g} s)")
