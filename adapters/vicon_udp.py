"""``vicon_udp`` pose source: Vicon Tracker's "UDP Object Stream" (spec/protocols.md).

Datagram: uint32 frame, uint8 item count, then items ``uint8 id, uint16 size,
payload[size]``; an object item (id 0, size 72) is ``char[24] name, f64×3
translation (mm), f64×3 rotation (rad, Euler XYZ)``, all little-endian.

*Unverified* device behaviour, kept configurable: the Euler convention (we take
R = Rx(rx)·Ry(ry)·Rz(rz) and the yaw of the body x-axis, atan2(R10, R00)), and that an
occluded object is sent as an exact all-zero pose (treated as "not visible").

Every datagram is either parsed or dropped and counted by reason; nothing raises
into the loop.
"""

from __future__ import annotations

import asyncio
import collections
import ipaddress
import math
import socket
import struct
from collections.abc import AsyncIterator
from dataclasses import dataclass

from robotd.config.schema import ConfigError, Node
from robotd.runtime.adapters import AdapterContext, PoseSample
from robotd.runtime.clock import Clock

HEADER = struct.Struct("<IB")
ITEM_HEADER = struct.Struct("<BH")
OBJECT = struct.Struct("<24s6d")  # 72 bytes
OBJECT_ID = 0
FRAME_MOD = 2**32


class ParseError(ValueError):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class ViconObject:
    name: str
    t_mm: tuple[float, float, float]
    r_rad: tuple[float, float, float]


def parse_datagram(data: bytes) -> tuple[int, list[ViconObject]]:
    """Frame number and the tracked objects; other item ids are skipped by size.
    Raises :class:`ParseError` (with a short reason) for anything malformed."""
    if len(data) < HEADER.size:
        raise ParseError("short header")
    frame, count = HEADER.unpack_from(data, 0)
    off = HEADER.size
    objects: list[ViconObject] = []
    for _ in range(count):
        if off + ITEM_HEADER.size > len(data):
            raise ParseError("truncated item header")
        item_id, size = ITEM_HEADER.unpack_from(data, off)
        off += ITEM_HEADER.size
        if off + size > len(data):
            raise ParseError("item size overruns datagram")
        if item_id == OBJECT_ID:
            if size != OBJECT.size:
                raise ParseError("object item of wrong size")
            raw, tx, ty, tz, rx, ry, rz = OBJECT.unpack_from(data, off)
            vals = (tx, ty, tz, rx, ry, rz)
            if not all(math.isfinite(v) for v in vals):
                raise ParseError("non-finite value")
            name = raw.split(b"\0", 1)[0].decode("utf-8", "replace")
            objects.append(ViconObject(name, (tx, ty, tz), (rx, ry, rz)))
        off += size
    if off != len(data):
        raise ParseError("trailing bytes")
    return frame, objects


def yaw_xyz(rx: float, ry: float, rz: float) -> float:
    """Heading of the body x-axis in the horizontal plane for R = Rx·Ry·Rz."""
    cx, sx = math.cos(rx), math.sin(rx)
    cy, sy = math.cos(ry), math.sin(ry)
    cz, sz = math.cos(rz), math.sin(rz)
    r00 = cy * cz
    r10 = cx * sz + sx * sy * cz
    return math.atan2(r10, r00)


def build_datagram(frame: int, objects: list[ViconObject], extra_items: list[tuple[int, bytes]] = ()) -> bytes:
    """The inverse of :func:`parse_datagram` (used by the emitter and the tests)."""
    body = b""
    for o in objects:
        payload = OBJECT.pack(o.name.encode()[:24].ljust(24, b"\0"), *o.t_mm, *o.r_rad)
        body += ITEM_HEADER.pack(OBJECT_ID, len(payload)) + payload
    for item_id, payload in extra_items:
        body += ITEM_HEADER.pack(item_id, len(payload)) + payload
    return HEADER.pack(frame % FRAME_MOD, len(objects) + len(extra_items)) + body


@dataclass(frozen=True)
class MocapTransform:
    """World pose of a mocap point: p_W = R(yaw)·(s·p_M) + (x, y); θ_W = θ_M + yaw."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    scale: float = 0.001  # mm → m

    def apply(self, tx: float, ty: float, th: float) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        px, py = tx * self.scale, ty * self.scale
        return (self.x + c * px - s * py, self.y + s * px + c * py, math.atan2(math.sin(th + self.yaw),
                                                                                math.cos(th + self.yaw)))


class ViconUdpSource(asyncio.DatagramProtocol):
    simulated = False

    def __init__(self, clock: Clock, host: str, port: int, object_name: str, allowed: list, xf: MocapTransform,
                 queue_size: int = 64):
        self.clock = clock
        self.host, self.port = host, port
        self.object_name = object_name
        self.allowed = allowed  # list of ip_network
        self.xf = xf
        self.drops: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self.gaps = 0  # frames missing between consecutive accepted ones
        self.last_frame: int | None = None
        self._q: asyncio.Queue[PoseSample] = asyncio.Queue(queue_size)
        self.transport: asyncio.DatagramTransport | None = None
        self.bound: tuple[str, int] | None = None
        self.opened = asyncio.Event()  # set once bound: an emitter can learn the port

    # --- asyncio protocol -------------------------------------------------------
    def datagram_received(self, data: bytes, addr) -> None:  # noqa: ANN001
        t = self.clock.now()
        try:
            ip = ipaddress.ip_address(addr[0])
        except ValueError:
            self.drops["bad source address"] += 1
            return
        if not any(ip in net for net in self.allowed):
            self.drops["source not allowed"] += 1
            return
        try:
            frame, objects = parse_datagram(data)
        except ParseError as e:
            self.drops[e.reason] += 1
            return
        obj = next((o for o in objects if o.name == self.object_name), None)
        if obj is None:
            self.drops["object not in frame"] += 1
            return
        if obj.t_mm == (0.0, 0.0, 0.0) and obj.r_rad == (0.0, 0.0, 0.0):
            self.drops["not visible (all-zero pose)"] += 1
            return
        if self.last_frame is not None:
            ahead = (frame - self.last_frame) % FRAME_MOD
            if ahead == 0:
                self.drops["duplicate frame"] += 1
                return
            if ahead >= FRAME_MOD // 2:
                self.drops["stale (reordered) frame"] += 1
                return
            self.gaps += ahead - 1
        self.last_frame = frame
        x, y, th = self.xf.apply(obj.t_mm[0], obj.t_mm[1], yaw_xyz(*obj.r_rad))
        sample = PoseSample(t, x, y, th)
        if self._q.full():  # the loop only wants the newest
            self._q.get_nowait()
            self.drops["queue overflow (older pose superseded)"] += 1
        self._q.put_nowait(sample)
        self.accepted += 1

    def error_received(self, exc: Exception) -> None:
        self.drops[f"socket error: {type(exc).__name__}"] += 1

    # --- PoseSource ---------------------------------------------------------------
    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        fam = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        self.transport, _ = await loop.create_datagram_endpoint(lambda: self, local_addr=(self.host, self.port),
                                                                family=fam)
        self.bound = self.transport.get_extra_info("sockname")[:2]
        self.opened.set()

    async def poses(self) -> AsyncIterator[PoseSample]:
        while True:
            yield await self._q.get()

    async def close(self) -> None:
        if self.transport is not None:
            self.transport.close()

    def diagnostics(self) -> dict:
        return {"accepted": self.accepted, "frame_gaps": self.gaps, "dropped": dict(self.drops)}


def parse_hostport(text: str, path: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    try:
        if not sep:
            raise ValueError
        ipaddress.ip_address(host)
        p = int(port)
        if not 0 <= p <= 65535:
            raise ValueError
    except ValueError:
        raise ConfigError(path, f"expected HOST:PORT with a numeric IP, e.g. 127.0.0.1:51001; got {text!r}") from None
    return host, p


def create_source(opts: Node, ctx: AdapterContext) -> ViconUdpSource:
    host, port = parse_hostport(opts.string("bind", "127.0.0.1:51001"), f"{opts.path}.bind")
    name = opts.string("object")
    if len(name.encode()) > 24:
        raise ConfigError(f"{opts.path}.object", "Vicon object names are at most 24 bytes")
    allowed_raw = opts.raw("allow_from", ["127.0.0.0/8", "::1/128"])
    if not isinstance(allowed_raw, list) or not allowed_raw:
        raise ConfigError(f"{opts.path}.allow_from", "expected a non-empty list of addresses or networks")
    allowed = []
    for i, a in enumerate(allowed_raw):
        try:
            allowed.append(ipaddress.ip_network(str(a), strict=False))
        except ValueError:
            raise ConfigError(f"{opts.path}.allow_from[{i}]", f"not an IP address or network: {a!r}") from None
    t = opts.section("mocap_to_world")
    xf = MocapTransform(t.number("x", 0.0), t.number("y", 0.0), math.radians(t.number("yaw_deg", 0.0)),
                        t.number("scale", 0.001, gt=0))
    t.done()
    return ViconUdpSource(ctx.clock, host, port, name, allowed, xf)
