"""The hardware-like plant of `robotd sim` (robotd/plant/{drive,robot,wheels}.py) for a batch of
robots, event for event.

Every robot keeps its own simulated clock, as its single-robot twin does: the drive's events
(a command reaching the board, the line freeing with a newer request waiting) fall at times of
its own — a ``mogo`` line's length depends on the digits of its channel values — so the batch
applies them in rounds (each robot its next event) and integrates each robot in the 1 ms
substeps of :class:`~robotd.plant.robot.SimRobot`, split where its own events fall. What the
scalar model does per robot is done here per robot, in the same order and with the same float
operations: sub-tick error diffusion (:class:`~robotd.runtime.resolution.SubTick`), the
saturation and quantisation of :class:`~robotd.plant.wheels.Kinematics`, one command on the line
at a time with the newest request winning, first-order lag, skid slip.

Not modelled: a command latency (``plant.latency_s`` > 0) — the sweep refuses such a plant.
"""

from __future__ import annotations

import math

import numpy as np

from robotd.plant.batch_unicycle import unicycle_step
from robotd.plant.drive import REPLY, line_time
from robotd.plant.robot import SUBSTEP
from robotd.plant.wheels import Kinematics

# per-robot state, in the order the arrays are kept (see ``take`` / ``join``)
FIELDS = ("x", "y", "th", "rt", "clock", "cv", "cw", "av", "aw", "res1", "res2",
          "newest", "nv", "nw", "busy", "a1", "a1v", "a1w", "a2", "a2v", "a2w")
PREFIX = len("mogo 1:") + len(" 2:")


def digits(c: np.ndarray) -> np.ndarray:
    """len(str(c)) of integers: the characters a channel value takes on the line."""
    a = np.abs(c)
    n = np.ones(c.shape, np.int64)
    for p in (10, 100, 1000, 10000, 100000):
        n += a >= p
    return n + (c < 0)


class BatchHardware:
    """Robots ``x, y, th`` (true poses) behind a CoroWare-like drive (``kin`` None: commands exact),
    a serial line at ``baud`` (0: none) and an actuator with ``lag_s`` and ``slip``."""

    def __init__(self, x: np.ndarray, y: np.ndarray, th: np.ndarray, kin: Kinematics | None, baud: int,
                 lag_s: float, slip: float, subtick: bool = True):
        self.kin, self.baud, self.lag_s, self.slip, self.subtick = kin, baud, lag_s, slip, subtick
        n = x.size
        z = np.zeros(n)
        for name in FIELDS:
            setattr(self, name, z.copy())
        self.x, self.y, self.th = x.astype(float).copy(), y.astype(float).copy(), th.astype(float).copy()
        self.newest = np.zeros(n, bool)
        self.busy = np.full(n, -1.0)
        self.a1, self.a2 = np.full(n, math.inf), np.full(n, math.inf)  # pending arrivals (inf: none), a1 first

    # --- the robot -------------------------------------------------------------------------
    def advance(self, idx: np.ndarray) -> None:
        """Integrate the robots ``idx`` up to their clocks (SimRobot._integrate, without latency)."""
        live = idx[self.rt[idx] < self.clock[idx]]
        while live.size == self.x.size and live.size:  # everyone: whole arrays, no gathering
            dt = np.minimum(SUBSTEP, self.clock - self.rt)
            self._substep(slice(None), dt)
            self.rt = self.rt + dt
            live = np.flatnonzero(self.rt < self.clock)
        while live.size:
            dt = np.minimum(SUBSTEP, self.clock[live] - self.rt[live])
            self._substep(live, dt)
            rt = self.rt[live] + dt
            self.rt[live] = rt
            live = live[rt < self.clock[live]]

    def _substep(self, live: np.ndarray | slice, dt: np.ndarray) -> None:
        """One substep of the robots ``live``: the lag, then the unicycle with the turn rate slipped."""
        v, w = self.av[live], self.aw[live]
        if self.lag_s > 0:
            k = 1.0 - np.exp(-dt / self.lag_s)
            v = v + k * (self.cv[live] - v)
            w = w + k * (self.cw[live] - w)
        else:
            v, w = self.cv[live], self.cw[live]
        self.av[live], self.aw[live] = v, w
        self.x[live], self.y[live], self.th[live] = unicycle_step(self.x[live], self.y[live], self.th[live],
                                                                  v, w * (1.0 - self.slip), dt)

    # --- the drive -------------------------------------------------------------------------
    def _channels(self, idx: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(v, ω) the board drives and the mogo line's length, sub-tick residuals carried (to_channels)."""
        k = self.kin
        if k is None:
            return v, w, np.full(idx.size, len("mogo"))
        half, tpm = k.half_track_m, k.ticks_per_m
        left, right = (v - w * half) * tpm, (v + w * half) * tpm
        peak = np.maximum(np.abs(left), np.abs(right))
        with np.errstate(divide="ignore"):
            s = np.where(peak > 0, np.minimum(1.0, k.max_ticks / peak), 1.0)
        left, right = left * s, right * s
        lim = k.max_ticks
        plain = (left == 0.0) & (right == 0.0)
        if not self.subtick:
            plain[:] = True
        r1, r2 = self.res1[idx], self.res2[idx]
        want1, want2 = left + r1, right + r2
        q1 = np.clip(np.where(plain, np.round(left), np.floor(want1 + 0.5)), -lim, lim)
        q2 = np.clip(np.where(plain, np.round(right), np.floor(want2 + 0.5)), -lim, lim)
        self.res1[idx] = np.where(plain, 0.0, np.clip(want1 - q1, -1.0, 1.0))
        self.res2[idx] = np.where(plain, 0.0, np.clip(want2 - q2, -1.0, 1.0))
        c1, c2 = (q1, q2) if k.left_channel == 1 else (q2, q1)
        c1, c2 = k.sign_1 * c1, k.sign_2 * c2
        length = PREFIX + digits(c1.astype(np.int64)) + digits(c2.astype(np.int64))
        a, b = c1 * k.sign_1, c2 * k.sign_2  # from_channels (the configured drive is the true one here)
        lt, rt = (a, b) if k.left_channel == 1 else (b, a)
        lt, rt = lt / tpm, rt / tpm
        return 0.5 * (lt + rt), (rt - lt) / (2 * half), length

    def _deliver(self, idx: np.ndarray, t: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        v, w, length = self._channels(idx, v, w)
        if self.baud:
            t = np.maximum(t, self.busy[idx])
            arrive = t + 10.0 * (length + 1) / self.baud  # line_time
            self.busy[idx] = t + 10.0 * (length + 1 + len(REPLY)) / self.baud
        else:
            arrive = t
        # insort: the arrival goes after any earlier one (a1 holds the first pending)
        first = np.isinf(self.a1[idx]) | (arrive < self.a1[idx])
        f, s = idx[first], idx[~first]
        self.a2[f], self.a2v[f], self.a2w[f] = self.a1[f], self.a1v[f], self.a1w[f]
        self.a1[f], self.a1v[f], self.a1w[f] = arrive[first], v[first], w[first]
        self.a2[s], self.a2v[s], self.a2w[s] = arrive[~first], v[~first], w[~first]

    def next_event(self, idx: np.ndarray) -> np.ndarray:
        waiting = self.newest[idx] & (self.busy[idx] > 0)
        return np.minimum(self.a1[idx], np.where(waiting, self.busy[idx], math.inf))

    def _at(self, idx: np.ndarray, t: np.ndarray) -> None:
        self.clock[idx] = np.maximum(self.clock[idx], t)
        for _ in range(2):  # the arrivals due, first first: the robot takes each at its time
            due = self.a1[idx] <= t
            d = idx[due]
            if d.size == 0:
                break
            self.advance(d)
            self.cv[d], self.cw[d] = self.a1v[d], self.a1w[d]
            self.a1[d], self.a1v[d], self.a1w[d] = self.a2[d], self.a2v[d], self.a2w[d]
            self.a2[d] = math.inf
        free = self.newest[idx] & (self.busy[idx] > 0) & (self.busy[idx] <= t)
        f = idx[free]
        if f.size:
            self.newest[f] = False
            self.busy[f] = -1.0
            self._deliver(f, t[free], self.nv[f], self.nw[f])

    def run_until(self, idx: np.ndarray, t: float | np.ndarray) -> None:
        """Apply every event of the robots ``idx`` up to ``t`` (one time, or one per robot)."""
        t = np.broadcast_to(np.asarray(t, float), idx.shape)
        while idx.size:
            nxt = self.next_event(idx)
            due = nxt <= t
            if not due.any():
                return
            idx, t, nxt = idx[due], t[due], nxt[due]
            self._at(idx, nxt)

    def request(self, idx: np.ndarray, t: float, v: np.ndarray, w: np.ndarray) -> None:
        """DriveModel.request for the robots ``idx`` at time t: the newest waits while the line is busy."""
        if self.baud:
            busy = self.busy[idx] > t
            b = idx[busy]
            self.newest[b], self.nv[b], self.nw[b] = True, v[busy], w[busy]
            idx, v, w = idx[~busy], v[~busy], w[~busy]
        if idx.size:
            self.newest[idx] = False
            self._deliver(idx, np.full(idx.size, t), v, w)
            self.run_until(idx, t)

    def stop(self, idx: np.ndarray, t: float) -> None:
        """DriveModel.stop: the residual dropped, nothing waits, 0 after any command on the line."""
        if idx.size == 0:
            return
        self.res1[idx] = self.res2[idx] = 0.0
        self.newest[idx] = False
        z = np.zeros(idx.size)
        self._deliver(idx, np.full(idx.size, t), z, z)
        self.run_until(idx, t)

    def at_rest(self, horizon_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """SimRobot.at_rest for every robot: where each comes to rest ``horizon_s`` after its clock
        under the commands it has (this batch's state is used up)."""
        idx = np.arange(self.x.size)
        self.advance(idx)
        self.clock = self.rt + horizon_s
        self.advance(idx)
        return self.x, self.y, self.th

    # --- batch bookkeeping -----------------------------------------------------------------
    def keep(self, idx: np.ndarray) -> None:
        for name in FIELDS:
            setattr(self, name, getattr(self, name)[idx])

    def take(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {name: getattr(self, name)[idx] for name in FIELDS}

    def join(self, parts: list[dict[str, np.ndarray]]) -> BatchHardware:
        """A batch of the same plant made of the robots in ``parts`` (from ``take``)."""
        out = BatchHardware(np.zeros(0), np.zeros(0), np.zeros(0), self.kin, self.baud, self.lag_s, self.slip,
                            self.subtick)
        for name in FIELDS:
            setattr(out, name, np.concatenate([p[name] for p in parts]) if parts else getattr(out, name))
        return out


__all__ = ["BatchHardware", "digits", "line_time"]
