"""The kinematic unicycle, integrated exactly."""

from __future__ import annotations

import math

from robotd.control.angles import wrap


def unicycle_step(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact integral of ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω over dt with (v, ω) held."""
    if abs(w) < 1e-9:
        # second-order expansion avoids the 0/0 of the arc formula
        c, s = math.cos(th + 0.5 * w * dt), math.sin(th + 0.5 * w * dt)
        return (x + v * dt * c, y + v * dt * s, wrap(th + w * dt))
    th2 = th + w * dt
    r = v / w
    return (x + r * (math.sin(th2) - math.sin(th)), y - r * (math.cos(th2) - math.cos(th)), wrap(th2))
