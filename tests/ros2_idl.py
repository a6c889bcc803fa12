"""Standard ROS 2 messages written out for pycdr2 from their .msg definitions (Jazzy): a CDR decoder
that shares nothing with rosbags, robotd's encoder. No `from __future__ import annotations`: pycdr2
reads the field types at run time.

Each message is one line: its ROS type name and its fields in .msg order, made into the same
``@dataclass class Name(IdlStruct, typename=…)`` pycdr2's docs show, by :func:`message`."""

import types
from dataclasses import dataclass

from pycdr2 import IdlStruct
from pycdr2.types import float32, float64, int32, sequence, uint8, uint32


def message(typename: str, **fields: object) -> type:
    """``@dataclass class <Name>(IdlStruct, typename=typename)`` with ``fields`` (name → pycdr2 type,
    in the .msg's order) as its annotated fields."""
    name = typename.rsplit("/", 1)[1]
    cls = types.new_class(name, (IdlStruct,), {"typename": typename},
                          lambda ns: ns.update(__annotations__=dict(fields), __module__=__name__))
    return dataclass(cls)


XYZ = {"x": float64, "y": float64, "z": float64}
SEC_NANOSEC = {"sec": int32, "nanosec": uint32}
RGBA = {"r": float32, "g": float32, "b": float32, "a": float32}

Time = message("builtin_interfaces/msg/Time", **SEC_NANOSEC)
Duration = message("builtin_interfaces/msg/Duration", **SEC_NANOSEC)
Header = message("std_msgs/msg/Header", stamp=Time, frame_id=str)
ColorRGBA = message("std_msgs/msg/ColorRGBA", **RGBA)
Vector3 = message("geometry_msgs/msg/Vector3", **XYZ)
Point = message("geometry_msgs/msg/Point", **XYZ)
Quaternion = message("geometry_msgs/msg/Quaternion", **XYZ, w=float64)
Twist = message("geometry_msgs/msg/Twist", linear=Vector3, angular=Vector3)
TwistStamped = message("geometry_msgs/msg/TwistStamped", header=Header, twist=Twist)
Pose = message("geometry_msgs/msg/Pose", position=Point, orientation=Quaternion)
PoseStamped = message("geometry_msgs/msg/PoseStamped", header=Header, pose=Pose)
CompressedImage = message("sensor_msgs/msg/CompressedImage", header=Header, format=str, data=sequence[uint8])
UVCoordinate = message("visualization_msgs/msg/UVCoordinate", u=float32, v=float32)
MeshFile = message("visualization_msgs/msg/MeshFile", filename=str, data=sequence[uint8])
Marker = message(
    "visualization_msgs/msg/Marker",
    header=Header, ns=str, id=int32, type=int32, action=int32, pose=Pose, scale=Vector3, color=ColorRGBA,
    lifetime=Duration, frame_locked=bool, points=sequence[Point], colors=sequence[ColorRGBA],
    texture_resource=str, texture=CompressedImage, uv_coordinates=sequence[UVCoordinate], text=str,
    mesh_resource=str, mesh_file=MeshFile, mesh_use_embedded_materials=bool,
)
MarkerArray = message("visualization_msgs/msg/MarkerArray", markers=sequence[Marker])
