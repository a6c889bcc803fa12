"""Read a robotd MCAP log back: messages per stream, metadata, and whether it is complete.

A file cut short by a SIGKILL has no summary; it is read record by record up to the
last complete chunk instead of refusing it.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from robotd.telemetry.recorder import stream_of


@dataclass
class Log:
    path: Path
    complete: bool = False  # summary and index present (a clean stop)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    # topic → [(log_time_ns, publish_time_ns, message dict)]
    messages: dict[str, list[tuple[int, int, dict]]] = field(default_factory=lambda: defaultdict(list))

    def stream(self, name: str, robot: str | None = None) -> list[tuple[int, int, dict]]:
        out = []
        for topic, msgs in self.messages.items():
            if stream_of(topic) == name and (robot is None or topic.split("/")[1] == robot):
                out.extend(msgs)
        return sorted(out, key=lambda m: m[0])

    @property
    def robots(self) -> list[str]:
        return sorted({t.split("/")[1] for t in self.messages if t.startswith("robotd/")})

    def config_yaml(self) -> str | None:
        return self.metadata.get("robotd.config", {}).get("yaml")


def read_log(path: str | Path) -> Log:
    log = Log(Path(path))
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, emit_chunks=True).records:
                recs = breakup_chunk(rec) if isinstance(rec, Chunk) else [rec]
                for r in recs:
                    _take(log, r)
                if type(rec).__name__ == "Footer":
                    log.complete = True
        except (McapError, EOFError, ValueError, OSError, KeyError):
            pass  # truncated: keep what was complete
    return log


def _take(log: Log, r) -> None:  # noqa: ANN001
    if isinstance(r, Schema):
        log.schemas[r.id] = r
    elif isinstance(r, Channel):
        log.channels[r.id] = r
    elif isinstance(r, Metadata):
        log.metadata[r.name] = dict(r.metadata)
    elif isinstance(r, Message):
        ch = log.channels.get(r.channel_id)
        if ch is not None:
            log.messages[ch.topic].append((r.log_time, r.publish_time, json.loads(r.data)))
