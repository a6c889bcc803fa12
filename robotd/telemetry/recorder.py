"""MCAP recording from the bus: one channel per key expression, JSON Schema stored,
log time = receive time, publish time = the sender's wall clock.

The writer runs on its own thread behind a bounded queue: the control loop never
waits for it; what does not fit is dropped and counted. Chunks are closed every
``flush_s`` (0.5 s), so a SIGKILL loses at most that much; a clean stop writes the
summary and index so seeking readers open the file.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from robotd.telemetry.bus import PREFIX, read_wall_attachment
from robotd.telemetry.schemas import schema_for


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
        for name, data in (metadata or {}).items():
            self.w.add_metadata(name, data)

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

    def close(self) -> None:
        self.w.finish()
        self._fh.close()


class Recorder:
    """Subscribes to a key expression on a Zenoh session and writes everything to MCAP."""

    def __init__(self, session, keyexpr: str, path: str | Path, queue_size: int = 10000,  # noqa: ANN001
                 metadata: dict[str, dict[str, str]] | None = None, flush_s: float = 0.5):
        self.session, self.keyexpr = session, keyexpr
        self.log = McapLog(path, metadata)
        self.path = self.log.path
        self.flush_s = flush_s
        self.q: queue.Queue = queue.Queue(queue_size)
        self.dropped = 0
        self.received = 0
        self.batch_s = 0.05
        self._stop = threading.Event()
        self._arrived = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="robotd-recorder", daemon=True)
        self._sub = None

    def _on_sample(self, sample) -> None:  # noqa: ANN001 — zenoh callback thread
        with self._arrived:
            self.received += 1
            self._arrived.notify_all()
        item = (str(sample.key_expr), sample.payload.to_bytes(), time.time_ns(),
                read_wall_attachment(sample.attachment))
        try:
            self.q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def start(self) -> Recorder:
        self._thread.start()
        self._sub = self.session.declare_subscriber(self.keyexpr, self._on_sample)
        return self

    def _run(self) -> None:
        # Wake every `batch_s` and drain everything queued, rather than waking per message:
        # each wake-up competes for the GIL with the control loop's thread.
        last_flush = time.monotonic()
        dirty = False
        stopping = False
        while not stopping:
            stopping = self._stop.wait(self.batch_s)
            while True:
                try:
                    item = self.q.get_nowait()
                except queue.Empty:
                    break
                self.log.write(*item)
                dirty = True
            if dirty and time.monotonic() - last_flush >= self.flush_s:
                self.log.flush()
                last_flush, dirty = time.monotonic(), False
        self.log.close()

    def stop(self, expect: int = 0, timeout: float = 1.0) -> None:
        """Stop recording; with ``expect``, first wait (bounded) until that many samples arrived, so
        the last messages a daemon published before stopping are not cut off in flight."""
        with self._arrived:
            self._arrived.wait_for(lambda: self.received >= expect, timeout)
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
        self._stop.set()
        self._thread.join(timeout=10)
