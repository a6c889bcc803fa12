"""Vicon UDP: datagram sent on loopback → pose yielded to the loop (µs), and parser throughput.

    python bench/bench_vicon.py [--seconds 10] [--rate 250]
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import socket
import statistics
import time

from robotd.runtime.clock import ScaledClock
from robotd_adapters.vicon_udp import MocapTransform, ViconObject, ViconUdpSource, build_datagram, parse_datagram


async def latency(seconds: float, rate: float) -> list[float]:
    clock = ScaledClock()
    src = ViconUdpSource(clock, "127.0.0.1", 0, "robot1", [ipaddress.ip_network("127.0.0.0/8")], MocapTransform())
    await src.open()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent: list[int] = []
    got: list[int] = []
    n = int(seconds * rate)

    async def consume():
        async for _ in src.poses():
            got.append(time.perf_counter_ns())
            if len(got) == n:
                return

    def sender() -> None:  # its own thread, like the mocap PC: the loop only receives
        t = time.perf_counter()
        for k in range(n):
            data = build_datagram(k + 1, [ViconObject("robot1", (100.0 + k, 200.0, 0.0), (0.0, 0.0, 0.1)),
                                          ViconObject("other", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))])
            sent.append(time.perf_counter_ns())
            sock.sendto(data, src.bound)
            t += 1.0 / rate
            time.sleep(max(0.0, t - time.perf_counter()))

    task = asyncio.ensure_future(consume())
    await asyncio.gather(asyncio.to_thread(sender), asyncio.wait_for(task, seconds + 10))
    sock.close()
    await src.close()
    return [(g - s) / 1000.0 for s, g in zip(sent, got, strict=True)]


def throughput(n: int = 200000) -> float:
    data = build_datagram(1, [ViconObject(f"obj{i}", (1.0, 2.0, 3.0), (0.1, 0.2, 0.3)) for i in range(3)])
    t0 = time.perf_counter()
    for _ in range(n):
        parse_datagram(data)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=250.0)
    a = ap.parse_args()
    us = sorted(asyncio.run(latency(a.seconds, a.rate)))
    p99 = us[int(0.99 * (len(us) - 1))]
    print(f"send → pose available at {a.rate:g} Hz over {len(us)} datagrams: "
          f"p50 {statistics.median(us):.0f} µs, p99 {p99:.0f} µs, max {us[-1]:.0f} µs")
    print(f"parser throughput (3 objects per datagram): {throughput():,.0f} datagrams/s")


if __name__ == "__main__":
    main()
