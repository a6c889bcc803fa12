"""Random valid sphere worlds, for property tests, Monte Carlo runs and benchmarks."""

from __future__ import annotations

import math
import random

from robotd.world import Circle, Pose, World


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


def random_free_pose(rng: random.Random, world: World, clearance: float = 0.08) -> Pose:
    room = world.c_room
    for _ in range(100000):
        rho = room.r * math.sqrt(rng.random())
        ang = rng.uniform(-math.pi, math.pi)
        x, y = room.x + rho * math.cos(ang), room.y + rho * math.sin(ang)
        if world.clearance(x, y) >= clearance:
            return Pose(x, y, rng.uniform(-math.pi, math.pi))
    raise RuntimeError("no free pose found")
