"""Speed is earned (robotd/runtime/monitors/earned.py): the speed probe on the hardware-like plant
of `robotd sim` (the board's channel ticks computed with the configured kinematics, turned into
motion by the true ones — plant/wheels.py and plant/drive.py, the same code as `robotd
mock-firmware`), and the cap's bound under every wiring against those kinematics."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import replace

import pytest
from helpers import ROOT

from robotd import config
from robotd.config.plant import HARDWARE
from robotd.control.world import Pose
from robotd.offline.sim import simulate
from robotd.plant.wheels import Kinematics
from robotd.runtime.monitors.earned import SCALE_MAX, worst_true_speed

LAB = Pose.from_deg(-1.0018, -1.0158, 11.0)
FIELDS = ("drive.left_channel", "drive.sign_1", "drive.sign_2", "drive.wheel_diameter_m", "drive.track_multiplier")


def run(true: Kinematics, start: Pose = LAB, seed: int = 1, **plant):
    cfg = config.load(ROOT / "configs" / "lab-s3.yaml")
    res = simulate(cfg.world, cfg.goal, start, cfg.make_controller(), cfg.sim.dt, 30.0, limits=cfg.limits,
                   plant=replace(HARDWARE, seed=seed, **plant), kinematics=true, configured=Kinematics(),
                   gate=cfg.outliers, loop=cfg.loop, motion=cfg.motion)
    tr = res.trajectory
    peak = max(math.hypot(tr.x[i + 1] - tr.x[i], tr.y[i + 1] - tr.y[i]) / (tr.t[i + 1] - tr.t[i])
               for i in range(len(tr.t) - 1) if tr.t[i + 1] > tr.t[i])  # the true robot's speed
    moved = math.hypot(res.final.x - start.x, res.final.y - start.y)  # at rest
    return res, peak, moved, cfg.limits.v_max


def test_a_wheel_half_again_too_large_is_named_before_it_gets_fast():
    """The 0.66 m/s case of bench_wiring (lab start, correct wiring, wheels 1.5× the configured):
    the old cap judged agreement at crawl speeds, where the absolute noise allowance (0.02 m/s)
    hid a 1.5× scale, so the cap lifted and the robot ran at 1.5 × 0.44 m/s. The probe's fit
    measures the scale relative to the command."""
    res, peak, moved, v_max = run(replace(Kinematics(), wheel_diameter_m=0.15))
    assert res.reason == "fault" and "speed probe" in res.detail, res.detail
    assert {f for f in FIELDS if f in res.detail} == {"drive.wheel_diameter_m"}, res.detail
    assert "→ ~0.1" in res.detail  # the value to set (0.15 m, within the tolerance)
    assert peak <= 0.2 * v_max and moved < 0.05, (peak, moved)


def test_a_slightly_fast_drive_earns_its_speed_and_stays_under_v_max():
    """Within the wheel tolerance (1.07×) the probe trusts the drive, and clips |v| to v_max / gain:
    the true robot never exceeds limits.v_max (without the clip it would run at 1.07 × v_max)."""
    res, peak, _, v_max = run(replace(Kinematics(), wheel_diameter_m=0.107))
    assert "motion monitor" not in res.detail, res.detail
    assert 0.8 * v_max < peak <= v_max * 1.01, peak


def test_the_correct_drive_arrives_after_the_probe():
    res, peak, _, v_max = run(Kinematics())
    assert res.arrived, res.detail
    assert peak <= v_max * 1.01


def test_the_probe_reads_a_drive_without_lag_or_slip():
    """The mock firmware's defaults (no lag, no slip) against a config lag of 0.15 s: the probe's
    fit takes the lag that explains the poses, so a right drive is not read as a wrong one."""
    res, _, _, _ = run(Kinematics(), lag_s=0.0, slip=0.0)
    assert res.arrived, res.detail


def test_the_cap_bounds_the_true_speed_under_every_wiring_and_scale():
    """worst_true_speed against the wheel kinematics themselves: (v, ω) → channel ticks with the
    configured geometry, → body motion with any signed wiring and wheel/track scale up to 2×."""
    conf = Kinematics()
    rng = random.Random(24)
    for (left, s1, s2), _ in itertools.product(itertools.product((1, 2), (1, -1), (1, -1)), range(60)):
        true = replace(conf, left_channel=left, sign_1=s1, sign_2=s2,
                       wheel_diameter_m=conf.wheel_diameter_m * rng.uniform(0.5, SCALE_MAX),
                       track_multiplier=conf.track_multiplier * rng.uniform(0.5, SCALE_MAX))
        v, w = rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)
        left_t, right_t, _ = conf.wheel_ticks(v, w)
        c1, c2 = (left_t, right_t) if conf.left_channel == 1 else (right_t, left_t)
        vt, _ = true.from_channels(conf.sign_1 * c1, conf.sign_2 * c2)
        assert abs(vt) <= worst_true_speed(v, w, conf.half_track_m) * (1 + 1e-9), (left, s1, s2, v, w)


@pytest.mark.parametrize("wheel", [0.05, 0.2])
def test_the_probe_moves_the_robot_less_than_five_centimetres(wheel):
    """The probe's distance bound (k·v_p·T, k ≤ 2) on the fastest and slowest wheels, both
    signs inverted (the probe's forward step goes the wrong way at full scale)."""
    res, _, moved, _ = run(replace(Kinematics(), sign_1=-1, sign_2=1, wheel_diameter_m=wheel))
    assert res.reason == "fault" and moved < 0.05, (moved, res.detail)


def test_the_probe_backs_away_from_a_boundary_it_faces():
    """Put down 1 cm from the table, facing it: the probe's straight step goes backward (more
    room behind), the drive is trusted, and the robot never leaves free space."""
    start = Pose.from_deg(0.61, -0.1, 180.0)
    res, _, _, _ = run(Kinematics(), start=start)
    assert res.min_clearance_m >= 0 and "collision" not in res.detail and "outside free space" not in res.detail
    assert "motion monitor" not in res.detail, res.detail
    v = [c for c in res.trajectory.v if c != 0.0]
    assert v and v[0] < 0, v[:5]  # the probe's first command: backward
