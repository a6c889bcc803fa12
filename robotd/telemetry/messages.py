"""Builders for the messages of robotd/telemetry/schemas.py."""

from __future__ import annotations

import math

from robotd.control.world import Pose, World

FRAME = "world"


def stamp(t_wall: float) -> dict:
    sec = int(t_wall)
    return {"sec": sec, "nsec": min(999_999_999, int(round((t_wall - sec) * 1e9)))}


def _pose(x: float, y: float, theta: float) -> dict:
    return {"position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}}


def pose_in_frame(x: float, y: float, theta: float, t_wall: float) -> dict:
    return {"timestamp": stamp(t_wall), "frame_id": FRAME, "pose": _pose(x, y, theta)}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _loop(points, color: dict, thickness: float) -> dict:
    return {"type": 1, "pose": _pose(0, 0, 0), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points],
            "color": color, "colors": [], "indices": []}


# Foxglove's official SceneEntity schema requires every primitive array, empty or not.
PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def _entity(eid: str, t_wall: float, **prims) -> dict:
    return {"timestamp": stamp(t_wall), "frame_id": FRAME, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], **{k: prims.get(k, []) for k in PRIMITIVES}}


def scene_update(world: World, goal: Pose, t_wall: float) -> dict:
    """Room, obstacles (true outlines, and the C-space ones when the robot has a radius), goal frame."""
    ents = [_entity("room", t_wall, lines=[_loop(world.room.boundary(128), _color(0, 0, 0), 0.02)])]
    for i, o in enumerate(world.obstacles):
        ents.append(_entity(f"obstacle/{i}", t_wall, lines=[_loop(o.boundary(64), _color(0.5, 0.5, 0.5), 0.02)]))
    if world.robot_radius > 0:
        ents.append(_entity("c-space", t_wall, lines=[_loop(s.boundary(64), _color(0.3, 0.3, 0.3, 0.5), 0.005)
                                                      for s in (world.c_room, *world.c_obstacles)]))
    ents.append(_entity("goal", t_wall, arrows=[{"pose": _pose(goal.x, goal.y, goal.theta), "shaft_length": 0.15,
                                                 "shaft_diameter": 0.02, "head_length": 0.05, "head_diameter": 0.05,
                                                 "color": _color(1, 0, 0)}]))
    return {"deletions": [], "entities": ents}


def room_update(robot_id: str, x: float, y: float, radius: float, discs, t_wall: float) -> dict:  # noqa: ANN001
    """A robot in a room (the ``room`` stream): its footprint at its pose (blue), and each peer's disc
    as this robot's field and envelope see it — both footprints + margin + stale growth, around the
    peer's last pose (orange). Every robot's goal is in its own ``scene``."""
    circle = [(math.cos(2 * math.pi * k / 32), math.sin(2 * math.pi * k / 32)) for k in range(32)]
    foot = [(x + radius * c, y + radius * s) for c, s in circle]
    ents = [_entity(f"{robot_id}/footprint", t_wall, lines=[_loop(foot, _color(0.12, 0.47, 0.71), 0.01)])]
    ents.append(_entity(f"{robot_id}/peers", t_wall, lines=[
        _loop([(d.x + d.radius * c, d.y + d.radius * s) for c, s in circle], _color(1.0, 0.5, 0.05, 0.8), 0.006)
        for d in discs]))
    return {"deletions": [], "entities": ents}


def pose_from_frame(msg: object) -> tuple[float, float, float, float] | None:
    """(x, y, θ, wall time) of a :func:`pose_in_frame` message as another daemon published it (the
    peer tracker reads ``robotd/<peer>/pose/filtered`` with it); None for anything that is not one
    (a missing field, a non-finite number, a quaternion that is not a rotation): a hostile or
    garbled sample is dropped, never read as a pose at the origin."""
    from robotd.telemetry.quaternion import quaternion_yaw

    try:
        ts, p = msg["timestamp"], msg["pose"]  # type: ignore[index]
        pos, q = p["position"], p["orientation"]
        x, y = float(pos["x"]), float(pos["y"])
        t_wall = float(ts["sec"]) + float(ts["nsec"]) * 1e-9
        th = quaternion_yaw(float(q["x"]), float(q["y"]), float(q["z"]), float(q["w"]))
    except (KeyError, TypeError, ValueError, OverflowError):
        return None
    if th is None or not all(math.isfinite(v) for v in (x, y, t_wall)):
        return None
    return x, y, th, t_wall
