"""Closed-loop behaviour on the paper's scenarios S1 and S2."""

import math
from dataclasses import replace
from pathlib import Path

import pytest

from robotd import config
from robotd.control.controller import ReverseGuard
from robotd.control.world import Pose
from robotd.offline.sim import simulate

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def run(cfg, start=None, **ctl):
    if ctl:
        cfg = replace(cfg, controller=replace(cfg.controller, **ctl))
    c = cfg.make_controller()
    return simulate(cfg.world, cfg.goal, start or cfg.start, c, cfg.sim.dt, cfg.sim.duration_s), c


def test_s1_arrives_within_5s_accurately_without_collision():
    res, _ = run(config.load(CONFIGS / "paper-s1.yaml"))
    assert res.arrived and res.reason == "arrived"
    assert res.duration_s <= 5.0
    assert res.position_error_m <= 0.02
    assert res.heading_error_deg <= 3.0
    assert res.min_clearance_m > 0
    # it goes round the obstacle: first left (x decreasing) while above it
    assert min(res.trajectory.x) < 0


def test_s1_with_wrong_sign_field_is_what_the_spec_warns_about():
    """Guard the sign: F = +Γ∇φ (the paper's typo) must not be what we run."""
    cfg = config.load(CONFIGS / "paper-s1.yaml")
    f = cfg.reference_field()
    s = f.sample(*f.to_goal(0.5, 0.7))
    gx, gy = s.grad
    # at a point with s_d ≈ 0 (near the obstacle) F ≈ −∇φ: downhill
    assert s.s_d < 1e-3 and s.F[0] * gx + s.F[1] * gy < 0


def test_s2_start_in_reverse_region_backs_in():
    cfg = config.load(CONFIGS / "paper-s2-hybrid.yaml")
    res, c = run(cfg)
    assert c.in_reverse_region(*c.field.to_goal(cfg.start.x, cfg.start.y))
    assert res.arrived and res.min_clearance_m > 0
    assert all(s == -1 for s in res.trajectory.sigma)
    assert all(v <= 0 for v in res.trajectory.v)
    # backing in: heading stays near the goal heading, no turn-around
    assert max(abs(math.degrees(t)) for t in res.trajectory.theta) < 90


def test_s2_same_start_without_hybrid_turns_round():
    cfg = config.load(CONFIGS / "paper-s2-hybrid.yaml")
    res, _ = run(cfg, hybrid=False)
    assert res.arrived
    assert max(abs(math.degrees(t)) for t in res.trajectory.theta) > 90


BRIEF = Pose.from_deg(0.2, -0.3, 60.0)  # passes through R for ~0.16 s with forward speed


def dwell(res, c):
    best = cur = 0
    for x, y in zip(res.trajectory.x, res.trajectory.y):
        cur = cur + 1 if c.in_reverse_region(*c.field.to_goal(x, y)) else 0
        best = max(best, cur)
    return best


def test_s2_brief_pass_through_region_does_not_flip_sigma():
    cfg = config.load(CONFIGS / "paper-s2-hybrid.yaml")
    res, c = run(cfg, start=BRIEF)
    assert 0 < dwell(res, c) * cfg.sim.dt < cfg.controller.delta_s
    assert res.arrived and all(s == 1 for s in res.trajectory.sigma)
    assert c.guard is not None and c.guard.flipped_at is None


def test_s2_staying_longer_than_delta_flips_sigma_and_still_arrives():
    cfg = config.load(CONFIGS / "paper-s2-hybrid.yaml")
    res, c = run(cfg, start=BRIEF, delta_s=0.05)
    assert c.guard.flipped_at is not None
    assert res.trajectory.sigma[0] == 1 and res.trajectory.sigma[-1] == -1
    assert res.arrived and res.min_clearance_m > 0


def test_reverse_guard_state_machine_on_a_simulated_clock():
    g = ReverseGuard(0.5, start_in_region=False)
    seq = [(0.0, False), (0.1, True), (0.5, True), (0.59, True), (0.6, False), (0.7, True), (1.1, True)]
    assert [g.update(t, inside) for t, inside in seq] == [1] * 7
    assert g.update(1.2, True) == -1 and g.flipped_at == pytest.approx(1.2)
    assert g.update(1.3, False) == -1  # never returns to +1
    assert ReverseGuard(0.5, start_in_region=True).sigma == -1
