"""The stall watchdog (robotd/runtime/monitors/stall.py) for a batch of robots: the twin of
``Stall.check``'s decision (no progress over ``window_s`` ends the mission), branch for branch,
with its constants. Its detail (why: stale, below the drive's resolution) is the scalar's to say.
"""

from __future__ import annotations

import math

import numpy as np

from robotd.control.batch_angles import wrap
from robotd.control.world import Pose
from robotd.runtime.monitors.stall import MOVED


class BatchStall:
    def __init__(self, n: int, goal: Pose, window_s: float = 3.0, progress_m: float = 0.002,
                 progress_deg: float = 0.5, pose_timeout_s: float = 0.1, smooth_s: float = 0.25,
                 resolution: tuple[float, float] | None = None):
        self.goal = goal
        self.window_s, self.progress_m, self.progress = window_s, progress_m, math.radians(progress_deg)
        self.pose_timeout_s, self.smooth_s, self.resolution = pose_timeout_s, smooth_s, resolution
        nan = np.full(n, np.nan)
        self.last_t, self.avg_d, self.avg_h, self.pose_t = nan.copy(), nan.copy(), nan.copy(), nan.copy()
        self.ref_t, self.ref_d, self.ref_h, self.t0 = nan.copy(), nan.copy(), nan.copy(), nan.copy()
        self.at_x, self.at_y = np.zeros(n), np.zeros(n)
        self.stale_s, self.fine_s = np.zeros(n), np.zeros(n)

    def check(self, rows: np.ndarray, t: float, pt: np.ndarray, px: np.ndarray, py: np.ndarray, pth: np.ndarray,
              prev_v: np.ndarray, prev_w: np.ndarray) -> np.ndarray:
        """``Stall.check`` for the robots ``rows`` (each with a pose): True where the mission ends stalled."""
        if self.window_s <= 0 or rows.size == 0:
            return np.zeros(rows.size, bool)
        g = self.goal
        d = np.hypot(px - g.x, py - g.y)
        h = np.abs(wrap(pth - g.theta))
        lt = self.last_t[rows]
        dt = np.where(np.isnan(lt), 0.0, np.maximum(0.0, t - lt))
        self.last_t[rows] = t
        ad, ah = self.avg_d[rows], self.avg_h[rows]
        none = np.isnan(ad)
        same = ~none & (pt == self.pose_t[rows])
        k = 1.0 - np.exp(-dt / self.smooth_s) if self.smooth_s > 0 else np.ones(rows.size)
        ad = np.where(none, d, np.where(same, ad, ad + k * (d - ad)))
        ah = np.where(none, h, np.where(same, ah, ah + k * (h - ah)))
        self.avg_d[rows], self.avg_h[rows], self.pose_t[rows] = ad, ah, pt
        d, h = ad, ah
        stale = t - pt > self.pose_timeout_s
        self.stale_s[rows] += np.where(stale, dt, 0.0)
        if self.resolution is not None:
            vr, wr = self.resolution
            fine = ~stale & (np.abs(prev_v) / vr + np.abs(prev_w) / (2.0 * wr) < 0.5)
            self.fine_s[rows] += np.where(fine, dt, 0.0)
        ref_t, ref_d, ref_h, t0 = self.ref_t[rows], self.ref_d[rows], self.ref_h[rows], self.t0[rows]
        no_ref = np.isnan(ref_t)
        settling = ~no_ref & (ref_t == t0) & (t - t0 < 2.0 * self.smooth_s)
        # settling: the window still counts from the first pose, the best so far kept
        self.ref_d[rows] = np.where(settling, np.minimum(d, ref_d), ref_d)
        self.ref_h[rows] = np.where(settling, np.minimum(h, ref_h), ref_h)
        self.t0[rows] = np.where(no_ref, t, t0)
        ax = np.where(no_ref, px, self.at_x[rows])
        ay = np.where(no_ref, py, self.at_y[rows])
        moved = np.hypot(px - ax, py - ay) > MOVED * self.progress_m
        prog = ~settling & (no_ref | (d <= ref_d - self.progress_m) | (h <= ref_h - self.progress) | moved)
        r = rows[prog]
        self.ref_t[r] = t
        self.ref_d[r] = np.where(no_ref[prog], d[prog], np.minimum(d[prog], ref_d[prog]))
        self.ref_h[r] = np.where(no_ref[prog], h[prog], np.minimum(h[prog], ref_h[prog]))
        ax[prog], ay[prog] = px[prog], py[prog]
        self.at_x[rows], self.at_y[rows] = ax, ay
        self.stale_s[r] = self.fine_s[r] = 0.0
        return ~settling & ~prog & (t - ref_t >= self.window_s)

    def keep(self, idx: np.ndarray) -> None:
        for name in ("last_t", "avg_d", "avg_h", "pose_t", "ref_t", "ref_d", "ref_h", "t0", "at_x", "at_y",
                     "stale_s", "fine_s"):
            setattr(self, name, getattr(self, name)[idx])
