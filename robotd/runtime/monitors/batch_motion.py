"""What the motion monitor (robotd/runtime/monitors/motion.py) decides about earning speed, for a
batch of robots: the twin of ``MotionMonitor.check`` as far as ``earned_v`` / ``earned_w`` go.

Per robot the same piecewise-constant command input (``Segment``: the command, the lag state and
the running integrals at each change), the same accepted poses (heading unwrapped pose to pose),
the same window rule (one pose at or before ``window_s`` ago, a gap over twice that is not
judged, a window ending within ``window_s``/10 of the last judged one adds nothing), the same
expected means over the window for no lag and the full lag, the same symptoms (a window showing
one does not count as agreement) and the same agreement runs. Both histories are ring buffers of
the last ``slots`` ticks, enough for every window the scalar monitor can still judge.

Left to the scalar monitor: its fault (a symptom persisting — a drive that does not follow; the
sweep's plant is the configured drive) and its diagnosis, and the aliasing guard (a gap of poses
over 50 ms under fast turning), which only skips windows.
"""

from __future__ import annotations

import math

import numpy as np

from robotd.control.batch_angles import wrap
from robotd.runtime.monitors.motion import MotionParams

SEG = ("start", "v", "w", "ev", "ew", "iv", "iw", "jv", "jw")


def _big_small(now: np.ndarray, lagged: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    first = np.abs(now) >= np.abs(lagged)
    return np.where(first, now, lagged), np.where(first, lagged, now)


def _sure(now: np.ndarray, lagged: np.ndarray, small: np.ndarray, thr: float) -> np.ndarray:
    return (now * lagged > 0) & (np.abs(small) >= thr)


class BatchMotion:
    def __init__(self, n: int, p: MotionParams, dt: float):
        self.p = p
        self.K = int(math.ceil(2.0 * p.window_s / dt)) + 8
        z = np.zeros(n)
        self.seg = {k: z.copy() for k in SEG}  # the segment in force now
        self.seg_ring = {k: np.zeros((n, self.K)) for k in SEG}  # … at each of the last K ticks
        self.seg_ring["start"][:] = math.inf  # empty slots are never "at or before" a time
        self.seg_init = np.zeros(n, bool)
        self.pose_ring = {k: np.zeros((n, self.K)) for k in ("t", "x", "y", "th")}
        self.pose_ring["t"][:] = math.inf
        self.pose_n = np.zeros(n, np.int64)
        self.judged = np.full(n, np.nan)
        self.agree_v, self.agree_w = np.full(n, np.nan), np.full(n, np.nan)
        self.earned_v = np.full(n, not p.enabled or p.earn_s <= 0)
        self.earned_w = self.earned_v.copy()
        self.tick = 0

    @property
    def earned(self) -> np.ndarray:
        return self.earned_v & self.earned_w

    def _next(self, at: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        """Segment.next for the robots ``at`` (a new command from ``start``)."""
        s, tau = self.seg, self.p.lag_s
        start = np.maximum(self._start_for, s["start"])[at]
        iv, iw, jv, jw = self._integral({k: s[k][at] for k in SEG}, start)
        span = start - s["start"][at]
        k = np.exp(-span / tau) if tau > 0 else np.zeros(at.size)
        ev = s["v"][at] + (s["ev"][at] - s["v"][at]) * k
        ew = s["w"][at] + (s["ew"][at] - s["w"][at]) * k
        for name, val in zip(SEG, (start, v, w, ev, ew, iv, iw, jv, jw)):
            s[name][at] = val

    def _integral(self, g: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, ...]:
        """Segment.integral of the segments ``g`` at times t."""
        tau = self.p.lag_s
        span = t - g["start"]
        decay = tau * (1.0 - np.exp(-span / tau)) if tau > 0 else np.zeros(span.shape)
        return (g["iv"] + g["v"] * span, g["iw"] + g["w"] * span,
                g["jv"] + g["v"] * span + (g["ev"] - g["v"]) * decay,
                g["jw"] + g["w"] * span + (g["ew"] - g["w"]) * decay)

    def _at(self, rows: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """MotionMonitor._integral: the integrals at t of the robots ``rows``, from the segment in force then."""
        starts = self.seg_ring["start"][rows]
        ok = starts <= t[:, None]
        col = np.argmax(np.where(ok, starts, -math.inf), axis=1)
        g = {k: self.seg_ring[k][rows, col] for k in SEG}
        return self._integral(g, np.maximum(t, g["start"]))

    def check(self, now: float, prev_v: np.ndarray, prev_w: np.ndarray, prev_since: np.ndarray,
              has_pose: np.ndarray, pt: np.ndarray, px: np.ndarray, py: np.ndarray, pth: np.ndarray) -> None:
        """One tick of every robot: the command last sent (since ``prev_since``) and the newest
        accepted pose (where ``has_pose``)."""
        p = self.p
        if not p.enabled:
            return
        s = self.seg
        new = ~self.seg_init
        if new.any():
            s["start"][new] = np.minimum(now, prev_since[new])
            for k in SEG[1:]:
                s[k][new] = 0.0
            self.seg_init[:] = True
        self._start_for = prev_since
        ch = np.flatnonzero((prev_v != s["v"]) | (prev_w != s["w"]))
        if ch.size:
            self._next(ch, prev_v[ch], prev_w[ch])
        slot = self.tick % self.K
        self.tick += 1
        for k in SEG:
            self.seg_ring[k][:, slot] = s[k]
        # the poses: each newer one appended, heading unwrapped from the last
        n = self.pose_n
        last = (n - 1) % self.K
        rows = np.arange(n.size)
        last_t = np.where(n > 0, self.pose_ring["t"][rows, last], -math.inf)
        add = np.flatnonzero(has_pose & (pt > last_t))
        if add.size:
            first = n[add] == 0
            lth = self.pose_ring["th"][add, last[add]]
            th = np.where(first, pth[add], lth + wrap(pth[add] - lth))
            col = n[add] % self.K
            for k, val in (("t", pt[add]), ("x", px[add]), ("y", py[add]), ("th", th)):
                self.pose_ring[k][add, col] = val
            self.pose_n[add] += 1
        j = np.flatnonzero(has_pose & (self.pose_n > 0))
        if j.size == 0:
            return
        newest = (self.pose_n[j] - 1) % self.K
        t1 = self.pose_ring["t"][j, newest]
        fresh = np.isnan(self.judged[j]) | (t1 - self.judged[j] >= p.window_s / 10)
        j, newest, t1 = j[fresh], newest[fresh], t1[fresh]
        if j.size == 0:
            return
        # the window's first pose: the newest at or before its start, else the oldest kept
        ts = self.pose_ring["t"][j]
        start = t1 - p.window_s
        le = ts <= start[:, None]
        col = np.where(le.any(axis=1), np.argmax(np.where(le, ts, -math.inf), axis=1),
                       np.argmin(ts, axis=1))
        t0 = ts[np.arange(j.size), col]
        dt = t1 - t0
        spanned = ~(t0 > t1 - p.window_s) & ~(dt > 2.0 * p.window_s)
        j, newest, col, t0, t1, dt = j[spanned], newest[spanned], col[spanned], t0[spanned], t1[spanned], dt[spanned]
        if j.size == 0:
            return
        self.judged[j] = t1
        pr = self.pose_ring
        x0, y0, th0 = pr["x"][j, col], pr["y"][j, col], pr["th"][j, col]
        x1, y1, th1 = pr["x"][j, newest], pr["y"][j, newest], pr["th"][j, newest]
        dth = th1 - th0
        mid = th0 + 0.5 * dth
        v = ((x1 - x0) * np.cos(mid) + (y1 - y0) * np.sin(mid)) / dt
        w = dth / dt
        a, b = self._at(j, t0), self._at(j, t1)
        nn = t1 - t0
        ev_now, ev_lag = (b[0] - a[0]) / nn, (b[2] - a[2]) / nn
        ew_now, ew_lag = (b[1] - a[1]) / nn, (b[3] - a[3]) / nn
        found = self._symptoms(v, w, ev_now, ev_lag, ew_now, ew_lag)
        self._agreement(j, t1, v, w, ev_now, ev_lag, ew_now, ew_lag, found)

    def _symptoms(self, v, w, evn, evl, ewn, ewl) -> np.ndarray:  # noqa: ANN001 — arrays
        """Whether MotionMonitor._symptoms finds any symptom in each window."""
        p = self.p
        evb, evs = _big_small(evn, evl)
        ewb, ews = _big_small(ewn, ewl)
        judge_v, judge_w = _sure(evn, evl, evs, p.v_min), _sure(ewn, ewl, ews, p.omega_min)
        loose_v = _sure(evn, evl, evs, 0.5 * p.v_min) & (np.abs(v) >= p.v_min)
        jv = judge_v | loose_v
        av, aw = np.abs(v), np.abs(w)
        found = judge_w & (w * ewb < 0) & (aw >= 0.3 * np.abs(ews))
        found |= jv & (v * evb < 0) & (av >= 0.3 * np.abs(evs))
        quiet_w = np.abs(ewb) < 0.5 * p.omega_min
        found |= judge_v & quiet_w & (aw >= p.omega_min) & (av < 0.5 * np.abs(evs))
        quiet_v = np.abs(evb) < 0.5 * p.v_min
        crawl = (av > 1.5 * np.abs(evb)) & (aw < 0.6 * np.abs(ews))
        found |= judge_w & (av >= p.v_min) & (crawl | (quiet_v & (aw < 0.5 * np.abs(ews))))
        found |= jv & (v * evb > 0) & (av > p.ratio_max * np.abs(evb) + p.v_noise)
        found |= judge_w & (w * ewb > 0) & (aw > p.ratio_max * np.abs(ewb) + p.omega_noise)
        found |= ((judge_v | judge_w) & (av < np.maximum(0.2 * np.abs(evs), p.v_noise))
                  & (aw < np.maximum(0.2 * np.abs(ews), p.omega_noise)))
        return found

    def _agreement(self, j, t1, v, w, evn, evl, ewn, ewl, found) -> None:  # noqa: ANN001 — arrays
        p = self.p
        for obs, now, lag, lo, thr, noise, since, earned in (
                (v, evn, evl, 0.5, 0.5 * p.v_min, p.v_noise, self.agree_v, self.earned_v),
                (w, ewn, ewl, 0.3, 0.5 * p.omega_min, p.omega_noise, self.agree_w, self.earned_w)):
            big, small = _big_small(now, lag)
            judged = _sure(now, lag, small, thr)
            ok = (~found & (obs * big > 0) & (np.abs(obs) >= lo * np.abs(small))
                  & (np.abs(obs) <= p.ratio_max * np.abs(big) + noise))
            s = since[j]
            s = np.where(judged & ~ok, np.nan, np.where(judged & ok & np.isnan(s), t1, s))
            since[j] = s
            earned[j] |= judged & ok & (t1 - s >= p.earn_s)

    def keep(self, idx: np.ndarray) -> None:
        for d in (self.seg, self.seg_ring, self.pose_ring):
            for k in d:
                d[k] = d[k][idx]
        for name in ("seg_init", "pose_n", "judged", "agree_v", "agree_w", "earned_v", "earned_w"):
            setattr(self, name, getattr(self, name)[idx])
