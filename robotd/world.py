"""World model: room, obstacles, robot radius, goal pose; validity rules of spec §6.

Shapes are stored as the user wrote them (the robot's real surroundings). The
configuration space — obstacles grown and the room shrunk by the robot radius —
is what the field, the validity rules and the clearance figure use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robotd.navigation import Disk, SphereWorldPotential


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


@dataclass(frozen=True, slots=True)
class Circle:
    x: float
    y: float
    r: float

    def grown(self, d: float) -> Circle:
        return Circle(self.x, self.y, self.r + d)

    def signed_distance(self, x: float, y: float) -> float:
        """> 0 outside the circle, < 0 inside."""
        return math.hypot(x - self.x, y - self.y) - self.r


@dataclass(frozen=True)
class World:
    room: Circle
    obstacles: tuple[Circle, ...] = ()
    robot_radius: float = 0.0
    obstacle_paths: tuple[str, ...] = field(default=())

    # --- configuration space --------------------------------------------------
    @property
    def c_room(self) -> Circle:
        return self.room.grown(-self.robot_radius)

    @property
    def c_obstacles(self) -> tuple[Circle, ...]:
        return tuple(o.grown(self.robot_radius) for o in self.obstacles)

    def clearance(self, x: float, y: float) -> float:
        """Distance from the robot centre to the nearest C-space boundary; < 0 is a collision."""
        d = -self.c_room.signed_distance(x, y)
        for o in self.c_obstacles:
            d = min(d, o.signed_distance(x, y))
        return d

    def in_free_space(self, x: float, y: float) -> bool:
        return self.clearance(x, y) > 0.0

    def potential(self, goal: Pose, kappa: float) -> SphereWorldPotential:
        room = self.c_room
        return SphereWorldPotential(
            Disk(room.x, room.y, room.r),
            [Disk(o.x, o.y, o.r) for o in self.c_obstacles],
            (goal.x, goal.y),
            kappa,
        )

    # --- spec §6 ----------------------------------------------------------------
    def problems(self, points: dict[str, Pose]) -> list[tuple[str, str]]:
        """Validity problems as (field path, message); ``points`` maps paths to poses that
        must lie in free space (goal, start)."""
        out: list[tuple[str, str]] = []
        R = self.robot_radius
        margin = f" with the robot radius {R:g} m as margin" if R > 0 else ""
        room = self.c_room
        if room.r <= 0:
            out.append(("robot.radius", f"robot radius {R:g} m does not fit in the room (radius {self.room.r:g} m)"))
            return out
        paths = self.obstacle_paths or tuple(f"world.obstacles[{i}]" for i in range(len(self.obstacles)))
        cobs = self.c_obstacles
        for i, (o, co) in enumerate(zip(self.obstacles, cobs)):
            for name, p in points.items():
                if co.signed_distance(p.x, p.y) <= 0:
                    what = "contains" if o.signed_distance(p.x, p.y) <= 0 else "is within the robot radius of"
                    out.append((paths[i], f"{what} the {name} pose ({p.x:g}, {p.y:g})"))
            reach = math.hypot(co.x - room.x, co.y - room.y) + co.r
            if reach >= room.r:
                out.append((
                    paths[i],
                    f"is not strictly inside the room{margin}: it reaches {reach:.4g} m from the room centre, "
                    f"the room's free radius is {room.r:.4g} m",
                ))
            for j in range(i):
                cj = cobs[j]
                gap = math.hypot(co.x - cj.x, co.y - cj.y) - co.r - cj.r
                if gap <= 0:
                    out.append((paths[i], f"overlaps {paths[j]}{margin} (gap {gap:.4g} m)"))
        for name, p in points.items():
            if room.signed_distance(p.x, p.y) >= 0:
                out.append((name, f"pose ({p.x:g}, {p.y:g}) is outside the room{margin}"))
        return out
