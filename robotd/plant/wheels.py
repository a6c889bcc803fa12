"""Skid-steer wheel kinematics of a CoroWare base: (v, ω) ↔ the Serializer's ``mogo`` channel
values (encoder ticks per velocity-PID period). The ``coroware_serial`` sink, its mock firmware
and the hardware-like plant of ``robotd sim`` all convert through this one class."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robotd.runtime.resolution import SubTick


@dataclass(frozen=True)
class Kinematics:
    """(v, ω) ↔ mogo channel values (encoder ticks per velocity-PID loop period)."""

    wheel_diameter_m: float = 0.1
    ticks_per_rev: int = 624
    pid_period_s: float = 1.0 / 60.0  # the board's vpid loop period
    track_width_m: float = 0.3
    track_multiplier: float = 1.875  # skid-steer: turns as if the track were this much wider
    left_channel: int = 1
    sign_1: int = 1
    sign_2: int = -1
    max_ticks: int = 127  # board limit on |mogo value|

    @property
    def ticks_per_m(self) -> float:
        return self.ticks_per_rev / (math.pi * self.wheel_diameter_m) * self.pid_period_s

    @property
    def half_track_m(self) -> float:
        return 0.5 * self.track_width_m * self.track_multiplier

    def resolution(self) -> dict[str, float]:
        """What one tick is worth: on both sides (m/s), and as a one-tick difference between
        the sides (rad/s). Requests below these round to nothing without sub-tick diffusion."""
        return {"m_per_s_per_tick": 1.0 / self.ticks_per_m,
                "rad_per_s_per_tick": 1.0 / (self.ticks_per_m * 2.0 * self.half_track_m)}

    def wheel_ticks(self, v: float, w: float) -> tuple[float, float, float]:
        """(left, right) in fractional ticks after saturation, and the scale applied: saturation
        scales v and ω together so the path curvature survives the board's limit."""
        half = self.half_track_m
        left, right = (v - w * half) * self.ticks_per_m, (v + w * half) * self.ticks_per_m
        peak = max(abs(left), abs(right))
        k = min(1.0, self.max_ticks / peak) if peak > 0 else 1.0
        return left * k, right * k, k

    def to_channels(self, v: float, w: float, subtick: SubTick | None = None) -> tuple[int, int, float]:
        """Quantised (ch1, ch2) and the saturation scale. With ``subtick`` the rounding residual
        of each wheel is carried into the next call (sub-tick commands); without, plain rounding."""
        left, right, k = self.wheel_ticks(v, w)
        if subtick is None:
            left, right = round(left), round(right)
        else:
            left, right = subtick.quantise((left, right))
        c1, c2 = (left, right) if self.left_channel == 1 else (right, left)
        return self.sign_1 * c1, self.sign_2 * c2, k

    def from_channels(self, c1: int, c2: int) -> tuple[float, float]:
        a, b = c1 * self.sign_1, c2 * self.sign_2
        left, right = (a, b) if self.left_channel == 1 else (b, a)
        left, right = left / self.ticks_per_m, right / self.ticks_per_m
        half = self.half_track_m
        return 0.5 * (left + right), (right - left) / (2 * half)
