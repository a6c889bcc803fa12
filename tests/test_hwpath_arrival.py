"""The arrival rule and the final approach: a mission ends inside its tolerance with margin, not on
the first (noisy) sample that touches its edge, and the last centimetres do not chase the field's
singular heading reference."""

import math
import random
from dataclasses import replace
from pathlib import Path

from robotd import config
from robotd.control.controller import ArrivalRule, ControllerParams, final_approach
from robotd.control.world import Pose
from robotd.offline.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
P = ControllerParams(arrive_position_m=0.01, arrive_heading_rad=math.radians(1.0), arrive_margin=0.5,
                     arrive_window_s=0.1, arrive_settle_s=2.0)


def feed(rule, samples, dt=0.01):
    """Index of the first sample that ends the mission, or None."""
    for i, (r, th) in enumerate(samples):
        if rule.update(i * dt, r, th, 0.0):
            return i
    return None


def test_one_noisy_sample_inside_the_target_does_not_end_the_mission():
    rng = random.Random(1)
    # the robot stands 0.8 cm away (outside the 0.5 cm target); one frame in ten reads 0.2 cm
    samples = [(0.002, 0.0)] + [(0.002 if rng.random() < 0.1 else 0.008, 0.0) for _ in range(150)]
    assert feed(ArrivalRule(P), samples) is None
    edge = ArrivalRule(replace(P, arrive_window_s=0.0))  # judged on single samples, one of them ends it
    assert feed(edge, samples) is not None


def test_a_steady_approach_ends_at_the_target_not_at_the_tolerance():
    samples = [(0.02 - 0.0001 * i, 0.0) for i in range(200)]  # 1 cm/s straight in
    i = feed(ArrivalRule(P), samples)
    window = [r for r, _ in samples[max(0, i - 10): i + 1]]  # the 0.1 s the rule averaged
    assert sum(window) / len(window) <= 0.005 < samples[i][0] + 0.0006
    assert samples[i][0] <= 0.005  # at the target (half the tolerance), with margin


def test_creeping_inside_the_tolerance_ends_after_the_settle_time():
    samples = [(0.008, math.radians(0.8))] * 400  # inside 1 cm / 1°, never at 0.5 cm / 0.5°
    # the first full window (0.1 s), then exactly settle_s = 2 s inside, of 10 ms samples
    assert feed(ArrivalRule(P), samples) == 210


def test_the_heading_judged_is_the_one_at_rest():
    coasting = replace(P, arrive_coast_s=0.5)
    rule = ArrivalRule(coasting)
    # inside the target, but turning at 0.05 rad/s: it will come to rest 1.4° further on
    assert not any(rule.update(i * 0.01, 0.001, 0.0, 0.05) for i in range(50))
    assert any(rule.update(1 + i * 0.01, 0.001, 0.0, 0.0) for i in range(50))


def test_final_approach_drives_along_the_goal_axis_with_the_heading_held():
    p = replace(P, final_radius_m=0.03, final_gain=2.0, k1=0.5)
    v, w, ref = final_approach(-0.02, 0.0, 0.0, p)
    assert v > 0 and w == 0.0 and ref == 0.0  # behind the goal, on the axis: straight on
    v, w, _ = final_approach(0.01, 0.0, 0.0, p)
    assert v < 0  # overshot: back up, still facing the goal heading
    v, w, ref = final_approach(-0.02, 0.0, math.radians(5.0), p)
    assert w < 0  # turned left of the goal heading: turn right
    _, _, ref = final_approach(-0.02, 0.01, 0.0, p)  # 1 cm left of the axis, driving forward
    assert ref < 0  # steer back to the axis (beyond the dead zone)
    _, _, ref = final_approach(-0.02, 0.001, 0.0, p)
    assert ref == 0.0  # 1 mm: inside the dead zone (a quarter of the 0.5 cm target), the heading wins
    _, _, ref = final_approach(0.0, 0.01, 0.0, p)
    assert ref == 0.0  # no way left to correct it in: the heading wins
    assert abs(final_approach(-0.5, 0.0, 0.0, p)[0]) <= p.k1 * math.tanh(0.5)


def test_lab_mission_ends_with_margin_on_the_ideal_unicycle_and_the_heading_within_the_target():
    cfg = config.load(ROOT / "configs" / "lab-s3.yaml")
    res = simulate(cfg.world, cfg.goal, cfg.start, cfg.make_controller(), cfg.sim.dt, 40.0, limits=cfg.limits)
    c = cfg.controller
    assert res.arrived
    assert res.position_error_m <= c.arrive_margin * c.arrive_position_m + 1e-4
    assert res.heading_error_deg <= math.degrees(c.arrive_margin * c.arrive_heading_rad)
    # the paper's law without the final approach ends with the heading off by more (paper §6)
    plain = cfg.make_controller()
    plain.p = replace(c, final_radius_m=0.0)
    plain.arrival.p = plain.p
    res0 = simulate(cfg.world, cfg.goal, cfg.start, plain, cfg.sim.dt, 40.0, limits=cfg.limits)
    assert (not res0.arrived) or res0.heading_error_deg > res.heading_error_deg


def test_near_goal_starts_converge_from_either_side_of_the_axis():
    cfg = config.load(ROOT / "configs" / "lab-s3.yaml")
    g = cfg.goal
    c, s = math.cos(g.theta), math.sin(g.theta)
    for qx, qy, dth in ((-0.05, 0.004, 5.0), (-0.05, -0.004, -5.0), (-0.025, 0.002, 20.0), (0.01, 0.0, 0.0)):
        start = Pose(g.x + c * qx - s * qy, g.y + s * qx + c * qy, g.theta + math.radians(dth))
        res = simulate(cfg.world, g, start, cfg.make_controller(), cfg.sim.dt, 30.0, limits=cfg.limits)
        assert res.arrived, (qx, qy, dth, res.reason)
        assert res.position_error_m <= 0.01 and res.heading_error_deg <= 0.5, (qx, qy, dth, res.summary())
