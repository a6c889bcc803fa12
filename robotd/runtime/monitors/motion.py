"""Does the robot do what it is told? The motion monitor compares the motion observed in the
accepted poses with the (v, ω) sent to the drive, and names the likely cause when they disagree.

Over a short window the observed body velocities are

    ω_obs = wrap(θ₁ − θ₀) / Δt,   v_obs = ((x₁ − x₀) cos θ̄ + (y₁ − y₀) sin θ̄) / Δt

(θ̄ the mid-window heading), and the expected ones are the commands sent, passed through a
first-order lag of the configured time constant (actuator lag plus latency) and averaged over the
same window. A symptom must persist before it trips, so a single noisy window never stops a
mission. What each wiring mistake looks like on a differential drive, with channel ticks
c_left = v − ωb/2 and c_right = v + ωb/2:

- channels swapped: v kept, ω reversed → "turning the wrong way";
- both signs inverted: v and ω reversed → "driving the wrong way";
- one sign inverted: v and ω exchange roles (ω_obs = 2v/b, v_obs = ωb/2) → "turning although
  commanded straight" (or driving although commanded to turn on the spot);
- wheel kinematics off by a factor k: v_obs = k·v (and ω likewise) → "moving k× faster";
- motors off, wheels blocked, a drive that ignores its commands → "not moving".

Skid steering loses turn rate (ω_obs < ω), so slower-than-commanded turning is normal and never
trips; only the wrong sign, too fast, or not moving at all do.

The symptom says what is wrong; *which fields to change* comes from the motion itself: every
judged window is a (commanded, observed) pair, and when a symptom trips the pairs are fitted to the
8 signed wirings with free wheel and track scales (robotd/runtime/wiring.py, the fit of `robotd
calibrate`); the fault names exactly the drive fields whose fitted value differs from the
configured one (with the configured drive's kinematics known, a ``coroware_serial`` drive).

Speed is earned (``earned``): until windows have shown the robot doing what it was told on both
axes for ``earn_s`` each, the loop caps its commands (monitors/earned.py).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from robotd.control.angles import wrap
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end
from robotd.runtime.wiring import differing_fields, fit_rows

MIN_WINDOWS = 4  # a symptom trips only after this many judged windows showed it, however long it lasted


@dataclass(frozen=True)
class MotionParams:
    enabled: bool = True
    window_s: float = 0.25  # observation window for the observed velocities
    lag_s: float = 0.15  # first-order time constant from command to motion (actuator lag + latency)
    persist_s: float = 0.15  # a symptom must last this long before it trips
    stuck_s: float = 1.0  # "not moving" must last this long (starting from rest is slow)
    v_min: float = 0.05  # m/s: below this the forward speed is not judged
    omega_min: float = 0.3  # rad/s: below this the turn rate is not judged
    ratio_max: float = 1.12  # observed/expected above this is "faster than commanded"
    v_noise: float = 0.02  # m/s of observed-speed noise allowed on top of the ratio
    omega_noise: float = 0.1  # rad/s likewise
    # speed is earned: commands capped to these until both axes agreed for earn_s (0: no cap)
    earn_s: float = 0.2
    earn_v: float = 0.1  # m/s
    earn_omega: float = 0.5  # rad/s (> omega_min, so the capped turn is judged)


@dataclass(frozen=True, slots=True)
class Axis:
    """The expected value of one axis (v or ω) at both ends of the lag range."""

    now: float  # if the robot followed its commands at once
    lagged: float  # if it followed them with the full configured lag

    @property
    def big(self) -> float:
        return self.now if abs(self.now) >= abs(self.lagged) else self.lagged

    @property
    def small(self) -> float:
        return self.lagged if abs(self.now) >= abs(self.lagged) else self.now

    def sure(self, threshold: float) -> bool:
        """Both ends say "moving, this way": same sign and at least ``threshold``."""
        return self.now * self.lagged > 0 and abs(self.small) >= threshold


@dataclass(frozen=True, slots=True)
class Segment:
    """A command (v, ω) in force from ``start``, with the lag model's state at ``start`` and the
    running integrals of the command (I) and of the lagged command (J) up to ``start``: any window's
    mean is then two lookups, not a sum over every tick in it."""

    start: float
    v: float
    w: float
    ev: float
    ew: float
    iv: float
    iw: float
    jv: float
    jw: float

    def integral(self, t: float, tau: float) -> tuple[float, float, float, float]:
        """(∫v, ∫ω, ∫v_lagged, ∫ω_lagged) from the first segment's start to t (t in this segment):
        within it the lagged command is u + (e − u)·exp(−(s − start)/τ)."""
        span = t - self.start
        decay = tau * (1.0 - math.exp(-span / tau)) if tau > 0 else 0.0
        return (self.iv + self.v * span, self.iw + self.w * span,
                self.jv + self.v * span + (self.ev - self.v) * decay,
                self.jw + self.w * span + (self.ew - self.w) * decay)

    def next(self, start: float, v: float, w: float, tau: float) -> Segment:
        iv, iw, jv, jw = self.integral(start, tau)
        k = math.exp(-(start - self.start) / tau) if tau > 0 else 0.0
        return Segment(start, v, w, self.v + (self.ev - self.v) * k, self.w + (self.ew - self.w) * k,
                       iv, iw, jv, jw)


# a fitted wheel diameter this far (relative) from the configured one is named: the speed probe
# (monitors/earned.py) measures the forward gain to ~2 % (1σ) on the hardware-like plant, and a
# 0.75× or 1.5× wheel must be named (and the 1.2×, read ~1.15× with one sign inverted), a 1.0× one never
WHEEL_TOLERANCE = 0.12
# the fitted track multiplier over the configured one outside this range is named: skid slip alone
# makes a robot turn slower than modelled (the hardware-like plant's 30 % slip fits as 1.43×, the
# probe's spread over mocap noise reaches 1.8×, and 1.75× in `robotd demo` on a loaded machine);
# turning faster than modelled has no such excuse: beyond 1.2× (the windows' ratio_max 1.12 and
# noise would trip on it later anyway, after the cap has lifted)
TRACK_RANGE = (1 / 1.2, 2.5)
PLAUSIBLE = (0.2, 5.0)  # wheel and turn scales a diagnosis may assume, relative to the configured ones
FIT_SPAN_S = 1.5  # the judged windows of the last this many seconds are fitted


class MotionMonitor:
    def __init__(self, p: MotionParams | None = None, kinematics=None):  # noqa: ANN001 — plant.wheels.Kinematics
        self.p = p or MotionParams()
        self.kin = kinematics  # the configured drive's, for the diagnosis (None: a drive without known geometry)
        # judged windows: (t, v expected, ω expected, v observed, ω observed), the last FIT_SPAN_S
        self._rows: deque[tuple[float, float, float, float, float]] = deque()
        self._fit_cache: tuple[float, object] | None = None
        self._agree_since: dict[str, float | None] = {"v": None, "w": None}
        self._earned = {"v": self.p.earn_s <= 0, "w": self.p.earn_s <= 0}
        self._poses: deque = deque()  # (t, x, y, θ unwrapped, gap to the previous pose), newest last
        # the command as a piecewise-constant input, one Segment per change; before the first
        # command the robot was told nothing, i.e. to stand still
        self._segs: deque[Segment] = deque()
        # symptom → (mission time first seen, windows that showed it) in the current run of it
        self._since: dict[str, tuple[float, int]] = {}
        self._judged_up_to: float | None = None  # newest pose time of the last judged window
        self._quiet_until = -math.inf  # no judgement before (after a drive fault)
        # True while the speed probe (monitors/earned.py) runs: it judges those commands itself, from a
        # fit of the whole probe, which names the fields better than these windows can
        self.probing = False

    def _update_expected(self, tick: Tick) -> None:
        v, w = tick.prev_command
        if not self._segs:  # standing still until told otherwise
            self._segs.append(Segment(min(tick.now, tick.prev_since), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        last = self._segs[-1]
        if (v, w) != (last.v, last.w):
            self._segs.append(last.next(max(tick.prev_since, last.start), v, w, self.p.lag_s))

    def _trim(self) -> None:
        """Keep one pose at or before the window's start (the window's first sample) and
        the commands from the one in force then."""
        start = self._poses[-1][0] - self.p.window_s
        while len(self._poses) > 1 and self._poses[1][0] <= start:
            self._poses.popleft()
        first = self._poses[0][0]
        while len(self._segs) > 1 and self._segs[1].start <= first:
            self._segs.popleft()

    def _observed(self) -> tuple[float, float, float, float] | None:
        """(t₀, t₁, v_obs, ω_obs) over the newest window, or None if the poses do not span it."""
        t1, x1, y1, th1, _ = self._poses[-1]
        t0, x0, y0, th0, _ = self._poses[0]
        dt = t1 - t0
        if t0 > t1 - self.p.window_s or dt > 2.0 * self.p.window_s:  # not spanned yet, or a gap
            return None
        dth = th1 - th0  # unwrapped
        mid = th0 + 0.5 * dth
        v = ((x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)) / dt
        return t0, t1, v, dth / dt

    def _may_alias(self) -> bool:
        """Could the heading have turned half a turn between two poses of the window?"""
        gap = max(s[4] for s in self._poses)
        return gap * max(abs(s.w) for s in self._segs) > 2.0 if gap > 0.05 else False

    def _integral(self, t: float) -> tuple[float, float, float, float]:
        segs = self._segs
        i = len(segs) - 1
        while i > 0 and segs[i].start > t:
            i -= 1
        return segs[i].integral(max(t, segs[i].start), self.p.lag_s)

    def _expected_over(self, t0: float, t1: float) -> tuple[Axis, Axis]:
        """Mean expected (v, ω) over [t0, t1], exactly, for no lag and for the full lag."""
        a, b = self._integral(t0), self._integral(t1)
        n = t1 - t0
        return Axis((b[0] - a[0]) / n, (b[2] - a[2]) / n), Axis((b[1] - a[1]) / n, (b[3] - a[3]) / n)

    def _symptoms(self, v: float, w: float, ev: Axis, ew: Axis) -> dict[str, str]:
        p = self.p
        out: dict[str, str] = {}
        # an axis is judged only where every lag in [0, lag_s] agrees it should be moving that way
        judge_v, judge_w = ev.sure(p.v_min), ew.sure(p.omega_min)
        # a small command (a turn towards the goal under the speed-earned cap) answered by clear
        # motion is judged too: a robot backing into a wall at a crawl is no better
        loose_v = ev.sure(0.5 * p.v_min) and abs(v) >= p.v_min
        if judge_w and w * ew.big < 0 and abs(w) >= 0.3 * abs(ew.small):
            out["turn_reversed"] = (f"turning the wrong way (ω {w:+.2f} rad/s observed, {ew.big:+.2f} commanded): "
                                    "channels swapped (drive.left_channel)")
            if not (judge_v or loose_v):  # too little forward motion to tell the two apart
                out["turn_reversed"] += (", or both channel signs inverted (drive.sign_1, drive.sign_2): the "
                                         "forward speed so far was too small to tell which")
        if (judge_v or loose_v) and v * ev.big < 0 and abs(v) >= 0.3 * abs(ev.small):
            out["drive_reversed"] = (f"driving the wrong way (v {v:+.3f} m/s observed, {ev.big:+.3f} commanded): "
                                     "check drive.left_channel, drive.sign_1 and drive.sign_2")
        quiet_w = abs(ew.big) < 0.5 * p.omega_min
        if judge_v and quiet_w and abs(w) >= p.omega_min and abs(v) < 0.5 * abs(ev.small):
            out["roles_exchanged"] = (f"turning at {w:+.2f} rad/s although commanded straight: one channel's "
                                      "sign is inverted (drive.sign_1 or drive.sign_2)")
        # hardly commanded forward — or, under the speed-earned cap, a small forward command while
        # turning: driving clearly faster than told while turning well below the skid allowance
        quiet_v = abs(ev.big) < 0.5 * p.v_min
        crawl = abs(v) > 1.5 * abs(ev.big) and abs(w) < 0.6 * abs(ew.small)
        if judge_w and abs(v) >= p.v_min and (crawl or (quiet_v and abs(w) < 0.5 * abs(ew.small))):
            out["roles_exchanged"] = (f"driving at {v:+.3f} m/s although commanded to turn on the spot: one "
                                      "channel's sign is inverted (drive.sign_1 or drive.sign_2)")
        if "turn_reversed" in out and "drive_reversed" in out:
            del out["turn_reversed"], out["drive_reversed"]
            out["both_reversed"] = (f"driving and turning the wrong way (v {v:+.3f} vs {ev.big:+.3f} m/s, ω "
                                    f"{w:+.2f} vs {ew.big:+.2f} rad/s): both channel signs inverted "
                                    "(drive.sign_1, drive.sign_2)")
        elif "drive_reversed" in out:
            out["drive_reversed"] += " — with ω right, that is channels swapped and both signs inverted"
        if (judge_v or loose_v) and v * ev.big > 0 and abs(v) > p.ratio_max * abs(ev.big) + p.v_noise:
            if judge_w and abs(w) < 0.5 * abs(ew.small):
                # driving too fast while hardly turning: the wheels' roles look exchanged
                out["too_fast"] = (f"moving {abs(v) / abs(ev.big):.2f}× faster than commanded while turning at "
                                   f"{abs(w) / abs(ew.big):.2f}× the commanded rate: one channel's sign is "
                                   "inverted (drive.sign_1 or drive.sign_2), or the wheel kinematics are wrong")
            else:
                out["too_fast"] = (f"moving {abs(v) / abs(ev.big):.2f}× faster than commanded ({abs(v):.3f} vs "
                                   f"{abs(ev.big):.3f} m/s): check the wheel kinematics (drive.wheel_diameter_m, "
                                   "drive.ticks_per_rev, drive.pid_period_s)")
        if judge_w and w * ew.big > 0 and abs(w) > p.ratio_max * abs(ew.big) + p.omega_noise:
            out["turn_too_fast"] = (f"turning {abs(w) / abs(ew.big):.2f}× faster than commanded: check "
                                    "drive.track_width_m and drive.track_multiplier")
        if (judge_v or judge_w) and abs(v) < max(0.2 * abs(ev.small), p.v_noise) \
                and abs(w) < max(0.2 * abs(ew.small), p.omega_noise):
            out["not_moving"] = (f"not moving although commanded (v {ev.big:+.3f} m/s, ω {ew.big:+.2f} rad/s): "
                                 "motors off, wheels blocked or the drive not following its commands")
        return out

    @property
    def earned_v(self) -> bool:
        return not self.p.enabled or self._earned["v"]

    @property
    def earned_w(self) -> bool:
        return not self.p.enabled or self._earned["w"]

    @property
    def earned(self) -> bool:
        """The robot has been seen doing what it was told, forward and turning (or the monitor is off)."""
        return not self.p.enabled or (self._earned["v"] and self._earned["w"])

    def earn(self) -> None:
        """Both axes shown right (the speed probe's fit, monitors/earned.py): the cap lifts."""
        self._earned = {"v": True, "w": True}

    def _agreement(self, t1: float, v: float, w: float, ev: Axis, ew: Axis, found: dict[str, str]) -> None:
        """Runs of windows whose judged axis showed the commanded motion (same sign, magnitude within
        the lag range, ratio and noise; turning may lose up to 70 % to skid)."""
        p = self.p
        # judged from half the symptoms' thresholds: the capped commands are small, and an axis
        # shown right sooner lifts the cap sooner (the noise allowance still applies)
        for axis, obs, ex, lo, thr, noise in (("v", v, ev, 0.5, 0.5 * p.v_min, p.v_noise),
                                              ("w", w, ew, 0.3, 0.5 * p.omega_min, p.omega_noise)):
            if not ex.sure(thr):
                continue
            ok = (not found and obs * ex.big > 0 and abs(obs) >= lo * abs(ex.small)
                  and abs(obs) <= p.ratio_max * abs(ex.big) + noise)
            if not ok:
                self._agree_since[axis] = None
                continue
            since = self._agree_since[axis]
            if since is None:
                self._agree_since[axis] = since = t1
            if t1 - since >= p.earn_s:
                self._earned[axis] = True

    def _fit(self):  # noqa: ANN202 — wiring.Fit | None
        """The wiring fit of the judged windows kept (None: too few, or a drive of unknown geometry)."""
        k = self.kin
        if k is None or len(self._rows) < MIN_WINDOWS:
            return None
        t_last = self._rows[-1][0]
        if self._fit_cache is not None and self._fit_cache[0] == t_last:
            return self._fit_cache[1]
        rows = np.array(self._rows)[:, 1:]
        fit = fit_rows(rows[:, :2], rows[:, 2:], k.ticks_per_m, k.half_track_m, plausible=PLAUSIBLE)
        self._fit_cache = (t_last, fit)
        return fit

    def diagnosis(self) -> str:
        """The drive fields whose values the observed motion contradicts, from the wiring fit."""
        fit = self._fit()
        if fit is None or not math.isfinite(fit.residual) or fit.residual > 0.6:
            return ""
        fields = self._fields(fit)
        if not fields:
            return ""
        if fit.runner_up < 1.25 * fit.residual + 0.02:
            # another wiring explains the motion so far nearly as well (a robot that has only
            # turned cannot tell swapped channels from both signs inverted): no guess
            return "; the motion so far fits more than one wiring: `robotd calibrate` tells them apart"
        return ("; the motion seen fits " + ", ".join(fields)
                + " — change exactly these, or measure them with `robotd calibrate`")

    def _fields(self, fit) -> list[str]:  # noqa: ANN001 — wiring.Fit
        k, p = self.kin, self.p
        rows = np.array(self._rows)[:, 1:]
        # a scale is named only if its axis was commanded in some windows (at half the judging
        # threshold: the capped commands of a robot turning towards its goal are small)
        v_seen = int(np.count_nonzero(np.abs(rows[:, 0]) >= 0.5 * p.v_min))
        w_seen = int(np.count_nonzero(np.abs(rows[:, 1]) >= 0.5 * p.omega_min))
        return differing_fields(fit, k, WHEEL_TOLERANCE, TRACK_RANGE, (v_seen >= 2, v_seen >= 2 and w_seen >= 2))

    def check(self, tick: Tick) -> Verdict | None:
        if not self.p.enabled:
            return None
        self._update_expected(tick)
        if not tick.drive_ok:
            # the link to the drive failed: what the wheels did meanwhile was not what was sent
            # (a board keeps its last command). Judge again once a window of delivered commands
            # and the lag have passed.
            self._quiet_until = tick.now + self.p.window_s + 3.0 * self.p.lag_s
            self._since.clear()
        if tick.now < self._quiet_until:
            return None
        pose = tick.pose
        if pose is None:
            return None
        if not self._poses:
            self._poses.append((pose.t, pose.x, pose.y, pose.theta, 0.0))
        elif pose.t > self._poses[-1][0]:
            # heading unwrapped pose to pose, so a fast turn across ±π is not read as a reversal
            last = self._poses[-1]
            self._poses.append((pose.t, pose.x, pose.y, last[3] + wrap(pose.theta - last[3]), pose.t - last[0]))
        self._trim()
        t1 = self._poses[-1][0]
        if self._judged_up_to is not None and t1 - self._judged_up_to < self.p.window_s / 10:
            return None  # judged a window ending moments ago: a new one would tell nothing new
        obs = self._observed()
        if obs is None:
            return None  # not enough poses yet, or a gap in them
        self._judged_up_to = t1
        if self._may_alias():
            return None
        ev, ew = self._expected_over(obs[0], obs[1])
        found = self._symptoms(obs[2], obs[3], ev, ew)
        if ev.sure(self.p.v_min) or ew.sure(self.p.omega_min):
            self._rows.append((t1, ev.lagged, ew.lagged, obs[2], obs[3]))
            while self._rows[0][0] < t1 - FIT_SPAN_S:
                self._rows.popleft()
        self._agreement(t1, obs[2], obs[3], ev, ew, found)
        if self.probing:
            self._since.clear()
            return None
        for name in list(self._since):
            if name not in found:  # a window that shows the symptom gone resets it
                del self._since[name]
        for name, detail in found.items():
            first, n = self._since.get(name, (tick.t, 0))
            self._since[name] = (first, n + 1)
            need = self.p.stuck_s if name == "not_moving" else self.p.persist_s
            if tick.t - first >= need and n + 1 >= MIN_WINDOWS:
                diag = self.diagnosis()
                if diag.startswith("; the motion seen fits"):  # the fit names the cause: the symptom's guess goes
                    detail = detail.split(": ", 1)[0]
                return end(State.FAULTED, "fault", f"motion monitor: {detail}{diag}")
        return None
