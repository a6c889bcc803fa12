"""The serial link cannot confuse boards or replies (#16 item 4), against the mock firmware on
real pseudo-terminals: late replies discarded, reconnects only to the same device, an unreachable
board ends the mission in bounded time, and the watchdog thread stops the wheels while the
event loop is blocked."""

from __future__ import annotations

import asyncio
import os
import time
from dataclasses import replace
from pathlib import Path

import pytest
from helpers import mission_time

from robotd import config
from robotd.config.plant import STALL_BUDGET_S
from robotd.daemon.demo import run_demo
from robotd.runtime.mission import State
from robotd.runtime.monitors import LastLine
from robotd_adapters.coroware import CorowareSerialSink, Kinematics, SinkFault
from robotd_adapters.coroware_mock import MockFirmware, serving_in_thread

ROOT = Path(__file__).resolve().parent.parent


async def wait_until(pred, timeout: float, what: str) -> None:
    """Wait for a condition the event loop makes true, with a deadline."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.002)


def run_sink(body, **kw):
    """Open a sink on a fresh mock firmware (same event loop), run ``body(sink, fw)``, clean up."""
    async def main():
        fw = MockFirmware(None)
        await fw.start()
        sink = CorowareSerialSink(fw.path, 19200, Kinematics(), **kw)
        try:
            await sink.open()
            return await body(sink, fw)
        finally:
            await sink.close()
            fw.close()
    return asyncio.run(main())


def test_a_late_reply_is_never_taken_for_the_next_command():
    async def body(sink, fw):
        fw.slow_s = 0.13
        fw.inject("slow")  # the mogo's ACK comes ~0.15 s after it, past our 0.1 s timeout
        with pytest.raises(SinkFault, match="reply timeout"):
            await sink.command("mogo 1:5 2:-5")
        fw.wheels = (3, -4)  # what `vel` must report
        # the next command is written while the late ACK is still on its way
        vel = await asyncio.wait_for(sink.command("vel"), 2.0)
        return vel, sink.late_replies

    vel, late = run_sink(body, reply_timeout_s=0.1)
    assert vel == "3 -4"  # not the mogo's late "ACK"
    assert late == 1


def demo(cfg=None, resume=False, on_ready=None, **drive):
    cfg = cfg or config.load(ROOT / "configs" / "sim.yaml")
    cfg = replace(cfg, drive={"type": "coroware_serial", "resume_after_fault": resume, **drive})

    async def main():
        loop, fw, _ = await run_demo(cfg, 19200, on_ready=on_ready)
        return loop, fw

    return asyncio.run(main())


def at(t: float, action):
    """on_ready hook: run ``action(fw, loop)`` ``t`` seconds into the mission (on the demo's clock).
    Counted from the mission's start, not the clock's: opening the port and the first pose take
    longer on a loaded machine, and a fault 0.5 s earlier on the path hits the robot where it
    passes the obstacle with 8 cm to spare (a CI run ended "outside free space" that way)."""
    def ready(fw, loop):
        when = mission_time(loop, t)

        async def later():
            await when
            action(fw, loop)
        ready.task = asyncio.ensure_future(later())
    return ready


def test_delayed_replies_mid_mission_resync_and_the_mission_arrives():
    loop, fw = demo(resume=True, on_ready=at(1.0, lambda fw, loop: fw.inject("slow")))
    s = loop.summary()
    assert s["arrived"], s.get("detail")
    d = s["drive"]
    assert d["faults"] == ["reply timeout"], d  # nothing else: no "unexpected output", no failed handshake
    assert d["late_replies"] >= 1 and d["reconnects"] == 1 and d["reopens"] == 0
    assert s["stopped"] and fw.commands[-1] == "stop"
    # the late reply was a stall (the board ran the last mogo meanwhile: tests/test_link_stall.py), and
    # the loop handed the drive's stall budget to the last line, which held every command through it
    ll = next(m for m in loop.monitors if isinstance(m, LastLine))
    assert ll.stall_s == d["stall_budget_s"] == STALL_BUDGET_S and d["max_stall_s"] >= fw.slow_s


def test_a_board_that_stops_answering_ends_the_mission_within_the_unreachable_timeout():
    marks = {}

    def cut(fw, loop):
        fw.mute = True  # the board still hears us but we never hear it: a cut receive wire
        marks["cut"] = loop.clock.now()
        finish = loop.mission.finish

        def finishing(state, reason, detail=""):
            marks.setdefault("fault", loop.clock.now())
            return finish(state, reason, detail)
        loop.mission.finish = finishing

    loop, fw = demo(resume=True, unreachable_timeout_s=0.5, on_ready=at(1.0, cut))
    s = loop.summary()
    assert loop.mission.state is State.FAULTED and "unreachable" in s["detail"], s.get("detail")
    took = marks["fault"] - marks["cut"]
    # first the reply timeout (0.1 s) must notice, then 0.5 s unreachable, then the next tick (0.01 s)
    assert 0.5 < took < 0.1 + 0.5 + 0.25, took  # measured 1.098–1.108 s for 0.1 + 1.0 s under load
    assert s["stopped"] is False  # honest: nothing confirmed the stop
    assert fw.wheels == (0, 0)  # the board heard the recovery's stop though


def test_a_reused_pty_number_is_a_different_device_and_is_refused():
    async def main():
        fw = MockFirmware(None)
        await fw.start()
        path = fw.path
        sink = CorowareSerialSink(path, 19200, Kinematics(), resume_after_fault=True)
        others: list[MockFirmware] = []
        try:
            await sink.open()
            await sink.send(0.2, 0.0)
            await wait_until(lambda: fw.wheels != (0, 0), 2.0, "the first mogo")
            fw.close()  # the board's pty goes away (USB unplugged, mock killed)
            await wait_until(lambda: sink.ser is None or not sink.ready, 2.0, "the sink to notice")
            # another process opens ptys until it gets our old number
            for _ in range(20):
                other = MockFirmware(None)
                await other.start()
                others.append(other)
                if other.path == path:
                    break
            assert others[-1].path == path, [o.path for o in others]
            await wait_until(lambda: sink._refused is not None, 5.0, "the refusal")
            with pytest.raises(SinkFault, match="different device"):
                await sink.send(0.2, 0.0)
            t0 = time.monotonic()
            with pytest.raises(SinkFault, match="stop not confirmed"):
                await sink.stop()
            return others[-1].commands, time.monotonic() - t0, sink.diagnostics()
        finally:
            await sink.close()
            for o in others:
                o.close()

    told, stop_s, diag = asyncio.run(main())
    assert told == []  # not one byte reached the other process's board
    assert stop_s < 0.05  # no retrying against a device we know is not ours
    assert diag["faults"] == ["port lost", "different device"]


def test_a_path_that_now_leads_to_another_device_is_refused(tmp_path):
    link = tmp_path / "robot-board"

    async def main():
        a, b = MockFirmware(None), MockFirmware(None)
        await a.start()
        await b.start()
        os.symlink(a.path, link)
        sink = CorowareSerialSink(str(link), 19200, Kinematics(), resume_after_fault=True)
        try:
            await sink.open()
            link.unlink()
            os.symlink(b.path, link)  # a udev rule now points our name at another board
            a.close()
            await wait_until(lambda: sink._refused is not None, 5.0, "the refusal")
            return str(sink._refused), b.commands
        finally:
            await sink.close()
            a.close()
            b.close()

    why, told = asyncio.run(main())
    assert "different device" in why and "path changed" in why, why
    assert told == []


def test_same_board_after_a_reset_is_accepted_and_its_identity_kept():
    loop, fw = demo(resume=True, on_ready=at(1.0, lambda fw, loop: fw.inject("reset")))
    s = loop.summary()
    assert s["arrived"], s.get("detail")
    assert s["drive"]["faults"] == ["unexpected banner (board reset?)"] and s["drive"]["reconnects"] == 1
    assert s["drive"]["device"].startswith(fw.path)


def test_a_board_answering_with_other_firmware_after_a_fault_is_refused():
    def swap(fw, loop):
        fw.inject("reset")
        fw.version = "Element 1.1 (someone else's)"

    loop, fw = demo(resume=True, on_ready=at(1.0, swap))
    s = loop.summary()
    assert loop.mission.state is State.FAULTED and "different device" in s["detail"], s.get("detail")
    assert "firmware answers" in s["detail"]
    i = len(fw.commands) - 1 - fw.commands[::-1].index("fw")
    assert fw.commands[i + 1:] == [], fw.commands[i:]  # after its answer to fw it was told nothing


def block_event_loop(seconds: float, probe):
    """Block this thread (the event loop's) the way a stuck callback would; probe at the end."""
    time.sleep(seconds)
    return probe()


@pytest.mark.parametrize("watchdog_s", [0.1, 0.0])
def test_watchdog_stops_the_wheels_while_the_event_loop_is_blocked(watchdog_s):
    fw = MockFirmware(None)

    async def main():
        sink = CorowareSerialSink(fw.path, 19200, Kinematics(), watchdog_s=watchdog_s)
        try:
            await sink.open()
            handed = time.monotonic()
            await sink.send(0.3, 0.0)
            await wait_until(lambda: fw.wheels != (0, 0), 2.0, "the mogo")
            wheels = block_event_loop(0.6, lambda: fw.wheels)
            return wheels, handed, sink.diagnostics()
        finally:
            await sink.close()

    with serving_in_thread(fw):
        wheels, handed, diag = asyncio.run(main())
    if watchdog_s == 0:
        assert wheels != (0, 0)  # the failure it guards against: the board keeps the last mogo
        return
    assert wheels == (0, 0) and diag["watchdog_stops"] == 1
    t_stop = next(t for t, c in fw.received if c == "stop" and t > handed)
    latency = t_stop - handed
    # never early; late only by thread wake-ups (two threads here: watchdog and board). bench/
    # bench_serial_link.py measured +0.1 to +82 ms at load average 12 on 2 cores: allow 0.3 s
    assert watchdog_s <= latency + 0.002 < watchdog_s + 0.3, latency


def test_watchdog_stop_is_not_undone_by_the_resend_when_the_loop_goes_quiet():
    async def body(sink, fw):
        await sink.send(0.3, 0.0)
        await wait_until(lambda: fw.wheels != (0, 0), 2.0, "the mogo")
        n = len(fw.commands)
        # the control loop stops handing commands but the event loop runs on
        await wait_until(lambda: "stop" in fw.commands[n:], 2.0, "the watchdog's stop")
        k = len(fw.commands)
        await asyncio.sleep(3 * sink.resend_s)  # three resend periods: the wire's pace, not a sync
        return fw.commands[k:], fw.wheels

    after, wheels = run_sink(body, watchdog_s=0.1, resend_s=0.05)
    assert wheels == (0, 0) and not any(c.startswith("mogo") for c in after), after


def test_no_watchdog_trip_and_no_late_reply_in_a_normal_mission():
    loop, fw = demo()
    s = loop.summary()
    assert s["arrived"] and s["drive"]["watchdog_stops"] == 0
    assert s["drive"]["late_replies"] == 0 and s["drive"]["unsolicited"] == 0


def test_identity_follows_the_by_id_name_when_udev_gave_one(tmp_path):
    from robotd_adapters.serial_port import different_device, identify

    by_id = tmp_path / "by-id"
    by_id.mkdir()
    fds = [os.openpty() for _ in range(2)]
    try:
        (a_path, b_path) = (os.ttyname(s) for _, s in fds)
        (a_fd, b_fd) = (s for _, s in fds)
        link = by_id / "usb-FTDI_FT232R_A1B2C3-if00-port0"
        link.symlink_to(a_path)
        old = identify(a_path, a_fd, by_id)
        assert old.by_id == str(link) and old.path == a_path
        # the same adapter replugged comes back under another number: its by-id name follows it
        link.unlink()
        link.symlink_to(b_path)
        assert different_device(old, identify(b_path, b_fd, by_id)) is None
        # another adapter at the old number: the name no longer leads there
        link.unlink()
        (by_id / "usb-Prolific_PL2303_ZZ-if00").symlink_to(a_path)
        why = different_device(old, identify(a_path, a_fd, by_id))
        assert why is not None and "no longer" in why and "Prolific" in why, why
        # no by-id name at all: the node itself must match
        plain = identify(a_path, a_fd, tmp_path / "none")
        assert plain.by_id is None and different_device(plain, identify(b_path, b_fd, tmp_path / "none"))
    finally:
        for m, s in fds:
            os.close(m)
            os.close(s)
