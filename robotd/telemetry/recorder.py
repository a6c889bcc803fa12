"""MCAP recording from the bus: one channel per key expression, JSON Schema stored,
log time = receive time, publish time = the sender's wall clock.

The writer runs on its own thread behind a bounded queue: the control loop never
waits for it; what does not fit is dropped and counted. Chunks are closed every
``flush_s`` (0.4 s; with the 50 ms batching, a SIGKILL loses at most 0.5 s); a clean stop writes the
summary and index so seeking readers open the file (after a crash, ``robotd log recover``
rebuilds them: robotd/telemetry/recover.py).

Only messages that match their stream's schema are written; the others (a forged or
broken publisher on the bus) are skipped and counted per key. A ``config`` message —
each mission's config and goal — is also stored as an MCAP metadata record
``robotd.mission``, once per mission, so a log from any recorder replays and plots alone.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import deque
from pathlib import Path

import msgspec
import zenoh
from mcap.writer import CompressionType, Writer

from robotd.telemetry.bus import PREFIX, read_wall_attachment
from robotd.telemetry.quiet import QuietWindow
from robotd.telemetry.schemas import compile_all, schema_for, valid

MISSION_METADATA = "robotd.mission"
TICK_WAIT_S = 0.02  # longest wait for a tick to end: a stalled loop never stops the log
MIN_PER_TICK = 8  # messages written per tick even when the loop leaves no window at all
FLUSH_NEEDS_S = 0.003  # a chunk flush holds the GIL ~1-3 ms: start it when a tick has just ended
_decode = msgspec.json.Decoder().decode  # ~3x json.loads: the recorder validates every message


def stream_of(topic: str) -> str:
    """robotd/<robot>/<stream…> → <stream…>"""
    parts = topic.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == PREFIX else topic


class McapLog:
    """Thread-confined MCAP writer (call only from one thread)."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]] | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("wb")
        self.w = Writer(self._fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="robotd")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self.messages = 0
        self.invalid: dict[str, int] = {}  # key → messages skipped as not matching the stream's schema
        self._announced: set[tuple[str, str]] = set()
        for name, data in (metadata or {}).items():
            self.w.add_metadata(name, data)

    def record(self, topic: str, data: bytes, log_ns: int, publish_ns: int | None = None,
               trusted: bool = False) -> bool:
        """Validate and write one message from the bus; False (and counted) when it is skipped.
        ``trusted``: published by this process's own :class:`~robotd.telemetry.bus.Bus` (messages
        built by the stage telemetry, whose schemas tests/test_telemetry.py checks): written without
        decoding and validating again — that was most of the recorder's time per message."""
        stream = stream_of(topic)
        if trusted:
            self.write(topic, data, log_ns, publish_ns)
            if stream == "config":  # decoded for the mission's metadata record only
                self._announce(topic, _decode(data), log_ns, publish_ns or log_ns)
            return True
        try:
            msg = _decode(data)
        except (msgspec.DecodeError, ValueError):
            msg = None
        if msg is None or not valid(stream, msg):
            self.invalid[topic] = self.invalid.get(topic, 0) + 1
            return False
        self.write(topic, data, log_ns, publish_ns)
        if stream == "config":
            self._announce(topic, msg, log_ns, publish_ns or log_ns)
        return True

    def _announce(self, topic: str, msg: dict, log_ns: int, publish_ns: int) -> None:
        digest = hashlib.sha1(json.dumps([msg["mission"], msg["goal"], msg["config"]]).encode()).hexdigest()
        if (topic, digest) in self._announced:
            return
        self._announced.add((topic, digest))
        self.w.add_metadata(MISSION_METADATA, {
            "robot": msg["robot"], "mission": str(msg["mission"]), "kind": msg["kind"],
            "goal": json.dumps(msg["goal"]), "rate_hz": repr(msg["rate_hz"]), "yaml": msg["config"],
            "path": msg.get("path", ""), "log_ns": str(log_ns), "publish_ns": str(publish_ns)})

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int | None = None) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            schema = schema_for(stream_of(topic))
            sid = self._schemas.get(schema["title"])
            if sid is None:
                sid = self.w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
                self._schemas[schema["title"]] = sid
            ch = self._channels[topic] = self.w.register_channel(topic, "json", sid)
        self._seq += 1
        self.w.add_message(ch, log_time=log_ns, data=data, publish_time=publish_ns or log_ns, sequence=self._seq)
        self.messages += 1

    def flush(self) -> None:
        self.w.flush()
        self._fh.flush()  # out of Python's buffer: a SIGKILL loses only what came after

    def close(self) -> None:
        self.w.finish()
        self._fh.close()


class Recorder:
    """Subscribes to a key expression on a Zenoh session and writes everything to MCAP."""

    def __init__(self, session, keyexpr: str, path: str | Path, queue_size: int = 10000,  # noqa: ANN001
                 metadata: dict[str, dict[str, str]] | None = None, flush_s: float = 0.4):
        self.session, self.keyexpr = session, keyexpr
        self.log = McapLog(path, metadata)
        self.path = self.log.path
        self.flush_s = flush_s
        self.queue_size = queue_size
        self.q: deque = deque()
        self.dropped = 0
        self.received = 0
        self.batch_s = 0.05
        self.quiet = QuietWindow()  # a control loop in this process closes it before each tick
        self._stop = threading.Event()
        self._arrived = threading.Event()  # set when `received` reaches `_expect`
        self._expect = 1 << 62
        self._thread = threading.Thread(target=self._run, name="robotd-recorder", daemon=True)
        self._sub = None
        self._bus = None

    def _on_sample(self, sample) -> None:  # noqa: ANN001 — zenoh callback thread
        # As little as possible here (a GIL-atomic deque append, no lock); the recorder thread
        # unpacks the sample (``None`` payload: a zenoh Sample, from another session).
        self._offer((sample, None, time.time_ns(), None))

    def _on_local(self, topic: str, data: bytes, publish_ns: int) -> None:
        """Bus.local: a publication of this process's own bus, on the publishing thread."""
        self._offer((topic, data, time.time_ns(), publish_ns))

    def _offer(self, item: tuple) -> None:
        self.received += 1
        if self.received >= self._expect:  # stop() waits for this count (an int compare otherwise)
            self._arrived.set()
        if len(self.q) >= self.queue_size:
            self.dropped += 1
        else:
            self.q.append(item)

    def start(self, bus=None) -> Recorder:  # noqa: ANN001 — the Bus publishing on this session
        """With ``bus`` (the daemon's own, on the same session), its publications are handed over
        in-process (``Bus.local``) and the subscription takes only other sessions' samples: the
        same messages, without a Zenoh callback thread per sample."""
        self._thread.start()
        if bus is not None:
            bus.local.append(self._on_local)
            self._bus = bus
            self._sub = self.session.declare_subscriber(self.keyexpr, self._on_sample,
                                                        allowed_origin=zenoh.Locality.REMOTE)
        else:
            # every sample will be validated: compile the validators now (~0.1 s), not on this
            # thread in the middle of the first ticks. With a bus only other sessions' samples are
            # (rare: a validator is compiled at its stream's first one) — a `run --speed 20` of a
            # 10 s mission no longer pays ~13 ms of CPU per simulated second for them
            compile_all()
            self._sub = self.session.declare_subscriber(self.keyexpr, self._on_sample)
        return self

    def _run(self) -> None:
        # Wake every `batch_s` and drain everything queued, rather than waking per message:
        # each wake-up competes for the GIL with the control loop's thread. Write only while the
        # loop's quiet window is open (see robotd.telemetry.quiet).
        last_flush = time.monotonic()
        dirty = False
        stopping = False
        while not stopping:
            stopping = self._stop.wait(self.batch_s)
            credit = 0  # messages still allowed while the window is closed
            while self.q:
                if self.quiet.open_for() > 0:
                    credit = 0
                elif credit:
                    credit -= 1
                else:
                    self.quiet.wait(TICK_WAIT_S)
                    # a loop whose window never opens (a very high rate) still gets a few per tick
                    credit = MIN_PER_TICK - 1 if self.quiet.open_for() <= 0 else 0
                topic, data, log_ns, publish_ns = self.q.popleft()
                if data is None:  # a zenoh Sample from another session: validated
                    self.log.record(str(topic.key_expr), topic.payload.to_bytes(), log_ns,
                                    read_wall_attachment(topic.attachment))
                else:
                    self.log.record(topic, data, log_ns, publish_ns, trusted=True)
                dirty = True
            if dirty and time.monotonic() - last_flush >= self.flush_s:
                # a chunk flush is the longest hold (~1-3 ms): start it early in a window
                self.quiet.wait(TICK_WAIT_S, need=FLUSH_NEEDS_S)
                self.log.flush()
                last_flush, dirty = time.monotonic(), False
        self.log.close()

    @property
    def invalid(self) -> dict[str, int]:
        return self.log.invalid

    def log_invalid_text(self) -> str:
        return ", ".join(f"{n} from {t}" for t, n in sorted(self.log.invalid.items()))

    def counters(self) -> dict:
        """For the diagnostics stream."""
        return {"recorder_dropped": self.dropped, "recorder_invalid": sum(self.log.invalid.values())}

    def stop(self, expect: int = 0, timeout: float = 1.0) -> None:
        """Stop recording; with ``expect``, first wait (bounded) until that many samples arrived, so
        the last messages a daemon published before stopping are not cut off in flight."""
        self._expect = expect
        if self.received < expect:
            self._arrived.wait(timeout)
        if self._bus is not None:
            if self._on_local in self._bus.local:
                self._bus.local.remove(self._on_local)
            self._bus = None
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
        self._stop.set()
        self._thread.join(timeout=10)
