"""`robotd serve` with `telemetry.ros2`: the mission start that opens the ROS 2 session does it off
the event loop (#27 review) — a router that takes seconds to answer (here one that never does)
must not stop the daemon answering queries, or let a second start in meanwhile."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import time

import yaml
from helpers import ROOT

from robotd.config import loader


def test_a_start_waiting_for_the_ros2_router_leaves_the_event_loop_running(tmp_path):
    from robotd.daemon.serve import Server

    # a real TCP listener that accepts and never speaks: Zenoh's handshake waits for its open timeout
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"listen": ["tcp/127.0.0.1:0"], "record": False, "ros2": True}
    d["ros2"] = {"connect": [f"tcp/127.0.0.1:{silent.getsockname()[1]}"]}
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(d))
    srv = Server(loader.load(p), speed=5.0, log=lambda *a, **k: None)
    seen: dict = {}

    async def drive_it(s: Server) -> None:
        try:
            gaps: list[float] = []
            done = asyncio.Event()

            async def ticker() -> None:  # what a tick or the watchdog would see: the loop's own turns
                last = time.monotonic()
                while not done.is_set():
                    await asyncio.sleep(0.01)
                    now = time.monotonic()
                    gaps.append(now - last)
                    last = now

            tick = asyncio.ensure_future(ticker())
            t0 = time.monotonic()
            start = asyncio.ensure_future(s._start((0.0, 0.0, 0.0)))
            while not s.starting and not start.done():
                await asyncio.sleep(0.005)
            assert not start.done(), "the start returned before opening the ROS 2 session"
            await asyncio.sleep(0.5)  # well into the handshake that will not come
            seen["status"] = await s._handle("status", s.mission_key("status"), b"")
            seen["second"] = await s._handle("start", s.mission_key("start"), b'{"robot": "sim1", "goal": [0, 0, 0]}')
            seen["result"] = await start
            seen["waited_s"] = time.monotonic() - t0
            done.set()
            await tick
            seen["max_gap_s"] = max(gaps)
        finally:  # a failed check above must not leave the daemon serving
            os.kill(os.getpid(), signal.SIGTERM)

    tasks: list = []
    try:
        code = asyncio.run(srv.serve(lambda s: tasks.append(asyncio.ensure_future(drive_it(s)))))
    finally:
        silent.close()
    assert code == 143
    ok, body = seen["status"]
    assert ok and body["state"] == "idle", body
    ok, body = seen["second"]
    assert not ok and body["reason"] == "busy", body
    ok, body = seen["result"]
    assert not ok and body["reason"] == "config" and "ROS 2 router" in body["error"], body
    assert seen["waited_s"] > 1.0  # the stall was real …
    assert seen["max_gap_s"] < 0.5, seen  # … and the event loop went on turning through it
    assert srv.current is None and not srv.starting
