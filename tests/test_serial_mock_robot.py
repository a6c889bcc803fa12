"""`robotd mock-firmware` as a bring-up mock robot: a subprocess with its own kinematics and a
Vicon stream, and `robotd run` on a config pointing at it — a hardware-in-the-loop run without
the demo harness. Also a frozen board (SIGSTOP/SIGCONT of that process) mid-mission."""

from __future__ import annotations

import json
import os
import selectors
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml
from helpers import CLI, ROOT, robotd


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MockRobot:
    """`robotd mock-firmware …` in a subprocess; its stderr (every command it heard) is collected."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([*CLI, "mock-firmware", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        ready = sel.select(timeout=30)
        sel.close()
        if not ready:
            self.close()
            raise AssertionError("mock-firmware printed no pty path within 30 s")
        self.path = self.proc.stdout.readline().strip()
        self.heard: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            with self._cond:
                self.heard.append(line.strip().removeprefix("← ").strip())
                self._cond.notify_all()

    def wait_heard(self, pred, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self.heard), timeout)

    def close(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        return self.proc.returncode


@pytest.fixture
def mock_robot():
    robots: list[MockRobot] = []

    def start(*args: str) -> MockRobot:
        robots.append(MockRobot(*args))
        return robots[-1]

    yield start
    for r in robots:
        r.close()


def hil_config(tmp_path: Path, port: str, udp: int, **drive) -> Path:
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg.pop("start")  # the mock robot has its own; robotd only sees the mocap stream
    cfg["pose_source"] = {"type": "vicon_udp", "bind": f"127.0.0.1:{udp}", "object": "sim1"}
    cfg["drive"] = {"type": "coroware_serial", "port": port, **drive}
    cfg["telemetry"] = {"enabled": False}
    p = tmp_path / "hil.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


S1_START = "0.5,0.7,-90"


@pytest.mark.parametrize("kin", [
    {},  # the config defaults
    # other wheels, no skid multiplier, channel 2 not inverted, sides swapped: config says the same
    {"wheel_diameter_m": 0.12, "track_multiplier": 1.0, "sign_2": 1, "left_channel": 2},
])
def test_run_against_the_mock_robot_arrives(tmp_path, mock_robot, kin):
    udp = free_udp_port()
    flags = {"wheel_diameter_m": "--wheel-diameter", "track_multiplier": "--track-multiplier", "sign_2": "--sign-2",
             "left_channel": "--left-channel"}
    args = [a for k, v in kin.items() for a in (flags[k], str(v))]
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", S1_START, *args)
    assert robot.path.startswith("/dev/")
    r = robotd("run", str(hil_config(tmp_path, robot.path, udp, **kin)), "--json", "-q", timeout=120)
    assert r.returncode == 0, (r.stderr, r.stdout[-800:])
    s = json.loads(r.stdout)
    assert s["arrived"] and s["stopped"] and s["min_clearance_m"] > 0, s
    assert s["drive"]["faults"] == [] and s["drive"]["watchdog_stops"] == 0
    assert robot.wait_heard(lambda h: h and h[-1] == "stop", 5)
    assert robot.close() == 0  # SIGTERM: a clean exit


@pytest.mark.parametrize("resume", [True, False])
def test_a_frozen_board_sigstop_sigcont_confuses_no_reply(tmp_path, mock_robot, resume):
    udp = free_udp_port()
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", S1_START)
    cfg = hil_config(tmp_path, robot.path, udp, resume_after_fault=resume)
    run = subprocess.Popen([*CLI, "run", str(cfg), "--json", "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        assert robot.wait_heard(lambda h: sum(c.startswith("mogo") for c in h) >= 20, 30), robot.heard[-5:]
        os.kill(robot.proc.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        threading.Event().wait(0.3)  # how long the board is frozen: the fault itself, not a sync
        os.kill(robot.proc.pid, signal.SIGCONT)
        frozen = time.monotonic() - t_stop
        out, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(10)
    s = json.loads(out)
    d = s["drive"]
    assert "Traceback" not in err
    assert d["faults"][:1] == ["reply timeout"], d
    assert not {"unexpected output", "handshake", "garbage", "NAK"} & set(d["faults"]), d
    if resume:
        assert s["arrived"] and run.returncode == 0, (frozen, s.get("detail"), d)
        assert d["late_replies"] >= 1 and d["reopens"] == 0
    else:
        assert s["reason"] == "fault" and "reply timeout" in s["detail"] and run.returncode == 1, s
    assert s["stopped"], s  # the board answered the final stop once it thawed


def test_a_frozen_daemon_sigstop_sigcont_confuses_no_reply(tmp_path, mock_robot):
    # the whole daemon is frozen (every thread): the board keeps the last mogo meanwhile. On thaw
    # the answers already waiting are taken for what they answer (not a reply timeout) and the
    # mission carries on (stale pose → hold → resume) to arrival.
    udp = free_udp_port()
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", S1_START)
    cfg = hil_config(tmp_path, robot.path, udp)
    run = subprocess.Popen([*CLI, "run", str(cfg), "--json", "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        assert robot.wait_heard(lambda h: sum(c.startswith("mogo") for c in h) >= 20, 30), robot.heard[-5:]
        os.kill(run.pid, signal.SIGSTOP)
        threading.Event().wait(0.3)  # how long the daemon is frozen: the fault itself, not a sync
        n = len(robot.heard)
        os.kill(run.pid, signal.SIGCONT)
        out, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGCONT)
            run.kill()
            run.wait(10)
    s = json.loads(out)
    d = s["drive"]
    assert s["arrived"] and run.returncode == 0 and s["stopped"], (s.get("detail"), d)
    assert d["faults"] == [] and d["unsolicited"] == 0, d  # every answer taken for what it answers
    # on thaw the watchdog thread and the event loop race: if the watchdog runs first (it saw the
    # silence) its stop is among the first commands after the thaw, and its answer is discarded
    assert d["watchdog_stops"] in (0, 1), d
    if d["watchdog_stops"]:
        assert robot.wait_heard(lambda h: "stop" in h[n:n + 3], 5), robot.heard[n:n + 3]
        assert d["late_replies"] >= 1


@pytest.mark.parametrize("args, field", [
    (["--vicon-to", "10.1.2.3:51001"], "--vicon-to: refusing to send to 10.1.2.3"),
    (["--baud", "1234"], "--baud: 1234 is not a standard baud rate"),
    (["--left-channel", "3"], "--left-channel"),
    (["--start", "1,2"], "--start"),
])
def test_mock_firmware_refuses_bad_options_in_one_line(args, field):
    r = robotd("mock-firmware", *args, timeout=30)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.splitlines() == [r.stderr.strip()] and r.stderr.startswith(f"robotd: error: {field}"), r.stderr
