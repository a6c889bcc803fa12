"""Speed is earned (monitors/earned.py ``SpeedEarned``), for a batch of robots.

The speed probe — its straight and turn steps, their direction, whole-tick amplitudes and ramp,
the fit of the 2×2 map through the 8-wiring fit and the verdict — is not written a second time:
during the probe (≤ 2 × ``SpeedEarned.step_s`` from each robot's first command, ~0.7 s) every
robot runs its own ``SpeedEarned``, fed the tick exactly as robotd/offline/sim.py feeds it (the
newest accepted pose, the command last sent and since when). When a robot's probe is over, its
outcome goes into arrays and the batch takes over:

- ``DONE``: the cap lifted; |v| clipped to v_max / gain when the probe measured the drive faster;
- ``CAPPED`` (probe inconclusive): each axis capped at earn_v / earn_omega until the motion
  monitor's windows (runtime/monitors/batch_motion.py) agree, and the wiring bound
  2·(|v| + |ω|·h) ≤ v_max;
- ``CRAWL`` (limits below the probe's steps, no probe): the same cap without the wiring bound;
- a fault: the probe's verdict, its detail kept per robot.

The scalar ``SpeedEarned`` reads its ``MotionMonitor`` only for the parameters, the kinematics and
``earned`` outside the probe's steps; the windows' ``earned`` is the batch twin's, so the scalar
monitor given to each probe is never fed (the twin is, every tick, for every robot).
"""

from __future__ import annotations

import numpy as np

from robotd.runtime.adapters import PoseSample
from robotd.runtime.monitors.base import Tick
from robotd.runtime.monitors.batch_motion import BatchMotion
from robotd.runtime.monitors.earned import SCALE_MAX, SpeedEarned
from robotd.runtime.monitors.motion import MotionMonitor

PROBE, DONE, CAPPED, CRAWL = range(4)  # the phase of each robot (PROBE: its SpeedEarned decides)
_AFTER = {"done": DONE, "capped": CAPPED, "crawl": CRAWL}


class BatchEarned:
    def __init__(self, n: int, motion: BatchMotion, kinematics, world, limits):  # noqa: ANN001 — Kinematics, World, Limits
        self.motion, self.kin, self.limits = motion, kinematics, limits
        self.v_max = limits.v_max if limits is not None else None
        self.phase = np.full(n, PROBE, np.int8)
        self.gain = np.ones(n)
        # one scalar SpeedEarned per robot while it probes (None once its outcome is in the arrays)
        self.probes: list[SpeedEarned | None] = [SpeedEarned(MotionMonitor(motion.p, kinematics), world, limits)
                                                 for _ in range(n)]

    @staticmethod
    def _tick(t: float, r: int, pv, pw, p_at, has, lt, lx, ly, lth) -> Tick:  # noqa: ANN001 — arrays
        pose = PoseSample(float(lt[r]), float(lx[r]), float(ly[r]), float(lth[r])) if has[r] else None
        return Tick(t, t, pose, (float(pv[r]), float(pw[r])), float(p_at[r]))

    def _settle(self, r: int) -> None:
        """A probe that has ended: its outcome into the arrays."""
        se = self.probes[r]
        ph = _AFTER.get(se.phase) if se is not None else None
        if ph is None:
            return
        self.phase[r], self.gain[r] = ph, se.gain
        if ph == DONE:  # the probe's fit showed both axes right (MotionMonitor.earn)
            self.motion.earned_v[r] = self.motion.earned_w[r] = True
        self.probes[r] = None

    def check(self, rows: np.ndarray, t: float, *tick) -> list[tuple[int, str]]:  # noqa: ANN002 — pv, pw, p_at, has, lt, lx, ly, lth
        """``SpeedEarned.check`` of the robots ``rows`` (those the monitors before it let through):
        the (row, detail) of each probe that ended its mission."""
        faults = []
        for r in rows[self.phase[rows] == PROBE].tolist():
            se = self.probes[r]
            if se.phase not in ("forward", "turn"):
                continue
            verdict = se.check(self._tick(t, r, *tick))
            if verdict is not None and verdict.state is not None:
                faults.append((r, verdict.detail))
            self._settle(r)
        return faults

    def cap(self, rows: np.ndarray, t: float, v: np.ndarray, w: np.ndarray, *tick) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN002
        """``SpeedEarned.cap`` of the commands (v, ω) of the robots ``rows``."""
        v, w = v.copy(), w.copy()
        m = self.motion
        ph = self.phase[rows]
        for k in np.flatnonzero(ph == PROBE).tolist():
            r = int(rows[k])
            se = self.probes[r]
            if se.phase == "idle" and m.earned[r]:
                se.phase = "done"  # SpeedEarned.cap: the windows earned it already (its monitor is not fed)
                self._settle(r)
                continue
            v[k], w[k] = se.cap(self._tick(t, r, *tick), float(v[k]), float(w[k]))
            self._settle(r)
        ph = self.phase[rows]
        earned = m.earned[rows]
        lift = ((ph == CAPPED) | (ph == CRAWL)) & earned
        self.phase[rows[lift]] = DONE
        ph = self.phase[rows]
        s = np.ones(rows.size)
        av, aw = np.abs(v), np.abs(w)
        with np.errstate(divide="ignore", invalid="ignore"):
            done = ph == DONE
            if self.v_max is not None:
                g = self.gain[rows]
                clip = done & (g > 1.0) & (av * g > self.v_max)
                s = np.where(clip, self.v_max / (g * av), s)
            slow = (ph == CAPPED) | (ph == CRAWL)
            p = m.p
            ev, ew = m.earned_v[rows], m.earned_w[rows]
            s = np.where(slow & ~ev & (av > p.earn_v), p.earn_v / av, s)
            s = np.where(slow & ~ew & (aw * s > p.earn_omega), p.earn_omega / aw, s)
            if self.v_max is not None and self.kin is not None:
                worst = SCALE_MAX * (av * s + aw * s * self.kin.half_track_m)  # earned.worst_true_speed
                s = np.where((ph == CAPPED) & (worst > self.v_max), s * self.v_max / worst, s)
        keep = ph != PROBE
        v[keep], w[keep] = v[keep] * s[keep], w[keep] * s[keep]
        return v, w

    def keep(self, idx: np.ndarray) -> None:
        self.phase, self.gain = self.phase[idx], self.gain[idx]
        self.probes = [self.probes[i] for i in idx.tolist()]
