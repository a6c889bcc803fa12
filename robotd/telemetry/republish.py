"""Put a log back on Zenoh at its original pace (× speed), for live viewers (and, with
``settings.foxglove``, on a Foxglove WebSocket server fed from that Zenoh session)."""

from __future__ import annotations

import json
import time

from robotd.telemetry.bus import BusSettings, open_session, wall_attachment
from robotd.telemetry.logread import Log


def republish(log: Log, settings: BusSettings, speed: float = 1.0) -> int:
    msgs = sorted(((t, topic, m) for topic, ms in log.messages.items() for t, _, m in ms), key=lambda x: x[0])
    if not msgs:
        return 0
    session = open_session(settings)
    fox = None
    try:
        if settings.foxglove:
            import sys

            from robotd.telemetry.foxglove import FoxgloveBridge

            fox = FoxgloveBridge(session, settings.foxglove, sorted(log.messages))
            print(f"foxglove: {fox.url}", file=sys.stderr)
        t0_log, t0 = msgs[0][0], time.monotonic()
        for t, topic, m in msgs:
            due = t0 + (t - t0_log) / 1e9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing the replay, not synchronising anything
            session.put(topic, json.dumps(m), attachment=wall_attachment(t / 1e9))
    finally:
        if fox is not None:
            fox.stop()
        session.close()
    return len(msgs)
