"""Make a log cut short by a crash (SIGKILL, power loss) whole again, like rosbag2's reindex.

The recorder closes a chunk every 0.4 s, so a killed log is a valid MCAP prefix: header,
schemas, channels, metadata and complete chunks, then at most one torn record, and no
summary, index or footer. Seeking readers (``mcap.reader.make_reader(f).iter_messages()``)
refuse such a file. Recovery reads it linearly up to the last complete record and writes
a new file with every schema, channel, message (times and sequence numbers kept),
metadata record and attachment, then the summary and index.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer


@dataclass
class Recovery:
    source: Path
    out: Path | None
    complete: bool  # the source already had its footer: nothing to recover
    messages: int = 0
    channels: int = 0
    metadata: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    torn_bytes: int = 0  # bytes after the last complete record (lost)
    stopped_at: str = ""  # why the linear read ended

    def as_dict(self) -> dict:
        span = (self.last_ns - self.first_ns) / 1e9 if self.first_ns is not None and self.last_ns else 0.0
        return {"log": str(self.source), "out": str(self.out) if self.out else None, "complete": self.complete,
                "messages": self.messages, "channels": self.channels, "metadata": self.metadata,
                "duration_s": span, "last_log_time_ns": self.last_ns, "torn_bytes": self.torn_bytes,
                "stopped_at": self.stopped_at}


def is_complete(path: str | Path) -> bool:
    """Whether the file ends in an MCAP footer and magic (a clean close)."""
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        if size < 8 + 29:
            return False
        fh.seek(size - 8)
        return fh.read(8) == b"\x89MCAP0\r\n"


def recover(src: str | Path, out: str | Path) -> Recovery:
    src, out = Path(src), Path(out)
    rec = Recovery(src, out, complete=False)
    header: Header | None = None
    size = src.stat().st_size
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    with src.open("rb") as fh, tmp.open("wb") as oh:
        w: Writer | None = None
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        reader = StreamReader(fh, skip_magic=False)
        good_end = 0
        try:
            for r in reader.records:
                if isinstance(r, Header):
                    header = r
                    w = Writer(oh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
                    w.start(profile=r.profile, library=r.library)
                elif w is None:
                    raise McapError("no MCAP header")
                elif isinstance(r, Schema):
                    if r.id not in schema_ids:
                        schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel):
                    if r.id not in channel_ids:
                        channel_ids[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                               schema_ids.get(r.schema_id, 0), dict(r.metadata))
                        rec.channels += 1
                elif isinstance(r, Message):
                    ch = channel_ids.get(r.channel_id)
                    if ch is not None:
                        w.add_message(ch, log_time=r.log_time, data=r.data, publish_time=r.publish_time,
                                      sequence=r.sequence)
                        rec.messages += 1
                        rec.first_ns = r.log_time if rec.first_ns is None else min(rec.first_ns, r.log_time)
                        rec.last_ns = r.log_time if rec.last_ns is None else max(rec.last_ns, r.log_time)
                elif isinstance(r, Metadata):
                    w.add_metadata(r.name, dict(r.metadata))
                    rec.metadata += 1
                elif isinstance(r, Attachment):
                    w.add_attachment(r.log_time, r.create_time, r.name, r.media_type, r.data)
                elif isinstance(r, Footer):
                    rec.complete = True
                good_end = fh.tell()
            rec.stopped_at = "end of file"
        except (McapError, EOFError, ValueError, KeyError) as e:  # the torn tail
            rec.stopped_at = f"{type(e).__name__} after byte {good_end}"
        if header is None or w is None:
            tmp.unlink(missing_ok=True)
            raise ValueError(f"{src}: not an MCAP file (no header)")
        rec.torn_bytes = max(0, size - good_end) if not rec.complete else 0
        w.finish()
    tmp.replace(out)
    return rec
