"""The motion monitor against a miswired robot.

The "hardware" here is a stand-in written from first principles in this file: the drive turns
(v, ω) into left/right wheel speeds with the *configured* track width, the wiring mistake acts on
those wheel speeds (channels swapped, a sign inverted, wheels 1.2× too fast, blocked), and the
robot moves with what the wheels really do, through the simulated robot (lag, skid slip). The
monitor never sees any of this; it must infer the mistake from the poses alone.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace

import pytest
from helpers import ROOT

from robotd import config
from robotd.daemon import assemble
from robotd.runtime.mission import State

TRACK = 0.3  # m: what the configuration believes


def wheels(v: float, w: float) -> tuple[float, float]:
    return v - w * TRACK / 2, v + w * TRACK / 2


def body(left: float, right: float) -> tuple[float, float]:
    return (left + right) / 2, (right - left) / TRACK


WIRING = {
    "correct": lambda lft, rgt: (lft, rgt),
    "swapped": lambda lft, rgt: (rgt, lft),
    "sign_1": lambda lft, rgt: (-lft, rgt),
    "both_signs": lambda lft, rgt: (-lft, -rgt),
    "fast_1.2": lambda lft, rgt: (1.2 * lft, 1.2 * rgt),
    "blocked": lambda lft, rgt: (0.0, 0.0),
}


class Miswired:
    """Wraps the mock drive: what it is told goes through the wiring before it reaches the robot."""

    def __init__(self, inner, wiring):
        self.inner, self.wiring = inner, wiring
        self.simulated = True
        self.first_send: float | None = None

    async def open(self):
        await self.inner.open()

    async def close(self):
        await self.inner.close()

    async def stop(self):
        await self.inner.stop()

    async def send(self, v, w):
        if self.first_send is None:
            self.first_send = self.inner.clock.now()
        await self.inner.send(*body(*self.wiring(*wheels(v, w))))

    def __getattr__(self, name):
        return getattr(self.inner, name)


def run(cfg_name: str, wiring: str, speed: float = 4.0, lag: float = 0.1, slip: float = 0.3,
        noise: tuple[float, float] = (0.001, 0.3), **start):
    cfg = config.load(ROOT / "configs" / cfg_name)
    data_start = cfg.start if not start else replace(cfg.start, **start)
    cfg = replace(cfg, start=data_start, telemetry=replace(cfg.telemetry, enabled=False),
                  pose_source={"type": "sim", "rate_hz": 100, "noise_m": noise[0], "noise_deg": noise[1]},
                  drive={"type": "mock", "lag_s": lag, "slip": slip})
    loop = assemble.build(cfg, speed=speed)
    loop.sink = Miswired(loop.sink, WIRING[wiring])
    asyncio.run(assemble.run_loop(loop))
    return loop


def moved(loop) -> float:
    calls = loop.sink.inner.calls
    x0, y0 = calls[0][4], calls[0][5]
    return max(math.hypot(c[4] - x0, c[5] - y0) for c in calls)


@pytest.mark.parametrize("cfg_name", ["paper-s1.yaml", "lab-s3.yaml", "paper-s2-hybrid.yaml"])
def test_correct_wiring_with_lag_slip_and_noise_never_trips(cfg_name):
    loop = run(cfg_name, "correct", lag=0.15)
    s = loop.summary()
    assert s["arrived"], s.get("detail")


def test_swapped_channels_are_named_within_half_a_second():
    # lab-s3's start must turn hard towards the goal: the reversed turn shows at once
    loop = run("lab-s3.yaml", "swapped")
    m = loop.mission
    assert m.state is State.FAULTED and "turning the wrong way" in m.detail, m.detail
    assert "drive.left_channel" in m.detail, m.detail
    assert loop.events == [] or all("stale" not in e for _, e in loop.events)
    t_end = loop.sink.inner.calls[-1][0]
    # speed is earned: the speed probe's two steps (0.35 s straight, 0.35 s turning) are fitted
    # before the fault, which then names the exact fields: 0.7 s, the judging tick and the stop on
    # a loaded machine (0.5 s before the cap)
    assert t_end - loop.sink.first_send <= 0.9, t_end - loop.sink.first_send
    assert moved(loop) < 0.05 and loop.min_clearance > 0
    assert loop.sink.inner.calls[-1][1] == "stop"


def test_one_inverted_sign_is_named():
    loop = run("lab-s3.yaml", "sign_1")
    m = loop.mission
    assert m.state is State.FAULTED and "sign is inverted" in m.detail, m.detail
    # the capped turn (speed is earned) comes out as a crawl forward at ~0.06 m/s: slower to be
    # sure of than the uncapped lunge (1 s before the cap), while the robot moves centimetres
    # at a crawl instead of decimetres at full speed
    assert loop.sink.inner.calls[-1][0] - loop.sink.first_send <= 5.0
    assert moved(loop) < 0.2 and loop.min_clearance > 0
    assert max(abs(c[2]) for c in loop.sink.inner.calls if c[1] != "stop") <= loop.limits.v_max


def test_both_signs_inverted_is_named():
    loop = run("lab-s3.yaml", "both_signs")
    m = loop.mission
    assert m.state is State.FAULTED and "both channel signs inverted" in m.detail, m.detail
    assert loop.sink.inner.calls[-1][0] - loop.sink.first_send <= 1.0
    assert moved(loop) < 0.05


def test_kinematics_twenty_percent_off_are_reported_after_the_ramp():
    # start facing along the field so the robot drives straight away. While the speed ramps up a
    # 1.2× robot with lag cannot be told from a 1.0× one without (physics, not a threshold), so the
    # report comes once the command is steady: ramp (0.5 s at 1 m/s²) + settling + persistence
    cfg = config.load(ROOT / "configs" / "paper-s1.yaml")
    f = cfg.reference_field()
    heading = f.sample(*f.to_goal(cfg.start.x, cfg.start.y)).theta_d + cfg.goal.theta
    loop = run("paper-s1.yaml", "fast_1.2", theta=heading)
    m = loop.mission
    assert m.state is State.FAULTED and "faster than commanded" in m.detail and "wheel" in m.detail, m.detail
    # + the time to earn the speed (both axes agreeing at the capped speed, where a 1.2× robot is
    # within the ratio and noise allowed: the cap lifts, and the ratio shows at the full speed)
    assert loop.sink.inner.calls[-1][0] - loop.sink.first_send <= 2.5
    assert loop.sink.inner.calls[-1][1] == "stop"


def test_blocked_wheels_are_not_moving():
    loop = run("paper-s1.yaml", "blocked")
    m = loop.mission
    assert m.state is State.FAULTED and "not moving although commanded" in m.detail, m.detail
    # stuck_s (1 s) after the commands are large enough to judge (S1 starts slowly, turning)
    assert loop.sink.inner.calls[-1][0] - loop.sink.first_send <= 1.0 + 0.6


def test_monitor_can_be_switched_off():
    cfg = config.load(ROOT / "configs" / "paper-s1.yaml")
    cfg = replace(cfg, motion=replace(cfg.motion, enabled=False), telemetry=replace(cfg.telemetry, enabled=False),
                  drive={"type": "mock"})
    loop = assemble.build(cfg, speed=8.0)
    loop.sink = Miswired(loop.sink, WIRING["fast_1.2"])
    asyncio.run(assemble.run_loop(loop))
    assert "motion monitor" not in loop.mission.detail


def test_expected_motion_integral_matches_a_fine_numerical_lag_simulation():
    """The monitor's exact window mean of the lagged command, against Euler integration of
    ė = (u − e)/τ at 10 µs steps over the same piecewise-constant command."""
    from robotd.runtime.monitors.base import Tick
    from robotd.runtime.monitors.motion import MotionMonitor, MotionParams

    mon = MotionMonitor(MotionParams(lag_s=0.15))
    steps = [(0.00, (0.2, 1.0)), (0.13, (0.5, -2.0)), (0.31, (0.0, 0.0)), (0.37, (0.4, 0.5))]
    for since, cmd in steps:
        mon.check(Tick(since + 0.001, since + 0.001, None, cmd, since))
    t0, t1 = 0.05, 0.45
    ev, ew = mon._expected_over(t0, t1)
    e = [0.0, 0.0]
    acc = [0.0, 0.0]
    dt = 1e-5
    t = 0.0
    while t < t1:
        u = [c for s, c in steps if s <= t][-1]
        for i in range(2):
            e[i] += dt * (u[i] - e[i]) / 0.15
            if t >= t0:
                acc[i] += e[i] * dt
        t += dt
    assert abs(ev.lagged - acc[0] / (t1 - t0)) < 1e-3 and abs(ew.lagged - acc[1] / (t1 - t0)) < 1e-3
    # and the no-lag end is the plain time-weighted mean of the commands
    plain_v = (0.2 * (0.13 - t0) + 0.5 * (0.31 - 0.13) + 0.0 * 0.06 + 0.4 * (t1 - 0.37)) / (t1 - t0)
    assert abs(ev.now - plain_v) < 1e-9


def test_a_drive_fault_suspends_judgement_until_delivered_commands_have_shown():
    """A frozen board kept its last command while the loop sent others: that disagreement is the
    link's, not the wiring's. The monitor stays quiet for a window plus the lag after the fault."""
    from robotd.runtime.adapters import PoseSample
    from robotd.runtime.monitors.base import Tick
    from robotd.runtime.monitors.motion import MotionMonitor, MotionParams

    def run(fault_at):
        mon = MotionMonitor(MotionParams())
        for k in range(300):  # 3 s at 100 Hz: the robot keeps 0.5 m/s while told 0.2 m/s from 1 s on
            t = k * 0.01
            cmd = (0.5, 0.0) if t < 1.0 else (0.2, 0.0)
            ok = fault_at is None or not fault_at <= t < fault_at + 0.05
            obey = 1.55  # the board obeys again (0.55 s after the command changed)
            x = 0.5 * t if t < obey else 0.5 * obey + 0.2 * (t - obey)
            v = mon.check(Tick(t, t, PoseSample(t, x, 0.0, 0.0), cmd, 0.0 if t < 1.0 else 1.0, drive_ok=ok))
            if v is not None:
                return t, v.detail
        return None

    assert run(None) is not None and "faster than commanded" in run(None)[1]  # no fault: a real disagreement
    assert run(0.95) is None  # the link failed as the speeds parted: suspended, then the robot obeys
