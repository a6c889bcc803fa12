"""Telemetry figures: recorder throughput, publishing cost per tick, replay speed, MCAP size.

    python bench/bench_telemetry.py
"""

from __future__ import annotations

import asyncio
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from robotd.config import loader as config
from robotd.offline.replay import recompute
from robotd.runtime import assemble as runtime
from robotd.telemetry.bus import Bus, BusSettings, open_session
from robotd.telemetry.logread import read_log
from robotd.telemetry.recorder import Recorder

ROOT = Path(__file__).resolve().parent.parent


def recorder_throughput(tmp: Path, n: int = 50000) -> float:
    s = open_session(BusSettings())
    rec = Recorder(s, "robotd/bench/**", tmp / "throughput.mcap", queue_size=n + 10).start()
    bus = Bus(s, "bench")
    msg = {"t": 1.0, "k": 1, "pose": {"t": 1.0, "x": 0.1, "y": 0.2, "theta": 0.3}, "v_raw": 0.5, "omega_raw": 1.0,
           "v": 0.5, "omega": 1.0, "prev": [0.4, 0.9], "sigma": 1, "theta_d": 0.1, "phi": 0.3, "s_d": 0.5,
           "F": [0.1, 0.2]}
    t0 = time.perf_counter()
    for _ in range(n):
        bus.publish("cmd", msg)
    rec.stop()
    dt = time.perf_counter() - t0
    s.close()
    return rec.log.messages / dt, rec.dropped


def long_run(tmp: Path, seconds: float = 144.0, speed: float = 20.0) -> tuple[dict, float]:
    cfg = config.load(ROOT / "configs" / "sim.yaml")
    cfg = replace(cfg, controller=replace(cfg.controller, arrive_position_m=-1.0),
                  loop=replace(cfg.loop, mission_timeout_s=seconds),
                  telemetry=replace(cfg.telemetry, log_dir=str(tmp)))
    loop = runtime.build(cfg, speed)
    runtime.attach_telemetry(loop, cfg)
    costs: list[float] = []
    real = loop._publish

    def timed(*a):
        t0 = time.perf_counter()
        real(*a)
        costs.append(time.perf_counter() - t0)

    loop._publish = timed
    asyncio.run(runtime.run_loop(loop))
    log = runtime.detach_telemetry(loop)
    costs.sort()
    return {"log": log, "ticks": loop.stats.ticks, "publish_us_p50": costs[len(costs) // 2] * 1e6,
            "publish_us_p99": costs[int(0.99 * (len(costs) - 1))] * 1e6}, cfg


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rate, dropped = recorder_throughput(tmp)
        print(f"recorder throughput: {rate:,.0f} messages/s into MCAP ({dropped} dropped)")
        rt, _ = long_run(tmp, 20.0, 1.0)
        print(f"publishing cost added to a tick (real time, 100 Hz): p50 {rt['publish_us_p50']:.1f} µs, "
              f"p99 {rt['publish_us_p99']:.1f} µs ({rt['ticks']} ticks)")
        secs = 144.0
        info, cfg = long_run(tmp, secs, 20.0)
        size = os.path.getsize(info["log"])
        print(f"MCAP size: {size / 1e6:.2f} MB for {secs:g} s = {size / (secs / 60) / 1e6:.2f} MB per minute")
        t0 = time.perf_counter()
        log = read_log(info["log"])
        r = recompute(log, cfg)  # the effective config: this bench changed it in code, not in YAML
        dt = time.perf_counter() - t0
        print(f"replay of a {secs:g} s run at 100 Hz ({r['commands']} commands): {dt:.2f} s incl. reading "
              f"({secs / dt:.0f}× real time), identical={r['identical']}")
        print(json.dumps({"throughput": rate, "publish_us_p50": rt["publish_us_p50"],
                          "publish_us_p99": rt["publish_us_p99"], "bytes_per_min": size / (secs / 60),
                          "replay_s": dt}))


if __name__ == "__main__":
    main()
