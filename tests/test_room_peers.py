"""The peers as moving disc obstacles (robotd/control/peers.py, docs/math.md §9): exact derivatives
against central differences, the clearance, the pass rule's discs and the stale margin."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.config import loader
from robotd.control.navigation import SphereWorldPotential
from robotd.control.peers import (
    PassRule,
    PeerDisc,
    PeerState,
    StaleGrowth,
    clearance_with_peers,
    discs_from_states,
    field_discs,
    has_priority,
    pass_disc,
    with_peers,
)
from robotd.control.world import Circle, World

LAB = loader.load("configs/lab-s3.yaml")
DISCS = [PeerDisc(-1.0, 0.8, 0.35, "r2"), PeerDisc(1.2, -0.5, 0.35, "r3")]


def central(P, x: float, y: float, e: float = 1e-5) -> tuple[float, ...]:
    """(φx, φy, φxx, φxy, φyy) by central differences of φ (values) and of φx, φy."""
    v = P.value
    gx = (v(x + e, y) - v(x - e, y)) / (2 * e)
    gy = (v(x, y + e) - v(x, y - e)) / (2 * e)
    dx = [(a - b) / (2 * e) for a, b in zip(P.derivs(x + e, y), P.derivs(x - e, y))]
    dy = [(a - b) / (2 * e) for a, b in zip(P.derivs(x, y + e), P.derivs(x, y - e))]
    return gx, gy, dx[1], dx[2], dy[2]


@pytest.mark.parametrize("pt", [(-1.3, 0.2), (0.9, 0.3), (-0.5, -0.9), (1.5, -0.2)])
def test_star_world_with_peers_derivatives_match_finite_differences(pt):
    P = with_peers(LAB.world.potential(LAB.goal, LAB.kappa, LAB.lam, LAB.rho0), DISCS)
    d = P.derivs(*pt)
    fd = central(P, *pt)
    assert d[0] == pytest.approx(P.value(*pt), rel=1e-12)
    for exact, approx in zip(d[1:], fd):
        assert exact == pytest.approx(approx, rel=1e-5, abs=1e-6)


def test_sphere_world_peers_are_obstacles_and_phi_is_one_on_their_circle():
    w = World(Circle(0, 0, 2.0), (Circle(0.5, 0.5, 0.2),), 0.1)
    from robotd.control.world import Pose

    P0 = w.potential(Pose(1.0, 0.0, 0.0), 3.0)
    P = with_peers(P0, [PeerDisc(-0.8, -0.3, 0.4, "r2")])
    assert isinstance(P, SphereWorldPotential) and len(P.obstacles) == 2
    # an independent formula: φ = γ/(γ^κ + β)^{1/κ} with β the product written out
    x, y = -0.2, 0.9
    g = (x - 1.0) ** 2 + y**2
    beta = ((1.9**2 - x * x - y * y) * ((x - 0.5) ** 2 + (y - 0.5) ** 2 - 0.3**2)
            * ((x + 0.8) ** 2 + (y + 0.3) ** 2 - 0.16))
    assert P.value(x, y) == pytest.approx(g / (g**3 + beta) ** (1 / 3), rel=1e-12)
    on = (-0.8 + 0.4 * math.cos(1.0), -0.3 + 0.4 * math.sin(1.0))
    assert P.value(*on) == pytest.approx(1.0, abs=1e-9)
    for exact, approx in zip(P.derivs(x, y)[1:], central(P, x, y)):
        assert exact == pytest.approx(approx, rel=1e-5, abs=1e-6)
    assert with_peers(P0, []) is P0


def test_star_world_phi_is_one_on_a_peer_circle_and_below_one_outside():
    P = with_peers(LAB.world.potential(LAB.goal, LAB.kappa, LAB.lam, LAB.rho0), DISCS)
    d = DISCS[0]
    for a in (0.0, 1.0, 2.5, 4.0):
        assert P.value(d.x + d.radius * math.cos(a), d.y + d.radius * math.sin(a)) == pytest.approx(1.0, abs=1e-9)
        assert P.value(d.x + 1.05 * d.radius * math.cos(a), d.y + 1.05 * d.radius * math.sin(a)) < 1.0
    assert P.value(LAB.goal.x, LAB.goal.y) == 0.0


def test_clearance_with_peers_is_the_distance_to_the_nearest_circle():
    clear = clearance_with_peers(LAB.world.clearance, DISCS)
    assert clear(-1.0, 0.3) == pytest.approx(min(LAB.world.clearance(-1.0, 0.3), 0.5 - 0.35))
    assert clear(-1.0, 0.8) < 0.0  # inside r2's disc
    fn = LAB.world.clearance
    assert clearance_with_peers(fn, []) is fn


def test_stale_margin_grows_with_age_and_speed_and_is_capped():
    g = StaleGrowth(speed_floor_mps=0.2, cap_m=0.5)
    s = [PeerState("r2", 0.0, 0.0, 10.0, 0.4, 0.15)]
    assert discs_from_states(s, 10.0, 0.15, 0.05, g)[0].radius == pytest.approx(0.35)
    assert discs_from_states(s, 10.5, 0.15, 0.05, g)[0].radius == pytest.approx(0.35 + 0.2)
    slow = [PeerState("r2", 0.0, 0.0, 10.0, 0.0, 0.15)]
    assert discs_from_states(slow, 11.0, 0.15, 0.05, g)[0].radius == pytest.approx(0.35 + 0.2)
    assert discs_from_states(s, 100.0, 0.15, 0.05, g)[0].radius == pytest.approx(0.35 + 0.5)


def test_priority_is_a_strict_order():
    assert has_priority("r1", "r2") and not has_priority("r2", "r1")
    assert not has_priority("r1", "r1")


coord = st.floats(-3, 3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(coord, coord, coord, coord, coord, coord, st.floats(0.05, 1.0), st.booleans())
def test_pass_disc_holds_the_true_disc_and_never_the_robot_or_goal(x, y, gx, gy, cx, cy, r, yields):
    disc = PeerDisc(cx, cy, r, "p")
    rule = PassRule()
    out = pass_disc(x, y, gx, gy, disc, yields, rule)
    # holds the true disc: centre distance + true radius ≤ the new radius
    assert math.hypot(out.x - cx, out.y - cy) + r <= out.radius + 1e-12
    if out != disc:
        assert math.hypot(x - out.x, y - out.y) >= out.radius + rule.gap_m - 1e-12
        assert math.hypot(gx - out.x, gy - out.y) >= out.radius + rule.gap_m - 1e-12
    for f in field_discs(x, y, gx, gy, "me", [disc], rule):
        assert math.hypot(x - f.x, y - f.y) > f.radius and math.hypot(gx - f.x, gy - f.y) > f.radius


def test_keep_right_sends_two_head_on_robots_to_their_own_right():
    # r1 at (−1, 0) bound for (1, 0), r2 the mirror image: each sees the other shifted to its left
    a = pass_disc(-1.0, 0.0, 2.5, 0.0, PeerDisc(0.5, 0.0, 0.35, "r2"), False, PassRule())
    b = pass_disc(0.5, 0.0, -3.0, 0.0, PeerDisc(-1.0, 0.0, 0.35, "r1"), True, PassRule())
    assert a.y > 0.0 and b.y < 0.0  # r1's left is +y, r2's left is −y
    assert b.radius > a.radius  # r2 has no priority: it yields


def test_controller_with_peers_is_the_static_controller_without_them():
    c1, c2 = LAB.make_controller(), LAB.make_controller()
    a = c1.compute(-1.0, -1.0, 0.2, 0.0)
    b = c2.compute(-1.0, -1.0, 0.2, 0.0, peers=[])
    assert (a.v, a.omega) == (b.v, b.omega)
    far = c2.compute(-1.0, -1.0, 0.2, 0.01, peers=[PeerDisc(1.6, 1.0, 0.3, "r2")])
    assert far.v != a.v or far.omega != a.omega  # a peer is an obstacle of the whole field (KR form)


def test_envelope_stops_short_of_a_peer_straight_ahead():
    c = LAB.make_controller()
    # heading +x at (−1.0, 0.6), a peer's disc 5 cm ahead: the envelope caps v to what stops in 5 cm
    cmd = c.compute(-1.0, 0.6, 0.0, 0.0, peers=[PeerDisc(-0.6, 0.6, 0.35, "r2")])
    free = c.compute(-1.0, 0.6, 0.0, 0.01)
    assert abs(cmd.v) < 0.2 and abs(free.v) > abs(cmd.v)


@pytest.mark.parametrize("pt", [(-1.3, 0.2), (0.9, 0.3), (-0.5, -0.9), (1.5, -0.2), (0.6, 0.6)])
def test_the_float_tick_path_equals_the_jet_formula(pt):
    from robotd.control.jet import Jet

    P = with_peers(LAB.world.potential(LAB.goal, LAB.kappa, LAB.lam, LAB.rho0), DISCS)
    j = P._jet(*Jet.variables(*pt))
    assert P.derivs(*pt) == pytest.approx((j.v, j.x, j.y, j.xx, j.xy, j.yy), rel=1e-9, abs=1e-12)
