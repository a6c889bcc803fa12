"""The one encoding: JSON, with a JSON Schema per stream stored in every MCAP file.

Pose and scene use Foxglove's well-known schemas (``foxglove.PoseInFrame``,
``foxglove.SceneUpdate``) so a log opens in Foxglove with no configuration. The documents
below are written here; for the ``foxglove.*`` types they list every field of Foxglove's
official definition and require all of them, as Foxglove's JSON schemas do
(tests/test_foxglove_schemas.py checks that against the descriptors foxglove-sdk ships).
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
config                    robotd.MissionConfig    as each mission starts, then 1 Hz: config
                                                  (YAML) and goal; recorders store it as metadata
room                      foxglove.SceneUpdate    in a room, 10 Hz: the robot's footprint at its
                                                  pose, the peers' discs as it sees them
========================  ======================  =====================================
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import fastjsonschema

NUM = {"type": "number"}
INT = {"type": "integer"}
STR = {"type": "string"}


def obj(title: str, props: dict[str, Any], required: list[str] | None = None) -> dict:
    d: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    if required:
        d["required"] = required
    return d


def fox(title: str, props: dict[str, Any]) -> dict:
    """A Foxglove well-known type: as in Foxglove's official JSON schemas, every field is required."""
    return obj(title, props, list(props))


def arr(items: dict) -> dict:
    return {"type": "array", "items": items}


BOOL = {"type": "boolean"}
TIME = obj("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                       "maximum": 999999999}}, ["sec", "nsec"])
DURATION = obj("duration", {"sec": INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
               ["sec", "nsec"])
VECTOR3 = fox("foxglove.Vector3", {"x": NUM, "y": NUM, "z": NUM})
QUATERNION = fox("foxglove.Quaternion", {"x": NUM, "y": NUM, "z": NUM, "w": NUM})
POSE = fox("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
COLOR = fox("foxglove.Color", {"r": NUM, "g": NUM, "b": NUM, "a": NUM})
POINT3 = fox("foxglove.Point3", {"x": NUM, "y": NUM, "z": NUM})
LINE = fox("foxglove.LinePrimitive", {
    "type": {"enum": [0, 1, 2], "description": "0 line strip, 1 line loop, 2 line list"},
    "pose": POSE, "thickness": NUM, "scale_invariant": BOOL, "points": arr(POINT3), "color": COLOR,
    "colors": arr(COLOR), "indices": arr({"type": "integer", "minimum": 0}),
})
ARROW = fox("foxglove.ArrowPrimitive", {"pose": POSE, "shaft_length": NUM, "shaft_diameter": NUM,
                                        "head_length": NUM, "head_diameter": NUM, "color": COLOR})
CUBE = fox("foxglove.CubePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
SPHERE = fox("foxglove.SpherePrimitive", {"pose": POSE, "size": VECTOR3, "color": COLOR})
CYLINDER = fox("foxglove.CylinderPrimitive", {"pose": POSE, "size": VECTOR3, "bottom_scale": NUM, "top_scale": NUM,
                                              "color": COLOR})
TRIANGLES = fox("foxglove.TriangleListPrimitive", {"pose": POSE, "points": arr(POINT3), "color": COLOR,
                                                   "colors": arr(COLOR),
                                                   "indices": arr({"type": "integer", "minimum": 0})})
TEXT = fox("foxglove.TextPrimitive", {"pose": POSE, "billboard": BOOL, "font_size": NUM, "scale_invariant": BOOL,
                                      "color": COLOR, "text": STR})
MODEL = fox("foxglove.ModelPrimitive", {"pose": POSE, "scale": VECTOR3, "color": COLOR, "override_color": BOOL,
                                        "url": STR, "media_type": STR,
                                        "data": {"type": "string", "contentEncoding": "base64"}})
ENTITY = fox("foxglove.SceneEntity", {
    "timestamp": TIME, "frame_id": STR, "id": STR, "lifetime": DURATION, "frame_locked": BOOL,
    "metadata": arr(fox("foxglove.KeyValuePair", {"key": STR, "value": STR})),
    "arrows": arr(ARROW), "cubes": arr(CUBE), "spheres": arr(SPHERE), "cylinders": arr(CYLINDER),
    "lines": arr(LINE), "triangles": arr(TRIANGLES), "texts": arr(TEXT), "models": arr(MODEL),
})
SCENE_UPDATE = fox("foxglove.SceneUpdate", {
    "deletions": arr(fox("foxglove.SceneEntityDeletion", {"timestamp": TIME, "type": {"enum": [0, 1]}, "id": STR})),
    "entities": arr(ENTITY),
})
POSE_IN_FRAME = fox("foxglove.PoseInFrame", {"timestamp": TIME, "frame_id": STR, "pose": POSE})

POSE2 = obj("robotd.Pose2D", {"t": NUM, "x": NUM, "y": NUM, "theta": NUM}, ["t", "x", "y", "theta"])
TICK = obj("robotd.Tick", {"t": {**NUM, "description": "mission time, s (daemon clock)"},
                           "k": INT, "lateness_ms": NUM, "compute_ms": NUM,
                           "pose_age_ms": {"type": ["number", "null"]}, "state": STR, "commanded": {"type": "boolean"}},
           ["t", "k", "state", "commanded"])
COMMAND = obj("robotd.Command", {
    "t": NUM, "k": INT, "pose": POSE2,
    "heading_error_deg": {**NUM, "description": "θ − θ_goal, wrapped to (−180°, 180°]: for live plots"},
    "phi": NUM, "s_d": NUM, "F": {"type": "array", "items": NUM}, "theta_d": NUM, "sigma": INT,
    "v_raw": NUM, "omega_raw": NUM, "v": NUM, "omega": NUM,
    "v_limited": {**NUM, "description": "after the limits, before a safety monitor shaped it (speed is earned); "
                                        "present only when one did"},
    "omega_limited": NUM,
    "prev": {"type": "array", "items": NUM, "minItems": 2, "maxItems": 2,
             "description": "the command before, as the limits saw it"},
}, ["t", "k", "pose", "v_raw", "omega_raw", "v", "omega", "prev"])
MISSION = obj("robotd.Mission", {"t": NUM, "state": STR, "reason": STR, "detail": STR,
                                 "goal": {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3,
                                          "description": "x, y (m), θ (deg)"},
                                 # on the final state: what the run's summary reports, judged on one pose
                                 "final_pose": obj("robotd.FinalPose", {"x": NUM, "y": NUM, "theta_deg": NUM},
                                                   ["x", "y", "theta_deg"]),
                                 "position_error_m": NUM, "heading_error_deg": NUM}, ["t", "state"])
LOOP_STATS = obj("robotd.LoopStats", {
    "t": NUM, "rate_hz": {**NUM, "description": "mean tick rate since the mission started"}, "ticks": INT,
    "lateness_p50_ms": {**NUM, "description": "over the ticks since the previous loop message (~1 s)"},
    "lateness_p99_ms": {**NUM, "description": "idem"}, "lateness_max_ms": {**NUM, "description": "idem"},
    "overruns": INT}, ["t", "ticks"])
STATUS = obj("robotd.Status", {"robot": STR, "state": STR, "goal": {"type": ["array", "null"]}, "missions": INT,
                               "refusals": INT, "last": {"type": ["object", "null"]}}, ["robot", "state"])
MISSION_CONFIG = obj("robotd.MissionConfig", {
    "t": NUM, "robot": STR, "mission": {"type": "integer", "minimum": 1}, "kind": {"enum": ["run", "sim"]},
    "goal": {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3, "description": "x, y (m), θ (rad)"},
    "rate_hz": NUM, "config": {"type": "string", "description": "the config, YAML"}, "path": STR,
}, ["t", "robot", "mission", "kind", "goal", "rate_hz", "config"])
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
    "config": MISSION_CONFIG,
    "room": SCENE_UPDATE,
}


def schema_for(stream: str) -> dict:
    """The schema of a stream; unknown streams (a third party's) get an open object schema."""
    return STREAMS.get(stream, obj(f"robotd.{stream.replace('/', '_')}", {}))


_validators: dict[str, Callable[[Any], Any]] = {}  # by schema title


def validator(stream: str) -> Callable[[Any], Any]:
    schema = schema_for(stream)
    v = _validators.get(schema["title"])
    if v is None:
        v = _validators[schema["title"]] = fastjsonschema.compile(schema)
    return v


def compile_all() -> None:
    """Compile every stream's validator now (SceneUpdate's takes ~0.1 s): a daemon does it before
    its loop starts, not on the recorder's thread in the middle of the first ticks."""
    for stream in STREAMS:
        validator(stream)


def valid(stream: str, msg: Any) -> bool:
    """Whether a decoded message matches its stream's schema (compiled once per schema)."""
    v = validator(stream)
    try:
        v(msg)
    except fastjsonschema.JsonSchemaException:
        return False
    return True
