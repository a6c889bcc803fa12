"""`robotd calibrate`: drive a short, bounded test pattern and fit the drive from the mocap poses.

The pattern (straight both ways, turns on the spot both ways) is commanded in (v, ω) through the
configured drive, so what is measured is the 2×2 map M from commanded to observed body velocities,
[v_obs, ω_obs]ᵀ = M [v, ω]ᵀ. On a differential drive every wiring of the two channels is a signed
permutation A of the wheel speeds, and with the true ticks-per-metre t and half-track h

    M = T(u, g) · A · W,   W = t_c [[1, −h_c], [1, h_c]],   T = [[u/2, u/2], [−g/2, g/2]],

u = 1/t, g = 1/(h t): row 0 of M depends on u only, row 1 on g only, so for each of the 8
wirings the fit is two one-dimensional least squares. The wiring that explains M best, the true
t and h, and the lag (time lost against a step, from each segment's distance) are the result,
expressed as corrections of the configured `coroware_serial` section.
"""

from __future__ import annotations

import asyncio
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from robotd.config.loader import Config
from robotd.config.schema import ConfigError
from robotd.control.angles import wrap
from robotd.runtime import adapters
from robotd.runtime.adapters import AdapterContext, DeviceError, PoseSample
from robotd.runtime.clock import ScaledClock
from robotd.runtime.outliers import OutlierGate
from robotd.runtime.wiring import WIRINGS, Fit, corrected_channels, fit_drive, fitted_drive  # noqa: F401 — calibrate's API


@dataclass(frozen=True)
class Pattern:
    v: float = 0.15  # m/s of the straight segments
    omega: float = 1.0  # rad/s of the turns
    segment_s: float = 1.5  # each motion segment
    rest_s: float = 0.6  # standing still between segments
    settle_s: float = 0.5  # the start of a segment not used for the steady-state fit

    def segments(self) -> list[tuple[float, float]]:
        return [(self.v, 0.0), (-self.v, 0.0), (0.0, self.omega), (0.0, -self.omega)]

    @property
    def reach_m(self) -> float:
        """How far the pattern takes a robot whose drive does what it is told."""
        return self.v * self.segment_s


@dataclass
class Segment:
    cmd: tuple[float, float]
    t0: float
    t1: float
    poses: list[PoseSample] = field(default_factory=list)

    def observed(self, settle: float) -> tuple[float, float] | None:
        """Steady (v, ω) after ``settle`` s: heading change and the displacement along the heading."""
        ps = [p for p in self.poses if p.t >= self.t0 + settle]
        if len(ps) < 5:
            return None
        a, b = ps[0], ps[-1]
        dt = b.t - a.t
        dth = sum(wrap(q.theta - p.theta) for p, q in itertools.pairwise(ps))
        mid = a.theta + 0.5 * dth
        v = ((b.x - a.x) * math.cos(mid) + (b.y - a.y) * math.sin(mid)) / dt
        return v, dth / dt

    def lag(self, steady: tuple[float, float], half_track_m: float = 0.15) -> float | None:
        """Time lost against an instant step: segment time − distance / steady speed, on the axis
        the robot actually moved (a mis-wired drive turns on the spot when told to drive: the
        distance along the commanded axis is then noise, and the lag comes out negative). The
        axes are compared as wheel speeds: v against ω × the half-track. None when neither moved."""
        ps = [p for p in self.poses if p.t >= self.t0]
        if len(ps) < 5:
            return None
        a, b = ps[0], ps[-1]
        if abs(steady[0]) >= abs(steady[1]) * half_track_m:
            dist = math.hypot(b.x - a.x, b.y - a.y)
            speed = abs(steady[0])
        else:
            dist = abs(sum(wrap(q.theta - p.theta) for p, q in itertools.pairwise(ps)))
            speed = abs(steady[1])
        if speed < 1e-6:
            return None
        return (self.t1 - self.t0) - dist / speed


class CalibrationError(Exception):
    """The run was stopped or the fit is too poor to suggest values; the message says why."""


async def drive_pattern(cfg: Config, pattern: Pattern, on_step=None) -> list[Segment]:  # noqa: ANN001
    """Open the configured adapters, drive the pattern, return the poses per segment. The wheels
    are stopped on a stale pose, on leaving the calibration area or free space, on any fault."""
    clock = ScaledClock()
    ctx = AdapterContext(clock=clock, start=cfg.start, seed=cfg.sim.seed, loop_rate_hz=cfg.loop.rate_hz,
                         shared={})
    source = adapters.create(adapters.POSE_SOURCES, cfg.adapter_node("pose_source"), ctx)
    sink = adapters.create(adapters.DRIVE_SINKS, cfg.adapter_node("drive"), ctx)
    gate = OutlierGate(cfg.outliers) if cfg.outliers is not None else None
    if gate is not None:  # a source may keep its frame state in step with the gate (as in the loop)
        gate.on_verdict = getattr(source, "gate_verdict", None)
    latest: list[PoseSample] = []
    segments: list[Segment] = []
    failure: list[str] = []

    async def consume() -> None:
        async for p in source.poses():
            q = gate.update(p) if gate is not None else p
            if q is not None:
                latest.append(q)
                if segments and segments[-1].t0 <= q.t <= segments[-1].t1:
                    segments[-1].poses.append(q)

    await source.open()
    try:
        await sink.open()
    except DeviceError:
        await source.close()
        raise
    task = asyncio.ensure_future(consume())
    period = 1.0 / 50.0
    try:
        t_wait = clock.now()
        while not latest:
            if clock.now() - t_wait > cfg.loop.startup_timeout_s:
                raise CalibrationError(f"no pose within {cfg.loop.startup_timeout_s:g} s: is the robot in the "
                                       "mocap volume and pose_source right? (`robotd run` says more)")
            await asyncio.sleep(period)
        home = latest[-1]
        need = 2.5 * pattern.reach_m
        clear = cfg.world.clearance(home.x, home.y)
        if clear < need:
            raise CalibrationError(f"the robot at ({home.x:.2f}, {home.y:.2f}) has {clear:.2f} m of free space "
                                   f"around it; the pattern needs {need:.2f} m: move it to open floor")
        for cmd in pattern.segments():
            for v, w, dur in ((*cmd, pattern.segment_s), (0.0, 0.0, pattern.rest_s)):
                t0 = clock.now()
                if (v, w) != (0.0, 0.0):
                    segments.append(Segment((v, w), t0, t0 + dur))
                while clock.now() - t0 < dur:
                    p = latest[-1]
                    if clock.now() - p.t > cfg.loop.pose_timeout_s:
                        raise CalibrationError(f"stale pose ({1000 * (clock.now() - p.t):.0f} ms old): stopped")
                    if math.hypot(p.x - home.x, p.y - home.y) > need or cfg.world.clearance(p.x, p.y) <= 0:
                        raise CalibrationError(f"left the calibration area at ({p.x:.2f}, {p.y:.2f}): stopped — the "
                                               "drive moves far more than commanded; check wheel_diameter_m first")
                    if (v, w) == (0.0, 0.0):
                        await sink.stop()
                    else:
                        await sink.send(v, w)
                    if on_step is not None:
                        on_step(clock.now())
                    await asyncio.sleep(period)
                if segments and segments[-1].cmd == (v, w):
                    segments[-1].t1 = clock.now()
    except (CalibrationError, DeviceError):
        raise
    except Exception as e:  # noqa: BLE001 — any drive or source fault stops the pattern, reported
        failure.append(f"{type(e).__name__}: {e}")
    finally:
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, Exception):  # noqa: BLE001
            pass
        try:
            await asyncio.wait_for(sink.stop(), cfg.loop.stop_timeout_s)
        finally:
            await sink.close()
            await source.close()
    if failure:
        raise CalibrationError(f"stopped: {failure[0]}")
    return segments


def analyse(segments: list[Segment], pattern: Pattern, kin=None) -> dict:  # noqa: ANN001
    """Fit M, the wiring and the kinematics; refuse a poor fit. ``kin`` is the configured drive's
    kinematics (wheel_diameter_m, ticks_per_rev, pid_period_s, track_width_m, track_multiplier,
    left_channel, sign_1, sign_2, ticks_per_m — the coroware_serial ones), or None for a drive
    whose geometry robotd does not know: then only M is reported."""
    rows_cmd, rows_obs, lags = [], [], []
    for s in segments:
        obs = s.observed(pattern.settle_s)
        if obs is None:
            raise CalibrationError(f"too few poses during the segment commanding {s.cmd}: mocap rate too low?")
        rows_cmd.append(s.cmd)
        rows_obs.append(obs)
    C, O = np.array(rows_cmd), np.array(rows_obs)
    M = np.linalg.lstsq(C, O, rcond=None)[0].T
    if np.abs(O).max(axis=0)[0] < 0.2 * pattern.v and np.abs(O).max(axis=0)[1] < 0.2 * pattern.omega:
        raise CalibrationError("the robot hardly moved: motors off, wheels blocked, or the drive ignores mogo")
    if kin is None:
        return {"M": M.tolist(), "note": "a drive without known kinematics: only the (v, ω) map is measured"}
    half_c = 0.5 * kin.track_width_m * kin.track_multiplier
    fit = fit_drive(M, kin.ticks_per_m, half_c)
    pred = C @ M.T
    rel = float(np.sqrt(np.mean((O - pred) ** 2)) / (np.sqrt(np.mean(O ** 2)) or 1.0))
    for s, obs in zip(segments, rows_obs):
        lag = s.lag(obs, half_c)
        if lag is not None:
            lags.append(lag)
    lag_note = None
    if not lags:
        lag_note = "no segment moved enough to time"
    elif float(np.median(lags)) < -0.02:  # time cannot be gained against a step: the poses disagree
        lag_note = f"the segments' timing is inconsistent (median {float(np.median(lags)):+.3f} s): not reported"
        lags = []
    got = fitted_drive(fit, kin)  # the fields the fit says the board has (the motion monitor's too)
    left, s1, s2, wheel, mult = (got[k] for k in ("left_channel", "sign_1", "sign_2", "wheel_diameter_m",
                                                  "track_multiplier"))
    confident = fit.residual < 0.08 and fit.runner_up > 3 * max(fit.residual, 1e-3) and rel < 0.08
    out = {
        "M": M.tolist(), "residual": fit.residual, "runner_up_residual": fit.runner_up, "segment_residual": rel,
        "lag_s": max(0.0, float(np.median(lags))) if lags else None,
        **({"lag_note": lag_note} if lag_note else {}),
        "drive": {"wheel_diameter_m": round(wheel, 5), "track_multiplier": round(mult, 4), "left_channel": left,
                  "sign_1": s1, "sign_2": s2},
        "configured": {"wheel_diameter_m": kin.wheel_diameter_m, "track_multiplier": kin.track_multiplier,
                       "left_channel": kin.left_channel, "sign_1": kin.sign_1, "sign_2": kin.sign_2},
        "metres_per_tick_ratio": kin.ticks_per_m / fit.ticks_per_m,
        "confident": confident,
    }
    if not confident:
        raise CalibrationError(f"poor fit (wiring residual {fit.residual:.3f}, next wiring {fit.runner_up:.3f}, "
                               f"segments {rel:.3f}): nothing suggested; check for slip on the floor, a "
                               "stalled wheel, or mocap noise, and run again")
    return out


def validate_pattern(p: Pattern, cfg: Config) -> None:
    lim = cfg.limits
    if not 0 < p.v <= lim.v_max:
        raise ConfigError("--speed", f"expected 0 < v ≤ limits.v_max = {lim.v_max:g} m/s, got {p.v:g}")
    if not 0 < p.omega <= lim.omega_max:
        raise ConfigError("--turn-rate", f"expected 0 < ω ≤ limits.omega_max = {lim.omega_max:g} rad/s, got "
                                         f"{p.omega:g}")
    if not 2 * p.settle_s < p.segment_s <= 10:
        raise ConfigError("--segment", f"expected {2 * p.settle_s:g} < s ≤ 10, got {p.segment_s:g}")


# --- the mocap-to-world transform from two marked poses -------------------------------------

async def measure_marks(cfg: Config, marks: list[tuple[float, float]], ask, seconds: float = 1.0
                        ) -> list[tuple[float, float]]:  # noqa: ANN001 — ask(prompt) blocks until the user is ready
    """For each mark: ask the user to put the robot there, then take the median of ``seconds`` of
    raw poses (as the configured transform gives them) that arrived after the answer. No drive is
    opened: nothing moves."""
    clock = ScaledClock()
    ctx = AdapterContext(clock=clock, start=cfg.start, seed=cfg.sim.seed, loop_rate_hz=cfg.loop.rate_hz, shared={})
    source = adapters.create(adapters.POSE_SOURCES, cfg.adapter_node("pose_source"), ctx)
    poses: list[PoseSample] = []

    async def consume() -> None:
        async for p in source.poses():
            poses.append(p)
            del poses[:-2000]

    await source.open()
    task = asyncio.ensure_future(consume())
    out = []
    try:
        for mx, my in marks:
            await asyncio.to_thread(ask, f"put the robot's centre on the mark at ({mx:g}, {my:g}) m and press Enter")
            t0 = clock.now()
            while clock.now() - t0 < seconds + cfg.loop.startup_timeout_s:
                await asyncio.sleep(0.05)
                got = [p for p in poses if p.t >= t0]
                if got and got[-1].t - got[0].t >= seconds:
                    break
            got = [p for p in poses if p.t >= t0]
            if len(got) < 5:
                raise CalibrationError(f"no poses while the robot stood on ({mx:g}, {my:g}): is it in the mocap "
                                       "volume and pose_source right?")
            out.append((float(np.median([p.x for p in got])), float(np.median([p.y for p in got]))))
    finally:
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, Exception):  # noqa: BLE001
            pass
        await source.close()
    return out


def fit_mocap(marks: list[tuple[float, float]], seen: list[tuple[float, float]], current: dict) -> dict:
    """The mocap_to_world {x, y, yaw_deg, scale} that puts the poses ``seen`` (through the current
    transform ``current``) on the world ``marks``: p_W = R(yaw)·(scale·p_mocap) + (x, y)."""
    yaw_c = math.radians(current.get("yaw_deg", 0.0))
    tx, ty = current.get("x", 0.0), current.get("y", 0.0)
    c, s = math.cos(yaw_c), math.sin(yaw_c)
    # undo the current transform: scale·p_mocap
    m = [(c * (x - tx) + s * (y - ty), -s * (x - tx) + c * (y - ty)) for x, y in seen]
    (p1, p2), (m1, m2) = marks, m
    dp = (p2[0] - p1[0], p2[1] - p1[1])
    dm = (m2[0] - m1[0], m2[1] - m1[1])
    lp, lm = math.hypot(*dp), math.hypot(*dm)
    if lp < 0.5:
        raise CalibrationError(f"the marks are {lp:.2f} m apart; put them at least 0.5 m apart (a metre or more is "
                               "better: the yaw error is the position noise over that distance)")
    if lm < 0.2 * lp:
        raise CalibrationError("the robot did not move between the marks (the two poses seen are "
                               f"{lm:.3f} m apart): was it moved before pressing Enter?")
    yaw = math.atan2(dp[1], dp[0]) - math.atan2(dm[1], dm[0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    mx, my = (m1[0] + m2[0]) / 2, (m1[1] + m2[1]) / 2
    px, py = (p1[0] + p2[0]) / 2, (p1[1] + p2[1]) / 2
    x, y = px - (cy * mx - sy * my), py - (sy * mx + cy * my)
    ratio = lp / lm
    return {"mocap_to_world": {"x": round(x, 4), "y": round(y, 4),
                               "yaw_deg": round(math.degrees(math.atan2(sy, cy)), 3),
                               "scale": current.get("scale", 0.001)},
            "length_ratio": ratio, "scale_suspect": abs(ratio - 1.0) > 0.02}
