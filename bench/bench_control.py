"""One full control evaluation (φ derivatives → F, DF → v, ω): median and p99 in µs.

    python bench/bench_control.py [--n 20000]

Compares the exact Jacobian with the naive one (central differences of F, four
extra field evaluations per tick), and the paper's dipole with the dilated one
(field.dilation, docs/math.md), which should cost the same.
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import statistics
import time
from pathlib import Path

from robotd.config import loader as config
from robotd.control.controller import Controller, ControllerParams
from robotd.control.field import ReferenceField
from robotd.control.world import Circle, Pose, World
from robotd.offline.worldgen import random_free_pose, random_sphere_world


class NaiveJacobianField(ReferenceField):
    """Same field, DF by central differences: what you would write without the derivation."""

    H = 1e-6

    def sample(self, qx, qy):
        s = super().sample(qx, qy)
        h = self.H
        a, b = super().sample(qx + h, qy).F, super().sample(qx - h, qy).F
        c, d = super().sample(qx, qy + h).F, super().sample(qx, qy - h).F
        df = ((a[0] - b[0]) / (2 * h), (c[0] - d[0]) / (2 * h), (a[1] - b[1]) / (2 * h), (c[1] - d[1]) / (2 * h))
        return type(s)(s.phi, s.s_d, s.z, s.grad, s.F, df)


def time_controller(ctl: Controller, points: list[Pose], n: int) -> list[float]:
    out = []
    gc.disable()
    try:
        for i in range(n):
            p = points[i % len(points)]
            t0 = time.perf_counter_ns()
            ctl.compute(p.x, p.y, p.theta, 0.0)
            out.append((time.perf_counter_ns() - t0) / 1000.0)
    finally:
        gc.enable()
    return out


def stats(us: list[float]) -> tuple[float, float]:
    us = sorted(us)
    return statistics.median(us), us[int(0.99 * (len(us) - 1))]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--dilation", type=float, default=config.DEFAULT_DILATION,
                    help="μ of the dilated field timed beside the paper's (with the default fade-out radius)")
    args = ap.parse_args()
    rng = random.Random(1)
    s1 = World(Circle(0, 0, 1), (Circle(0.4, 0.4, 0.2),))
    w10 = random_sphere_world(rng, 10, r_range=(0.05, 0.12), gap=0.04)
    goal = Pose(0.0, 0.0, 0.0)
    s3 = config.load(Path(__file__).resolve().parent.parent / "configs" / "lab-s3.yaml")
    cases = (("S1 (1 obstacle)", s1, goal, None), ("10 obstacles", w10, None, None),
             ("S3 star world", s3.world, s3.goal, s3))
    for name, world, g, cfg in cases:
        g = g or random_free_pose(rng, world, 0.1)
        pts = [random_free_pose(rng, world, 0.03) for _ in range(500)]
        row = []
        paper, dilated = (1.0, 0.0), (args.dilation, config.DEFAULT_DILATION_RADIUS)
        for cls, (mu, rc) in ((ReferenceField, paper), (NaiveJacobianField, paper), (ReferenceField, dilated)):
            pot = (world.potential(g, cfg.kappa, cfg.lam, cfg.rho0) if cfg
                   else world.potential(g, 2.0 + 0.5 * len(world.obstacles)))
            field = cls(pot, (g.x, g.y, g.theta), 0.5, mu, rc)
            ctl = Controller(field, ControllerParams(arrive_position_m=1e-9))
            time_controller(ctl, pts, 2000)  # warm-up
            row.append(stats(time_controller(ctl, pts, args.n)))
        (m, p99), (nm, np99), (dm, dp99) = row
        print(f"{name:16s} exact: median {m:6.1f} µs  p99 {p99:6.1f} µs | naive FD Jacobian: "
              f"median {nm:6.1f} µs  p99 {np99:6.1f} µs | naive/exact {nm / m:4.2f}× | "
              f"dilated μ={mu:g} r_c={rc:g}: median {dm:6.1f} µs  p99 {dp99:6.1f} µs  (n={args.n})")
    room_peers(s3, rng, args.n)


def room_peers(cfg, rng: random.Random, n: int) -> None:  # noqa: ANN001 — a Config
    """The S3 tick with 4 peers (issue #29): the whole controller — pass rule, the field with the
    peers' discs, the braking envelope's clearance with them — as the daemon calls it per tick."""
    from robotd.control.peers import PassRule, PeerDisc

    world = cfg.world
    for k in (0, 4):
        ctl = cfg.make_controller().in_room("r1", PassRule())
        cases = []
        while len(cases) < 500:
            p = random_free_pose(rng, world, 0.03)
            discs = []
            while len(discs) < k:
                q = random_free_pose(rng, world, 0.03)
                if math.hypot(q.x - p.x, q.y - p.y) > 0.45 and math.hypot(q.x - cfg.goal.x, q.y - cfg.goal.y) > 0.4:
                    discs.append(PeerDisc(q.x, q.y, 0.35, f"r{len(discs) + 2}"))
            cases.append((p, discs))
        out = []
        gc.disable()
        try:
            for i in range(2000 + n):
                p, discs = cases[i % len(cases)]
                t0 = time.perf_counter_ns()
                ctl.compute(p.x, p.y, p.theta, 0.0, peers=discs)
                out.append((time.perf_counter_ns() - t0) / 1000.0)
                ctl.reset()
        finally:
            gc.enable()
        m, p99 = stats(out[2000:])
        print(f"S3 + {k} peers     controller with envelope: median {m:6.1f} µs  p99 {p99:6.1f} µs  (n={n})")


if __name__ == "__main__":
    main()
