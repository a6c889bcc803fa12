"""Control loop timing: N seconds at R Hz with the sim source and mock sink, in real time.

    python bench/bench_loop.py [--seconds 60] [--rate 200] [--telemetry] [--timer timerfd|asyncio] [--uvloop]
    python bench/bench_loop.py --speed 20 --seconds 120 --rate 100 --telemetry   # CPU per simulated second

Reports lateness p50/p99/max, overruns and the daemon's CPU use (user and system, % of one
core), with what else was going on: the load average and the CPU time the hypervisor took
(steal) during the run. The mission is made endless (a negative arrival tolerance) so the loop
runs for the whole period (``--seconds`` of mission time: real seconds unless ``--speed``, which
runs the simulated clock N× faster and adds the CPU per simulated second). ``--timer asyncio``
measures the fallback (asyncio's timer and, in real time, the 1.2 ms spin the clock used before
it had a timerfd).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

from robotd.config import loader as config
from robotd.daemon import assemble as runtime
from robotd.runtime.clock import ScaledClock

sys.path.insert(0, str(Path(__file__).resolve().parent))
from soak import steal_ms  # noqa: E402 — bench/ is on the path when this runs as a script

ROOT = Path(__file__).resolve().parent.parent


PEER_RADIUS = 0.05
PEER_ORBIT_M = 0.88  # the peers circle the sim room (radius 1) outside its obstacle, far from the goal


class RoomPeers:
    """N peers on one Zenoh session (listening on a free loopback port the daemon connects to), each
    publishing robotd/peerK/pose/filtered at 100 Hz from a thread, circling at 0.3 m/s."""

    def __init__(self, n: int):
        import socket
        import threading

        from robotd.telemetry.bus import Bus, BusSettings, open_session
        from robotd.telemetry.messages import pose_in_frame

        with socket.socket() as sk:
            sk.bind(("127.0.0.1", 0))
            port = sk.getsockname()[1]
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.session = open_session(BusSettings(listen=(self.endpoint,)))
        self.buses = [Bus(self.session, f"peer{i}") for i in range(n)]
        self._stop = threading.Event()

        def run() -> None:
            import math

            t0 = time.monotonic()
            k = 0
            while not self._stop.is_set():
                t = time.monotonic() - t0
                for i, b in enumerate(self.buses):
                    a = 2 * math.pi * i / n + 0.3 * t / PEER_ORBIT_M
                    b.publish("pose/filtered", pose_in_frame(PEER_ORBIT_M * math.cos(a), PEER_ORBIT_M * math.sin(a),
                                                             a + math.pi / 2, time.time()))
                k += 1
                self._stop.wait(max(0.0, t0 + 0.01 * k - time.monotonic()))
        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(5)
        for b in self.buses:
            b.close()
        self.session.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--speed", type=float, default=1.0, help="clock speed, as `robotd run --speed N`")
    ap.add_argument("--uvloop", action="store_true", help="use uvloop's event loop (pip install uvloop)")
    ap.add_argument("--telemetry", action="store_true", help="publish on Zenoh and record MCAP, as `robotd run` does")
    ap.add_argument("--timer", choices=("timerfd", "asyncio"), default="timerfd",
                    help="how the clock's sleeps end: the kernel timer (default) or the asyncio fallback")
    ap.add_argument("--peers", type=int, default=0,
                    help="a room of N peers circling the room, each publishing pose/filtered at 100 Hz over Zenoh "
                         "(implies --telemetry): the peer tracker, the separation monitor and the field's discs")
    args = ap.parse_args()
    args.telemetry = args.telemetry or args.peers > 0
    cfg = config.load(ROOT / "configs" / "sim.yaml")
    cfg = replace(
        cfg,
        controller=replace(cfg.controller, arrive_position_m=-1.0),
        # an endless mission: no stall watchdog (it would end it once the robot sits at the goal)
        loop=replace(cfg.loop, rate_hz=args.rate, mission_timeout_s=args.seconds, stall_window_s=0.0),
    )
    try:
        clock = ScaledClock(args.speed, precise=args.timer == "timerfd")
    except TypeError:  # an older robotd's clock (always asyncio's timer + spin): for before/after figures
        clock = ScaledClock(args.speed)
    loop = runtime.build(cfg, args.speed, clock=clock)
    tmp = None
    if args.telemetry:
        import tempfile

        tmp = tempfile.TemporaryDirectory()
        cfg = replace(cfg, telemetry=replace(cfg.telemetry, log_dir=tmp.name, listen=("tcp/127.0.0.1:0",)))
        peers = None
        if args.peers:
            peers = RoomPeers(args.peers)
            cfg = replace(cfg, telemetry=replace(cfg.telemetry, connect=(peers.endpoint,)))
            from robotd.runtime.peers import PeerSpec, RoomParams

            runtime.attach_room(loop, cfg, RoomParams(tuple(PeerSpec(f"peer{i}", PEER_RADIUS) for i in
                                                            range(args.peers)), cfg.world.robot_radius))
        runtime.attach_telemetry(loop, cfg)
    load0, st0 = os.getloadavg()[0], steal_ms()
    r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    if args.uvloop:
        import uvloop

        uvloop.run(runtime.run_loop(loop))
    else:
        asyncio.run(runtime.run_loop(loop))
    r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    load1, st1 = os.getloadavg()[0], steal_ms()
    if tmp is not None:
        if args.peers:
            s_room = loop.summary().get("room")
            peers.stop()
        runtime.detach_telemetry(loop)
        tmp.cleanup()
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    s = loop.summary()["loop"]
    s["cpu_percent_of_one_core"] = 100.0 * cpu / (w1 - w0)
    s["cpu_user_percent"] = 100.0 * (r1.ru_utime - r0.ru_utime) / (w1 - w0)
    s["cpu_system_percent"] = 100.0 * (r1.ru_stime - r0.ru_stime) / (w1 - w0)
    # per tick: on a loaded machine the loop runs fewer ticks than asked, and % of a core hides that
    s["cpu_us_per_tick"] = 1e6 * cpu / max(loop.stats.ticks, 1)
    s["timer"] = getattr(clock, "timer", "asyncio+spin")
    if args.speed != 1.0:
        s["speed"] = args.speed
        s["cpu_ms_per_simulated_s"] = 1000.0 * cpu / max(loop.stats.elapsed, 1e-9)
    s["load_average_1min"] = [round(load0, 2), round(load1, 2)]  # other work on the machine, start and end
    if st0 is not None and st1 is not None:
        s["steal_percent"] = 100.0 * (st1 - st0) / 1000.0 / (w1 - w0) / (os.cpu_count() or 1)
    s["overrun_fraction"] = s["overruns"] / max(s["ticks"], 1)
    s["event_loop"] = "uvloop" if args.uvloop else "asyncio"
    s["telemetry"] = bool(args.telemetry)
    if args.peers:
        s["peers"] = args.peers
        s["peer_samples_heard"] = sum(p["heard"] for p in s_room["peers"].values())
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in s.items()}, indent=1))


if __name__ == "__main__":
    main()
