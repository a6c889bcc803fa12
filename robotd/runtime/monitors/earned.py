"""Speed is earned: before the drive is trusted with real speed, a short *probe* measures what it
does with a known forward command and a known turn, and the mission is stopped as soon as the
measured map from commanded to observed (v, ω) is confidently not the one the config describes.

The probe (docs/safety.md "Speed is earned"), from the first command of a mission:

1. forward: ``(±v_p, 0)`` for ``T`` (v_p = earn_v / 2; T = earn_s + lag_s; amplitudes moved to whole
   encoder ticks per wheel when the kinematics are known: 0.060 m/s, 0.43 / 0.11 rad/s), the way the controller
   wants to go unless the free distance that way is too short for it and the other way is longer;
2. turn: ``(0, ±ω_p)`` for ``T`` (ω_p = 0.9·earn_omega, the controller's turn direction) — or only
   0.3·earn_omega when step 1 showed no straight motion: on a drive with one sign inverted a turn
   command drives the robot forward, and the small turn keeps that translation short;
3. the poses of both steps are fitted to the lagged commands, s(t) = a + M_v·E_v(t) + M_ω·E_ω(t)
   for the path length s and the heading θ (E the commands through a first-order lag: the configured
   ``monitors.motion.lag_s`` unless another of 0–0.4 s leaves a residual 10 % smaller), giving the
   2×2 map M. With the configured drive's
   kinematics M goes through the 8-wiring fit shared with `robotd calibrate`
   (robotd/runtime/wiring.py) and every field whose fitted value differs is named with the value
   to set; without them M is compared with the identity.

Distance: on every wiring and any wheel/track scale k ≤ 2 the probe moves at most
k·v_p·T (step 1; lag only delays that distance) or k·(0.3·earn_omega)·h·T (step 2 when step 1
showed no straight motion; h the configured half-track) — 4.2 cm and 2.1 cm with the defaults.

After the probe the cap lifts, and a drive measured faster than commanded (within the wheel
tolerance) has its forward speed clipped to v_max / (gain + 0.03), so the true speed stays within the limits.
When the probe cannot conclude (the last line refused it, poses missing) the old cap stays: each
axis at most ``earn_v`` / ``earn_omega`` until the motion monitor's windows agree, and a command is
further scaled so that k·(|v| + |ω|·h) ≤ v_max — the fastest the wheels can move the robot under
any signed mixing of the two channels and a scale k ≤ 2 (|v_true| ≤ k·(|c_left| + |c_right|)/2
with |c| ≤ |v| + |ω|·h).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from robotd.control.angles import wrap
from robotd.control.envelope import trace
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end
from robotd.runtime.monitors.motion import TRACK_RANGE, WHEEL_TOLERANCE, MotionMonitor, Segment
from robotd.runtime.wiring import differing_fields, fit_drive

SCALE_MAX = 2.0  # the largest wheel/track scale error the cap is designed for (0.5× … 2×)
PROBE_LAGS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4)  # s: the lags the probe's fit tries
PROBE_DELAYS = (0.0, 0.05, 0.1)  # s: and the dead times on top (commands reaching the wheels late)
MISFIT_MAX = 3.0  # residual per pose over the noise's: the sim's plant gives ~1, beyond this no verdict
MOVED_CHI2 = 50.0  # the probe's fit explains less than this over standing still: not moving
GAIN_ERROR = 0.03  # the probe's forward gain error (1σ, hardware-like plant, 10 seeds)
MIN_POSES = 10  # fewer poses during the probe: inconclusive
NOISE_M, NOISE_RAD = 1e-3, 5e-3  # the residuals' weights (mocap noise of position and heading)


def worst_true_speed(v: float, w: float, half_track_m: float, scale: float = SCALE_MAX) -> float:
    """The fastest the robot can move when (v, ω) is sent to a drive whose two channels are mixed
    by any signed permutation and whose wheels are up to ``scale`` × the configured: each wheel
    gets |v ± ω·h| ≤ |v| + |ω|·h and the body speed is half the signed sum of the two."""
    return scale * (abs(v) + abs(w) * half_track_m)


class SpeedEarned:
    def __init__(self, motion: MotionMonitor, world=None, limits=None):  # noqa: ANN001 — World, Limits
        self.motion = motion
        self.world = world  # for the probe's direction (None: forward)
        # the command limits: the probe's steps ramp within them, a probe they do not allow is not
        # run, and the fallback cap's bound under every wiring uses v_max (None: none of these)
        self.limits = limits
        self.v_max = limits.v_max if limits is not None else None
        self._last_now: float | None = None
        self.capped = 0  # commands scaled down or replaced by the probe
        self.lifted_at: float | None = None  # mission time the cap lifted
        # idle → forward → turn → done (trusted) | capped (probe inconclusive); idle → crawl (limits
        # below the probe's steps) → done once the windows agree
        self.phase = "idle"
        self.map: list[list[float]] | None = None  # the probe's fitted (v, ω) map
        self.explained = 0.0  # χ² the fit explains over standing still
        self.misfit = 0.0  # the fit's residual per pose, over the mocap noise's
        self.gain = 1.0  # the probe's forward gain; > 1: |v| is clipped to v_max / gain
        self._t0 = 0.0
        self._dir_v = self._dir_w = 1.0
        self._w_amp = 0.0
        self._want = (0.0, 0.0)  # the last command the probe replaced
        self._straight = False  # the straight step moved the robot straight (not turned it)
        self._poses: list[tuple[float, float, float, float]] = []  # (t, x, y, θ unwrapped)
        self._cmds: list[tuple[float, float, float]] = []  # (handed to the drive at, v, ω)

    # the probe's amplitudes and step length, from the cap's settings
    @property
    def step_s(self) -> float:
        p = self.motion.p
        return p.earn_s + p.lag_s  # shorter steps measured the turn gain of a right drive 0.51–0.84×

    def _whole_ticks(self, v: float, w: float) -> tuple[float, float]:
        """(v, ω) moved to the nearest whole number of encoder ticks per wheel (at least one) when
        the drive's kinematics are known: the board then does exactly what the probe assumes,
        with or without sub-tick commands (0.05 m/s is 1.66 ticks, which plain rounding makes 2:
        a right drive would read 1.2× fast)."""
        k = self.motion.kin
        if k is None:
            return v, w
        if v:
            return max(1, round(v * k.ticks_per_m)) / k.ticks_per_m, 0.0
        per = k.ticks_per_m * k.half_track_m  # ticks per wheel per rad/s
        return 0.0, max(1, round(w * per)) / per

    @property
    def probe_v(self) -> float:
        return self._whole_ticks(0.5 * self.motion.p.earn_v, 0.0)[0]

    @property
    def probe_w(self) -> float:
        return self._whole_ticks(0.0, 0.9 * self.motion.p.earn_omega)[1]

    @property
    def probe_w_small(self) -> float:
        return self._whole_ticks(0.0, 0.3 * self.motion.p.earn_omega)[1]

    def _record(self, tick: Tick) -> None:
        c = tick.prev_command
        if not self._cmds or c != self._cmds[-1][1:]:
            self._cmds.append((tick.prev_since, c[0], c[1]))
        pose = tick.pose
        if pose is not None and (not self._poses or pose.t > self._poses[-1][0]):
            th = pose.theta if not self._poses else self._poses[-1][3] + wrap(pose.theta - self._poses[-1][3])
            self._poses.append((pose.t, pose.x, pose.y, th))

    def check(self, tick: Tick) -> Verdict | None:
        if self.phase not in ("forward", "turn"):
            return None
        self._record(tick)
        if tick.now < self._t0 + 2.0 * self.step_s:
            return None
        return self._judge(tick)

    # -- the probe ------------------------------------------------------------------------------

    def _start(self, tick: Tick, v: float) -> None:
        self._t0 = tick.now
        self.phase = "forward"
        self.motion.probing = True
        self._dir_v = -1.0 if v < 0 else 1.0
        pose = tick.pose
        if self.world is not None and pose is not None:
            need = SCALE_MAX * self.probe_v * self.step_s + 0.01
            c, s = math.cos(pose.theta), math.sin(pose.theta)
            free = {d: trace(self.world.clearance, pose.x, pose.y, d * c, d * s, 2 * need, 12) for d in (1.0, -1.0)}
            if free[self._dir_v] < need and free[-self._dir_v] > free[self._dir_v]:
                self._dir_v = -self._dir_v
        self._record(tick)
        tick.note(f"speed probe: {self._dir_v * self.probe_v:+.3f} m/s for {self.step_s:.2f} s, then a turn")

    def _to_turn(self) -> None:
        self.phase = "turn"
        self._dir_w = -1.0 if self._want[1] < 0 else 1.0
        # forward (or backward) motion seen? The path length against the lagged command: a drive
        # with one sign inverted turned instead, and would drive when told to turn
        s = self._path()
        ts = np.array([p[0] for p in self._poses])
        ev = self._lagged(ts, self.motion.p.lag_s)[:, 0] if len(ts) else np.zeros(0)
        forward = len(ts) >= 2 and abs(s[-1]) >= 0.4 * abs(ev[-1])
        self._w_amp = self.probe_w if forward else self.probe_w_small
        self._straight = forward

    def _path(self) -> np.ndarray:
        """Path length along the heading, pose by pose (each step projected on its mid heading)."""
        p = np.array(self._poses) if self._poses else np.zeros((0, 4))
        if len(p) < 2:
            return np.zeros(len(p))
        mid = 0.5 * (p[1:, 3] + p[:-1, 3])
        ds = np.diff(p[:, 1]) * np.cos(mid) + np.diff(p[:, 2]) * np.sin(mid)
        return np.concatenate([[0.0], np.cumsum(ds)])

    def _lagged(self, ts: np.ndarray, tau: float) -> np.ndarray:
        """(∫v, ∫ω) of the commands through a first-order lag τ, from the robot at rest, at each time."""
        first = min(ts[0], self._cmds[0][0]) if self._cmds else ts[0]
        segs = [Segment(first, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
        for since, v, w in self._cmds:
            if (v, w) != (segs[-1].v, segs[-1].w):
                segs.append(segs[-1].next(max(since, segs[-1].start), v, w, tau))
        out, j = np.zeros((len(ts), 2)), 0
        for i, t in enumerate(ts):
            while j + 1 < len(segs) and segs[j + 1].start <= t:
                j += 1
            _, _, jv, jw = segs[j].integral(max(t, segs[j].start), tau)
            out[i] = jv, jw
        return out

    def fit(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """(M, lag, the commands' raw integrals at the end) of the probe so far, or None (too few poses)."""
        if len(self._poses) < MIN_POSES:
            return None
        p = np.array(self._poses)
        ts, s, th = p[:, 0], self._path(), p[:, 3] - p[0, 3]
        costs = []
        for tau, delay in itertools.product(sorted({*PROBE_LAGS, self.motion.p.lag_s}), PROBE_DELAYS):
            E = self._lagged(ts - delay, tau)
            X = np.column_stack([E - E[0], np.ones(len(ts))])
            if self._straight:
                # the straight step moved the robot straight: the wiring is one whose map is
                # diagonal (right, swapped, both signs, or both), so the path is fitted to the
                # forward command and the heading to the turn alone — a full fit let the straight
                # step's coast leak into the turn's column and read a right drive as 0.80×
                cs, rs = _diagonal(X, s, 0)
                ct, rt = _diagonal(X, th, 1)
            else:
                cs, rs = np.linalg.lstsq(X, s, rcond=None)[:2]
                ct, rt = np.linalg.lstsq(X, th, rcond=None)[:2]
            cost = ((float(rs[0]) if len(rs) else 0.0) / NOISE_M ** 2
                    + (float(rt[0]) if len(rt) else 0.0) / NOISE_RAD ** 2)
            costs.append((cost, (tau, delay), np.array([[cs[0], cs[1]], [ct[0], ct[1]]])))
        # the configured lag (monitors.motion.lag_s, no delay) unless another explains the poses
        # clearly better (10 % less residual): over steps this short a longer lag and a larger gain
        # explain nearly the same poses, and fitting the lag freely read a correct drive as 1.28× on
        # noise alone — but a drive whose lag is far from the configured one (the mock firmware's
        # 0 s), or commands reaching the wheels late (a loaded machine), must not be misread
        conf = min(costs, key=lambda c: (abs(c[1][0] - self.motion.p.lag_s), c[1][1]))
        best = min(costs, key=lambda c: c[0])
        if best[0] >= 0.9 * conf[0]:
            best = conf
        # how much the motion explains over standing still (χ² in units of the mocap noise)
        still = (float(np.sum((s - s.mean()) ** 2)) / NOISE_M ** 2
                 + float(np.sum((th - th.mean()) ** 2)) / NOISE_RAD ** 2)
        self.explained = still - best[0]
        self.misfit = best[0] / (2 * len(ts))  # ~1 when the model explains the poses to the mocap noise
        raw = self._lagged(ts[-1:], 0.0)[0] - self._lagged(ts[:1], 0.0)[0]
        return best[2], best[1][0] + best[1][1], raw

    def _judge(self, tick: Tick) -> Verdict | None:
        m = self.motion
        m.probing = False
        got = self.fit()
        if got is None or self._w_amp == 0.0 or abs(got[2][0]) < 0.5 * self.probe_v * self.step_s \
                or abs(got[2][1]) < 0.5 * self._w_amp * self.step_s:
            self.phase = "capped"  # refused by the last line, or no poses: the windows judge instead
            tick.note("speed probe inconclusive (the commands were held or the poses missing): the speed stays "
                      "capped until the motion monitor has seen the drive obey")
            return None
        M, lag, _ = got
        self.map = M.tolist()
        if self.misfit > MISFIT_MAX:
            # the poses do not follow any lagged version of the commands (late ticks on a loaded
            # machine, a jittery mocap): no verdict from this fit — the windows judge instead
            self.phase = "capped"
            tick.note(f"speed probe inconclusive (the poses fit the commands {self.misfit:.1f}× worse than the "
                      "mocap noise): the speed stays capped until the motion monitor has seen the drive obey")
            return None
        (a, b), (c, d) = M
        pv, pw = self._dir_v * self.probe_v, self._dir_w * self._w_amp
        shown = (f"speed probe: forward {pv:+.3f} m/s gave v {a * pv:+.3f} m/s, ω {c * pv:+.2f} rad/s; turn "
                 f"{pw:+.2f} rad/s gave v {b * pw:+.3f} m/s, ω {d * pw:+.2f} rad/s")
        kin = m.kin
        if self.explained < MOVED_CHI2:
            return end(State.FAULTED, "fault", f"motion monitor: not moving although commanded ({shown}): motors "
                                               "off, wheels blocked or the drive not following its commands")
        if kin is not None:
            # no residual test: the fit's residual mixes m/s and rad/s, and a turn of ±0.02 rad/s
            # noise during the straight step alone reads as 0.35 on a right drive
            fit = fit_drive(M, kin.ticks_per_m, kin.half_track_m)
            fields = differing_fields(fit, kin, WHEEL_TOLERANCE, TRACK_RANGE)
            if fields:
                return end(State.FAULTED, "fault", f"motion monitor: {symptom(M, False)} ({shown}); the motion seen "
                                                   f"fits {', '.join(fields)} — change exactly these, or measure "
                                                   "them with `robotd calibrate`")
        else:
            what = symptom(M, True)
            if what:
                return end(State.FAULTED, "fault", f"motion monitor: {what} ({shown})")
        self.phase = "done"
        # a drive clearly faster than commanded (within the tolerance) is clipped by its gain plus
        # the probe's error (~3 %, 1σ on the hardware-like plant); a gain within that of 1 is noise
        self.gain = float(a) + GAIN_ERROR if a > 1.0 + GAIN_ERROR else 1.0
        m.earn()
        tick.note(f"speed probe: the drive did what it was told (forward gain {a:.2f}, turn gain {d:.2f}, lag "
                  f"{lag:.2f} s, misfit {self.misfit:.1f}); cap lifted")
        return None

    # -- the command -------------------------------------------------------------------------------

    def cap(self, tick: Tick, v: float, w: float) -> tuple[float, float]:
        m = self.motion
        dt = tick.now - self._last_now if self._last_now is not None and tick.now > self._last_now else 0.01
        self._last_now = tick.now
        if self.phase == "idle":
            lim = self.limits
            if m.earned:
                self.phase = "done"
            elif lim is not None and (self.probe_v > lim.v_max or self.probe_w > lim.omega_max):
                # limits below the probe's steps (a creep): the windows judge, and the wiring bound is
                # not applied — every wheel is already slower than 2·(v_max + ω_max·h), a crawl
                self.phase = "crawl"
            else:
                self._start(tick, v)
        if self.phase in ("forward", "turn"):
            self._want = (v, w)
            if self.phase == "forward" and tick.now >= self._t0 + self.step_s:
                self._to_turn()
            self.capped += 1
            step = (self._dir_v * self.probe_v, 0.0) if self.phase == "forward" else (0.0, self._dir_w * self._w_amp)
            if self.limits is not None:  # ramped within accel_max / alpha_max (the fit uses what was sent)
                step = self.limits.apply(*step, *tick.prev_command, dt)
            return step
        if self.phase in ("capped", "crawl") and m.earned:
            self.phase = "done"
        if self.phase == "done":
            if self.lifted_at is None:
                self.lifted_at = tick.t
            # a drive measured faster than commanded: |v| clipped (not scaled: the limits ramp from
            # the command sent) to v_max / gain, so the true speed stays within the limits
            if self.gain > 1.0 and self.v_max is not None and abs(v) * self.gain > self.v_max:
                k = self.v_max / (self.gain * abs(v))
                return v * k, w * k
            return v, w
        # the probe could not conclude: each axis is capped until it has earned its speed, by one
        # factor (the curvature kept), and the wheels' speed is bounded under every wiring
        p = m.p
        s = 1.0
        if not m.earned_v and abs(v) > p.earn_v:
            s = p.earn_v / abs(v)
        if not m.earned_w and abs(w) * s > p.earn_omega:
            s = p.earn_omega / abs(w)
        if self.v_max is not None and m.kin is not None and self.phase == "capped":
            worst = worst_true_speed(v * s, w * s, m.kin.half_track_m)
            if worst > self.v_max:
                s *= self.v_max / worst
        if s < 1.0:
            self.capped += 1
        return v * s, w * s


def _diagonal(X: np.ndarray, y: np.ndarray, col: int) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of y on column ``col`` of X and its intercept (the other command's coefficient 0),
    as (coefficients in X's layout, the residual sum of squares as lstsq gives it)."""
    c, r = np.linalg.lstsq(X[:, [col, 2]], y, rcond=None)[:2]
    out = np.zeros(3)
    out[col], out[2] = c
    return out, r


def symptom(M: np.ndarray, fields: bool) -> str:
    """What the probe's map M (commanded → observed (v, ω)) looks like, in words; with ``fields``
    (a drive of unknown geometry) the fields to check too. "" when it looks right."""
    (a, b), (c, d) = M
    hint = (lambda f: f" ({f})") if fields else (lambda f: "")
    if abs(b * c) > abs(a * d):
        return ("turning when commanded straight and driving when commanded to turn: one channel's sign is "
                "inverted" + hint("drive.sign_1 or drive.sign_2"))
    if a < 0 and d < 0:
        return "driving and turning the wrong way: both channel signs inverted" + hint("drive.sign_1, drive.sign_2")
    if d < 0:
        return "turning the wrong way: channels swapped" + hint("drive.left_channel")
    if a < 0:
        return ("driving the wrong way: channels swapped and both signs inverted"
                + hint("drive.left_channel, drive.sign_1, drive.sign_2"))
    if abs(a - 1.0) > WHEEL_TOLERANCE:
        return (f"moving {a:.2f}× {'faster' if a > 1 else 'slower'} than commanded: the wheel kinematics are wrong"
                + hint("drive.wheel_diameter_m, drive.ticks_per_rev, drive.pid_period_s"))
    lo, hi = TRACK_RANGE
    # a drive of unknown geometry: slower turning is skid (never a fault), only too fast is
    if not (fields or 1.0 / hi <= d) or d > 1.0 / lo:
        return (f"turning at {d:.2f}× the commanded rate: the track is wrong"
                + hint("drive.track_width_m, drive.track_multiplier"))
    return ""
