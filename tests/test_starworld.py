"""Star worlds (issue #3, in progress): the S3 world — map orientation and closed loop.

Derivatives of φ̃ on random star worlds are the next step (see the session note)."""

import math
import random

from robotd.controller import Controller, ControllerParams
from robotd.field import ReferenceField
from robotd.shapes import Superellipse
from robotd.sim import unicycle_step
from robotd.starworld import StarWorldPotential

H = 1e-6


def s3_potential(lam=10.0):
    # S3 as planned for configs/lab-s3.yaml: a 4 m × 3 m lab (superellipse n = 2), a round table
    # of radius 0.35 m containing the world origin. The paper gives neither size.
    room = Superellipse(0.0, 0.0, 2.0, 1.5, 2)
    table = Superellipse(0.1, -0.1, 0.35, 0.35, 1)
    return room, table, StarWorldPotential(room, [table], (0.5, 0.5), 2.0, lam=lam)


def test_s3_room_radius_and_orientation_preserving_map():
    room, table, P = s3_potential()
    assert math.isclose(P.rho0, 2.142, abs_tol=1e-3)  # the spec's checked figure
    dets = [P.det_dh(x, y) for x in (i / 20 - 1.95 for i in range(79)) for y in (j / 20 - 1.45 for j in range(59))
            if room.level(x, y) < 0.999 and table.level(x, y) > 1.05]
    assert min(dets) > 0


def test_s3_closed_loop_arrives_without_collision():
    room, table, P = s3_potential()
    goal = (0.5, 0.5, math.radians(-134.5))
    c = Controller(ReferenceField(P, goal, 0.5), ControllerParams(arrive_heading_rad=math.radians(5)))
    x, y, th = -1.0018, -1.0158, math.radians(11)
    t, dt = 0.0, 0.01
    while t < 60:
        cmd = c.compute(x, y, th, t)
        if cmd.arrived:
            break
        x, y, th = unicycle_step(x, y, th, cmd.v, cmd.omega, dt)
        t += dt
        assert room.level(x, y) < 1 and table.level(x, y) > 1
    assert cmd.arrived
    assert math.hypot(x - 0.5, y - 0.5) <= 0.02
    assert abs(math.degrees(math.remainder(th - goal[2], 2 * math.pi))) <= 5


def test_s3_potential_derivatives_match_finite_differences():
    room, table, P = s3_potential()
    rng = random.Random(5)
    h = 1e-6
    checked = 0
    while checked < 40:
        x, y = rng.uniform(-1.9, 1.9), rng.uniform(-1.4, 1.4)
        if room.level(x, y) > 0.9 or table.level(x, y) < 1.3 or math.hypot(x, y) < 0.05:
            continue
        d = P.derivs(x, y)
        g = ((P.value(x + h, y) - P.value(x - h, y)) / (2 * h), (P.value(x, y + h) - P.value(x, y - h)) / (2 * h))
        a, b, c, e = P.derivs(x + h, y), P.derivs(x - h, y), P.derivs(x, y + h), P.derivs(x, y - h)
        hess = ((a[1] - b[1]) / (2 * h), (c[1] - e[1]) / (2 * h), (c[2] - e[2]) / (2 * h))
        gn = max(math.hypot(d[1], d[2]), 1e-3)
        hn = max(math.sqrt(d[3] ** 2 + 2 * d[4] ** 2 + d[5] ** 2), 1e-3)
        assert math.hypot(g[0] - d[1], g[1] - d[2]) / gn < 1e-6
        assert math.sqrt(sum((u - v) ** 2 for u, v in zip(hess, (d[3], d[4], d[5])))) / hn < 1e-6
        checked += 1
