"""Mock Serializer/Element firmware on a pseudo-terminal: what CI drives the real
``coroware_serial`` sink against.

Observable behaviour of the board: a banner at start and on ``reset``, replies
followed by the ``\\r\\n>`` prompt, ``ACK``/``NAK``, and reply delays that follow the
baud rate (10 bits per character, both directions). Behind it a simulated robot:
the commanded wheel velocities drive :class:`robotd.plant.robot.SimRobot`.

Fault injection (``faults``): ``nak``, ``slow`` (extra delay), ``silent`` (no reply),
``garbage``, ``reset`` (banner instead of a reply), ``vanish`` (the pty closes) —
each applied to the next mogo after it is armed with :meth:`inject`. Standing conditions:
``mute`` (commands are heard and obeyed, nothing is answered: a cut receive wire) and
``reply_delay_s`` (every reply that much later).

The board's kinematics (``kin``) are its own: give it true wheel sizes, channel map and signs
different from a config's to see what a mis-configured daemon does, or to calibrate against it.
"""

from __future__ import annotations

import asyncio
import os
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager

from robotd.plant.robot import SimRobot
from robotd_adapters.coroware import Kinematics

BANNER = "Serializer mock firmware 2.0\r\nRobotics Connection\r\n"
VERSION = "Serializer 2.0 (robotd mock)"


class MockFirmware:
    def __init__(self, robot: SimRobot | None, kin: Kinematics | None = None, baud: int = 19200,
                 slow_s: float = 0.3):
        self.robot, self.kin, self.baud = robot, kin or Kinematics(), baud
        self.slow_s = slow_s
        self.mute = False
        self.garbage_until = 0.0  # monotonic time: until then every reply is line noise (a spewing board)
        self.reply_delay_s = 0.0
        self.version = VERSION  # the answer to `fw` (another board answers differently)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.received: list[tuple[float, str]] = []  # every command line, with monotonic time
        self.pending_faults: deque[str] = deque()
        self.wheels = (0, 0)
        self._buf = bytearray()
        self._queue: asyncio.Queue[str] = asyncio.Queue()
        self._task: asyncio.Task | None = None
        self.closed = False

    def char_time(self, n: int) -> float:
        return 10.0 * n / self.baud

    def inject(self, fault: str) -> None:
        self.pending_faults.append(fault)

    @property
    def commands(self) -> list[str]:
        return [c for _, c in self.received]

    async def start(self) -> None:
        asyncio.get_running_loop().add_reader(self.master, self._readable)
        self._write(BANNER + ">")
        self._task = asyncio.ensure_future(self._serve())

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._drain()
        try:
            asyncio.get_running_loop().remove_reader(self.master)
        except (ValueError, OSError, RuntimeError):
            pass
        if self._task is not None:
            self._task.cancel()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def _write(self, text: str) -> None:
        try:
            os.write(self.master, text.encode())
        except OSError:
            pass

    def _drain(self) -> None:
        """The lines the host wrote just before it closed its end (its final ``stop``): a real board
        reads and executes them, so they are received and executed here too before the pty goes."""
        while select.select([self.master], [], [], 0)[0]:
            before = (len(self._buf), len(self.received))
            self._readable()
            if (len(self._buf), len(self.received)) == before:  # nothing more could be read
                break
        while not self._queue.empty():
            self._reply(self._queue.get_nowait())

    def _readable(self) -> None:
        try:
            data = os.read(self.master, 4096)
        except OSError:
            return
        self._buf += data
        while b"\r" in self._buf:
            line, _, rest = bytes(self._buf).partition(b"\r")
            self._buf = bytearray(rest)
            text = line.decode("ascii", "replace").strip()
            self.received.append((time.monotonic(), text))
            self._queue.put_nowait(text)

    def _set_wheels(self, c1: int, c2: int) -> None:
        self.wheels = (c1, c2)
        if self.robot is not None:
            self.robot.command(*self.kin.from_channels(c1, c2))

    def _reply(self, cmd: str) -> str:
        words = cmd.split()
        if not words:
            return ""
        op = words[0]
        if op == "fw":
            return self.version
        if op == "stop":
            self._set_wheels(0, 0)
            return "ACK"
        if op == "mogo":
            try:
                vals = dict(w.split(":") for w in words[1:])
                c1, c2 = int(vals.get("1", self.wheels[0])), int(vals.get("2", self.wheels[1]))
            except ValueError:
                return "NAK"
            if max(abs(c1), abs(c2)) > self.kin.max_ticks:
                return "NAK"
            self._set_wheels(c1, c2)
            return "ACK"
        if op == "vel":
            return f"{self.wheels[0]} {self.wheels[1]}"
        if op == "vpid":
            return "ACK" if len(words) > 1 else "P:2 I:0 D:5 L:45"
        if op in ("clrenc", "cfg"):
            return "ACK"
        return "NAK"

    async def _serve(self) -> None:
        while True:
            cmd = await self._queue.get()
            fault = self.pending_faults.popleft() if cmd.startswith("mogo") and self.pending_faults else None
            if cmd == "reset":
                fault = "reset"
            reply = self._reply(cmd) if fault not in ("reset",) else ""
            if fault == "nak":
                reply = "NAK"
            elif fault == "garbage" or time.monotonic() < self.garbage_until:
                reply = "\x07#%&?~"
            out = reply + "\r\n>"
            if fault == "reset":
                self._set_wheels(0, 0)  # the board reboots: motors off
                out = "\r\n" + BANNER + ">"
            delay = self.char_time(len(cmd) + 1 + len(out))
            if fault == "slow":
                delay += self.slow_s
            await asyncio.sleep(delay + self.reply_delay_s)  # the wire's own pace, not synchronisation
            if fault == "silent" or self.mute:
                continue
            if fault == "vanish":
                self._set_wheels(0, 0)
                self.close()
                return
            self._write(out)


@contextmanager
def serving_in_thread(fw: MockFirmware) -> Iterator[MockFirmware]:
    """Run the firmware on an event loop of its own thread: a board that keeps answering while
    the daemon's event loop is blocked (how the watchdog is tested)."""
    aio = asyncio.new_event_loop()
    started = threading.Event()

    def main() -> None:
        asyncio.set_event_loop(aio)
        aio.run_until_complete(fw.start())
        started.set()
        aio.run_forever()
        tasks = asyncio.all_tasks(aio)
        for t in tasks:
            t.cancel()
        aio.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))

    t = threading.Thread(target=main, name="mock-firmware", daemon=True)
    t.start()
    try:
        if not started.wait(5.0):
            raise RuntimeError("mock firmware did not start")
        yield fw
    finally:
        aio.call_soon_threadsafe(fw.close)
        aio.call_soon_threadsafe(aio.stop)
        t.join(5.0)
        aio.close()
