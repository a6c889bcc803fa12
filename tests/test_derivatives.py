"""Exact derivatives against central finite differences on random valid sphere worlds."""

import math
import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.control.field import ReferenceField
from robotd.offline.worldgen import random_free_pose, random_sphere_world

H = 1e-6
REL = 1e-6


def close(exact, approx, scale):
    return np.linalg.norm(np.subtract(exact, approx)) <= REL * max(scale, 1e-3)


def setup(seed, n):
    rng = random.Random(seed)
    w = random_sphere_world(rng, n)
    goal = random_free_pose(rng, w, 0.1)
    kappa = rng.choice([2.0, 2.5, 3.0, 4.0])
    pot = w.potential(goal, kappa)
    field = ReferenceField(pot, (goal.x, goal.y, goal.theta), rng.uniform(0.1, 0.9))
    return rng, w, goal, pot, field


def away_points(rng, w, goal, field, k=6):
    out = []
    while len(out) < k:
        p = random_free_pose(rng, w, 0.05)
        qx, qy = field.to_goal(p.x, p.y)
        if math.hypot(qx, qy) > 0.05 and abs(qy) > 0.01:
            out.append((p.x, p.y))
    return out


@settings(max_examples=60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_potential_gradient_and_hessian(seed, n):
    rng, w, goal, pot, _ = setup(seed, n)
    for x, y in away_points(rng, w, goal, _):
        phi, px, py, pxx, pxy, pyy = pot.derivs(x, y)
        assert math.isclose(phi, pot.value(x, y), rel_tol=1e-12)
        fd_g = [(pot.value(x + H, y) - pot.value(x - H, y)) / (2 * H),
                (pot.value(x, y + H) - pot.value(x, y - H)) / (2 * H)]
        assert close([px, py], fd_g, math.hypot(px, py)), (x, y)
        dxp, dxm = pot.derivs(x + H, y), pot.derivs(x - H, y)
        dyp, dym = pot.derivs(x, y + H), pot.derivs(x, y - H)
        fd_h = [(dxp[1] - dxm[1]) / (2 * H), (dyp[1] - dym[1]) / (2 * H),
                (dxp[2] - dxm[2]) / (2 * H), (dyp[2] - dym[2]) / (2 * H)]
        assert close([pxx, pxy, pxy, pyy], fd_h, np.linalg.norm([pxx, pxy, pxy, pyy])), (x, y)


@settings(max_examples=60)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_reference_field_jacobian(seed, n):
    rng, w, goal, _, field = setup(seed, n)
    for x, y in away_points(rng, w, goal, field):
        qx, qy = field.to_goal(x, y)
        s = field.sample(qx, qy)
        fxp, fxm = field.sample(qx + H, qy).F, field.sample(qx - H, qy).F
        fyp, fym = field.sample(qx, qy + H).F, field.sample(qx, qy - H).F
        fd = [(fxp[0] - fxm[0]) / (2 * H), (fyp[0] - fym[0]) / (2 * H),
              (fxp[1] - fxm[1]) / (2 * H), (fyp[1] - fym[1]) / (2 * H)]
        assert close(s.DF, fd, np.linalg.norm(s.DF)), (qx, qy)


def test_gradient_is_rotated_into_the_goal_frame():
    rng, w, goal, pot, field = setup(7, 2)
    x, y = away_points(rng, w, goal, field, 1)[0]
    qx, qy = field.to_goal(x, y)
    s = field.sample(qx, qy)
    gw = pot.derivs(x, y)[1:3]
    assert np.allclose(field.vec_to_world(*s.grad), gw, rtol=1e-12, atol=1e-14)
