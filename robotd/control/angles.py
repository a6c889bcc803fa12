"""Angle helpers shared by the controller, the simulator and the safety layer."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap(a: float) -> float:
    """Wrap an angle to (−π, π] (spec §5: without it the robot spins a full turn)."""
    w = math.fmod(a + math.pi, TWO_PI)
    if w <= 0.0:
        w += TWO_PI
    return w - math.pi
