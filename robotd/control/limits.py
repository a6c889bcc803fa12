"""Command limits between controller and drive: speed and acceleration bounds that
keep the commanded path curvature ω/v whenever the bounds allow it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Limits:
    v_max: float = 0.5  # m/s
    omega_max: float = 3.0  # rad/s
    accel_max: float = 1.0  # m/s²
    alpha_max: float = 8.0  # rad/s²

    def apply(self, v: float, w: float, v_prev: float, w_prev: float, dt: float) -> tuple[float, float]:
        """Scale (v, ω) by one factor s ∈ [0, 1] — same curvature — as large as the speed
        and acceleration bounds allow. When no common factor satisfies the acceleration
        bounds from the previous command (a sharp change of curvature), each axis is
        rate-limited on its own: the physical bound wins over the curvature."""
        s = 1.0
        if abs(v) > self.v_max:
            s = self.v_max / abs(v)
        if abs(w) * s > self.omega_max:
            s = self.omega_max / abs(w)
        lo, hi = 0.0, s
        for target, prev, step in ((v, v_prev, self.accel_max * dt), (w, w_prev, self.alpha_max * dt)):
            if target == 0.0:
                if abs(prev) > step:
                    lo, hi = 1.0, 0.0  # infeasible: this axis cannot reach 0 in one tick
                continue
            a, b = (prev - step) / target, (prev + step) / target
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        if lo <= hi:
            return (hi * v, hi * w)
        dv = self.accel_max * dt
        dw = self.alpha_max * dt
        vs, ws = s * v, s * w
        return (min(max(vs, v_prev - dv), v_prev + dv), min(max(ws, w_prev - dw), w_prev + dw))

