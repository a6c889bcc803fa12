"""World model: room, obstacles, robot radius, goal pose; validity rules of spec §6.

Shapes are stored as the user wrote them (the robot's real surroundings). The
configuration space — obstacles grown and the room shrunk by the robot radius —
is what the field, the validity rules and the clearance figure use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robotd.control.navigation import Disk, Potential, SphereWorldPotential
from robotd.control.shapes import Circle, Shape, Superellipse, inside, shapes_overlap

__all__ = ["Circle", "Pose", "Superellipse", "World"]


@dataclass(frozen=True, slots=True)
class Pose:
    x: float
    y: float
    theta: float  # radians

    @classmethod
    def from_deg(cls, x: float, y: float, theta_deg: float) -> Pose:
        return cls(float(x), float(y), math.radians(theta_deg))

    @property
    def theta_deg(self) -> float:
        return math.degrees(self.theta)


@dataclass(frozen=True)
class World:
    room: Shape
    obstacles: tuple[Shape, ...] = ()
    robot_radius: float = 0.0
    obstacle_paths: tuple[str, ...] = field(default=())

    # --- configuration space --------------------------------------------------
    @property
    def c_room(self) -> Shape:
        return self.room.grown(-self.robot_radius)

    @property
    def c_obstacles(self) -> tuple[Shape, ...]:
        return tuple(o.grown(self.robot_radius) for o in self.obstacles)

    @property
    def is_sphere_world(self) -> bool:
        return isinstance(self.room, Circle) and all(isinstance(o, Circle) for o in self.obstacles)

    def clearance(self, x: float, y: float) -> float:
        """Distance from the robot centre to the nearest boundary, less the robot radius
        (distance to the C-space boundary); < 0 is a collision. Measured on the true shapes."""
        d = -self.room.signed_distance(x, y)
        for o in self.obstacles:
            d = min(d, o.signed_distance(x, y))
        return d - self.robot_radius

    def in_free_space(self, x: float, y: float) -> bool:
        return self.clearance(x, y) > 0.0

    def potential(self, goal: Pose, kappa: float, lam: float = 10.0, rho0: float | None = None) -> Potential:
        """φ on the C-space: the sphere-world φ when every shape is a circle, else φ∘h (star world)."""
        room, obs = self.c_room, self.c_obstacles
        if self.is_sphere_world:
            return SphereWorldPotential(
                Disk(room.x, room.y, room.r), [Disk(o.x, o.y, o.r) for o in obs], (goal.x, goal.y), kappa
            )
        from robotd.control.starworld import StarWorldPotential

        return StarWorldPotential(room, list(obs), (goal.x, goal.y), kappa, lam=lam, rho0=rho0)

    def bbox(self) -> tuple[float, float, float, float]:
        r = self.room
        if isinstance(r, Circle):
            return (r.x - r.r, r.x + r.r, r.y - r.r, r.y + r.r)
        return (r.x - r.a, r.x + r.a, r.y - r.b, r.y + r.b)

    def free_grid(self, n: int, margin: float = 0.0) -> list[tuple[float, float]]:
        """Cell centres of an n×n grid over the room that lie in free space (clearance > margin)."""
        x0, x1, y0, y1 = self.bbox()
        pts = []
        for i in range(n):
            for j in range(n):
                x = x0 + (x1 - x0) * (i + 0.5) / n
                y = y0 + (y1 - y0) * (j + 0.5) / n
                if self.c_room.level(x, y) < 1.0 and all(o.level(x, y) > 1.0 for o in self.c_obstacles):
                    if margin <= 0 or self.clearance(x, y) > margin:
                        pts.append((x, y))
        return pts

    def choose_lambda(self, goal: Pose, kappa: float, rho0: float | None = None) -> float | None:
        """A λ that keeps h orientation-preserving on the free space (None: none of 10…1e15 does)."""
        if self.is_sphere_world:
            return 10.0
        from robotd.control.starworld import choose_lambda

        return choose_lambda(lambda lam: self.potential(goal, kappa, lam, rho0), self.free_grid(30),
                             self.near_boundary(), self.in_free_space)

    def near_boundary(self) -> list[tuple[float, float, float, float]]:
        """C-space boundary samples 2 % of the room's size inside the free space (see starworld)."""
        from robotd.control.starworld import near_boundary_points

        x0, x1, y0, y1 = self.bbox()
        return near_boundary_points(self.c_room, self.c_obstacles, 0.02 * max(x1 - x0, y1 - y0) / 2)

    # --- spec §6 ----------------------------------------------------------------
    def problems(self, points: dict[str, Pose]) -> list[tuple[str, str]]:
        """Validity problems as (field path, message); ``points`` maps paths to poses that
        must lie in free space (goal, start)."""
        out: list[tuple[str, str]] = []
        R = self.robot_radius
        margin = f" with the robot radius {R:g} m as margin" if R > 0 else ""
        room = self.c_room
        if (room.r if isinstance(room, Circle) else min(room.a, room.b)) <= 0:
            out.append(("robot.radius", f"robot radius {R:g} m does not fit in the room"))
            return out
        paths = self.obstacle_paths or tuple(f"world.obstacles[{i}]" for i in range(len(self.obstacles)))
        cobs = self.c_obstacles
        for i, (o, co) in enumerate(zip(self.obstacles, cobs)):
            for name, p in points.items():
                if co.level(p.x, p.y) <= 1.0:
                    what = "contains" if o.level(p.x, p.y) <= 1.0 else "is within the robot radius of"
                    out.append((paths[i], f"{what} the {name} pose ({p.x:g}, {p.y:g})"))
            if isinstance(co, Circle) and isinstance(room, Circle):
                reach = math.hypot(co.x - room.x, co.y - room.y) + co.r
                if reach >= room.r:
                    out.append((
                        paths[i],
                        f"is not strictly inside the room{margin}: it reaches {reach:.4g} m from the room centre, "
                        f"the room's free radius is {room.r:.4g} m",
                    ))
            else:
                ok, worst = inside(co, room)
                if not ok:
                    out.append((paths[i], f"is not strictly inside the room{margin}: its outline reaches room "
                                          f"level {worst:.3g} (the wall is at 1)"))
            for j in range(i):
                if shapes_overlap(co, cobs[j]):
                    out.append((paths[i], f"overlaps {paths[j]}{margin}"))
        for name, p in points.items():
            if room.level(p.x, p.y) >= 1.0:
                out.append((name, f"pose ({p.x:g}, {p.y:g}) is outside the room{margin}"))
        return out
