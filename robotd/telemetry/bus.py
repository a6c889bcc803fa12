"""The Zenoh session of a daemon and its publishers.

Safe by default (spec/telemetry.md): multicast scouting is always switched off, the
session listens on loopback only unless the config says otherwise, and nothing here
ever names a non-loopback address. A lab network uses ``telemetry.zenoh_config``: a
Zenoh JSON5 config file (authentication, TLS, access control) that robotd loads first
and then only overrides scouting, mode and endpoints it was given explicitly.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

PREFIX = "robotd"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"  # Zenoh's usual port, loopback only: the local CLI finds it


@dataclass(frozen=True)
class BusSettings:
    enabled: bool = True
    mode: str = "peer"  # peer | client | router
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # daemons default to DEFAULT_ENDPOINT via the config
    connect: tuple[str, ...] = ()
    zenoh_config: str | None = None  # path to a Zenoh JSON5 config (auth, ACL, TLS)
    record: bool = True
    log_dir: str = "logs"
    queue_size: int = 10000
    foxglove: str | None = None  # HOST:PORT of the live Foxglove WebSocket server (robotd/telemetry/foxglove.py)


def zenoh_config(s: BusSettings) -> zenoh.Config:
    conf = zenoh.Config.from_file(s.zenoh_config) if s.zenoh_config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(s.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    if s.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(s.listen)))
    if s.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
    return conf


class BusError(RuntimeError):
    pass


def open_session(s: BusSettings) -> zenoh.Session:
    try:
        return zenoh.open(zenoh_config(s))
    except zenoh.ZError as e:
        where = ", ".join(s.listen) if s.listen else ", ".join(s.connect)
        raise BusError(f"cannot open the Zenoh session ({s.mode}, {where}): {str(e).split(' at ')[0]}") from None


# One encoder for every message: msgspec's JSON encoder is ~6x faster than json.dumps and is
# what keeps telemetry's share of the control tick small (bench/bench_telemetry.py).
encode = msgspec.json.Encoder().encode


def key(robot_id: str, stream: str) -> str:
    return f"{PREFIX}/{robot_id}/{stream}"


def wall_attachment(t_wall: float) -> bytes:
    """The sender's wall-clock time (ns) travels as the sample's attachment: MCAP publish_time."""
    return struct.pack("<q", int(t_wall * 1e9))


def read_wall_attachment(att) -> int | None:  # noqa: ANN001 — a zenoh ZBytes or None
    if att is None:
        return None
    b = att.to_bytes()
    return struct.unpack("<q", b)[0] if len(b) == 8 else None


class Bus:
    """Publishes dicts as JSON under robotd/<robot_id>/<stream>."""

    def __init__(self, session: zenoh.Session, robot_id: str):
        self.session = session
        self.robot_id = robot_id
        self._pubs: dict[str, Any] = {}
        self.published = 0

    def publish(self, stream: str, msg: dict, t_wall: float | None = None) -> None:
        pub = self._pubs.get(stream)
        if pub is None:
            pub = self._pubs[stream] = self.session.declare_publisher(key(self.robot_id, stream))
        pub.put(encode(msg), attachment=wall_attachment(t_wall or time.time()))
        self.published += 1

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()
