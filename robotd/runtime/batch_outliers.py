"""The outlier gate (robotd/runtime/outliers.py) for a batch of robots, decision for decision.

One :class:`BatchGate` holds every robot's gate state as arrays: the trusted pose, the start-up
run of agreeing frames and the rival track (its newest frame and its length: the only parts of
the scalar gate's lists its decisions read). :meth:`update` judges one frame of each robot as
``OutlierGate.update`` does — unsupervised (no reacquisition monitor, as in `robotd sim`) and
timed by arrival (the frames carry no frame clock).
"""

from __future__ import annotations

import math

import numpy as np

from robotd.control.batch_angles import wrap
from robotd.runtime.outliers import RIVAL_WINDOW_S, GateParams


class BatchGate:
    def __init__(self, n: int, p: GateParams | None = None):
        self.p = p or GateParams()
        self.slack_m = self.p.k_sigma * self.p.noise_m * math.sqrt(2)
        self.slack_rad = self.p.k_sigma * self.p.noise_rad * math.sqrt(2)
        z = np.zeros(n)
        self.trusted = np.zeros(n, bool)
        self.tt, self.tx, self.ty, self.tth = z.copy(), z.copy(), z.copy(), z.copy()
        self.run_n = np.zeros(n, np.int64)  # start-up consensus frames, and the newest of them
        self.rt, self.rx, self.ry, self.rth = z.copy(), z.copy(), z.copy(), z.copy()
        self.riv_n = np.zeros(n, np.int64)  # rival track frames, and the newest of them
        self.vt, self.vx, self.vy, self.vth = z.copy(), z.copy(), z.copy(), z.copy()

    def _consistent(self, at, ax, ay, ath, t, x, y, th):  # noqa: ANN001, ANN202 — arrays
        dt = np.maximum(t - at, 0.0)
        p = self.p
        return ((np.hypot(x - ax, y - ay) <= p.v_max * dt + self.slack_m)
                & (np.abs(wrap(th - ath)) <= p.omega_max * dt + self.slack_rad))

    def update(self, idx: np.ndarray, t: float, x: np.ndarray, y: np.ndarray, th: np.ndarray) -> np.ndarray:
        """Judge the frame (t, x, y, θ) of each robot in ``idx``; True where it is the pose to use."""
        p = self.p
        tr = self.trusted[idx]
        ok = np.zeros(idx.size, bool)
        # start-up: a run of `confirm` frames that agree with each other
        s = np.flatnonzero(~tr)
        if s.size:
            j = idx[s]
            agree = self._consistent(self.rt[j], self.rx[j], self.ry[j], self.rth[j], t, x[s], y[s], th[s])
            n = np.where((self.run_n[j] > 0) & ~agree, 0, self.run_n[j]) + 1
            self.run_n[j] = np.minimum(n, p.reacquire)
            self.rt[j], self.rx[j], self.ry[j], self.rth[j] = t, x[s], y[s], th[s]
            conf = n >= p.confirm
            c = j[conf]
            self.trusted[c] = True
            self.tt[c], self.tx[c], self.ty[c], self.tth[c] = t, x[s][conf], y[s][conf], th[s][conf]
            self.run_n[c] = 0
            ok[s[conf]] = True
        # trusted: consistent with the trusted pose, else perhaps the start of a rival track
        k = np.flatnonzero(tr)
        if k.size:
            j = idx[k]
            good = self._consistent(self.tt[j], self.tx[j], self.ty[j], self.tth[j], t, x[k], y[k], th[k])
            g = j[good]
            self.tt[g], self.tx[g], self.ty[g], self.tth[g] = t, x[k][good], y[k][good], th[k][good]
            self.riv_n[g] = 0
            ok[k[good]] = True
            b = k[~good]
            jb = idx[b]
            far = ((np.hypot(x[b] - self.tx[jb], y[b] - self.ty[jb]) > p.v_max * RIVAL_WINDOW_S + self.slack_m)
                   | (np.abs(wrap(th[b] - self.tth[jb])) > p.omega_max * RIVAL_WINDOW_S + self.slack_rad))
            b, jb = b[far], jb[far]
            if b.size:
                n0 = self.riv_n[jb]
                cont = (n0 > 0) & (t - self.vt[jb] <= RIVAL_WINDOW_S) & self._consistent(
                    self.vt[jb], self.vx[jb], self.vy[jb], self.vth[jb], t, x[b], y[b], th[b])
                n = np.where(cont, n0, 0) + 1
                self.riv_n[jb] = np.minimum(n, p.reacquire)
                self.vt[jb], self.vx[jb], self.vy[jb], self.vth[jb] = t, x[b], y[b], th[b]
                adopt = n >= p.reacquire  # the gate switches to the rival track on its own
                a = jb[adopt]
                self.tt[a], self.tx[a], self.ty[a], self.tth[a] = t, x[b][adopt], y[b][adopt], th[b][adopt]
                self.riv_n[a] = 0
                ok[b[adopt]] = True
        return ok

    def keep(self, idx: np.ndarray) -> None:
        for name in ("trusted", "tt", "tx", "ty", "tth", "run_n", "rt", "rx", "ry", "rth",
                     "riv_n", "vt", "vx", "vy", "vth"):
            setattr(self, name, getattr(self, name)[idx])
