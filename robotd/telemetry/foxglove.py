"""Live view: a Foxglove WebSocket server (foxglove-sdk) fed from the Zenoh key space.

Every stream of a robot is advertised as a Foxglove channel with its JSON Schema
(``robotd/telemetry/schemas.py``, the same document the MCAP recorder stores). The
bridge takes the bytes exactly as they went over Zenoh — the stage telemetry is the
only publisher — and it subscribes to a key on Zenoh only while some Foxglove client
is subscribed to that channel: with no client connected it costs the control loop
nothing, not even a callback.

The Foxglove WebSocket protocol has no authentication, so the server listens on
loopback only; watch a robot from another machine through an SSH tunnel. Clients that offer
the protocol's legacy name ``foxglove.websocket.v1`` are let in by ``foxglove_legacy``.
"""

from __future__ import annotations

import ipaddress
import json
import threading
import time
from collections.abc import Iterable

from robotd.config.schema import ConfigError
from robotd.telemetry.bus import key, read_wall_attachment
from robotd.telemetry.recorder import stream_of
from robotd.telemetry.schemas import STREAMS, schema_for

DEFAULT_LISTEN = "127.0.0.1:8765"  # Foxglove's usual port
RING = 512  # samples kept per stream for a viewer that falls behind
RELAY_PERIOD_S = 0.02
TUNNEL_HINT = "tunnel it instead: ssh -L 8765:127.0.0.1:8765 <robot>"


def parse_listen(text: str, field: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) on a loopback address; port 0 lets the OS pick."""
    host, sep, port_s = str(text).rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise ConfigError(field, f"expected HOST:PORT (e.g. {DEFAULT_LISTEN}), got {text!r}")
    try:
        port = int(port_s)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise ConfigError(field, f"expected a port 0–65535 after the colon, got {port_s!r}")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ConfigError(field, f"{host} is not a loopback address; the Foxglove WebSocket protocol has no "
                                 f"authentication, so robotd serves it on 127.0.0.1 or ::1 only ({TUNNEL_HINT})")
    return ("127.0.0.1" if host == "localhost" else host), port


def robot_topics(robot_id: str) -> list[str]:
    return [key(robot_id, s) for s in STREAMS]


class FoxgloveBridge:
    """A Foxglove WebSocket server relaying ``topics`` from a Zenoh session on demand."""

    def __init__(self, session, listen: str, topics: Iterable[str], name: str = "robotd"):  # noqa: ANN001
        import foxglove  # imported here: only a daemon asked for a live view pays for it

        host, port = parse_listen(listen, "telemetry.foxglove.listen")
        self.session = session
        self._ctx = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, object] = {}
        self._subs: dict[str, object] = {}  # topic → Zenoh subscriber, while a client watches it
        self._watchers: dict[str, set[int]] = {}
        self.relayed = 0
        self._stop = threading.Event()
        self._watched = threading.Event()  # some client subscribed: the relay thread runs only then
        self._relay = threading.Thread(target=self._run_relay, name="robotd-foxglove", daemon=True)
        for topic in topics:
            self.add_topic(topic)
        from robotd.telemetry.foxglove_legacy import SubprotocolShim

        # the SDK server on an ephemeral port; clients connect to the shim on the port asked for,
        # which lets clients of the legacy subprotocol name in too (foxglove_legacy.py says why)
        self.server = foxglove.start_server(name=name, host=host, port=0, context=self._ctx, server_listener=self)
        try:
            self.shim = SubprotocolShim(host, port, self.server.port)
        except OSError as e:
            self.server.stop()
            raise ConfigError("telemetry.foxglove.listen", f"cannot listen on {host}:{port}: {e.strerror or e}; "
                                                           "pick another port (--foxglove=127.0.0.1:8766)") from None
        self._relay.start()
        self.url = f"ws://{'[' + host + ']' if ':' in host else host}:{self.shim.port}"

    @property
    def port(self) -> int:
        return self.shim.port

    def watching(self) -> bool:
        """Whether a client watches some channel (the bridge then subscribes on the daemon's session:
        robotd's Bus.in_session)."""
        return self._watched.is_set()

    def add_topic(self, topic: str) -> None:
        import foxglove

        with self._lock:
            if topic in self._channels:
                return
            schema = schema_for(stream_of(topic))
            self._channels[topic] = foxglove.Channel(
                topic, message_encoding="json", context=self._ctx,
                schema=foxglove.Schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()))

    # --- foxglove.websocket.ServerListener (called on the SDK's threads) -------------
    def on_subscribe(self, client, channel) -> None:  # noqa: ANN001
        topic = channel.topic
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                return
            watchers = self._watchers.setdefault(topic, set())
            watchers.add(client.id)
            if topic not in self._subs:
                import zenoh

                self._subs[topic] = self.session.declare_subscriber(topic, zenoh.handlers.RingChannel(RING))
                self._watched.set()

    def on_unsubscribe(self, client, channel) -> None:  # noqa: ANN001
        topic = channel.topic
        with self._lock:
            watchers = self._watchers.get(topic, set())
            watchers.discard(client.id)
            if not watchers and topic in self._subs:
                self._subs.pop(topic).undeclare()
                if not self._subs:
                    self._watched.clear()

    def _run_relay(self) -> None:
        n = 0
        while True:
            self._watched.wait()  # blocked, off the GIL, while nobody watches
            if self._stop.wait(RELAY_PERIOD_S):
                return
            with self._lock:
                pending = [(self._channels[t], sub) for t, sub in self._subs.items()]
            for ch, sub in pending:
                while (sample := self._next(sub)) is not None:
                    # the sender's clock as log time, as in the MCAP log: plots line up with the recording
                    ns = read_wall_attachment(sample.attachment) or time.time_ns()
                    ch.log(sample.payload.to_bytes(), log_time=ns)
                    self.relayed += 1
                    n += 1
                    if n % 16 == 0:
                        time.sleep(0)  # hand the GIL back: a control tick may be due

    @staticmethod
    def _next(sub):  # noqa: ANN001, ANN205
        try:
            return sub.try_recv()
        except Exception:  # noqa: BLE001 — undeclared meanwhile (the client left): nothing more to relay
            return None

    def stop(self) -> None:
        self._stop.set()
        self._watched.set()
        self._relay.join(timeout=5)
        with self._lock:
            for sub in self._subs.values():
                sub.undeclare()
            self._subs.clear()
        self.shim.stop()
        self.server.stop()
        for ch in self._channels.values():
            ch.close()


def layout(robot_id: str) -> str:
    """A Foxglove layout (JSON, built with foxglove-sdk's layout types) for one robot: the 3D panel
    with the room, obstacles, goal and the filtered and rejected poses; plots of the heading error
    and of v and ω before and after the limits."""
    import foxglove.layouts as fl

    def topic(stream: str) -> str:
        return key(robot_id, stream)

    def path(stream: str, field: str) -> str:
        return f'"{topic(stream)}".{field}'  # our topic names have no leading slash: quoted

    three_d = fl.ThreeDeePanel(title=f"{robot_id}: world", config=fl.ThreeDeeConfig(
        follow_tf="world", topics={
            topic("scene"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            topic("pose/filtered"): fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#1f77b4"),
            topic("pose/rejected"): fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#d62728"),
        }))

    def plot(title: str, series: list[tuple[str, str, str]]) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(show_legend=True, paths=[
            fl.PlotSeries(value=path(stream, field), label=label)
            for stream, field, label in series]))

    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot("heading error [deg]", [("cmd", "heading_error_deg", "θ − θ_goal")])),
        fl.SplitItem(content=plot("v [m/s]", [("cmd", "v_raw", "v before limits"), ("cmd", "v", "v sent")])),
        fl.SplitItem(content=plot("ω [rad/s]", [("cmd", "omega_raw", "ω before limits"), ("cmd", "omega", "ω sent")])),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1.2, content=three_d), fl.SplitItem(proportion=1, content=plots)])).to_json()
