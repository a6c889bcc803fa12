"""``coroware_serial`` drive sink: the Serializer/Element ASCII protocol of CoroWare's
CoroBot bases (spec/protocols.md). User documentation: docs/serial.md.

Framing: a command is a line ending in ``\\r``; a reply is complete when the prompt
``\\r\\n>`` arrives. One command is in flight at a time; while the line is busy the
newest (v, ω) replaces any older one waiting. Replies carry no id, so they are matched by
count (the board answers each command once, in order): a reply to a command we gave up on is
discarded, never taken for the next one; after any fault the line is re-synchronised with
``fw`` before it is trusted again.

A reply timeout, ``NAK``, garbage or an unexpected banner (the board reset) is a fault: the
sink tries to stop the wheels, records the fault with its kind, re-synchronises (re-opening the
port only if it was lost, and only if it is still the same device: see serial_port.py) and —
unless the config allows resuming — makes the next ``send`` raise so the mission ends. With
resuming, a board unreachable for ``unreachable_timeout_s`` ends the mission too.

*Unverified*, so configurable: which channel is the left side and each channel's sign; the
board has no command timeout of its own (we assume none: the host re-sends, stops, and runs a
watchdog thread that sends ``stop`` when the loop goes quiet).

A late reply is a stalled board, and a stalled board keeps its wheels on the last ``mogo``: it
reads nothing else until it has answered, so the ``stop`` we write on the timeout is executed
only when the stall ends (#24: a 0.3 s stall after a fast tight turn took a robot out of free
space). Nothing on the host can cut a stall short; ``stall_budget_s`` (``stall_budget_s`` here)
is the longest one the last line plans for (it holds every command that long before braking,
runtime/monitors/last_line.py). Stalls are measured (``max_stall_s``) and one beyond the budget is
counted (``stalls_over_budget``).
"""

from __future__ import annotations

import asyncio
import math
import os
import select
import termios
import threading
import time
from dataclasses import replace
from pathlib import Path

import serial

from robotd.config.devices import check_command_line, check_vpid
from robotd.config.plant import STALL_BUDGET_S, kinematics_options
from robotd.config.schema import ConfigError, Node
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import AdapterContext, DeviceError
from robotd.runtime.resolution import SubTick
from robotd.runtime.watchdog import Watchdog
from robotd_adapters.serial_port import (
    BY_ID_DIR,
    DeviceIdentity,
    check_baud,
    different_device,
    identify,
    open_serial,
    with_firmware,
)

PROMPT = b"\r\n>"
# Stray prompts tolerated between two real replies (line noise echoing a CR): more is garbage (#25).
MAX_UNSOLICITED = 5


class SinkFault(RuntimeError):
    def __init__(self, kind: str, detail: str = ""):
        super().__init__(f"{kind}{': ' + detail if detail else ''}")
        self.kind = kind


def wire_time(n_chars: int, baud: int) -> float:
    """Seconds n characters take on the line (8N1: 10 bits each)."""
    return 10.0 * n_chars / baud


# the longest mogo exchange: command with its \r, then reply and prompt
MOGO_ROUND_TRIP_CHARS = len("mogo 1:-127 2:-127\r") + len("NAK\r\n>")


def reply_kind(reply: str) -> str:
    """What an unexpected reply is: a reset banner is several lines of printable text (the board
    printed its greeting); anything else — bytes that are not printable ASCII, line noise, a
    baud-rate mismatch — is garbage, and named so (#25: not "board reset?")."""
    lines = [ln for ln in reply.replace("\r", "\n").split("\n") if ln]
    printable = all(ln.isascii() and ln.isprintable() for ln in lines) and "\ufffd" not in reply
    if printable and len(lines) > 1 and sum(c.isalpha() for c in reply) >= len(reply) // 3:
        return "unexpected banner (board reset?)"
    return "garbage"


class CorowareSerialSink:
    simulated = False

    def __init__(self, port: str, baud: int, kin: Kinematics, reply_timeout_s: float = 0.1,
                 resume_after_fault: bool = False, vpid: str | None = None, resend_s: float = 0.1,
                 unreachable_timeout_s: float = 1.0, handshake_timeout_s: float = 1.0, watchdog_s: float = 0.2,
                 by_id_dir: Path = BY_ID_DIR, subtick: bool = True, stop_retry_s: float = 3.0,
                 stall_budget_s: float = STALL_BUDGET_S):
        self.port_name, self.baud, self.kin = port, baud, kin
        # the longest a stalled board may keep executing a command (read by the last line at open)
        self.stall_budget_s = stall_budget_s
        self.max_stall_s = 0.0  # the longest command → reply time seen, late replies included
        self.stalls_over_budget = 0
        self._written_at: dict[int, float] = {}  # sequence number → when it was written (until answered)
        self._last_line = ""  # the last line written: close() makes sure it is a stop
        # sub-tick commands: each wheel's rounding residual is carried to the next mogo
        self.subtick = SubTick(2, kin.max_ticks, enabled=subtick)
        self.reply_timeout = reply_timeout_s
        self.handshake_timeout = handshake_timeout_s
        self.unreachable_timeout = unreachable_timeout_s
        self.resume = resume_after_fault
        self.vpid = vpid
        self.resend_s = resend_s
        self.stop_retry_s = stop_retry_s  # at close, how long an unconfirmed stop is retried
        self._stop_heard = True  # the board acknowledged a stop after the last mogo written
        self.final_stops = 0  # blind stops written at close because none was confirmed
        self.by_id_dir = by_id_dir
        self.ser: serial.Serial | None = None
        self._buf = bytearray()
        self._reply: asyncio.Future[bytes] | None = None
        self._lock = asyncio.Lock()  # one command in flight
        # Replies carry no id, but the board answers every command once and in order, so the k-th
        # prompt since the line was last synchronised answers the k-th command written. The
        # watchdog thread writes too, hence a thread lock around "number it, write it".
        self._wire = threading.Lock()
        self._sent = 0
        self._answered = 0
        self._reply_n = 0
        self._sync_q: asyncio.Queue[bytes] | None = None  # while synchronising, every reply goes here
        self._port_lost = False
        self._newest: tuple[float, float] | None = None  # (v, ω) requested; quantised when sent
        self._wake = asyncio.Event()
        self._writer: asyncio.Task | None = None
        self._recovering: asyncio.Task | None = None
        self._fault: SinkFault | None = None  # a fault the mission has not been told about
        self._refused: SinkFault | None = None  # a different device at our path: never talk to it
        self._unready_since: float | None = None
        self.faults: list[tuple[float, str]] = []
        self.reconnects = 0
        self.reopens = 0
        self.late_replies = 0  # answers to commands we had stopped waiting for: discarded
        self.unsolicited = 0  # answers to nothing we sent: discarded
        self._unsolicited_run = 0  # of them since the last real reply
        self.ready = False
        self.firmware = ""
        self.identity: DeviceIdentity | None = None
        self.last_write = 0.0
        self._newest_t = 0.0
        self.timings: list[tuple[float, float]] = []
        self.commands = 0
        self.watchdog = Watchdog(watchdog_s, self._watchdog_stop, "coroware-watchdog") if watchdog_s > 0 else None

    # --- serial plumbing ---------------------------------------------------------
    def _attach(self, ser: serial.Serial) -> None:
        self.ser = ser
        self._buf.clear()
        self._port_lost = False
        asyncio.get_running_loop().add_reader(ser.fileno(), self._readable)

    def _close_port(self) -> None:
        with self._wire:
            ser, self.ser = self.ser, None
        if ser is not None:
            try:
                asyncio.get_running_loop().remove_reader(ser.fileno())
            except (ValueError, OSError):
                pass
            try:
                ser.close()
            except OSError:
                pass

    def _write(self, line: str) -> int:
        """Write one command line; returns its sequence number. Called from the watchdog thread too.
        The line is checked again here: printable ASCII only, so it can only ever be one command."""
        try:
            data = check_command_line(line).encode("ascii") + b"\r"
        except ValueError as e:
            raise SinkFault("refused", str(e)) from None
        with self._wire:
            if self.ser is None:
                raise SinkFault("port lost", "not open")
            try:
                n = os.write(self.ser.fileno(), data)
            except BlockingIOError:
                raise SinkFault("write blocked", f"{line!r}: the output buffer is full") from None
            except OSError as e:
                raise SinkFault("port lost", str(e)) from None
            if n != len(data):  # the driver's buffer is full: the board is not reading
                raise SinkFault("write blocked", f"{n} of {len(data)} bytes of {line!r} written")
            self._sent += 1
            self.last_write = time.perf_counter()
            self._written_at[self._sent] = self.last_write
            self._last_line = line
            return self._sent

    def _flush_input(self) -> None:
        self._buf.clear()
        if self.ser is not None:
            try:
                termios.tcflush(self.ser.fileno(), termios.TCIFLUSH)
            except termios.error:
                pass

    def _readable(self) -> None:
        try:
            data = os.read(self.ser.fileno(), 4096)
        except BlockingIOError:
            return
        except OSError as e:
            self._lost(str(e))
            return
        if not data:
            # with VMIN=0 a tty read of nothing returns b"" too: only a hang-up is the end
            if self._hung_up():
                self._lost("hung up")
            return
        self._buf += data
        while True:
            i = self._buf.find(PROMPT)
            if i < 0:
                break
            text = bytes(self._buf[:i]).strip(b"\r\n")
            del self._buf[: i + len(PROMPT)]
            self._on_reply(text)
        if len(self._buf) > 512:  # a reply that never ends in a prompt is garbage, not a reply
            self._buf.clear()
            self._fail_pending(SinkFault("garbage", "no prompt in 512 bytes"))

    def _hung_up(self) -> bool:
        p = select.poll()
        p.register(self.ser.fileno(), select.POLLIN)
        return any(ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL) for _, ev in p.poll(0))

    def _lost(self, why: str) -> None:
        # a hung-up tty stays readable forever: stop watching it before anything else
        try:
            asyncio.get_running_loop().remove_reader(self.ser.fileno())
        except (ValueError, OSError, AttributeError):
            pass
        self._port_lost = True
        self._fail_pending(SinkFault("port lost", why))

    def _on_reply(self, text: bytes) -> None:
        self._answered += 1
        self._measure_stall(self._answered)
        if self._sync_q is not None:
            self._sync_q.put_nowait(text)
            return
        n = self._answered
        if self._reply is not None and not self._reply.done() and n == self._reply_n:
            self._unsolicited_run = 0
            self._reply.set_result(text)
        elif n <= self._sent:
            self.late_replies += 1  # a command we gave up on, or the watchdog's stop
        else:
            self._answered = self._sent  # answers nothing we sent: not a reply at all
            if b"\n" in text or len(text) > 8:
                self._fail_pending(SinkFault(reply_kind(text.decode("ascii", "replace")), repr(text[:40])))
            else:
                self.unsolicited += 1
                self._unsolicited_run += 1
                if self._unsolicited_run > MAX_UNSOLICITED:  # a board spewing prompts is not a board we can trust
                    self._unsolicited_run = 0
                    self._fail_pending(SinkFault("garbage", f"more than {MAX_UNSOLICITED} prompts answering "
                                                            "nothing since the last real reply"))

    def _measure_stall(self, n: int) -> None:
        """How long the board took to answer command ``n``: while it had not, it executed nothing
        after it (a stall longer than the budget is outside what the last line planned for)."""
        with self._wire:
            written = self._written_at.pop(n, None)
            if len(self._written_at) > 64:  # numbers skipped by a resync are never answered
                for k in [k for k in self._written_at if k < n]:
                    del self._written_at[k]
        if written is None:
            return
        took = time.perf_counter() - written
        self.max_stall_s = max(self.max_stall_s, took)
        if took > self.stall_budget_s:
            self.stalls_over_budget += 1

    def _fail_pending(self, fault: SinkFault) -> None:
        if self._reply is not None and not self._reply.done():
            self._reply.set_exception(fault)
        else:
            self._on_fault(fault)

    async def command(self, line: str) -> str:
        """Send one command and return its reply text (raises SinkFault)."""
        async with self._lock:
            if self._port_lost:
                raise SinkFault("port lost", "hung up")
            fut = self._reply = asyncio.get_running_loop().create_future()
            try:
                self._reply_n = self._write(line)
                self.commands += 1
                await asyncio.wait({fut}, timeout=self.reply_timeout)
                if not fut.done() and self.ser is not None and not self._port_lost \
                        and select.select([self.ser.fileno()], [], [], 0)[0]:
                    # the reply may be waiting unread: after a freeze (SIGSTOP, swap) the timer and
                    # the readable fd come due together, and the answer must win
                    self._readable()
                if not fut.done():
                    ms = self.reply_timeout * 1000
                    raise SinkFault("reply timeout", f"{line!r} got no prompt in {ms:.0f} ms (drive.reply_timeout_s)")
                text = fut.result()
            finally:
                self._reply = None
            return text.decode("ascii", "replace")

    async def _ack(self, line: str) -> None:
        if line.startswith("mogo"):
            self._stop_heard = False  # written now: until a stop is acknowledged, the wheels may turn
        reply = await self.command(line)
        if reply == "NAK":
            raise SinkFault("NAK", line)
        if reply != "ACK":
            raise SinkFault(reply_kind(reply), f"{line!r} → {reply[:40]!r}")
        if line == "stop":
            self._stop_heard = True

    async def _sync(self, strict: bool) -> str:
        """Bring the line to a known state and return the firmware's answer to ``fw``.

        Stale input is flushed; a banner before the answer is skipped. With ``strict`` (a fresh
        open: nothing can be outstanding) any other answer fails the handshake. Otherwise (after
        a fault) ``ACK``/``NAK`` before the version are late replies and are skipped, and after
        the version we wait for the line to go quiet, so no reply still on its way is later
        taken for the answer to the next command."""
        async with self._lock:
            if self.ser is None or self._port_lost:
                raise SinkFault("port lost", "not open")
            self._flush_input()
            q = self._sync_q = asyncio.Queue()
            aio = asyncio.get_running_loop()
            try:
                self._write("fw")
                self.commands += 1
                deadline = aio.time() + self.handshake_timeout
                skipped: list[str] = []
                while True:
                    try:
                        raw = await asyncio.wait_for(q.get(), max(0.0, deadline - aio.time()))
                    except TimeoutError:
                        ms = self.handshake_timeout * 1000
                        if skipped:
                            raise SinkFault("handshake", f"'fw' got only {skipped[-3:]} in {ms:.0f} ms") from None
                        raise SinkFault("handshake timeout", f"no reply to 'fw' in {ms:.0f} ms") from None
                    text = raw.decode("ascii", "replace").strip()
                    if not text or "\n" in text:  # a power-up or reset banner precedes its prompt
                        continue
                    if text in ("ACK", "NAK") or not text.isprintable():
                        if strict:
                            raise SinkFault("handshake", f"'fw' was answered {text[:40]!r}")
                        skipped.append(text)
                        self.late_replies += 1
                        continue
                    break
                if not strict:
                    gap = max(0.02, 3 * wire_time(len(text) + 8, self.baud))
                    while True:
                        try:
                            await asyncio.wait_for(q.get(), gap)
                            self.late_replies += 1
                        except TimeoutError:
                            break
                return text
            finally:
                self._sync_q = None
                with self._wire:
                    self._answered = self._sent

    async def _start_board(self, strict: bool) -> str:
        fw = await self._sync(strict)
        if self.identity is not None:
            why = different_device(self.identity, with_firmware(self.identity, fw))
            if why is not None:
                raise self._refuse(why)
        if self.vpid:
            check_vpid(self.vpid, "drive.vpid")  # again, at the wire: whoever built this sink
            await self._ack(f"vpid {self.vpid}")
        await self._ack("stop")
        return fw

    # --- faults and reconnection -------------------------------------------------
    def _on_fault(self, fault: SinkFault) -> None:
        if not self.ready or self._refused is not None:
            return
        self.ready = False
        self._unready_since = time.monotonic()
        self.subtick.reset()
        self.faults.append((time.monotonic(), fault.kind))
        if not self.resume:
            self._fault = fault
        self._recovering = asyncio.get_running_loop().create_task(self._recover())

    def _refuse(self, why: str) -> SinkFault:
        f = SinkFault("different device", f"{self.port_name}: {why}; refusing to reconnect (the board we were "
                                          "driving is gone: stop it by hand or e-stop if its wheels may still turn)")
        self._refused = self._fault = f
        self.faults.append((time.monotonic(), f.kind))
        self._close_port()
        return f

    def _reopen(self) -> None:
        """Open our path again, only if it is still the device we opened at the start."""
        self._close_port()
        ser = open_serial(self.port_name, self.baud)
        ident = identify(self.port_name, ser.fileno(), self.by_id_dir)
        why = different_device(replace(self.identity, firmware=""), ident)
        if why is None and self.identity.is_pty:
            why = "a pty that hung up never comes back; this one belongs to another process"
        if why is not None:
            ser.close()
            raise self._refuse(why)
        self.reopens += 1
        self._attach(ser)

    async def _recover(self) -> None:
        if not self._port_lost:  # stop first on the line we have; late replies are skipped by number
            try:
                await self._ack("stop")
            except SinkFault:
                pass
        delay = 0.05
        while self._refused is None:
            try:
                if self._port_lost or self.ser is None:
                    self._reopen()
                await self._start_board(strict=False)
                self.reconnects += 1
                self._unready_since = None
                self.ready = True
                return
            except (SinkFault, DeviceError, OSError, serial.SerialException):
                if self._refused is not None:
                    return
                await asyncio.sleep(delay)  # backoff between attempts
                delay = min(2 * delay, 1.0)

    def _watchdog_stop(self) -> None:
        """From the watchdog thread: the loop has gone quiet while the wheels may move."""
        try:
            self._write("stop")
        except SinkFault:
            pass

    async def _write_loop(self) -> None:
        """Send the newest command whenever the line is free; re-send it every resend_s so a
        board without its own timeout keeps hearing from us — but never a command the loop
        stopped renewing (the watchdog's bound), which would undo the watchdog's stop."""
        stale_after = self.watchdog.timeout_s if self.watchdog is not None else math.inf
        while True:
            try:
                await asyncio.wait_for(self._wake.wait(), self.resend_s)
            except TimeoutError:
                pass
            self._wake.clear()
            if not self.ready or self._newest is None:
                continue
            handed = self._newest_t
            if time.perf_counter() - handed > stale_after:
                continue
            # quantised here, once per mogo written: the carried remainder follows what the board got
            c1, c2, _ = self.kin.to_channels(*self._newest, self.subtick)
            try:
                await self._ack(f"mogo 1:{c1} 2:{c2}")
            except SinkFault as f:
                self._on_fault(f)
            else:
                # (handed over by the loop → first byte written, → acknowledged), for the bench
                self.timings.append((self.last_write - handed, time.perf_counter() - handed))

    # --- DriveSink -----------------------------------------------------------------
    async def open(self) -> None:
        """Open, handshake, stop. Every failure is a :class:`DeviceError` naming the field."""
        ser = open_serial(self.port_name, self.baud)
        ident = identify(self.port_name, ser.fileno(), self.by_id_dir)
        self._attach(ser)
        try:
            fw = await self._start_board(strict=True)
        except SinkFault as f:
            self._close_port()
            raise self._open_error(f) from None
        self.identity = with_firmware(ident, fw)
        self.firmware = fw
        self.ready = True
        self._writer = asyncio.ensure_future(self._write_loop())
        if self.watchdog is not None:
            self.watchdog.start()

    def _open_error(self, f: SinkFault) -> DeviceError:
        p = self.port_name
        if f.kind == "handshake timeout":
            return DeviceError("drive.port", f"no answer from {p} to the 'fw' handshake ({f})",
                               "check that the board is powered and cabled and that drive.baud is its rate "
                               "(default 19200)", usage=False)
        if f.kind == "handshake":
            return DeviceError("drive.port", f"{p} is not a Serializer/Element board ({f})",
                               "point drive.port at the board, and check drive.baud matches its `cfg baud`")
        if f.kind == "NAK" and self.vpid and "vpid" in str(f):
            return DeviceError("drive.vpid", f"the board refused 'vpid {self.vpid}'", "give it as p:i:d:loop")
        return DeviceError("drive.port", f"{p} failed the handshake ({f})", "check the board and its cable",
                           usage=False)

    async def send(self, v: float, omega: float) -> None:
        self._raise_if_unreachable()
        if self._fault is not None:
            raise self._fault
        self._newest = (v, omega)
        self._newest_t = time.perf_counter()
        self._wake.set()
        self._feed_watchdog()

    def _raise_if_unreachable(self) -> None:
        since = self._unready_since
        if self._fault is None and since is not None and time.monotonic() - since > self.unreachable_timeout:
            last = self.faults[-1][1] if self.faults else "?"
            raise SinkFault("unreachable", f"no working link to the board for {self.unreachable_timeout:g} s "
                                           f"(drive.unreachable_timeout_s; last fault: {last})")

    def _feed_watchdog(self) -> None:
        if self.watchdog is not None:
            self.watchdog.feed(self._newest is not None and any(self._newest))

    async def stop(self) -> None:
        self._newest = None
        self._feed_watchdog()
        self.subtick.reset()
        deadline = time.monotonic() + 1.0
        while True:
            if self._refused is not None:
                raise SinkFault("stop not confirmed", str(self._refused))
            # the loop waits here (a hold stops the wheels every tick), so send() — which says when the
            # link has been down for drive.unreachable_timeout_s — is not called: say it here too, and
            # never wait past it (an attempt may queue behind a re-synchronisation holding the line)
            self._raise_if_unreachable()
            until = deadline
            if self._unready_since is not None:
                until = min(until, self._unready_since + self.unreachable_timeout + 1e-3)
            try:
                if self._unready_since is None:  # the link is up: the ACK (or a fault) comes
                    await self._ack("stop")
                else:  # down: wait no longer than the link may stay down before the mission ends
                    await asyncio.wait_for(self._ack("stop"), max(0.0, until - time.monotonic()))
                return
            except TimeoutError:
                self._raise_if_unreachable()
                raise SinkFault("stop not confirmed", "no ACK to 'stop' within 1 s") from None
            except SinkFault as f:
                if time.monotonic() > deadline:
                    raise SinkFault("stop not confirmed", str(f)) from None
                if self.ready:
                    self._on_fault(f)
                await asyncio.sleep(0.02)  # let the reconnect run; bounded by the deadline

    async def close(self) -> None:
        """Stop until heard (#25): if the board has not confirmed a stop since the last command it
        was sent, the reconnection (which ends by stopping the wheels, with a bounded backoff) is
        given up to ``stop_retry_s`` to get through; then one final ``stop`` is written whatever
        the line's state, and only then is the port closed."""
        if self.watchdog is not None:
            self.watchdog.close()
        if self._writer is not None:
            self._writer.cancel()
        rec = self._recovering
        if not self._stop_heard and self._refused is None and self.identity is not None and self.stop_retry_s > 0:
            if rec is None or rec.done():  # no reconnection running: start one, it ends with a stop
                rec = self._recovering = asyncio.ensure_future(self._recover())
            try:
                await asyncio.wait_for(asyncio.shield(rec), self.stop_retry_s)
            except (TimeoutError, asyncio.CancelledError):
                pass
            except Exception:  # noqa: BLE001, S110 — the final attempt below is what matters now
                pass
        if rec is not None:
            rec.cancel()
        # a reconnection cancelled above may have written after the confirmed stop (its `fw`): the
        # board's last word must still be a stop
        if self._refused is None and (not self._stop_heard or self._last_line != "stop"):
            self.final_stops += 1
            try:
                self._write("stop")  # the final attempt: no reply awaited, the port closes next
            except SinkFault:
                pass
        self._close_port()

    def diagnostics(self) -> dict:
        out = {"firmware": self.firmware, "commands": self.commands, "reconnects": self.reconnects,
               "reopens": self.reopens, "faults": [k for _, k in self.faults], "late_replies": self.late_replies,
               "unsolicited": self.unsolicited, "stop_confirmed": self._stop_heard, "final_stops": self.final_stops,
               "stall_budget_s": self.stall_budget_s, "max_stall_s": round(self.max_stall_s, 4),
               "stalls_over_budget": self.stalls_over_budget,
               "resolution": {**self.kin.resolution(), "subtick": self.subtick.enabled}}
        if self.identity is not None:
            out["device"] = self.identity.describe()
        if self.watchdog is not None:
            out["watchdog_stops"] = len(self.watchdog.trips)
        return out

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


def _vpid(opts: Node) -> str | None:
    v = opts.raw("vpid", None)
    return None if v is None else check_vpid(v, f"{opts.path}.vpid")


def create_sink(opts: Node, ctx: AdapterContext) -> CorowareSerialSink:
    p = opts.path
    port = opts.string("port")
    baud = check_baud(opts.raw("baud", 19200), f"{p}.baud")
    # a reply cannot come faster than the wire carries it: the default leaves 3× that, a set value ≥ 1.5×
    wire = wire_time(MOGO_ROUND_TRIP_CHARS, baud)
    reply_timeout = opts.number("reply_timeout_s", max(0.1, 3 * wire), gt=0)
    if reply_timeout < 1.5 * wire:
        raise ConfigError(f"{p}.reply_timeout_s", f"{reply_timeout:g} s is shorter than a mogo round trip at "
                                                  f"{baud} baud allows; use at least {1.5 * wire:.3f}")
    periods = opts.integer("watchdog_periods", 20, ge=0)
    # a reply within the timeout is no fault, so the wheels may hold a command at least that long
    stall = opts.number("stall_budget_s", max(STALL_BUDGET_S, reply_timeout), ge=0, le=5)
    if stall < reply_timeout:
        raise ConfigError(f"{p}.stall_budget_s", f"{stall:g} s is shorter than drive.reply_timeout_s "
                                                 f"({reply_timeout:g} s), which a board may take without a fault; "
                                                 f"use at least {reply_timeout:g}")
    return CorowareSerialSink(
        port=port,
        baud=baud,
        kin=kinematics(opts),
        reply_timeout_s=reply_timeout,
        resume_after_fault=opts.boolean("resume_after_fault", False),
        vpid=opts.guard(lambda: _vpid(opts), None),
        resend_s=opts.number("resend_s", 0.1, gt=0),
        unreachable_timeout_s=opts.number("unreachable_timeout_s", 1.0, gt=0),
        handshake_timeout_s=opts.number("handshake_timeout_s", max(1.0, 10 * reply_timeout), gt=0),
        watchdog_s=periods / ctx.loop_rate_hz,
        subtick=opts.boolean("subtick", True),
        stop_retry_s=opts.number("stop_retry_s", 3.0, ge=0, le=60),
        stall_budget_s=stall,
    )
