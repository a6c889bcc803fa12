"""A second mocap track: hold the wheels, and adopt it only if the robot's own motion explains it.

The outlier gate (``robotd.runtime.outliers``) collects rejected poses that agree with each other
into a rival track. Left alone it would switch to that track after ``reacquire`` frames — and a
forged or reflected stream from an allowed address would steer the robot (the issue measured
1.85 s of driving on a pose 0.7 m off). Under this monitor the gate only reports:

- while a rival of at least ``confirm`` frames is being seen, the wheels are held;
- once it has ``reacquire`` frames, it is adopted only if the trusted track has gone quiet
  and the jump from the last accepted pose is no larger than the motion commanded since that
  pose (with a 50 % margin plus the measurement noise); otherwise the mission ends ``fault``
  with the reason, wheels stopped.
"""

from __future__ import annotations

import math

from robotd.control.angles import wrap
from robotd.runtime.adapters import PoseSample
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end, hold
from robotd.runtime.outliers import RIVAL_WINDOW_S, OutlierGate

MARGIN = 1.5  # allowed jump = MARGIN × commanded travel + noise slack


class Reacquisition:
    def __init__(self, gate: OutlierGate):
        self.gate = gate
        gate.supervise()
        self._since: PoseSample | None = None  # the accepted pose the travel is counted from
        self._last_now: float | None = None
        self.travel_m = 0.0  # |v| integrated over the commands sent since that pose
        self.turn_rad = 0.0
        self.holding = False

    def _integrate(self, tick: Tick) -> None:
        if tick.pose is not self._since:
            self._since, self.travel_m, self.turn_rad = tick.pose, 0.0, 0.0
        elif self._last_now is not None:
            dt = max(tick.now - self._last_now, 0.0)
            v, w = tick.prev_command
            self.travel_m += abs(v) * dt
            self.turn_rad += abs(w) * dt
        self._last_now = tick.now

    def check(self, tick: Tick) -> Verdict | None:
        self._integrate(tick)
        g = self.gate
        c = g.candidate
        if c is not None and tick.pose is not None:
            return self._decide(tick, c)
        if g.rival_track(tick.now) >= g.p.confirm:
            if not self.holding:
                self.holding = True
                r = g.rival[-1]
                tick.note(f"a second mocap track at ({r.x:.3f}, {r.y:.3f}): wheels held")
            return hold("a second mocap track")
        if self.holding:
            self.holding = False
            tick.note("second mocap track gone: mission continues")
        return None

    def _decide(self, tick: Tick, c: PoseSample) -> Verdict | None:
        g, p = self.gate, tick.pose
        jump = math.hypot(c.x - p.x, c.y - p.y)
        turn = abs(wrap(c.theta - p.theta))
        where = f"({c.x:.3f}, {c.y:.3f}) vs the last accepted pose ({p.x:.3f}, {p.y:.3f})"
        if tick.now - p.t <= RIVAL_WINDOW_S:
            g.candidate = None
            return end(State.FAULTED, "fault",
                       f"two mocap tracks for the robot: {where}, both still streaming — a second object with "
                       "the same name, a reflection, or a forged stream from an allowed address "
                       "(allow_from filters, it does not authenticate)")
        max_jump = MARGIN * self.travel_m + 2 * g.slack_m
        max_turn = MARGIN * self.turn_rad + 2 * g.slack_rad
        if jump <= max_jump and turn <= max_turn:
            g.adopt(c)
            self.holding = False
            tick.note(f"mocap track re-acquired at {where}: within the motion commanded since "
                      f"({self.travel_m:.3f} m, {math.degrees(self.turn_rad):.1f}°)")
            return hold("re-acquired the mocap track")
        g.candidate = None
        return end(State.FAULTED, "fault",
                   f"mocap track re-acquired {jump:.3f} m / {math.degrees(turn):.1f}° away at {where}, but the "
                   f"robot was commanded to move only {self.travel_m:.3f} m / {math.degrees(self.turn_rad):.1f}° "
                   "since: refusing to jump the robot's belief (a reflection, a second object, or a forged "
                   "stream?)")
