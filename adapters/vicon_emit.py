"""A Vicon-style emitter: turns a pose (a simulated robot's, or a fixed one) into
UDP Object Stream datagrams on loopback, with fault injection. The HIL demo and
the tests use it; `robotd vicon-emit` runs it standalone.
"""

from __future__ import annotations

import ipaddress
import math
import random
import socket
from collections.abc import Callable
from dataclasses import dataclass

from robotd.runtime.clock import Clock
from robotd_adapters.vicon_udp import ViconObject, build_datagram


@dataclass
class Faults:
    spike_prob: float = 0.0  # per frame
    spike_burst: tuple[int, int] = (1, 3)  # frames per spike event (uniform)
    spike_pos_m: tuple[float, float] = (0.2, 2.0)
    spike_deg: tuple[float, float] = (30.0, 180.0)
    startup_burst: int = 0  # spiked frames at the very start (Fig. 9)
    drop_prob: float = 0.0
    dup_prob: float = 0.0
    reorder_prob: float = 0.0
    extra_objects: int = 0
    garbage_prob: float = 0.0
    freeze_at_s: float | None = None  # from then on every frame repeats the last pose (a stuck bridge, #25)


def require_loopback(host: str) -> None:
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"refusing to send to {host}: the emitter only sends to loopback addresses")


class ViconEmitter:
    """Call :meth:`frame` per capture frame, or :meth:`run` to stream at a rate.

    ``truth()`` gives the pose in the mocap frame (metres, radians). Spiked frames
    are recorded in ``spiked`` (frame numbers) so tests can score the rejection.
    """

    def __init__(self, truth: Callable[[], tuple[float, float, float]], object_name: str, dest: tuple[str, int],
                 faults: Faults | None = None, seed: int = 0, frame0: int = 1):
        require_loopback(dest[0])
        self.truth, self.name, self.dest = truth, object_name, dest
        self.f = faults or Faults()
        self.rng = random.Random(seed)
        self.frame_no = frame0
        self.spiked: set[int] = set()
        self.sent = 0
        self._burst_left = self.f.startup_burst
        self._held: bytes | None = None
        self.frozen: tuple[float, float, float] | None = None  # the pose every frame repeats once frozen
        fam = socket.AF_INET6 if ":" in dest[0] else socket.AF_INET
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        # a room (robotd demo --robots N): more bodies in every frame, each given by its own truth(),
        # and the same datagram to every daemon's port — as one Vicon system serves a whole lab
        self.bodies: list[tuple[str, Callable[[], tuple[float, float, float]]]] = []
        self.also_to: list[tuple[str, int]] = []

    def add_body(self, name: str, truth: Callable[[], tuple[float, float, float]]) -> None:
        self.bodies.append((name, truth))

    def add_destination(self, dest: tuple[str, int]) -> None:
        require_loopback(dest[0])
        self.also_to.append(dest)

    def close(self) -> None:
        self.sock.close()

    def freeze(self) -> tuple[float, float, float]:
        """From now on, every frame carries this pose (new frame numbers, same values bit for bit)."""
        if self.frozen is None:
            self.frozen = self.truth()
        return self.frozen

    def _object(self, frame: int) -> ViconObject:
        x, y, th = self.frozen if self.frozen is not None else self.truth()
        f, r = self.f, self.rng
        spike = False
        if self._burst_left > 0:
            self._burst_left -= 1
            spike = True
        elif r.random() < f.spike_prob:
            self._burst_left = r.randint(*f.spike_burst) - 1
            spike = True
        if spike:
            self.spiked.add(frame)
            kind = r.random()
            if kind < 0.67:  # position jump (maybe with heading)
                d, a = r.uniform(*f.spike_pos_m), r.uniform(-math.pi, math.pi)
                x, y = x + d * math.cos(a), y + d * math.sin(a)
            if kind > 0.33:
                th += math.radians(r.uniform(*f.spike_deg)) * r.choice((-1, 1))
        return ViconObject(self.name, (x * 1000.0, y * 1000.0, 0.0), (0.0, 0.0, th))

    def datagram(self) -> bytes:
        frame = self.frame_no
        self.frame_no += 1
        objs = [self._object(frame)]
        for name, truth in self.bodies:
            x, y, th = truth()
            objs.append(ViconObject(name, (x * 1000.0, y * 1000.0, 0.0), (0.0, 0.0, th)))
        for i in range(self.f.extra_objects):
            objs.insert(i % 2, ViconObject(f"other{i}", (1000.0 * i, -500.0, 10.0), (0.1, 0.0, 0.3 * i)))
        return build_datagram(frame, objs, extra_items=[(7, b"\x01\x02\x03")] if self.f.extra_objects else [])

    def frame(self) -> None:
        f, r = self.f, self.rng
        data = self.datagram()
        if r.random() < f.garbage_prob:
            self._send(bytes(r.randrange(256) for _ in range(r.randint(0, 120))))
        if r.random() < f.drop_prob:
            return
        if self._held is not None:  # reordering: the held frame goes out after its successor
            self._send(data)
            self._send(self._held)
            self._held = None
            return
        if r.random() < f.reorder_prob:
            self._held = data
            return
        self._send(data)
        if r.random() < f.dup_prob:
            self._send(data)

    def _send(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)
        for dest in self.also_to:
            self.sock.sendto(data, dest)
        self.sent += 1

    async def run(self, clock: Clock, rate_hz: float, duration_s: float | None = None) -> None:
        t = t0 = clock.now()
        freeze_at = self.f.freeze_at_s
        while duration_s is None or t - t0 < duration_s:
            if freeze_at is not None and t - t0 >= freeze_at and self.frozen is None:
                self.freeze()
            self.frame()
            t += 1.0 / rate_hz
            await clock.sleep_until(t)

