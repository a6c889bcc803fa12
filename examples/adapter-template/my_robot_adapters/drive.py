"""``my_udp_drive``: (v, ω) commands to the robot as UDP datagrams, stops confirmed by the robot.

A drive sink is anything with ``simulated``, ``open()``, ``send(v, ω)``, ``stop()`` and
``close()`` (:class:`robotd.runtime.adapters.DriveSink`). robotd has already applied its speed and
acceleration limits; ``stop()`` must return only once the robot confirmed it (or raise): robotd
relies on it on every fault, signal and arrival.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import socket

from my_robot_adapters.protocol import address, decode, encode
from robotd.config.schema import Node
from robotd.runtime.adapters import AdapterContext, DeviceError


class UdpDrive:
    simulated = False  # a real device (robotd.runtime.adapters.is_simulated); True only for a stand-in

    def __init__(self, robot: tuple[str, int], answer_timeout_s: float, attempts: int):
        self.robot, self.timeout, self.attempts = robot, answer_timeout_s, attempts
        self.transport: asyncio.DatagramTransport | None = None
        self._waiting: dict[str, asyncio.Future] = {}
        self._seq = itertools.count(1)
        self.commands = 0

    async def open(self) -> None:
        drive = self

        class Replies(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr) -> None:  # noqa: ANN001
                msg = decode(data)
                if msg is None:
                    return
                key = msg["op"] if msg["op"] == "hello" else f"ack{msg.get('seq')}"
                fut = drive._waiting.pop(key, None)
                if fut is not None and not fut.done():
                    fut.set_result(msg)

        family = socket.AF_INET6 if ":" in self.robot[0] else socket.AF_INET
        try:
            self.transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
                Replies, remote_addr=self.robot, family=family)
        except OSError as e:
            raise DeviceError("drive.robot", f"cannot reach {self.robot[0]}:{self.robot[1]}: {e.strerror or e}",
                              "check the address") from None
        if not await self._ask("hello", encode("hello")):  # the robot is there before anything moves
            raise DeviceError("drive.robot", f"no answer from {self.robot[0]}:{self.robot[1]} within "
                                             f"{self.timeout:g} s", "is the robot on and listening?", usage=False)

    async def _ask(self, key: str, datagram: bytes) -> bool:
        """Send and wait for the answer, resending up to ``attempts`` times."""
        for _ in range(self.attempts):
            fut = asyncio.get_running_loop().create_future()
            self._waiting[key] = fut
            self.transport.sendto(datagram)
            try:
                await asyncio.wait_for(fut, self.timeout)
                return True
            except TimeoutError:
                continue
            finally:
                self._waiting.pop(key, None)
        return False

    async def send(self, v: float, omega: float) -> None:
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"refusing a non-finite command ({v}, {omega})")
        self.transport.sendto(encode("cmd", v=v, omega=omega))
        self.commands += 1

    async def stop(self) -> None:
        seq = next(self._seq)
        if not await self._ask(f"ack{seq}", encode("stop", seq=seq)):
            raise TimeoutError(f"stop not confirmed by {self.robot[0]}:{self.robot[1]} "
                               f"after {self.attempts} attempts")

    def diagnostics(self) -> dict:
        """Optional: shown under ``"drive"`` in `robotd run --json`."""
        return {"commands": self.commands}

    async def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


def create(options: Node, ctx: AdapterContext) -> UdpDrive:
    return UdpDrive(address(options, "robot", "127.0.0.1:51011"),
                    options.number("answer_timeout_s", 0.2, gt=0, le=5),
                    options.integer("attempts", 3, ge=1, le=10))
