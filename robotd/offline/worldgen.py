"""Random valid sphere worlds, for property tests, Monte Carlo runs and benchmarks."""

from __future__ import annotations

import math
import random

from robotd.control.shapes import Circle, Superellipse, inside, shapes_overlap
from robotd.control.world import Pose, World


def random_sphere_world(
    rng: random.Random,
    n_obstacles: int,
    *,
    room_radius: float = 1.0,
    r_range: tuple[float, float] = (0.08, 0.22),
    gap: float = 0.06,
) -> World:
    """A disk room at the origin with ``n_obstacles`` disjoint disks, each at least ``gap``
    from the wall and from each other (rejection sampling; raises if it cannot fit them)."""
    obstacles: list[Circle] = []
    for _ in range(20000):
        if len(obstacles) == n_obstacles:
            break
        r = rng.uniform(*r_range)
        rho = (room_radius - r - gap) * math.sqrt(rng.random())
        ang = rng.uniform(-math.pi, math.pi)
        c = Circle(rho * math.cos(ang), rho * math.sin(ang), r)
        if all(math.hypot(c.x - o.x, c.y - o.y) - c.r - o.r >= gap for o in obstacles):
            obstacles.append(c)
    else:
        raise RuntimeError(f"could not place {n_obstacles} obstacles")
    return World(Circle(0.0, 0.0, room_radius), tuple(obstacles))


def random_star_world(
    rng: random.Random, n_obstacles: int, *, gap: float = 0.15, max_exponent: int = 2
) -> World:
    """A superellipse room (semi-axes 1.5–2.5 × 1–2 m, exponent 1–4) with disjoint circle or
    superellipse obstacles (semi-axes 0.15–0.35 m, exponent 1..max_exponent), each at least
    ``gap`` from the wall and from each other."""
    room = Superellipse(0.0, 0.0, rng.uniform(1.5, 2.5), rng.uniform(1.0, 2.0), rng.randint(1, 4))
    obstacles: list[Circle | Superellipse] = []
    for _ in range(20000):
        if len(obstacles) == n_obstacles:
            break
        x, y = rng.uniform(-room.a, room.a), rng.uniform(-room.b, room.b)
        if rng.random() < 0.5:
            o: Circle | Superellipse = Circle(x, y, rng.uniform(0.15, 0.35))
        else:
            o = Superellipse(x, y, rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.35), rng.randint(1, max_exponent))
        if inside(o.grown(gap), room)[0] and not any(shapes_overlap(o.grown(gap), p) for p in obstacles):
            obstacles.append(o)
    else:
        raise RuntimeError(f"could not place {n_obstacles} obstacles")
    return World(room, tuple(obstacles))


def random_free_pose(rng: random.Random, world: World, clearance: float = 0.08) -> Pose:
    x0, x1, y0, y1 = world.bbox()
    for _ in range(100000):
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if world.c_room.level(x, y) < 1.0 and world.clearance(x, y) >= clearance:
            return Pose(x, y, rng.uniform(-math.pi, math.pi))
    raise RuntimeError("no free pose found")
