"""The last line (robotd/runtime/monitors/last_line.py) for a batch of robots: the twin of
``LastLine.command`` — the stopping arc of the command sphere-traced against the clearance, then
the straight stopping line of the motion observed over the last ``OBSERVE_S`` — with the
scalar monitor's constants and its pose history (a ring buffer per robot of the poses it was
shown, one at most per tick). ``clearance`` is a batch clearance (``robotd.offline.sweep_clearance``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from robotd.runtime.monitors.last_line import MAX_STEPS, OBSERVE_S

Clearance = Callable[[np.ndarray, np.ndarray], np.ndarray]


def arc_points(x: np.ndarray, y: np.ndarray, th: np.ndarray, kappa: np.ndarray,
               s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``arc_point`` for every robot."""
    straight = np.abs(kappa * s) < 1e-9
    th2 = th + kappa * s
    with np.errstate(divide="ignore", invalid="ignore"):
        ax = x + (np.sin(th2) - np.sin(th)) / kappa
        ay = y - (np.cos(th2) - np.cos(th)) / kappa
    return (np.where(straight, x + s * np.cos(th), ax), np.where(straight, y + s * np.sin(th), ay))


class BatchLastLine:
    def __init__(self, clearance: Clearance, n: int, accel_max: float, period_s: float, lag_s: float,
                 dt: float, margin_m: float = 0.005):
        self.clearance = clearance
        self.accel_max, self.horizon_s, self.margin = accel_max, period_s + lag_s, margin_m
        self.K = int(math.ceil(2.0 * OBSERVE_S / dt)) + 8
        self.ring_t = np.full((n, self.K), math.inf)
        self.ring_x, self.ring_y = np.zeros((n, self.K)), np.zeros((n, self.K))
        self.count = np.zeros(n, np.int64)
        self.refused = np.zeros(n, np.int64)

    def leaves(self, x: np.ndarray, y: np.ndarray, th: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``leaves_free_space`` for every robot: True where the stopping arc leaves free space."""
        out = np.zeros(x.shape, bool)
        length = np.abs(v) * self.horizon_s + v * v / (2.0 * self.accel_max)
        c0 = self.clearance(x, y)
        m = np.maximum(0.0, np.minimum(self.margin, c0 - 1e-4))
        live = np.flatnonzero((v != 0.0) & ~(c0 - m > length))
        if live.size == 0:
            return out
        x, y, th, m, length = x[live], y[live], th[live], m[live], length[live]
        sgn = np.where(v[live] > 0, 1.0, -1.0)
        kappa = w[live] / v[live]
        s = np.zeros(live.size)
        k = np.arange(live.size)  # still tracing
        for _ in range(MAX_STEPS):
            if k.size == 0:
                return out
            c = self.clearance(*arc_points(x[k], y[k], th[k], kappa[k], sgn[k] * s[k])) - m[k]
            hit = c <= 0.0
            out[live[k[hit]]] = True
            k, c = k[~hit], c[~hit]
            s[k] = s[k] + np.maximum(c, 1e-4)
            end = s[k] >= length[k]
            e = k[end]
            if e.size:
                ce = self.clearance(*arc_points(x[e], y[e], th[e], kappa[e], sgn[e] * length[e])) - m[e]
                out[live[e[ce <= 0.0]]] = True
            k = k[~end]
        for j in range(1, 17):  # a long graze: the rest at even spacing
            if k.size == 0:
                break
            sk = s[k] + (length[k] - s[k]) * j / 16
            hit = self.clearance(*arc_points(x[k], y[k], th[k], kappa[k], sgn[k] * sk)) - m[k] <= 0.0
            out[live[k[hit]]] = True
            k = k[~hit]
        return out

    def _observed(self, rows: np.ndarray, t: np.ndarray, x: np.ndarray,
                  y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``observed``: (known, speed, direction) from the poses of the last OBSERVE_S."""
        n = self.count[rows]
        last = (n - 1) % self.K
        last_t = np.where(n > 0, self.ring_t[rows, last], -math.inf)
        add = t > last_t
        a = rows[add]
        col = n[add] % self.K
        self.ring_t[a, col], self.ring_x[a, col], self.ring_y[a, col] = t[add], x[add], y[add]
        self.count[a] += 1
        ts = self.ring_t[rows]
        le = ts <= (t - OBSERVE_S)[:, None]
        col = np.where(le.any(axis=1), np.argmax(np.where(le, ts, -math.inf), axis=1), np.argmin(ts, axis=1))
        r = np.arange(rows.size)
        t0, x0, y0 = ts[r, col], self.ring_x[rows, col], self.ring_y[rows, col]
        known = ~(t - t0 < 0.5 * OBSERVE_S)
        dx, dy = x - x0, y - y0
        with np.errstate(divide="ignore", invalid="ignore"):
            speed = np.where(known, np.hypot(dx, dy) / (t - t0), 0.0)
        return known, speed, np.arctan2(dy, dx)

    def command(self, rows: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray, th: np.ndarray,
                v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``LastLine.command`` of the robots ``rows`` with poses (t, x, y, θ): True where refused."""
        at = self.leaves(x, y, th, v, w)
        known, speed, heading = self._observed(rows, t, x, y)
        look = np.flatnonzero(~at & known & (speed > 0.02))  # above the pose noise's apparent speed
        if look.size:
            at[look] = self.leaves(x[look], y[look], heading[look], speed[look], np.zeros(look.size))
        self.refused[rows[at]] += 1
        return at

    def keep(self, idx: np.ndarray) -> None:
        for name in ("ring_t", "ring_x", "ring_y", "count", "refused"):
            setattr(self, name, getattr(self, name)[idx])
