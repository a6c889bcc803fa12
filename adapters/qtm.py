"""``qtm`` pose source: Qualisys Track Manager's real-time server, through Qualisys's own asyncio
SDK ``qtm-rt`` (TCP, little-endian port 22223 by default).

Connect, ask for the 6DOF body names (``getparameters 6d``: bodies are numbered in the order the
XML lists them), stream ``6d`` frames (position in mm, 3×3 rotation matrix, column by column as
the SDK's examples read it); the body is chosen by ``body`` (its name in QTM). QTM's frame
timestamp (µs) is the outlier gate's clock and its frame number orders the stream. A body QTM does
not see is sent as NaN: not visible. The heading is the yaw of the body's x axis, Z up (QTM's
default), then ``mocap_to_world`` as in ``vicon_udp`` (scale 0.001: mm → m).

Connection lost (QTM closed, network, a stream the SDK cannot parse) → no poses: the loop's stale
pose rule holds the wheels; the source reconnects with backoff (0.25 s doubling to 4 s) and the
mission resumes. Every frame is used or dropped and counted by reason; a malformed stream is
counted and ends that connection (TCP cannot resynchronise), never a traceback.
"""

from __future__ import annotations

import asyncio
import collections
import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import AsyncIterator

import qtm_rt
from qtm_rt.packet import QRTComponentType, QRTPacketType
from qtm_rt.protocol import QTMProtocol
from qtm_rt.receiver import Receiver

from robotd.config.schema import Node
from robotd.runtime.adapters import AdapterContext, PoseSample
from robotd.runtime.clock import Clock
from robotd_adapters.background import end_task, queued_poses
from robotd_adapters.vicon_udp import (
    NAMES_KEPT,
    FramedPose,
    FrameOrder,
    MocapTransform,
    offer_newest,
    parse_hostport,
    read_mocap_transform,
)

RT_VERSION = "1.25"  # the RT protocol version qtm-rt speaks by default
BACKOFF_S = (0.25, 4.0)
CONNECT_TIMEOUT_S = 2.0


MAX_PACKET = 1 << 20  # bytes; a larger size field is a corrupt stream, not a frame
_HEADER = struct.Struct("<II")
_DATA_HEAD = struct.Struct("<qII")


class _CheckedReceiver(Receiver):
    """qtm-rt's packet splitter with the checks a hostile stream needs before its decoder runs:
    a size field below the header or above MAX_PACKET cannot be framed (the connection is closed and
    counted: TCP cannot resynchronise); a data packet whose components do not tile it, or any packet
    the SDK's decoder raises on, is dropped and counted by reason and the stream goes on."""

    def __init__(self, handlers, source: QtmSource, close) -> None:  # noqa: ANN001
        super().__init__(handlers)
        self.source, self.close = source, close

    def data_received(self, data: bytes) -> None:
        buf = self._received_data + data
        off = 0
        while len(buf) - off >= _HEADER.size:
            size, _ = _HEADER.unpack_from(buf, off)
            if not _HEADER.size <= size <= MAX_PACKET:
                self.source.drops["packet size field out of range: reconnecting"] += 1
                self._received_data = b""
                self.close()
                return
            off += size
        self._received_data = b""
        super().data_received(buf)

    def _parse_received(self, data, type_) -> None:  # noqa: ANN001
        why = _data_problem(data) if type_ == QRTPacketType.PacketData.value else None
        if why is None and type_ not in _TYPES:
            why = "unknown packet type"
        if why is not None:
            self.source.drops[why] += 1
            return
        try:
            super()._parse_received(data, type_)
        except Exception as e:  # noqa: BLE001 — whatever the SDK raised on a hostile packet
            self.source.drops[f"malformed packet ({type(e).__name__})"] += 1


_TYPES = {t.value for t in QRTPacketType}


def _data_problem(data: bytes) -> str | None:
    """Why a data packet's components do not tile it (the SDK's decoder would loop or overrun)."""
    if len(data) < _DATA_HEAD.size:
        return "truncated data packet"
    _, _, count = _DATA_HEAD.unpack_from(data, 0)
    off = _DATA_HEAD.size
    for _ in range(count):
        if off + _HEADER.size > len(data):
            return "component count overruns packet"
        size, _ = _HEADER.unpack_from(data, off)
        if size < _HEADER.size or off + size > len(data):
            return "component size overruns packet"
        off += size
    return None


class _GuardedProtocol(QTMProtocol):
    """qtm-rt's protocol with :class:`_CheckedReceiver` as its packet splitter."""

    def __init__(self, source: QtmSource, **kw) -> None:  # noqa: ANN003
        super().__init__(**kw)
        self._receiver = _CheckedReceiver(self._handlers, source, self._close)

    def _close(self) -> None:
        if self.transport is not None:
            self.transport.close()


def body_names(xml_text: bytes | str) -> list[str]:
    """Names of the 6DOF bodies in QTM's parameters XML, in their streaming order."""
    root = ET.fromstring(xml_text)
    return [(n.text or "") for n in root.findall("./The_6D/Body/Name")]


def yaw_of_matrix(m: tuple[float, ...]) -> float:
    """Heading of the body x axis (first column of R; QTM sends R column by column), Z up."""
    return math.atan2(m[1], m[0])


class QtmSource:
    simulated = False

    def __init__(self, clock: Clock, host: str, port: int, body: str, xf: MocapTransform,
                 field: str = "pose_source", resync_frames: int = 5, queue_size: int = 64):
        self.clock, self.host, self.port, self.body, self.xf, self.field = clock, host, port, body, xf, field
        self.drops: collections.Counter[str] = collections.Counter()
        self.order = FrameOrder(1000, resync_frames)
        self.accepted = 0
        self.frames = 0
        self.connects = 0
        self.connected = False
        self.names: list[str] = []
        self.index: int | None = None
        self._q: asyncio.Queue[PoseSample] = asyncio.Queue(queue_size)
        self._task: asyncio.Task | None = None
        self._conn: qtm_rt.QRTConnection | None = None
        self._lost = asyncio.Event()
        self.opened = asyncio.Event()
        self.last_error = ""

    # --- connection ------------------------------------------------------------------------------------
    async def _connect(self) -> qtm_rt.QRTConnection | None:
        loop = asyncio.get_running_loop()

        def proto() -> QTMProtocol:
            return _GuardedProtocol(self, loop=loop, on_disconnect=lambda exc: self._lost.set())

        try:
            transport, protocol = await asyncio.wait_for(loop.create_connection(proto, self.host, self.port),
                                                         CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as e:
            self.last_error = f"{type(e).__name__}: {e}"
            return None
        try:
            await asyncio.wait_for(protocol.set_version(RT_VERSION), CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, qtm_rt.QRTCommandException) as e:
            transport.close()  # connected but no handshake: the reconnect loop must not leak a socket per try
            self.last_error = f"{type(e).__name__}: {e}"
            return None
        return qtm_rt.QRTConnection(protocol, timeout=CONNECT_TIMEOUT_S)

    async def _session(self, conn: qtm_rt.QRTConnection) -> None:
        xml = await conn.get_parameters(parameters=["6d"])
        try:
            self.names = body_names(xml)
        except ET.ParseError:
            self.drops["unreadable 6d parameters XML"] += 1
            self.names = []
        self.index = self.names.index(self.body) if self.body in self.names else None
        if self.index is None:
            self.drops["body not in QTM's 6DOF bodies"] += 1
            await asyncio.sleep(1.0)  # QTM may not have the body defined yet; ask again
            return
        await conn.stream_frames(frames="allframes", components=["6d"], on_packet=self._packet)
        self.connected = True
        await self._lost.wait()

    async def _run(self) -> None:
        delay = BACKOFF_S[0]
        while True:
            self._lost.clear()
            self.connects += 1
            conn = await self._connect()
            if conn is not None:
                self._conn = conn
                try:
                    await self._session(conn)
                    delay = BACKOFF_S[0]
                except (TimeoutError, qtm_rt.QRTCommandException, OSError) as e:
                    self.last_error = f"{type(e).__name__}: {e}"
                    self.drops["QTM did not answer a request: reconnecting"] += 1
                finally:
                    self.connected = False
                    if conn.has_transport():
                        conn.disconnect()
                    self._conn = None
            await asyncio.sleep(delay)
            delay = min(delay * 2, BACKOFF_S[1])

    # --- frames ----------------------------------------------------------------------------------------
    def _packet(self, packet) -> None:  # noqa: ANN001 — a qtm_rt.QRTPacket
        t = self.clock.now()
        self.frames += 1
        try:
            if QRTComponentType.Component6d not in packet.components:
                self.drops["frame without 6D component"] += 1
                return
            info, bodies = packet.get_6d()
            ts, number = packet.timestamp, packet.framenumber
        except Exception as e:  # noqa: BLE001 — the SDK's decoder on a hostile frame
            self.drops[f"malformed 6D frame ({type(e).__name__})"] += 1
            return
        if self.index is None or self.index >= len(bodies):
            self.drops["body not in frame"] += 1
            return
        pos, rot = bodies[self.index]
        vals = (pos.x, pos.y, pos.z, *rot.matrix)
        if not all(math.isfinite(v) for v in vals):
            self.drops["not visible (NaN pose)"] += 1
            return
        why = self.order.admit(number)
        if why is not None:
            self.drops[why] += 1
            return
        x, y, th = self.xf.apply(pos.x, pos.y, yaw_of_matrix(rot.matrix))
        offer_newest(self._q, FramedPose(t, x, y, th, ts * 1e-6, frame=number), self.drops)
        self.accepted += 1

    def gate_verdict(self, sample: PoseSample, accepted: bool) -> None:
        if isinstance(sample, FramedPose):
            self.order.verdict(sample.frame, accepted)

    # --- PoseSource -------------------------------------------------------------------------------------
    async def open(self) -> None:
        # connecting happens in the background: QTM may start after robotd (the first-pose timeout
        # then explains what is missing); the mission waits for the first pose as with any source
        self._task = asyncio.ensure_future(self._run())
        self.opened.set()

    def poses(self) -> AsyncIterator[PoseSample]:
        return queued_poses(self._q)

    async def close(self) -> None:
        await end_task(self._task)
        if self._conn is not None and self._conn.has_transport():
            self._conn.disconnect()

    def diagnostics(self) -> dict:
        return {"accepted": self.accepted, "frames": self.frames, "frame_gaps": self.order.gaps,
                "resyncs": self.order.resyncs, "connects": self.connects, "connected": self.connected,
                "dropped": dict(self.drops)}

    def diagnose_no_pose(self) -> str:
        where = f"from QTM at {self.host}:{self.port} for body {self.body!r}"
        if not self.names and not self.frames:
            why = f" ({self.last_error})" if self.last_error else ""
            return f"no connection {where}{why} (is QTM running with its RT server on, and this port its " \
                   "little-endian port?)"
        if self.index is None:
            names = ", ".join(repr(n) for n in self.names[:NAMES_KEPT]) or "none"
            return f"QTM has no 6DOF body {self.body!r}; its bodies: {names} (check {self.field}.body)"
        if self.accepted:
            return (f"{self.accepted} poses arrived {where} but the outlier gate accepted none "
                    "(see outliers.confirm_frames and the noise settings)")
        worst = ", ".join(f"{k} ×{v}" for k, v in self.drops.most_common(3))
        return f"{self.frames} frames arrived {where}, none usable: {worst}"


def create_source(opts: Node, ctx: AdapterContext) -> QtmSource:
    host, port = opts.guard(lambda: parse_hostport(opts.string("host", "127.0.0.1:22223"), f"{opts.path}.host",
                                                   22223), ("127.0.0.1", 22223))
    body = opts.string("body")
    xf = read_mocap_transform(opts, 0.001)
    resync = opts.integer("resync_frames", 5, ge=2, le=1000)
    return QtmSource(ctx.clock, host, port, body, xf, opts.path, resync)
