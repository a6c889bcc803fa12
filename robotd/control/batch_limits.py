"""Command limits over a batch of robots: the vectorised twin of ``Limits.apply``
(robotd/control/limits.py), branch for branch."""

from __future__ import annotations

import numpy as np

from robotd.control.limits import Limits


def apply_limits(lim: Limits, v: np.ndarray, w: np.ndarray, v_prev: np.ndarray, w_prev: np.ndarray,
                 dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One common scale factor per robot that keeps its curvature, as large as the speed and
    acceleration bounds allow; each axis rate-limited on its own where no such factor exists."""
    with np.errstate(divide="ignore", invalid="ignore"):
        av, aw = np.abs(v), np.abs(w)
        s = np.where(av > lim.v_max, lim.v_max / av, 1.0)
        s = np.where(aw * s > lim.omega_max, lim.omega_max / aw, s)
        lo, hi = np.zeros_like(s), s
        for target, prev, step in ((v, v_prev, lim.accel_max * dt), (w, w_prev, lim.alpha_max * dt)):
            zero = target == 0.0
            stuck = zero & (np.abs(prev) > step)  # this axis cannot reach 0 in one tick
            a, b = (prev - step) / target, (prev + step) / target
            lo = np.where(zero, lo, np.maximum(lo, np.minimum(a, b)))
            hi = np.where(zero, hi, np.minimum(hi, np.maximum(a, b)))
            lo = np.where(stuck, 1.0, lo)
            hi = np.where(stuck, 0.0, hi)
    ok = lo <= hi
    dv, dw = lim.accel_max * dt, lim.alpha_max * dt
    v_out = np.where(ok, hi * v, np.minimum(np.maximum(s * v, v_prev - dv), v_prev + dv))
    w_out = np.where(ok, hi * w, np.minimum(np.maximum(s * w, w_prev - dw), w_prev + dw))
    return v_out, w_out
