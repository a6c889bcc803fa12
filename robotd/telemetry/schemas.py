"""The one encoding: JSON, with a JSON Schema per stream stored in every MCAP file.

Pose and scene use the *names and field layout* of Foxglove's well-known schemas
(``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``) so a log opens in Foxglove with no
configuration; the schema documents below are written here and cover the fields we send.
Streams (key ``robotd/<robot_id>/<stream>``):

========================  ======================  =====================================
stream                    schema                  when
========================  ======================  =====================================
pose/raw                  foxglove.PoseInFrame    every pose from the source
pose/filtered             foxglove.PoseInFrame    every pose the outlier gate accepts
pose/rejected             foxglove.PoseInFrame    every pose it rejects
scene                     foxglove.SceneUpdate    at start, then 1 Hz: room, obstacles, goal
tick                      robotd.Tick             every tick: timing, state
cmd                       robotd.Command          every tick that commands: pose used,
                                                  field at it, command before/after limits
mission                   robotd.Mission          on every state change
loop                      robotd.LoopStats        1 Hz
diagnostics               robotd.Diagnostics      events and 1 Hz counters
status                    robotd.Status           1 Hz from `robotd serve` (idle or not)
========================  ======================  =====================================
"""

from __future__ import annotations

from typing import Any

NUM = {"type": "number"}
INT = {"type": "integer"}
STR = {"type": "string"}


def obj(title: str, props: dict[str, Any], required: list[str] | None = None) -> dict:
    d: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    if required:
        d["required"] = required
    return d


TIME = obj("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                       "maximum": 999999999}}, ["sec", "nsec"])
DURATION = obj("duration", {"sec": INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}})
VECTOR3 = obj("foxglove.Vector3", {"x": NUM, "y": NUM, "z": NUM}, ["x", "y", "z"])
QUATERNION = obj("foxglove.Quaternion", {"x": NUM, "y": NUM, "z": NUM, "w": NUM}, ["x", "y", "z", "w"])
POSE = obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION}, ["position", "orientation"])
COLOR = obj("foxglove.Color", {"r": NUM, "g": NUM, "b": NUM, "a": NUM}, ["r", "g", "b", "a"])
POINT3 = obj("foxglove.Point3", {"x": NUM, "y": NUM, "z": NUM}, ["x", "y", "z"])
LINE = obj("foxglove.LinePrimitive", {
    "type": {"enum": [0, 1, 2], "description": "0 line strip, 1 line loop, 2 line list"},
    "pose": POSE, "thickness": NUM, "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": POINT3}, "color": COLOR,
    "colors": {"type": "array", "items": COLOR}, "indices": {"type": "array", "items": INT},
}, ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"])
ARROW = obj("foxglove.ArrowPrimitive", {"pose": POSE, "shaft_length": NUM, "shaft_diameter": NUM,
                                        "head_length": NUM, "head_diameter": NUM, "color": COLOR})
ENTITY = obj("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": STR, "id": STR, "lifetime": DURATION, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": obj("foxglove.KeyValuePair", {"key": STR, "value": STR})},
    "arrows": {"type": "array", "items": ARROW}, "lines": {"type": "array", "items": LINE},
}, ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata"])
SCENE_UPDATE = obj("foxglove.SceneUpdate", {
    "deletions": {"type": "array", "items": obj("foxglove.SceneEntityDeletion", {"timestamp": TIME,
                                                                                 "type": {"enum": [0, 1]},
                                                                                 "id": STR})},
    "entities": {"type": "array", "items": ENTITY},
}, ["deletions", "entities"])
POSE_IN_FRAME = obj("foxglove.PoseInFrame", {"timestamp": TIME, "frame_id": STR, "pose": POSE},
                    ["timestamp", "frame_id", "pose"])

POSE2 = obj("robotd.Pose2D", {"t": NUM, "x": NUM, "y": NUM, "theta": NUM}, ["t", "x", "y", "theta"])
TICK = obj("robotd.Tick", {"t": {**NUM, "description": "mission time, s (daemon clock)"},
                           "k": INT, "lateness_ms": NUM, "compute_ms": NUM,
                           "pose_age_ms": {"type": ["number", "null"]}, "state": STR, "commanded": {"type": "boolean"}},
           ["t", "k", "state", "commanded"])
COMMAND = obj("robotd.Command", {
    "t": NUM, "k": INT, "pose": POSE2,
    "phi": NUM, "s_d": NUM, "F": {"type": "array", "items": NUM}, "theta_d": NUM, "sigma": INT,
    "v_raw": NUM, "omega_raw": NUM, "v": NUM, "omega": NUM,
    "prev": {"type": "array", "items": NUM, "description": "the command before, as the limits saw it"},
}, ["t", "k", "pose", "v_raw", "omega_raw", "v", "omega", "prev"])
MISSION = obj("robotd.Mission", {"t": NUM, "state": STR, "reason": STR, "detail": STR,
                                 "goal": {"type": "array", "items": NUM}}, ["t", "state"])
LOOP_STATS = obj("robotd.LoopStats", {"t": NUM, "rate_hz": NUM, "ticks": INT, "lateness_p50_ms": NUM,
                                      "lateness_p99_ms": NUM, "lateness_max_ms": NUM, "overruns": INT})
STATUS = obj("robotd.Status", {"robot": STR, "state": STR, "goal": {"type": ["array", "null"]}, "missions": INT,
                               "refusals": INT, "last": {"type": ["object", "null"]}}, ["robot", "state"])
DIAGNOSTICS = obj("robotd.Diagnostics", {"t": NUM, "event": STR, "counters": {"type": "object"}}, ["t"])

STREAMS: dict[str, dict] = {
    "pose/raw": POSE_IN_FRAME,
    "pose/filtered": POSE_IN_FRAME,
    "pose/rejected": POSE_IN_FRAME,
    "scene": SCENE_UPDATE,
    "tick": TICK,
    "cmd": COMMAND,
    "mission": MISSION,
    "loop": LOOP_STATS,
    "diagnostics": DIAGNOSTICS,
    "status": STATUS,
}


def schema_for(stream: str) -> dict:
    """The schema of a stream; unknown streams (a third party's) get an open object schema."""
    return STREAMS.get(stream, obj(f"robotd.{stream.replace('/', '_')}", {}))
