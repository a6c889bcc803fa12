"""The last line: refuse a command that would take the robot out of free space before it could stop.

Independent of the controller (and of its braking envelope, robotd/control/envelope.py): whatever
computed the command, the monitor predicts where the robot goes if the command is held for one
period and the robot then stops as hard as the limits allow — the arc of the command's curvature,
of length

    L = |v|·(period + lag) + v² / (2·accel_max)

(``lag``: the drive's command-to-motion time, ``monitors.motion.lag_s``) — and refuses the command
(the wheels are held this tick, the mission goes on) if that arc comes within ``margin_m`` of the
boundary (the measured pose's noise: the free-space monitor judges the measured pose, and a robot
stopped a hair from the wall would fault on a noisy frame). A robot already inside the margin (put
down by a wall) may take any arc that brings it no nearer than it is. Turning on the
spot (v = 0) never moves the centre and is always allowed. Refusals are counted; the first of a
run of them is noted in the event log.

The arc is checked by sphere tracing the clearance along it: each step advances by the distance to
the nearest boundary, so no point between two steps can be outside free space.

What the robot *executes* is checked, not only what it is told (#24, a serial-link finding):

- a skid-steer base turns less than it is told (``turn_loss``: the fraction of the turn rate it
  may lose, default the hardware plant's 0.3, docs/hardware-path.md), so the arc is also traced
  at the curvatures ``κ·(1 − turn_loss)`` and halfway, whose circles are wider;
- a drive whose link stalls keeps executing the last command it got: a serial board whose reply is
  late processes nothing else meanwhile — the host's ``stop`` waits behind the late reply — so its
  wheels hold the command for the whole stall. The drive declares how long a stall it budgets
  (``stall_s``: ``drive.stall_budget_s`` of ``coroware_serial``, handed over by the loop when the
  drive opens) and that time is added to the hold: ``L = |v|·(period + lag + stall) + v²/(2a)``.
  A command that would leave free space if the link stalled right after it is refused now, while
  the wheels can still be told; a stall longer than the budget is outside the guarantee.

The robot may not be doing what it is told (a mis-wired drive drives backwards when told to turn):
so the motion *observed* in the poses of the last ``OBSERVE_S`` is checked the same way — the
straight line along the observed velocity, of that speed's stopping length. Either leaving free
space refuses the command.
"""

from __future__ import annotations

import math
from collections import deque

from robotd.control.world import World
from robotd.runtime.monitors.base import Tick, Verdict, hold

OBSERVE_S = 0.1  # the observed velocity: displacement over this long
MAX_STEPS = 48  # sphere-tracing steps along the stopping arc; a grazing arc that needs more is sampled
TURN_LOSS = 0.3  # the hardware plant's skid slip (robotd/config/plant.py HARDWARE.slip): the turn a base may lose


def arc_point(x: float, y: float, th: float, kappa: float, s: float) -> tuple[float, float]:
    """The point at arc length s (signed: negative reverses) along curvature kappa from (x, y, θ)."""
    if abs(kappa * s) < 1e-9:
        return x + s * math.cos(th), y + s * math.sin(th)
    th2 = th + kappa * s
    return x + (math.sin(th2) - math.sin(th)) / kappa, y - (math.cos(th2) - math.cos(th)) / kappa


class LastLine:
    def __init__(self, world: World, accel_max: float, period_s: float, lag_s: float, margin_m: float = 0.005,
                 stall_s: float = 0.0, turn_loss: float = TURN_LOSS):
        self.world = world
        self.margin = margin_m
        self.accel_max = accel_max
        self.base_horizon_s = period_s + lag_s
        self.turn_loss = turn_loss
        self.stall_s = 0.0
        self.horizon_s = self.base_horizon_s
        self.budget_stall(stall_s)
        self.refused = 0  # commands refused over the mission
        self._refusing = False
        self._poses: deque[tuple[float, float, float]] = deque()  # (t, x, y) of the last OBSERVE_S

    def budget_stall(self, stall_s: float) -> None:
        """Add the drive's link-stall budget (s) to the hold (the loop calls it when the drive opens)."""
        self.stall_s = max(0.0, float(stall_s))
        self.horizon_s = self.base_horizon_s + self.stall_s

    def check(self, tick: Tick) -> Verdict | None:
        return None  # it judges commands, not ticks (see ``command``)

    def stopping_length(self, v: float) -> float:
        return abs(v) * self.horizon_s + v * v / (2.0 * self.accel_max)

    def leaves_free_space(self, x: float, y: float, th: float, v: float, w: float) -> float | None:
        """The arc length at which the stopping arc of (v, ω) from (x, y, θ) leaves free space, or None:
        the commanded curvature first, then the wider ones of a base that loses part of the turn."""
        if v == 0.0:
            return None
        length = self.stopping_length(v)
        world = self.world
        # within the margin already (put down by a wall): any arc that gets no nearer is allowed
        m = max(0.0, min(self.margin, world.clearance(x, y) - 1e-4))
        if world.clearance(x, y) - m > length:  # the whole arc is inside the free disc around the robot
            return None
        kappa = w / v
        for k in (kappa, kappa * (1.0 - 0.5 * self.turn_loss), kappa * (1.0 - self.turn_loss)):
            at = self._arc_leaves(x, y, th, math.copysign(1.0, v), k, length, m)
            if at is not None:
                return at
            if kappa == 0.0 or self.turn_loss <= 0.0:
                break
        return None

    def _arc_leaves(self, x: float, y: float, th: float, sgn: float, kappa: float, length: float,
                    m: float) -> float | None:
        world = self.world

        def clear(x: float, y: float) -> float:
            return world.clearance(x, y) - m
        s = 0.0
        for _ in range(MAX_STEPS):
            c = clear(*arc_point(x, y, th, kappa, sgn * s))
            if c <= 0.0:
                return s
            s += max(c, 1e-4)
            if s >= length:
                c = clear(*arc_point(x, y, th, kappa, sgn * length))
                return None if c > 0.0 else length
        # a long graze: the rest at even spacing
        for k in range(1, 17):
            sk = s + (length - s) * k / 16
            if clear(*arc_point(x, y, th, kappa, sgn * sk)) <= 0.0:
                return sk
        return None

    def observed(self, t: float, x: float, y: float) -> tuple[float, float] | None:
        """(speed, direction of travel) from the poses of the last OBSERVE_S, or None (too few)."""
        ps = self._poses
        if not ps or t > ps[-1][0]:
            ps.append((t, x, y))
        while len(ps) > 2 and ps[1][0] <= t - OBSERVE_S:
            ps.popleft()
        t0, x0, y0 = ps[0]
        if t - t0 < 0.5 * OBSERVE_S:
            return None
        dx, dy = x - x0, y - y0
        return math.hypot(dx, dy) / (t - t0), math.atan2(dy, dx)

    def command(self, tick: Tick, v: float, w: float) -> Verdict | None:
        p = tick.pose
        if p is None:
            return None
        at = self.leaves_free_space(p.x, p.y, p.theta, v, w)
        seen = self.observed(p.t, p.x, p.y)
        if at is None and seen is not None and seen[0] > 0.02:  # above the pose noise's apparent speed
            at = self.leaves_free_space(p.x, p.y, seen[1], seen[0], 0.0)
        if at is None:
            self._refusing = False
            return None
        self.refused += 1
        detail = (f"last line: command v {v:+.3f} m/s, ω {w:+.2f} rad/s refused — stopping from it would leave "
                  f"free space after {at * 100:.1f} cm")
        if self.stall_s > 0.0:
            detail += f" (held through a {self.stall_s:g} s link stall: drive.stall_budget_s)"
        if not self._refusing:
            tick.note(detail)
        self._refusing = True
        return hold(detail)
