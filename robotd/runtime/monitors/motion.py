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
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from robotd.control.angles import wrap
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end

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


class MotionMonitor:
    def __init__(self, p: MotionParams | None = None):
        self.p = p or MotionParams()
        self._poses: deque = deque()  # (t, x, y, θ unwrapped) of accepted poses, newest last
        # the command as a piecewise-constant input: (start, v, ω, lagged v, lagged ω at start);
        # before the first command the robot was told nothing, i.e. to stand still
        self._segs: deque = deque([(-math.inf, 0.0, 0.0, 0.0, 0.0)])
        # symptom → (mission time first seen, windows that showed it) in the current run of it
        self._since: dict[str, tuple[float, int]] = {}
        self._judged_up_to: float | None = None  # newest pose time of the last judged window

    def _lagged(self, seg: tuple, t: float) -> tuple[float, float]:
        """The lag model's state at time t within a segment (exact first-order response)."""
        a, v, w, ev, ew = seg
        tau = self.p.lag_s
        if tau <= 0 or math.isinf(a):
            return (v, w) if tau <= 0 else (ev, ew)
        k = math.exp(-(t - a) / tau)
        return v + (ev - v) * k, w + (ew - w) * k

    def _update_expected(self, tick: Tick) -> None:
        v, w = tick.prev_command
        last = self._segs[-1]
        if (v, w) != (last[1], last[2]):
            start = max(tick.prev_since, last[0])
            ev, ew = self._lagged(last, start)
            self._segs.append((start, v, w, ev, ew))

    def _trim(self, now: float) -> None:
        horizon = now - 2.0 * self.p.window_s
        while len(self._poses) > 2 and self._poses[1][0] < horizon:
            self._poses.popleft()
        while len(self._segs) > 1 and self._segs[1][0] < horizon:
            self._segs.popleft()

    def _observed(self) -> tuple[float, float, float, float] | None:
        """(t₀, t₁, v_obs, ω_obs) over the newest window, or None if the poses do not span it."""
        t1, x1, y1, th1 = self._poses[-1]
        first = None
        for s in self._poses:
            if s[0] <= t1 - self.p.window_s:
                first = s
            else:
                break
        if first is None:
            return None
        t0, x0, y0, th0 = first
        dt = t1 - t0
        if dt <= 0 or dt > 2.0 * self.p.window_s:  # a gap in the poses: nothing to judge
            return None
        dth = th1 - th0  # unwrapped
        mid = th0 + 0.5 * dth
        v = ((x1 - x0) * math.cos(mid) + (y1 - y0) * math.sin(mid)) / dt
        return t0, t1, v, dth / dt

    def _largest_gap(self, t0: float, t1: float) -> float:
        gap, prev = 0.0, None
        for s in self._poses:
            if t0 <= s[0] <= t1:
                if prev is not None:
                    gap = max(gap, s[0] - prev)
                prev = s[0]
        return gap

    def _fastest_turn(self, t0: float, t1: float) -> float:
        """Largest |ω| commanded in [t0, t1]."""
        segs = list(self._segs)
        fast = 0.0
        for i, seg in enumerate(segs):
            b = segs[i + 1][0] if i + 1 < len(segs) else math.inf
            if seg[0] < t1 and b > t0:
                fast = max(fast, abs(seg[2]))
        return fast

    def _expected_over(self, t0: float, t1: float) -> tuple[Axis, Axis]:
        """Mean expected (v, ω) over [t0, t1], exactly, for no lag and for the full lag."""
        tau = self.p.lag_s
        acc = [0.0, 0.0, 0.0, 0.0]
        segs = list(self._segs)
        for i, seg in enumerate(segs):
            a, v, w = seg[0], seg[1], seg[2]
            b = segs[i + 1][0] if i + 1 < len(segs) else math.inf
            lo, hi = max(a, t0), min(b, t1)
            if hi <= lo:
                continue
            span = hi - lo
            ev, ew = self._lagged(seg, lo)
            # ∫ u + (e(lo) − u)·exp(−(s − lo)/τ) ds over [lo, hi]
            decay = tau * (1.0 - math.exp(-span / tau)) if tau > 0 else 0.0
            acc[0] += v * span
            acc[1] += w * span
            acc[2] += v * span + (ev - v) * decay
            acc[3] += w * span + (ew - w) * decay
        n = t1 - t0
        return Axis(acc[0] / n, acc[2] / n), Axis(acc[1] / n, acc[3] / n)

    def _symptoms(self, v: float, w: float, ev: Axis, ew: Axis) -> dict[str, str]:
        p = self.p
        out: dict[str, str] = {}
        # an axis is judged only where every lag in [0, lag_s] agrees it should be moving that way
        judge_v, judge_w = ev.sure(p.v_min), ew.sure(p.omega_min)
        if judge_w and w * ew.big < 0 and abs(w) >= 0.3 * abs(ew.small):
            out["turn_reversed"] = (f"turning the wrong way (ω {w:+.2f} rad/s observed, {ew.big:+.2f} commanded): "
                                    "channels swapped (drive.channel_map)")
        if judge_v and v * ev.big < 0 and abs(v) >= 0.3 * abs(ev.small):
            out["drive_reversed"] = (f"driving the wrong way (v {v:+.3f} m/s observed, {ev.big:+.3f} commanded): "
                                     "check drive.channel_map, drive.sign_1 and drive.sign_2")
        quiet_w = abs(ew.big) < 0.5 * p.omega_min
        if judge_v and quiet_w and abs(w) >= p.omega_min and abs(v) < 0.5 * abs(ev.small):
            out["roles_exchanged"] = (f"turning at {w:+.2f} rad/s although commanded straight: one channel's "
                                      "sign is inverted (drive.sign_1 or drive.sign_2)")
        quiet_v = abs(ev.big) < 0.5 * p.v_min
        if judge_w and quiet_v and abs(v) >= p.v_min and abs(w) < 0.5 * abs(ew.small):
            out["roles_exchanged"] = (f"driving at {v:+.3f} m/s although commanded to turn on the spot: one "
                                      "channel's sign is inverted (drive.sign_1 or drive.sign_2)")
        if "turn_reversed" in out and "drive_reversed" in out:
            del out["turn_reversed"], out["drive_reversed"]
            out["both_reversed"] = (f"driving and turning the wrong way (v {v:+.3f} vs {ev.big:+.3f} m/s, ω "
                                    f"{w:+.2f} vs {ew.big:+.2f} rad/s): both channel signs inverted "
                                    "(drive.sign_1, drive.sign_2)")
        elif "drive_reversed" in out:
            out["drive_reversed"] += " — with ω right, that is channels swapped and both signs inverted"
        if judge_v and v * ev.big > 0 and abs(v) > p.ratio_max * abs(ev.big) + p.v_noise:
            if judge_w and abs(w) < 0.5 * abs(ew.small):
                # driving too fast while hardly turning: the wheels' roles look exchanged
                out["too_fast"] = (f"moving {abs(v) / abs(ev.big):.2f}× faster than commanded while turning at "
                                   f"{abs(w) / abs(ew.big):.2f}× the commanded rate: one channel's sign is "
                                   "inverted (drive.sign_1 or drive.sign_2), or the wheel kinematics are wrong")
            else:
                out["too_fast"] = (f"moving {abs(v) / abs(ev.big):.2f}× faster than commanded ({abs(v):.3f} vs "
                                   f"{abs(ev.big):.3f} m/s): check the wheel kinematics (drive.wheel_diameter, "
                                   "ticks_per_rev, pid_period_s)")
        if judge_w and w * ew.big > 0 and abs(w) > p.ratio_max * abs(ew.big) + p.omega_noise:
            out["turn_too_fast"] = (f"turning {abs(w) / abs(ew.big):.2f}× faster than commanded: check "
                                    "drive.track_width and track_multiplier")
        if (judge_v or judge_w) and abs(v) < max(0.2 * abs(ev.small), p.v_noise) \
                and abs(w) < max(0.2 * abs(ew.small), p.omega_noise):
            out["not_moving"] = (f"not moving although commanded (v {ev.big:+.3f} m/s, ω {ew.big:+.2f} rad/s): "
                                 "motors off, wheels blocked or the drive not following its commands")
        return out

    def check(self, tick: Tick) -> Verdict | None:
        if not self.p.enabled:
            return None
        self._update_expected(tick)
        pose = tick.pose
        if pose is None:
            return None
        if not self._poses:
            self._poses.append((pose.t, pose.x, pose.y, pose.theta))
        elif pose.t > self._poses[-1][0]:
            # heading unwrapped pose to pose, so a fast turn across ±π is not read as a reversal
            last = self._poses[-1]
            self._poses.append((pose.t, pose.x, pose.y, last[3] + wrap(pose.theta - last[3])))
        self._trim(tick.now)
        obs = self._observed()
        if obs is None or obs[1] == self._judged_up_to:
            return None  # nothing new to judge (no poses, a gap, or the same window as last tick)
        self._judged_up_to = obs[1]
        if self._fastest_turn(obs[0], obs[1]) * self._largest_gap(obs[0], obs[1]) > 2.0:
            return None  # turning so fast that the heading may have gone half a turn between two poses
        found = self._symptoms(obs[2], obs[3], *self._expected_over(obs[0], obs[1]))
        for name in list(self._since):
            if name not in found:  # a window that shows the symptom gone resets it
                del self._since[name]
        for name, detail in found.items():
            first, n = self._since.get(name, (tick.t, 0))
            self._since[name] = (first, n + 1)
            need = self.p.stuck_s if name == "not_moving" else self.p.persist_s
            if tick.t - first >= need and n + 1 >= MIN_WINDOWS:
                return end(State.FAULTED, "fault", f"motion monitor: {detail}")
        return None
