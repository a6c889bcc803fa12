"""``natnet`` pose source: OptiTrack Motive's NatNet stream (3.0, 3.1, 4.0, 4.1).

Unicast (Motive's "Transmission Type: Unicast"): one UDP socket on ``local``; robotd sends
NAT_CONNECT to the server's command port (``server``, default port 1510), the server answers with
its server info (NatNet version) and streams frames of data to that socket; a keep-alive every
second keeps it streaming. Multicast: frames arrive on the data port (1511) from the group
(239.255.42.99 by default), which the socket joins — robotd never sends to a group address; its
requests (connect, model definitions) go to the server's unicast command port.

The rigid body is chosen by ``rigid_body`` (its name in Motive: names come from the model
definitions, asked for at start, while unknown, and whenever a frame says the models changed) or
by ``rigid_body_id``. A body whose "tracking valid" flag is clear is not visible. Positions are in
metres and rotations quaternions, as NatNet sends them; the heading is the yaw of the body's x axis
from the full rotation, with ``up_axis: y`` (Motive's default) or ``z``, then ``mocap_to_world``
as in ``vicon_udp``. Frame numbers order the stream (duplicates and reordered frames dropped, as in
``vicon_udp``) and the server's frame timestamp is the outlier gate's clock.

If the server goes away the stream goes stale (the loop holds the wheels); the source keeps
sending NAT_CONNECT every second until the server answers again, so the stream resumes without
restarting robotd. Every datagram is parsed or dropped and counted by reason.
"""

from __future__ import annotations

import asyncio
import collections
import errno
import ipaddress
import math
import socket
from collections.abc import AsyncIterator

from robotd.config.schema import ConfigError, Node
from robotd.runtime.adapters import AdapterContext, DeviceError, PoseSample
from robotd.runtime.clock import Clock
from robotd.telemetry.quaternion import quaternion_yaw
from robotd_adapters import natnet_codec as nn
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

DEFAULT_GROUP = "239.255.42.99"
KEEPALIVE_S = 1.0  # keep-alive / reconnect period
SILENT_S = 1.0  # no frame for this long: the server may have restarted, say connect again
MODELDEF_EVERY_S = 1.0  # ask for model definitions at most this often


def yaw_of(quat: tuple[float, float, float, float], up: str) -> float | None:
    """Heading of the body's x axis in the ground plane, Y-up (Motive's default) or Z-up axes; None
    for a quaternion that is not a rotation (:func:`robotd.telemetry.quaternion.quaternion_yaw`)."""
    return quaternion_yaw(*quat, up=up)


def ground(pos: tuple[float, float, float], up: str) -> tuple[float, float]:
    return (pos[0], -pos[2]) if up == "y" else (pos[0], pos[1])


class NatNetSource(asyncio.DatagramProtocol):
    simulated = False

    def __init__(self, clock: Clock, server: tuple[str, int], local: tuple[str, int], body: str | int,
                 up: str = "y", xf: MocapTransform | None = None, multicast: str | None = None,
                 version: tuple[int, int] = (4, 1), field: str = "pose_source", resync_frames: int = 5,
                 queue_size: int = 64):
        self.clock = clock
        self.server, self.local = server, local
        self.body = body  # name (str) or id (int)
        self.up, self.xf = up, xf or MocapTransform(scale=1.0)
        self.multicast = multicast
        self.version = version  # until the server's info says otherwise
        self.field = field
        self.drops: collections.Counter[str] = collections.Counter()
        self.order = FrameOrder(1000, resync_frames)
        self.names: dict[int, str] = {}
        self.datagrams = 0
        self.accepted = 0
        self.connects = 0  # NAT_CONNECT sent
        self.server_info: nn.ServerInfo | None = None
        self.names_seen: dict[str, None] = {}
        self.ids_seen: dict[int, None] = {}
        self._q: asyncio.Queue[PoseSample] = asyncio.Queue(queue_size)
        self.transport: asyncio.DatagramTransport | None = None
        self.bound: tuple[str, int] | None = None
        self._last_frame_at: float | None = None
        self._modeldef_at = -math.inf
        self._task: asyncio.Task | None = None
        self.opened = asyncio.Event()

    # --- asyncio protocol --------------------------------------------------------------------------
    def datagram_received(self, data: bytes, addr) -> None:  # noqa: ANN001
        t = self.clock.now()
        self.datagrams += 1
        if addr[0] != self.server[0]:
            self.drops["source is not the server"] += 1
            return
        try:
            msg, payload = nn.split_message(data)
            if msg == nn.NAT_FRAMEOFDATA:
                self._frame(nn.parse_frame(payload, self.version), t)
            elif msg in (nn.NAT_SERVERINFO, nn.NAT_MODELDEF) and addr[:2] != self.server:
                # replies come from the command port: anything else claiming to set the version or
                # the names is not the server's answer (a forged version would garble every frame)
                self.drops["reply not from the server's command port"] += 1
            elif msg == nn.NAT_SERVERINFO:
                info = nn.parse_server_info(payload)
                if info.version not in nn.SUPPORTED:
                    self.drops["server speaks an unsupported NatNet version"] += 1
                    return
                self.server_info, self.version = info, info.version
                self._ask_models(t, force=True)
            elif msg == nn.NAT_MODELDEF:
                self.names = nn.parse_model_names(payload, self.version)
            elif msg in (nn.NAT_RESPONSE, nn.NAT_MESSAGESTRING, nn.NAT_UNRECOGNIZED_REQUEST):
                pass  # replies to requests we do not depend on
            else:
                self.drops["unknown message id"] += 1
        except nn.ParseError as e:
            self.drops[e.reason] += 1

    def _frame(self, f: nn.Frame, t: float) -> None:
        self._last_frame_at = t  # the server streams to us (whether or not our body is in it)
        if f.models_changed:
            self._ask_models(t)
        if isinstance(self.body, str):
            rid = next((i for i, n in self.names.items() if n == self.body), None)
            if rid is None:
                self._remember(f)
                self._ask_models(t)
                self.drops["rigid body name not in model definitions"] += 1
                return
        else:
            rid = self.body
        rb = next((b for b in f.bodies if b.id == rid), None)
        if rb is None:
            self._remember(f)
            self.drops["rigid body not in frame"] += 1
            return
        if not rb.tracking_valid:
            self.drops["not visible (tracking not valid)"] += 1
            return
        why = self.order.admit(f.number)
        if why is not None:
            self.drops[why] += 1
            return
        gx, gy = ground(rb.pos, self.up)
        heading = yaw_of(rb.quat, self.up)
        if heading is None:
            self.drops["not a rotation (quaternion not unit length)"] += 1
            return
        x, y, th = self.xf.apply(gx, gy, heading)
        if not all(math.isfinite(v) for v in (x, y, th)):
            self.drops["non-finite pose"] += 1
            return
        offer_newest(self._q, FramedPose(t, x, y, th, f.timestamp, frame=f.number), self.drops)
        self.accepted += 1

    def _remember(self, f: nn.Frame) -> None:
        for b in f.bodies[:NAMES_KEPT]:
            if len(self.ids_seen) < NAMES_KEPT:
                self.ids_seen[b.id] = None

    def error_received(self, exc: Exception) -> None:
        self.drops[f"socket error: {type(exc).__name__}"] += 1

    def gate_verdict(self, sample: PoseSample, accepted: bool) -> None:
        if isinstance(sample, FramedPose):
            self.order.verdict(sample.frame, accepted)

    # --- requests ------------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, self.server)

    def _ask_models(self, t: float, force: bool = False) -> None:
        if force or t - self._modeldef_at >= MODELDEF_EVERY_S:
            self._modeldef_at = t
            self._send(nn.request(nn.NAT_REQUEST_MODELDEF))

    async def _keepalive(self) -> None:
        """Connect, keep alive, and connect again when the server has gone quiet (it restarted, or
        came back after being away: it forgets its unicast clients)."""
        while True:
            now = self.clock.now()
            quiet = self._last_frame_at is None or now - self._last_frame_at > SILENT_S
            if self.server_info is None or quiet:
                self.connects += 1
                self._send(nn.request(nn.NAT_CONNECT, "Ping"))
            elif self.multicast is None:
                self._send(nn.request(nn.NAT_KEEPALIVE))
            await self.clock.sleep_until(now + KEEPALIVE_S)

    # --- PoseSource ------------------------------------------------------------------------------------
    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        where = f"{self.field}.local"
        host, port = self.local
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            if self.multicast is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind(("", port))
                mreq = socket.inet_aton(self.multicast) + socket.inet_aton(host)  # join on the interface `local` names
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            else:
                sock.bind((host, port))
        except OSError as e:
            sock.close()
            if e.errno == errno.EADDRINUSE:
                raise DeviceError(where, f"UDP port {port} on {host} is already in use by another program",
                                  f"stop it or set {where} to a free port (0 = any)") from None
            if e.errno == errno.EADDRNOTAVAIL:
                raise DeviceError(where, f"{host} is not an address of this machine",
                                  "use the address of the interface Motive streams to (`ip addr` lists them)"
                                  ) from None
            raise DeviceError(where, f"cannot open UDP {host}:{port}: {e.strerror or e}", f"check {where}") from None
        sock.setblocking(False)
        self.transport, _ = await loop.create_datagram_endpoint(lambda: self, sock=sock)
        self.bound = self.transport.get_extra_info("sockname")[:2]
        self._task = asyncio.ensure_future(self._keepalive())
        self.opened.set()

    def poses(self) -> AsyncIterator[PoseSample]:
        return queued_poses(self._q)

    async def close(self) -> None:
        await end_task(self._task)
        if self.transport is not None:
            self._send(nn.request(nn.NAT_DISCONNECT))  # polite: the server stops streaming to us
            self.transport.close()

    def diagnostics(self) -> dict:
        out = {"accepted": self.accepted, "frame_gaps": self.order.gaps, "resyncs": self.order.resyncs,
               "connects": self.connects, "dropped": dict(self.drops)}
        if self.server_info is not None:
            out["server"] = {"app": self.server_info.app, "natnet": ".".join(map(str, self.server_info.version))}
        return out

    def diagnose_no_pose(self) -> str:
        host, port = self.server
        who = f"rigid body {self.body!r}" if isinstance(self.body, str) else f"rigid body id {self.body}"
        where = f"from the NatNet server {host}:{port} for {who}"
        if self.datagrams == 0:
            return (f"nothing arrived {where} (is Motive streaming, to this machine's interface, in "
                    f"{'multicast' if self.multicast else 'unicast'} mode?)")
        if self.accepted:
            return (f"{self.accepted} poses arrived {where} but the outlier gate accepted none "
                    "(see outliers.confirm_frames and the noise settings)")
        if isinstance(self.body, str) and self.names:
            names = ", ".join(repr(n) for n in list(self.names.values())[:NAMES_KEPT])
            return (f"{self.datagrams} datagrams arrived {where}; rigid bodies in Motive: {names} "
                    f"(check {self.field}.rigid_body)")
        if self.ids_seen and not isinstance(self.body, str):
            ids = ", ".join(str(i) for i in self.ids_seen)
            return (f"{self.datagrams} datagrams arrived {where}; rigid body ids seen: {ids} "
                    f"(check {self.field}.rigid_body_id)")
        worst = ", ".join(f"{k} ×{v}" for k, v in self.drops.most_common(3))
        return f"{self.datagrams} datagrams arrived {where}, none usable: {worst}"


def create_source(opts: Node, ctx: AdapterContext) -> NatNetSource:
    server = opts.guard(lambda: _hostport(opts.string("server", "127.0.0.1:1510"), f"{opts.path}.server", 1510),
                        ("127.0.0.1", 1510))
    mode = opts.string("mode", "unicast", choices=("unicast", "multicast"))
    group = None
    if mode == "multicast":
        group = opts.string("multicast_group", DEFAULT_GROUP)
        try:
            if not ipaddress.ip_address(group).is_multicast or ":" in group:
                raise ValueError
        except ValueError:
            opts.problem(f"{opts.path}.multicast_group", f"not an IPv4 multicast address: {group!r} "
                                                         f"(Motive's default is {DEFAULT_GROUP})")
            group = DEFAULT_GROUP
    default_local = "0.0.0.0:1511" if mode == "multicast" else ("127.0.0.1:0" if server[0] == "127.0.0.1" else
                                                                   "0.0.0.0:0")
    local = opts.guard(lambda: parse_hostport(opts.string("local", default_local), f"{opts.path}.local"),
                       ("127.0.0.1", 0))
    name = opts.raw("rigid_body", None)
    rid = opts.raw("rigid_body_id", None)
    body: str | int = "robot1"
    if (name is None) == (rid is None):
        opts.problem(f"{opts.path}.rigid_body", "give the rigid body's name in Motive (rigid_body) or its "
                                               "streaming id (rigid_body_id), one of the two")
    elif name is not None:
        body = opts.string("rigid_body")
    else:
        body = opts.integer("rigid_body_id", ge=0, le=2**31 - 1)
    up = opts.string("up_axis", "y", choices=("y", "z"))
    version = opts.guard(lambda: nn.parse_version(opts.raw("natnet_version", "4.1"), f"{opts.path}.natnet_version"),
                         (4, 1))
    xf = read_mocap_transform(opts, 1.0)
    resync = opts.integer("resync_frames", 5, ge=2, le=1000)
    return NatNetSource(ctx.clock, server, local, body, up, xf, group, version, opts.path, resync)


def _hostport(text: str, path: str, default_port: int) -> tuple[str, int]:
    host, port = parse_hostport(text, path, default_port)
    if ipaddress.ip_address(host).is_multicast:
        raise ConfigError(path, "the server is Motive's own address, not the multicast group")
    return host, port

