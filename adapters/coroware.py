"""``coroware_serial`` drive sink: the Serializer/Element ASCII protocol of CoroWare's
CoroBot bases (spec/protocols.md).

Framing: a command is a line ending in ``\\r``; a reply is complete when the prompt
``\\r\\n>`` arrives. One command is in flight at a time; while the line is busy the
newest (v, ω) replaces any older one waiting. A reply timeout, ``NAK``, garbage or an
unexpected banner (the board reset) is a fault: the sink tries to stop the wheels,
records the fault with its kind, reconnects with backoff, and — unless the config
allows resuming — makes the next ``send`` raise so the mission ends.

*Unverified*, so configurable: which channel is the left side and each channel's
sign; the board has no command timeout of its own (we assume none: the host re-sends
and stops).
"""

from __future__ import annotations

import asyncio
import os
import time

import serial

from robotd.config.plant import kinematics_options
from robotd.config.schema import Node
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import AdapterContext
from robotd.runtime.resolution import SubTick

PROMPT = b"\r\n>"


class SinkFault(RuntimeError):
    def __init__(self, kind: str, detail: str = ""):
        super().__init__(f"{kind}{': ' + detail if detail else ''}")
        self.kind = kind


class CorowareSerialSink:
    simulated = False

    def __init__(self, port: str, baud: int, kin: Kinematics, reply_timeout_s: float = 0.1,
                 resume_after_fault: bool = False, vpid: str | None = None, resend_s: float = 0.1,
                 subtick: bool = True):
        self.port_name, self.baud, self.kin = port, baud, kin
        # sub-tick commands: each wheel's rounding residual is carried to the next mogo
        self.subtick = SubTick(2, kin.max_ticks, enabled=subtick)
        self.reply_timeout = reply_timeout_s
        self.resume = resume_after_fault
        self.vpid = vpid
        self.resend_s = resend_s
        self.ser: serial.Serial | None = None
        self._buf = bytearray()
        self._reply: asyncio.Future[bytes] | None = None
        self._lock = asyncio.Lock()  # one command in flight
        self._newest: tuple[float, float] | None = None  # (v, ω) requested; quantised when sent
        self._wake = asyncio.Event()
        self._writer: asyncio.Task | None = None
        self._recovering: asyncio.Task | None = None
        self._fault: SinkFault | None = None  # a fault the mission has not been told about
        self.faults: list[tuple[float, str]] = []
        self.reconnects = 0
        self.ready = False
        self.firmware = ""
        self.last_write = 0.0
        self._newest_t = 0.0
        self.timings: list[tuple[float, float]] = []
        self.commands = 0

    # --- serial plumbing ---------------------------------------------------------
    def _open_port(self) -> None:
        self.ser = serial.Serial(self.port_name, self.baud, timeout=0, write_timeout=0, exclusive=True)
        self._buf.clear()
        asyncio.get_running_loop().add_reader(self.ser.fileno(), self._readable)

    def _close_port(self) -> None:
        if self.ser is not None:
            try:
                asyncio.get_running_loop().remove_reader(self.ser.fileno())
            except (ValueError, OSError):
                pass
            try:
                self.ser.close()
            except OSError:
                pass
            self.ser = None

    def _readable(self) -> None:
        try:
            data = os.read(self.ser.fileno(), 4096)
        except OSError as e:
            self._fail_pending(SinkFault("port lost", str(e)))
            return
        if not data:
            self._fail_pending(SinkFault("port lost", "end of file"))
            return
        self._buf += data
        while True:
            i = self._buf.find(PROMPT)
            if i < 0:
                break
            text = bytes(self._buf[:i]).strip(b"\r\n")
            del self._buf[: i + len(PROMPT)]
            if self._reply is not None and not self._reply.done():
                self._reply.set_result(text)
            else:
                self._fail_pending(SinkFault("unexpected output", repr(text[:40])))
        if len(self._buf) > 512:  # a reply that never ends in a prompt is garbage, not a reply
            self._buf.clear()
            self._fail_pending(SinkFault("garbage", "no prompt in 512 bytes"))

    def _fail_pending(self, fault: SinkFault) -> None:
        if self._reply is not None and not self._reply.done():
            self._reply.set_exception(fault)
        else:
            self._on_fault(fault)

    async def _await_reply(self, what: str) -> str:
        self._reply = asyncio.get_running_loop().create_future()
        try:
            text = await asyncio.wait_for(self._reply, self.reply_timeout)
        except TimeoutError:
            raise SinkFault("reply timeout", f"{what!r} got no prompt in {self.reply_timeout * 1000:.0f} ms") from None
        finally:
            self._reply = None
        return text.decode("ascii", "replace")

    async def command(self, line: str, *, skip_banner: bool = False) -> str:
        """Send one command and return its reply text (raises SinkFault)."""
        async with self._lock:
            if self.ser is None:
                raise SinkFault("port lost", "not open")
            self._reply = asyncio.get_running_loop().create_future()
            self.last_write = time.perf_counter()
            try:
                self.ser.write(line.encode() + b"\r")
            except (OSError, serial.SerialException) as e:
                raise SinkFault("port lost", str(e)) from None
            self.commands += 1
            reply = self._reply
            try:
                text = await asyncio.wait_for(reply, self.reply_timeout)
            except TimeoutError:
                ms = self.reply_timeout * 1000
                raise SinkFault("reply timeout", f"{line!r} got no prompt in {ms:.0f} ms") from None
            finally:
                self._reply = None
            out = text.decode("ascii", "replace")
            while skip_banner and "\n" in out:  # a power-up banner before the reply: read on
                out = await self._await_reply(line)
            return out

    async def _ack(self, line: str) -> None:
        reply = await self.command(line)
        if reply == "NAK":
            raise SinkFault("NAK", line)
        if reply != "ACK":
            kind = "unexpected banner (board reset?)" if "\n" in reply or len(reply) > 8 else "garbage"
            raise SinkFault(kind, f"{line!r} → {reply[:40]!r}")

    async def _handshake(self) -> None:
        fw = await self.command("fw", skip_banner=True)
        if not fw or fw in ("NAK", "ACK"):
            raise SinkFault("handshake", f"fw replied {fw!r}")
        self.firmware = fw.splitlines()[-1]
        if self.vpid:
            await self._ack(f"vpid {self.vpid}")
        await self._ack("stop")

    # --- faults and reconnection -------------------------------------------------
    def _on_fault(self, fault: SinkFault) -> None:
        if not self.ready:
            return
        self.ready = False
        self.subtick.reset()
        self.faults.append((time.monotonic(), fault.kind))
        if not self.resume:
            self._fault = fault
        self._recovering = asyncio.get_running_loop().create_task(self._recover())

    async def _recover(self) -> None:
        # stop first on the line we have, then reconnect
        try:
            await self._ack("stop")
        except SinkFault:
            pass
        delay = 0.05
        while True:
            self._close_port()
            try:
                self._open_port()
                await self._handshake()
                self.reconnects += 1
                self.ready = True
                return
            except (SinkFault, OSError, serial.SerialException):
                await asyncio.sleep(delay)  # backoff between reconnection attempts
                delay = min(2 * delay, 2.0)

    async def _write_loop(self) -> None:
        """Send the newest command whenever the line is free; re-send it every resend_s so a
        board without its own timeout keeps hearing from us."""
        while True:
            try:
                await asyncio.wait_for(self._wake.wait(), self.resend_s)
            except TimeoutError:
                pass
            self._wake.clear()
            if not self.ready or self._newest is None:
                continue
            c1, c2, _ = self.kin.to_channels(*self._newest, self.subtick)
            handed = self._newest_t
            try:
                await self._ack(f"mogo 1:{c1} 2:{c2}")
            except SinkFault as f:
                self._on_fault(f)
            else:
                # (handed over by the loop → first byte written, → acknowledged), for the bench
                self.timings.append((self.last_write - handed, time.perf_counter() - handed))

    # --- DriveSink -----------------------------------------------------------------
    async def open(self) -> None:
        try:
            self._open_port()
        except (OSError, serial.SerialException) as e:
            raise SinkFault("cannot open port", f"{self.port_name}: {e}") from None
        await self._handshake()
        self.ready = True
        self._writer = asyncio.ensure_future(self._write_loop())

    async def send(self, v: float, omega: float) -> None:
        if self._fault is not None:
            raise self._fault
        self._newest = (v, omega)
        self._newest_t = time.perf_counter()
        self._wake.set()

    async def stop(self) -> None:
        self._newest = None
        self.subtick.reset()
        deadline = time.monotonic() + 1.0
        while True:
            try:
                await self._ack("stop")
                return
            except SinkFault as f:
                if time.monotonic() > deadline:
                    raise SinkFault("stop not confirmed", str(f)) from None
                if self.ready:
                    self._on_fault(f)
                await asyncio.sleep(0.02)  # let the reconnect run; bounded by the deadline

    async def close(self) -> None:
        for t in (self._writer, self._recovering):
            if t is not None:
                t.cancel()
        self._close_port()

    def diagnostics(self) -> dict:
        return {"firmware": self.firmware, "commands": self.commands, "reconnects": self.reconnects,
                "faults": [k for _, k in self.faults],
                "resolution": {**self.kin.resolution(), "subtick": self.subtick.enabled}}

    @property
    def command_floor(self) -> tuple[float, float] | None:
        """(m/s, rad/s) per tick when commands below half of it are lost to rounding (sub-tick off):
        the stall monitor names them; None when sub-tick commands deliver them."""
        if self.subtick.enabled:
            return None
        r = self.kin.resolution()
        return r["m_per_s_per_tick"], r["rad_per_s_per_tick"]


def kinematics(opts: Node) -> Kinematics:
    return Kinematics(**kinematics_options(opts))


def create_sink(opts: Node, ctx: AdapterContext) -> CorowareSerialSink:
    return CorowareSerialSink(
        port=opts.string("port"),
        baud=opts.integer("baud", 19200, ge=300),
        kin=kinematics(opts),
        reply_timeout_s=opts.number("reply_timeout_s", 0.1, gt=0),
        resume_after_fault=opts.boolean("resume_after_fault", False),
        vpid=opts.raw("vpid", None),
        resend_s=opts.number("resend_s", 0.1, gt=0),
        subtick=opts.boolean("subtick", True),
    )
