"""The vectorised twins (robotd/control/batch_*.py) against the scalar reference, point by point,
and their derivatives against central differences."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from robotd.config import loader
from robotd.control.batch_controller import BatchController, BatchGuard
from robotd.control.batch_field import BatchField, potential_derivs
from robotd.control.batch_jet import BatchJet
from robotd.control.batch_limits import apply_limits
from robotd.control.controller import Controller, ReverseGuard
from robotd.control.field import ReferenceField
from robotd.control.jet import Jet
from robotd.control.limits import Limits
from robotd.control.world import Pose
from robotd.offline.sweep_clearance import BatchClearance
from robotd.offline.sweep_plant import IdealUnicycle
from robotd.offline.worldgen import random_free_pose, random_sphere_world
from robotd.plant.unicycle import unicycle_step

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def fields():
    s1 = loader.load(CONFIGS / "paper-s1.yaml")
    s3 = loader.load(CONFIGS / "lab-s3.yaml")
    w10 = random_sphere_world(random.Random(1), 10, r_range=(0.05, 0.12), gap=0.04)
    g10 = random_free_pose(random.Random(2), w10, 0.1)
    f10 = ReferenceField(w10.potential(g10, 7.0), (g10.x, g10.y, g10.theta), 0.5)
    return {"S1": (s1.world, s1.reference_field()), "10 obstacles": (w10, f10),
            "lab-s3": (s3.world, s3.reference_field())}


FIELDS = fields()


def free_points(world, n, seed, clearance=0.01):
    rng = random.Random(seed)
    return [random_free_pose(rng, world, clearance) for _ in range(n)]


@pytest.mark.parametrize("name", list(FIELDS))
def test_batch_field_equals_scalar_sample(name):
    world, field = FIELDS[name]
    pts = free_points(world, 300, 7)
    qx, qy = (np.array(v) for v in zip(*[field.to_goal(p.x, p.y) for p in pts]))
    b = BatchField(field).sample(qx, qy)
    for k, (x, y) in enumerate(zip(qx.tolist(), qy.tolist())):
        s = field.sample(x, y)
        got = (b.phi[k], b.s_d[k], b.gx[k], b.gy[k], b.fx[k], b.fy[k], b.dxx[k], b.dxy[k], b.dyx[k], b.dyy[k])
        want = (s.phi, s.s_d, *s.grad, *s.F, *s.DF)
        scale = max(1.0, max(abs(w) for w in want))
        assert np.allclose(got, want, rtol=1e-9, atol=1e-12 * scale), (k, got, want)


@pytest.mark.parametrize("name", list(FIELDS))
def test_batch_jacobian_against_central_differences(name):
    """DF of the batch field against differences of its own F: the derivatives are exact."""
    world, field = FIELDS[name]
    bf = BatchField(field)
    pts = free_points(world, 200, 11, clearance=0.05)
    qx, qy = (np.array(v) for v in zip(*[field.to_goal(p.x, p.y) for p in pts]))
    # stay off the positive x-axis of G, where Γ jumps by design (Lemma 3)
    keep = ~((qx > 0) & (np.abs(qy) < 1e-3))
    qx, qy = qx[keep], qy[keep]
    h = 1e-6
    s = bf.sample(qx, qy)
    xp, xm, yp, ym = bf.sample(qx + h, qy), bf.sample(qx - h, qy), bf.sample(qx, qy + h), bf.sample(qx, qy - h)
    fd = ((xp.fx - xm.fx) / (2 * h), (yp.fx - ym.fx) / (2 * h), (xp.fy - xm.fy) / (2 * h), (yp.fy - ym.fy) / (2 * h))
    for got, want in zip((s.dxx, s.dxy, s.dyx, s.dyy), fd):
        scale = np.maximum(1.0, np.abs(want))
        assert np.all(np.abs(got - want) <= 1e-5 * scale), np.max(np.abs(got - want) / scale)


def test_batch_jet_matches_scalar_jet_and_differences():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0.5, 2.0, 50), rng.uniform(0.5, 2.0, 50)

    def f(X, Y):
        return ((X * Y + 3.0) / (1.0 - Y * 0.2)).sqrt() * X.ipow(3) - 2.0 / Y

    X, Y = BatchJet.variables(x, y)
    b = f(X, Y)
    for k in range(x.size):
        s = f(*Jet.variables(float(x[k]), float(y[k])))
        assert np.allclose([b.v[k], b.x[k], b.y[k], b.xx[k], b.xy[k], b.yy[k]], [s.v, s.x, s.y, s.xx, s.xy, s.yy],
                           rtol=1e-13)
    h = 1e-5
    val = lambda u, w: f(BatchJet(u), BatchJet(w)).v  # noqa: E731
    assert np.allclose(b.x, (val(x + h, y) - val(x - h, y)) / (2 * h), rtol=1e-7)
    assert np.allclose(b.xy, (val(x + h, y + h) - val(x + h, y - h) - val(x - h, y + h) + val(x - h, y - h))
                       / (4 * h * h), rtol=1e-4)


def test_star_world_derivs_outside_free_space_are_nan_not_errors():
    world, field = FIELDS["lab-s3"]
    d = potential_derivs(field.potential, np.array([0.1, 5.0]), np.array([-0.1, 5.0]))  # table centre, outside
    assert all(np.isnan(v).all() or np.isfinite(v).all() for v in d)


@pytest.mark.parametrize("hybrid", [False, True])
def test_batch_controller_equals_scalar_over_time(hybrid):
    """Same poses fed to both at successive times: equal commands and the same guard flips."""
    cfg = loader.load(CONFIGS / ("paper-s2-hybrid.yaml" if hybrid else "paper-s1.yaml"))
    world, goal = cfg.world, cfg.goal
    rng = random.Random(5)
    # near the goal on its right (the reverse region) as well as anywhere
    pts = [Pose(goal.x + rng.uniform(0.0, 0.3), goal.y + rng.uniform(-0.2, 0.2), rng.uniform(-3, 3))
           for _ in range(100)] + free_points(world, 100, 6)
    pts = [p for p in pts if world.in_free_space(p.x, p.y)]
    scal = [Controller(cfg.reference_field(), cfg.controller) for _ in pts]
    bc = BatchController(BatchField(cfg.reference_field()), cfg.controller)
    x = np.array([p.x for p in pts])
    y = np.array([p.y for p in pts])
    th = np.array([p.theta for p in pts])
    flips = 0
    for step in range(80):
        t = 0.01 * step
        # drift the poses a little so robots enter and leave the region
        xs, ys = x + 0.002 * math.sin(0.3 * step), y + 0.002 * math.cos(0.2 * step)
        b = bc.compute(xs, ys, th, t)
        for k, c in enumerate(scal):
            s = c.compute(float(xs[k]), float(ys[k]), float(th[k]), t)
            assert b.arrived[k] == s.arrived
            if s.arrived:
                continue
            assert b.sigma[k] == s.sigma
            assert math.isclose(b.v[k], s.v, rel_tol=1e-9, abs_tol=1e-12)
            assert math.isclose(b.omega[k], s.omega, rel_tol=1e-9, abs_tol=1e-9)
        flips += int(np.count_nonzero(b.sigma < 0))
    if hybrid:
        assert flips > 0  # the guard was exercised


def test_batch_guard_equals_reverse_guard():
    """Definition 1 for many robots at once: random in/out sequences with runs longer and
    shorter than δ, σ compared at every tick."""
    rng = np.random.default_rng(12)
    n, dt, delta = 400, 0.01, 0.5
    start = rng.random(n) < 0.2
    scal = [ReverseGuard(delta, bool(s)) for s in start]
    batch = BatchGuard(delta, start)
    inside = rng.random(n) < 0.5
    flipped_later = 0
    for step in range(300):
        t = step * dt
        inside = np.where(rng.random(n) < 0.03, ~inside, inside)  # runs of ~0.33 s on average
        sig = batch.update(t, inside)
        for k, g in enumerate(scal):
            assert sig[k] == g.update(t, bool(inside[k])), (k, step)
        flipped_later = sum(1 for k, g in enumerate(scal) if g.sigma < 0 and not start[k])
    assert 0 < flipped_later < n - start.sum()


def test_batch_limits_equal_scalar_on_every_branch():
    lim = Limits(v_max=0.5, omega_max=3.0, accel_max=1.0, alpha_max=8.0)
    rng = random.Random(9)
    cases = [(rng.uniform(-1, 1), rng.uniform(-6, 6), rng.uniform(-0.6, 0.6), rng.uniform(-4, 4)) for _ in range(3000)]
    # targets of exactly 0 with a previous command that can / cannot reach it in one tick
    cases += [(0.0, 1.0, 0.3, 0.5), (0.0, 0.0, 0.005, 0.01), (0.2, 0.0, 0.1, 0.5), (0.0, 2.0, 0.001, 1.95),
              (0.0, 0.0, 0.3, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.3, 0.3, 0.3)]
    v, w, pv, pw = (np.array(c) for c in zip(*cases))
    bv, bw = apply_limits(lim, v, w, pv, pw, 0.01)
    branches = set()
    for k, c in enumerate(cases):
        sv, sw = lim.apply(*c, 0.01)
        assert (bv[k], bw[k]) == pytest.approx((sv, sw), rel=1e-12, abs=1e-15), c
        branches.add("kept curvature" if sv * c[1] == pytest.approx(sw * c[0], abs=1e-12) else "per axis")
    assert branches == {"kept curvature", "per axis"}


def test_ideal_plant_equals_unicycle_step():
    rng = np.random.default_rng(4)
    n = 500
    x, y, th = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-3.2, 3.2, n)
    v = rng.uniform(-0.5, 0.5, n)
    w = np.where(rng.random(n) < 0.2, rng.uniform(-1e-10, 1e-10, n), rng.uniform(-3, 3, n))  # straight branch too
    bx, by, bt = IdealUnicycle().step(x, y, th, v, w, 0.01)
    for k in range(n):
        sx, sy, st = unicycle_step(x[k], y[k], th[k], v[k], w[k], 0.01)
        assert (bx[k], by[k], bt[k]) == pytest.approx((sx, sy, st), rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("name", ["S1", "lab-s3"])
def test_batch_clearance_equals_world_clearance(name):
    world, _ = FIELDS[name]
    rng = np.random.default_rng(8)
    x0, x1, y0, y1 = world.bbox()
    x, y = rng.uniform(x0, x1, 3000), rng.uniform(y0, y1, 3000)
    got = BatchClearance(world)(x, y)
    want = np.array([world.clearance(a, b) for a, b in zip(x.tolist(), y.tolist())])
    near = np.abs(want) < 0.02
    assert near.sum() > 20
    # near a boundary the exact polyline distance (collisions are decided on it) ...
    assert np.all(np.sign(got) == np.sign(want))
    assert np.allclose(got[near], want[near], atol=1e-12)
    # ... elsewhere the interpolated table: within 0.5 mm, and within 1 % on the room's medial
    # axis (its corner diagonals here), where the distance has a kink and the clearance is large
    err = np.abs(got - want)
    assert np.max(err[want < 0.3]) < 5e-4
    assert np.all(err <= 0.01 * np.abs(want) + 1e-12)
