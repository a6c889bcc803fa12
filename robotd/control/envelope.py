"""The braking envelope: the forward speed a robot may command so that it can still stop inside
free space, whatever the command limits let it do (docs/math.md §8).

The paper's guarantee — the field points away from every boundary — holds for the unlimited
unicycle. With bounded turn rate and acceleration a robot put down facing a wall drives forward
while it turns round, and can leave free space before the field has turned it. The envelope bounds
|v| by the distance ``d`` to the boundary along the direction of travel (the heading, or its
opposite when reversing), measured by sphere tracing the clearance (an exact distance bound, so
every step stays in free space):

    v·T + v²/(2·a_b) ≤ d − m     ⇒     v_cap = a_b (√(T² + 2(d − m)/a_b) − T)      (0 when d ≤ m)

``T`` is the reaction time (one control period plus the drive's lag: the distance run before the
robot starts to slow), ``a_b`` a fraction of ``limits.accel_max`` (the limits then always let the
command follow the braking curve, with the rest as slack for the discretisation) and ``m`` a margin.
The turn rate is left as the controller asked: a robot facing a wall turns on the spot, and the
cap lifts as its heading leaves the wall. Where ``d`` is large (beyond ``reach``: the distance a
robot at ``v_max`` needs) the command passes unchanged — the paper's law, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from robotd.control.limits import Limits


@dataclass(frozen=True, slots=True)
class EnvelopeParams:
    reaction_s: float = 0.16  # T: control period + command-to-motion lag (monitors.motion.lag_s)
    brake_fraction: float = 0.5  # a_b = brake_fraction × limits.accel_max
    margin_m: float = 0.003  # m: the stop is planned this far inside free space (pose noise)
    trace_steps: int = 12  # sphere-tracing steps; fewer than it needs leave a shorter (safe) distance


def cap_speed(d: float, T: float, a: float, m: float) -> float:
    """The largest |v| with v·T + v²/(2a) ≤ d − m."""
    room = d - m
    if room <= 0.0:
        return 0.0
    return a * (math.sqrt(T * T + 2.0 * room / a) - T)


def stop_distance(v: float, T: float, a: float) -> float:
    """Distance run from speed |v| before standing still: T at v, then braking at a."""
    v = abs(v)
    return v * T + v * v / (2.0 * a)


HIT_M = 1e-4  # the tracer stops at this clearance: the boundary is reached
PROBE_M = 0.002  # a robot touching a boundary looks this far along the ray: is it leaving?


def trace(clearance: Callable[[float, float], float], x: float, y: float, ux: float, uy: float,
          reach: float, steps: int) -> float:
    """Free distance from (x, y) along the unit direction (ux, uy), up to ``reach``: each step
    advances by the clearance, which no boundary is nearer than. A lower bound when the steps run
    out (a ray grazing a wall converges slowly). From a point already touching a boundary (a start
    by the wall) the ray is free if the clearance grows along it: moving away."""
    s = 0.0
    c0 = clearance(x, y)
    if c0 <= HIT_M:
        if clearance(x + PROBE_M * ux, y + PROBE_M * uy) <= c0:
            return 0.0
        s = PROBE_M
    for _ in range(steps):
        c = clearance(x + s * ux, y + s * uy)
        if c <= HIT_M:
            return s if c > 0.0 else max(0.0, s + c)
        s += c
        if s >= reach:
            return reach
    return s


class Envelope:
    """``apply(x, y, θ, v) → v`` for one robot, on a clearance function (``World.clearance``)."""

    def __init__(self, clearance: Callable[[float, float], float], limits: Limits,
                 params: EnvelopeParams | None = None):
        self.clearance = clearance
        self.p = params or EnvelopeParams()
        self.a = self.p.brake_fraction * limits.accel_max
        # beyond this distance ahead even v_max is allowed: nothing is traced further
        self.reach = stop_distance(limits.v_max, self.p.reaction_s, self.a) + self.p.margin_m + 1e-3
        self.capped = 0  # commands the envelope slowed (for the summary)

    def limit(self, x: float, y: float, theta: float, v: float,
              clearance: Callable[[float, float], float] | None = None) -> float:
        """``clearance``: this tick's, if not the world's (the peers' discs added, robotd/control/peers.py)."""
        if v == 0.0:
            return v
        p = self.p
        clearance = clearance or self.clearance
        c = clearance(x, y)
        # d ≥ c: where even the clearance in every direction leaves room to stop, nothing to trace
        if c >= self.reach or cap_speed(c, p.reaction_s, self.a, p.margin_m) >= abs(v):
            return v
        sgn = 1.0 if v > 0.0 else -1.0
        d = trace(clearance, x, y, sgn * math.cos(theta), sgn * math.sin(theta), self.reach, p.trace_steps)
        vmax = cap_speed(d, p.reaction_s, self.a, p.margin_m)
        if abs(v) <= vmax:
            return v
        self.capped += 1
        return sgn * vmax
