"""The Zenoh session of a daemon and its publishers.

Safe by default (spec/telemetry.md, docs/security.md): multicast scouting is always
switched off, the session listens on loopback only unless the config says otherwise, and
nothing here ever names a non-loopback address. A lab network uses
``telemetry.zenoh_config``: a Zenoh JSON5 config file (authentication, TLS, access control)
that robotd loads first; robotd then sets mode and scouting, and always writes the listen
endpoints itself (an empty list means "listen nowhere", never Zenoh's all-interfaces default).
:func:`exposure_problem` is the rule the config loader applies: an endpoint off this machine
needs ``allow_network`` and authentication.
"""

from __future__ import annotations

import ipaddress
import json
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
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
    allow_network: bool = False  # endpoints off this machine allowed (then authentication is required)
    foxglove: str | None = None  # HOST:PORT of the live Foxglove WebSocket server (robotd/telemetry/foxglove.py)
    ros2: bool = False  # also publish the stages as ROS 2 messages on the `ros2` graph (robotd/telemetry/ros2/)


def _zerr(e: Exception) -> str:
    return str(e).split(" at /")[0].strip()


def zenoh_config(s: BusSettings) -> zenoh.Config:
    conf = zenoh.Config.from_file(s.zenoh_config) if s.zenoh_config else zenoh.Config()
    if s.zenoh_config:  # Zenoh would read a relative users file from the cwd: make it the config's folder
        d = json.loads(conf.get_json("transport/auth/usrpwd")).get("dictionary_file")
        if d and not Path(d).is_absolute():
            conf.insert_json5("transport/auth/usrpwd/dictionary_file",
                              json.dumps(str(Path(s.zenoh_config).resolve().parent / d)))
    conf.insert_json5("mode", json.dumps(s.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("listen/endpoints", json.dumps(list(s.listen)))
    if s.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
    return conf


def _endpoints(conf: zenoh.Config, which: str, mode: str) -> list[str]:
    v = json.loads(conf.get_json(f"{which}/endpoints"))
    if isinstance(v, dict):  # per-mode form {router: [...], peer: [...]}
        v = v.get(mode, [])
    return [str(e) for e in v]


LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")  # reachable only through this machine's file system


def is_local(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tcp/[::1]:0``…) stays on this machine.
    Host names other than ``localhost`` count as off the machine: robotd does not resolve them."""
    proto, _, addr = endpoint.partition("/")
    if proto in LOCAL_PROTOCOLS:
        return True
    host = addr.split("?")[0].split("#")[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def credentials(conf: zenoh.Config) -> dict:
    """The config's user/password section: ``{"user", "password", "dictionary_file"}`` (values may be None)."""
    return json.loads(conf.get_json("transport/auth/usrpwd"))


def exposure_problem(s: BusSettings) -> tuple[str, str] | None:
    """(field, what is wrong and the fix) if these settings reach off this machine unsafely, else None.

    Off-machine listen or connect endpoints need ``allow_network``; then listening needs Zenoh to
    authenticate who connects (a users file or mutual TLS) and an access-control list, and
    connecting needs credentials of our own (user/password or a TLS client certificate).
    """
    try:
        conf = zenoh_config(s)
    except zenoh.ZError as e:
        return "zenoh_config", f"not a usable Zenoh config ({s.zenoh_config}): {_zerr(e)}"
    listen = [e for e in _endpoints(conf, "listen", s.mode) if not is_local(e)]
    connect = [e for e in _endpoints(conf, "connect", s.mode) if not is_local(e)]
    if not listen and not connect:
        return None
    field, ep = ("listen", listen[0]) if listen else ("connect", connect[0])
    ep = ep if len(ep) <= 80 else ep[:77] + "..."
    if not s.allow_network:
        return field, (f"{ep} is not on this machine; a daemon stays on loopback unless told otherwise: set "
                       "telemetry.allow_network: true (with a zenoh_config that authenticates) or use tcp/127.0.0.1")
    where = f"telemetry.zenoh_config ({s.zenoh_config})" if s.zenoh_config else "telemetry.zenoh_config (unset)"
    up = credentials(conf)
    tls = json.loads(conf.get_json("transport/link/tls"))
    if listen:
        if not (up.get("dictionary_file") or tls.get("enable_mtls")):
            return field, (f"listening on {ep} needs authentication, and {where} has neither a users file "
                           "(transport.auth.usrpwd.dictionary_file) nor mutual TLS; "
                           "see configs/zenoh/router-auth.json5")
        if json.loads(conf.get_json("access_control/enabled")) is not True:
            return field, (f"listening on {ep} needs an access-control list, and {where} does not enable one "
                           "(access_control.enabled); see configs/zenoh/router-auth.json5")
    if connect and not ((up.get("user") and up.get("password")) or tls.get("connect_certificate")):
        return field, (f"connecting to {ep} needs credentials, and {where} has no user/password "
                       "(transport.auth.usrpwd) or TLS client certificate; see configs/zenoh/robot-r1.json5")
    if str(up.get("password") or "").startswith("change-me"):
        return "zenoh_config", (f"{s.zenoh_config} still has the shipped password {up['password']!r}; on a network "
                                "change it here and in the router's users file")
    return None


class BusError(RuntimeError):
    """The session could not be opened; ``field`` is the telemetry setting at fault
    (``listen``, ``connect`` or ``zenoh_config``), for callers that name it."""

    def __init__(self, message: str, field: str = "listen"):
        super().__init__(message)
        self.field = field


def _tcp_reachable(endpoint: str, timeout: float = 1.0) -> bool | None:
    """Whether something accepts TCP at a tcp/tls endpoint (None: another protocol, cannot tell)."""
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return None
    host, _, port = addr.split("?")[0].split("#")[0].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _who(s: BusSettings, conf: zenoh.Config | None) -> str:
    user = credentials(conf).get("user") if conf is not None else None
    if not s.zenoh_config:
        return "no credentials (no Zenoh config given)"
    return f"user {user!r} from {s.zenoh_config}" if user else f"no credentials in {s.zenoh_config}"


def open_session(s: BusSettings) -> zenoh.Session:
    """Open a session; on failure a :class:`BusError` saying, where Zenoh lets us tell, whether the
    router was unreachable or refused our credentials (Zenoh reports both as "Unable to connect")."""
    conf = None
    try:
        conf = zenoh_config(s)
        return zenoh.open(conf)
    except zenoh.ZError as e:
        err = _zerr(e)
        if conf is None:
            raise BusError(f"cannot use the Zenoh config {s.zenoh_config}: {err}", "zenoh_config") from None
        if not s.connect or "Unable to connect" not in err:
            where = ", ".join(s.listen) if s.listen else ", ".join(s.connect)
            raise BusError(f"cannot open the Zenoh session ({s.mode}, {where}): {err}",
                           "listen" if s.listen else "connect") from None
        reach = [_tcp_reachable(ep) for ep in s.connect]
        eps = ", ".join(s.connect)
        if all(r is False for r in reach):
            raise BusError(f"no Zenoh router is reachable at {eps} (nothing accepts connections there); "
                           "start it, or check the endpoint", "connect") from None
        if any(reach):
            raise BusError(f"the Zenoh router at {eps} is reachable but refused the session: it did not accept "
                           f"{_who(s, conf)}; check the user and password against the router's users file "
                           "(or it is not a compatible Zenoh router)", "zenoh_config") from None
        raise BusError(f"cannot open a Zenoh session to {eps}: either nothing is reachable there or it refused "
                       f"{_who(s, conf)}", "connect") from None


# One encoder for every message: msgspec's JSON encoder is ~6x faster than json.dumps and is
# what keeps telemetry's share of the control tick small (bench/bench_telemetry.py).
encode = msgspec.json.Encoder().encode


def key(robot_id: str, stream: str) -> str:
    return f"{PREFIX}/{robot_id}/{stream}"


_WALL = struct.Struct("<q")


def wall_attachment(t_wall: float) -> bytes:
    """The sender's wall-clock time (ns) travels as the sample's attachment: MCAP publish_time."""
    return _WALL.pack(int(t_wall * 1e9))


def read_wall_attachment(att) -> int | None:  # noqa: ANN001 — a zenoh ZBytes or None
    if att is None:
        return None
    b = att.to_bytes()
    return struct.unpack("<q", b)[0] if len(b) == 8 else None


class Bus:
    """Publishes dicts as JSON under robotd/<robot_id>/<stream>.

    Each message is encoded once and goes (1) to the in-process consumers in :attr:`local` (the
    daemon's MCAP recorder), (2) over the wire to other sessions only while one of them subscribes
    to that key (Zenoh's matching status, read per message: the same routing tables ``put`` uses),
    and (3) to subscribers of this very session, always — unless :attr:`in_session` lists what
    decides it (the daemon: a Foxglove bridge with a client watching). A put costs the control
    tick 5-20 µs of CPU even when nobody listens; most of the time nobody does (#27)."""

    def __init__(self, session: zenoh.Session, robot_id: str):
        self.session = session
        self.robot_id = robot_id
        self._pubs: dict[str, tuple[str, Any, Any]] = {}
        self.published = 0
        # In-process consumers of every publication, called as feed(key, payload, publish_ns) before
        # the put: the daemon's own MCAP recorder (Recorder.start(bus)). Over Zenoh each sample would
        # reach a subscriber of this session through zenoh-python's callback thread — a thread wake
        # and two interpreter-lock hand-overs per message, 5-6 messages a tick (#27).
        self.local: list[Callable[[str, bytes, int], None]] = []
        # None: subscribers of this session get every message. A list: only while one of these
        # says so (whoever subscribes on this session must then add its "am I listening" here)
        self.in_session: list[Callable[[], bool]] | None = None

    def _entry(self, stream: str) -> tuple[str, Any, Any]:
        k = key(self.robot_id, stream)
        remote = self.session.declare_publisher(k, allowed_destination=zenoh.Locality.REMOTE)
        local = self.session.declare_publisher(k, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        entry = self._pubs[stream] = (k, remote, local)
        return entry

    def publish(self, stream: str, msg: dict, t_wall: float | None = None) -> None:
        k, remote, local = self._pubs.get(stream) or self._entry(stream)
        data = encode(msg)
        wall_ns = int((t_wall or time.time()) * 1e9)
        for feed in self.local:
            feed(k, data, wall_ns)
        watch = self.in_session
        to_session = watch is None or any(w() for w in watch)
        to_wire = remote.matching_status.matching
        if to_session or to_wire:
            att = _WALL.pack(wall_ns)
            if to_session:
                local.put(data, attachment=att)
            if to_wire:
                remote.put(data, attachment=att)
        self.published += 1

    def close(self) -> None:
        self.local.clear()
        for _, remote, local in self._pubs.values():
            remote.undeclare()
            local.undeclare()
        self._pubs.clear()
