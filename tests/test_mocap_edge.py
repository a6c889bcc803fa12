"""#12.3/#12.4 for vicon_udp: bind errors as one line naming pose_source.bind, a "no pose" that says
why, stale/resumed events on stderr as they happen, kernel receive drops in diagnostics."""

import asyncio
import errno
import ipaddress
import json
import socket
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from helpers import CLI, ROOT, robotd

from robotd import config
from robotd.daemon import assemble as runtime
from robotd.runtime.adapters import DeviceError
from robotd.runtime.clock import ScaledClock
from robotd_adapters.vicon_emit import Faults, ViconEmitter
from robotd_adapters.vicon_udp import MocapTransform, ViconUdpSource, build_datagram, kernel_drops


def write_cfg(tmp_path: Path, bind: str, obj: str = "robot1", **loop) -> Path:
    data = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    data["pose_source"] = {"type": "vicon_udp", "bind": bind, "object": obj}
    data["loop"].update(loop)
    data["telemetry"] = {"enabled": False}
    p = tmp_path / "vicon.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def one_error_line(r, field):
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("robotd: error:")]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"robotd: error: {field}: "), lines[0]
    return lines[0]


@pytest.fixture
def busy_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


def test_bind_busy_is_one_line_exit_2_and_one_json_object(tmp_path, busy_port):
    cfg = write_cfg(tmp_path, f"127.0.0.1:{busy_port}")
    r = robotd("run", str(cfg), "-q", timeout=60)
    assert r.returncode == 2
    line = one_error_line(r, "pose_source.bind")
    assert "already in use" in line and str(busy_port) in line
    r = robotd("run", str(cfg), "--json", "-q", timeout=60)
    assert r.returncode == 2
    one_error_line(r, "pose_source.bind")
    out = json.loads(r.stdout)  # exactly one object: json.loads refuses trailing data
    assert out["reason"] == "fault" and out["error"]["field"] == "pose_source.bind"


def test_bind_to_an_address_that_is_not_ours(tmp_path):
    r = robotd("run", str(write_cfg(tmp_path, "192.0.2.1:51001")), "-q", timeout=60)  # TEST-NET-1: never local
    assert r.returncode == 2
    assert "not an address of this machine" in one_error_line(r, "pose_source.bind")


def test_bind_not_permitted_names_the_field_and_the_fix(monkeypatch):
    async def refuse(*a, **kw):
        raise PermissionError(errno.EACCES, "Permission denied")

    async def main():
        src = ViconUdpSource(ScaledClock(), "127.0.0.1", 80, "robot1", [ipaddress.ip_network("127.0.0.0/8")],
                             MocapTransform())
        monkeypatch.setattr(asyncio.get_running_loop(), "create_datagram_endpoint", refuse)
        with pytest.raises(DeviceError) as e:
            await src.open()
        return e.value

    e = asyncio.run(main())
    assert e.field == "pose_source.bind" and e.usage and "1024" in e.fix


def test_no_datagram_at_all_names_the_address_and_the_object(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = robotd("run", str(write_cfg(tmp_path, f"127.0.0.1:{port}", startup_timeout_s=0.3)), "--json", "-q",
               timeout=60)
    assert r.returncode == 1, r.stderr
    detail = json.loads(r.stdout)["detail"]
    assert "no pose within 0.3 s" in detail and "no datagram arrived" in detail
    assert f"127.0.0.1:{port}" in detail and "'robot1'" in detail


def mission(cfg, emit):
    loop_ = runtime.build(cfg, speed=1.0)
    src = loop_.source

    async def emit_when_bound():
        await src.opened.wait()
        await emit(loop_, ("127.0.0.1", src.bound[1]))

    async def main():
        task = asyncio.ensure_future(emit_when_bound())
        try:
            await asyncio.wait_for(loop_.run(), 60)
        finally:
            task.cancel()

    asyncio.run(main())
    return loop_


def vicon_cfg(**loop):
    cfg = config.load(ROOT / "configs" / "sim.yaml")
    cfg = replace(cfg, pose_source={"type": "vicon_udp", "bind": "127.0.0.1:0", "object": "robot1"})
    return replace(cfg, loop=replace(cfg.loop, **loop))


def test_wrong_object_name_lists_the_names_seen():
    async def emit(lp, dest):
        em = ViconEmitter(lambda: (0.5, 0.7, 0.0), "robot2", dest, Faults(extra_objects=1))
        try:
            await em.run(lp.clock, 100.0)
        finally:
            em.close()

    lp = mission(vicon_cfg(startup_timeout_s=0.3), emit)
    d = lp.summary()["detail"]
    assert "no pose within 0.3 s" in d and "'robot2'" in d and "'other0'" in d and "object" in d, d


def test_gate_that_confirms_nothing_says_so():
    async def emit(lp, dest):
        em = ViconEmitter(lambda: (0.5, 0.7, 0.0), "robot1", dest)
        try:
            await em.run(lp.clock, 100.0)
        finally:
            em.close()

    cfg = vicon_cfg(startup_timeout_s=0.3)
    cfg = replace(cfg, outliers=replace(cfg.outliers, confirm=1000))
    d = mission(cfg, emit).summary()["detail"]
    assert "outlier gate accepted none" in d and "confirm_frames" in d, d


def test_stale_and_resumed_print_to_stderr_as_they_happen(tmp_path):
    """`robotd run` with an emitter that pauses: the stale line appears while the mission is still
    running (read it before the process exits), then the resumed line."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = write_cfg(tmp_path, f"127.0.0.1:{port}", startup_timeout_s=10)
    data = yaml.safe_load(cfg.read_text())  # a fixed pose under a commanded robot is a frozen stream (#25):
    data["monitors"] = {"frozen": {"enabled": False}}  # off here, where staleness is the subject
    cfg.write_text(yaml.safe_dump(data))
    run = subprocess.Popen([*CLI, "run", str(cfg), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sending, stop = threading.Event(), threading.Event()

    def emitter():  # a 100 Hz Tracker that pauses while `sending` is clear
        frame = 1
        while not stop.is_set():
            if sending.is_set():
                sock.sendto(build_datagram(frame, [_obj()]), ("127.0.0.1", port))
                frame += 1
            clock_sleep(0.01)

    th = threading.Thread(target=emitter, daemon=True)
    th.start()
    try:
        sending.set()  # poses until the mission has started (the source may open after the first ones)
        line = _readline(run, 30)
        # the mock drive says so first (stderr is a pipe: the journal's text form, behind its level)
        assert line.startswith("robotd: info: simulated run: drive (mock)"), line
        line = _readline(run, 30)  # every mission starts with the speed probe: the mission runs
        assert "speed probe" in line, line
        sending.clear()  # the Tracker pauses: the stale line comes while the mission still runs
        line = _next_event(run, 10)
        assert "stale pose" in line, line
        sending.set()
        line = _next_event(run, 10)
        assert "resumed" in line, line
    finally:
        stop.set()
        th.join(5)
        sock.close()
        run.kill()
        run.communicate(timeout=30)


def _obj():
    from robotd_adapters.vicon_udp import ViconObject

    return ViconObject("robot1", (500.0, 700.0, 0.0), (0.0, 0.0, -1.5707963))


def clock_sleep(s):
    import time

    time.sleep(s)  # pacing the emitter like a 100 Hz Tracker; not synchronisation


def _next_event(proc, timeout):
    """The next stderr line that is not the speed probe's (every mission starts with it: docs/bringup.md)."""
    while "speed probe" in (line := _readline(proc, timeout)):
        pass
    return line


def _readline(proc, timeout):
    import select

    ready, _, _ = select.select([proc.stderr], [], [], timeout)
    assert ready, "no stderr line in time"
    return proc.stderr.readline()


def test_kernel_receive_drops_are_counted():
    """Fill a small receive buffer without reading: the kernel's drop counter for that socket rises."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        rx.bind(("127.0.0.1", 0))
        inode = __import__("os").fstat(rx.fileno()).st_ino
        if kernel_drops(inode) is None:
            pytest.skip("/proc/net/udp has no drops column here")
        for _ in range(500):
            tx.sendto(b"x" * 200, rx.getsockname())
        assert kernel_drops(inode) > 0
    finally:
        rx.close()
        tx.close()


if sys.platform != "linux":
    pytestmark = pytest.mark.skip("loopback UDP tests assume Linux")


def test_kernel_drops_reach_the_run_summary():
    async def emit(lp, dest):
        em = ViconEmitter(lp.sink.robot.pose, "robot1", dest)
        try:
            await em.run(lp.clock, 100.0)
        finally:
            em.close()

    cfg = vicon_cfg()
    cfg = replace(cfg, loop=replace(cfg.loop, mission_timeout_s=0.5))
    s = mission(cfg, emit).summary()
    assert s["pose"]["source"]["kernel_drops"] == 0  # read before the socket closed; nothing dropped at 100 Hz
