"""The in-process recorder keeps off the control loop's ticks (robotd/telemetry/quiet.py), and a
loop that leaves it no window, or stops ticking, never stops the log."""

from __future__ import annotations

import asyncio
import bisect
import time
from dataclasses import replace

from helpers import ROOT

from robotd import config
from robotd.telemetry import quiet as quiet_mod
from robotd.telemetry import recorder as recorder_mod
from robotd.telemetry.bus import Bus, BusSettings, open_session
from robotd.telemetry.recorder import MIN_PER_TICK, TICK_WAIT_S, Recorder
from robotd_adapters.demo import run_demo


def test_the_recorder_writes_between_ticks_not_into_them(tmp_path, monkeypatch):
    # The hardware path with telemetry, as the soak runs it. Every close_at() the loop makes
    # starts a closed stretch that lasts until its next call (the tick is over by then).
    closes: list[tuple[float, float]] = []  # (called at, closes at)
    writes: list[float] = []
    close_at, record = quiet_mod.QuietWindow.close_at, recorder_mod.McapLog.record

    def spy_close(self, t):  # noqa: ANN001, ANN202
        closes.append((time.monotonic(), t))
        close_at(self, t)

    def spy_record(self, *a, **k):  # noqa: ANN002, ANN003, ANN202
        writes.append(time.monotonic())
        return record(self, *a, **k)

    monkeypatch.setattr(quiet_mod.QuietWindow, "close_at", spy_close)
    monkeypatch.setattr(recorder_mod.McapLog, "record", spy_record)
    cfg = config.load(ROOT / "configs/sim.yaml")
    cfg = replace(cfg, loop=replace(cfg.loop, rate_hz=200.0))
    loop, _, code = asyncio.run(run_demo(cfg, 19200, log_dir=tmp_path))
    assert code is None and loop.mission.reason == "arrived"
    ticks = [c for c in closes if c[1] != float("inf")]
    assert len(ticks) >= loop.stats.ticks - 1  # the loop closed the window before every sleep
    # the stretch starts before the deadline by the clock's spin and then some
    assert all(t < called + 0.005 for called, t in ticks)
    starts = [t for _, t in ticks]
    ends = [called for called, _ in closes[1:]] + [float("inf")]
    inside = 0
    for w in writes:
        i = bisect.bisect_right(starts, w) - 1
        if i >= 0 and w < ends[i]:
            inside += 1
    # without the window ~40 % of the writes land in these stretches (they are 2 ms of every 5)
    assert len(writes) > 1000
    assert inside <= 0.02 * len(writes), (inside, len(writes))


def test_a_loop_that_stops_ticking_with_the_window_closed_does_not_stop_the_log(tmp_path):
    session = open_session(BusSettings(listen=()))
    try:
        rec = Recorder(session, "robotd/q1/**", tmp_path / "q.mcap").start()
        rec.quiet.close_at(time.monotonic() - 1.0)  # closed, and no tick will ever reopen it
        bus = Bus(session, "q1")
        n = 100 * MIN_PER_TICK  # ~2 s of waits; one message per wait would outlast stop()'s 10 s
        t0 = time.monotonic()
        for i in range(n):
            bus.publish("diagnostics", {"t": float(i), "event": "x", "counters": {}})
        rec.stop(expect=n, timeout=5.0)
        took = time.monotonic() - t0
        written = rec.log.messages + sum(rec.log.invalid.values())
        assert written == n and rec.dropped == 0
        # a few per wait: it did wait for ticks that never came, and gave up on each in time
        assert took >= (n / MIN_PER_TICK - 1) * TICK_WAIT_S
    finally:
        session.close()
