"""Appendix A properties of the reference field, on S1 and on random worlds."""

import math
import random

import pytest

from robotd.control.field import ReferenceField
from robotd.control.world import Circle, Pose, World
from robotd.offline.worldgen import random_free_pose, random_sphere_world


def s1_field(goal=Pose(0, 0, 0)):
    w = World(Circle(0, 0, 1), (Circle(0.4, 0.4, 0.2),))
    return w, ReferenceField(w.potential(goal, 2.0), (goal.x, goal.y, goal.theta), 0.5)


def boundary_points(w: World, f: ReferenceField, k: int = 24):
    """Points just inside free space near each boundary, with the inward normal.

    "Near" is where the lemma speaks: close enough that φ > 0.95 and so s_d ≈ 0.
    How close that is depends on the world (β can be small everywhere), so walk in.
    """
    room = w.c_room
    for i in range(k):
        a = 2 * math.pi * (i + 0.5) / k
        c, s = math.cos(a), math.sin(a)
        cases = [((room.x, room.y), -room.r, (-c, -s))] + [((o.x, o.y), o.r, (c, s)) for o in w.c_obstacles]
        for (cx, cy), r, n in cases:
            d = 1e-2
            while True:
                rr = abs(r) - d if r < 0 else r + d
                p = (cx + rr * c, cy + rr * s)
                if f.sample(*f.to_goal(*p)).phi > 0.95 or d < 1e-10:
                    break
                d /= 10
            yield p, n


@pytest.mark.parametrize("seed", range(8))
def test_field_points_into_free_space_near_every_boundary(seed):
    rng = random.Random(seed)
    w = random_sphere_world(rng, rng.randint(1, 4))
    goal = random_free_pose(rng, w, 0.15)
    f = ReferenceField(w.potential(goal, 3.0), (goal.x, goal.y, goal.theta), 0.5)
    for (x, y), (nx, ny) in boundary_points(w, f):
        F = f.vec_to_world(*f.sample(*f.to_goal(x, y)).F)
        assert F[0] * nx + F[1] * ny > 0, (x, y)


def test_s1_field_points_into_free_space_near_boundaries():
    w, f = s1_field()
    for (x, y), (nx, ny) in boundary_points(w, f):
        F = f.sample(x, y).F
        assert F[0] * nx + F[1] * ny > 0


@pytest.mark.parametrize("goal", [Pose(0, 0, 0), Pose(-0.2, -0.3, math.radians(-134.5))])
def test_field_near_goal_follows_the_negative_x_axis_in(goal):
    _, f = s1_field(goal)
    for r in (0.003, 0.01, 0.03):
        Fn = f.sample(-r, 0.0).F  # on the negative x-axis of G: points at the goal (+x)
        assert abs(math.atan2(Fn[1], Fn[0])) < math.radians(2)
        Fp = f.sample(r, 0.0).F  # positive x-axis close to the goal: points away (+x)
        assert abs(math.atan2(Fp[1], Fp[0])) < math.radians(2)


def test_field_is_continuous_across_negative_x_axis_and_not_positive():
    _, f = s1_field()
    e = 1e-7
    a, b = f.sample(-0.05, e).F, f.sample(-0.05, -e).F
    assert math.dist(a, b) < 1e-5
    c, d = f.sample(0.5, e).F, f.sample(0.5, -e).F  # Lemma 3: a jump by design
    assert math.dist(c, d) > 0.1 * math.hypot(*c)
