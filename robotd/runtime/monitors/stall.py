"""No silent stalls: a running mission that stops getting closer ends ``stalled``, saying why.

Progress is the best distance to the goal, or the best heading error, improving by at least
``progress_m`` / ``progress_deg`` — or the robot moving on, more than ``MOVED`` × ``progress_m``
from where it last made progress (the way round an obstacle leads away from the goal for a while).
``window_s`` without any of these ends the mission (wheels stopped), instead of a robot standing
still until the mission timeout. Both errors are smoothed first (a
moving average over ``smooth_s``), so mocap noise cannot pass for progress. The detail names the
likely cause from what most of the window saw: ticks held by a stale pose, or commands below
what one drive tick can express (a drive without sub-tick commands rounds those to 0).
"""

from __future__ import annotations

import math

from robotd.control.angles import wrap
from robotd.control.world import Pose
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end

MOSTLY = 0.75  # share of the window a cause must cover to be named
MOVED = 10.0  # moving this many progress_m from the last progress point is progress too


class Stall:
    def __init__(self, goal: Pose, window_s: float = 3.0, progress_m: float = 0.002, progress_deg: float = 0.5,
                 pose_timeout_s: float = 0.1, smooth_s: float = 0.25):
        self.goal = goal
        self.window_s, self.progress_m, self.progress = window_s, progress_m, math.radians(progress_deg)
        self.pose_timeout_s, self.smooth_s = pose_timeout_s, smooth_s
        self.resolution: tuple[float, float] | None = None  # the drive's (m/s, rad/s) per tick, set by the loop
        self._ref: tuple[float, float, float] | None = None  # (t, best distance, best heading error)
        self._at: tuple[float, float] = (0.0, 0.0)  # where the robot was at the last progress
        self._avg: tuple[float, float] | None = None  # smoothed (distance, heading error)
        self._last_t: float | None = None
        self._t0: float | None = None  # the first pose's tick
        self._pose_t: float | None = None  # time stamp of the last pose averaged in
        self._stale_s = self._fine_s = 0.0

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
        dt = 0.0 if self._last_t is None else max(0.0, tick.t - self._last_t)
        self._last_t = tick.t
        if self._avg is None:
            self._avg = (d, h)
        elif p.t == self._pose_t:
            pass  # the same pose again (a stale stream): no news, nothing to average
        else:
            k = 1.0 - math.exp(-dt / self.smooth_s) if self.smooth_s > 0 else 1.0
            self._avg = (self._avg[0] + k * (d - self._avg[0]), self._avg[1] + k * (h - self._avg[1]))
        self._pose_t = p.t
        d, h = self._avg
        ref = self._ref
        age = tick.pose_age
        if age is not None and age > self.pose_timeout_s:
            self._stale_s += dt
        elif self.resolution is not None and self._below_resolution(*tick.prev_command):
            self._fine_s += dt
        if ref is not None and ref[0] == self._t0 and tick.t - self._t0 < 2.0 * self.smooth_s:
            # the average is still settling from its first (noisy) sample: what it moves is not
            # progress; the window still counts from the first pose
            self._ref = (self._t0, min(d, ref[1]), min(h, ref[2]))
            return None
        if ref is None:
            self._t0, self._at = tick.t, (p.x, p.y)
        moved = math.hypot(p.x - self._at[0], p.y - self._at[1]) > MOVED * self.progress_m
        if ref is None or d <= ref[1] - self.progress_m or h <= ref[2] - self.progress or moved:
            self._ref = (tick.t, min(d, ref[1]) if ref else d, min(h, ref[2]) if ref else h)
            self._at = (p.x, p.y)
            self._stale_s = self._fine_s = 0.0
            return None
        span = tick.t - ref[0]
        if span < self.window_s:
            return None
        if self._stale_s >= MOSTLY * span:
            why = f"held by a stale pose for {self._stale_s:.1f} s"
        elif self._fine_s >= MOSTLY * span:
            vr, wr = self.resolution
            why = f"commands below the drive's resolution ({vr:.4f} m/s, {wr:.4f} rad/s per tick) for {span:.1f} s"
        else:
            why = f"no progress for {span:.1f} s"
        return end(State.ABORTED, "stalled",
                   f"{why}: {d * 100:.1f} cm and {math.degrees(h):.1f}° from the goal "
                   f"(best {ref[1] * 100:.1f} cm, {math.degrees(ref[2]):.1f}°; progress needed "
                   f"{self.progress_m * 100:.1f} cm or {math.degrees(self.progress):.1f}° per {self.window_s:g} s)")
