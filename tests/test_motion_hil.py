"""The motion monitor on the hardware path: `robotd run` with the real vicon_udp source and
coroware_serial drive against `robotd mock-firmware`, whose *true* kinematics differ from what the
config says — a board wired with its channels swapped, or wheels 1.2× larger than configured.
The mock's Vicon stream gives the true pose; the board's record gives every command it obeyed."""

from __future__ import annotations

import json
import math

from helpers import robotd
from test_serial_mock_robot import free_udp_port, hil_config, mock_robot  # noqa: F401 — fixture

# lab-s3's start must turn first (towards the goal behind the table): a reversed turn shows at once
START = "-1.0018,-1.0158,11"


def lab_config(tmp_path, port, udp):
    import yaml
    from helpers import ROOT

    p = hil_config(tmp_path, port, udp)
    cfg = yaml.safe_load(p.read_text())
    lab = yaml.safe_load((ROOT / "configs" / "lab-s3.yaml").read_text())
    for k in ("world", "goal", "field", "controller", "limits"):
        cfg[k] = lab[k]
    cfg["robot"] = {"id": "sim1", "radius": lab["robot"]["radius"]}
    p.write_text(yaml.safe_dump(cfg))
    return p


def mogo_count(heard):
    return sum(c.startswith("mogo") for c in heard)


def test_swapped_channels_end_the_mission_with_the_wiring_detail(tmp_path, mock_robot):  # noqa: F811
    udp = free_udp_port()
    # config: left = channel 1 (default); the board is wired the other way round
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", START,
                       "--left-channel", "2")
    r = robotd("run", str(lab_config(tmp_path, robot.path, udp)), "--json", "-q", timeout=120)
    s = json.loads(r.stdout)
    assert r.returncode == 1 and s["reason"] == "fault", s
    assert "turning the wrong way" in s["detail"] and "drive.left_channel" in s["detail"], s["detail"]
    assert s["stopped"] and s["min_clearance_m"] > 0
    # within 0.8 s of the first command (the speed probe's two 0.35 s steps, then the fault), at
    # the board's command rate (~83 mogo/s at 19200 baud, counted from the board's own record, so
    # machine load does not stretch the bound)
    assert robot.wait_heard(lambda h: h and h[-1] == "stop", 5)
    first = next(i for i, c in enumerate(robot.heard) if c.startswith("mogo"))
    sent = mogo_count(robot.heard[first:])
    assert sent <= 0.8 * 100 + 5, sent  # the loop hands over at most 100 commands a second
    x0, y0 = -1.0018, -1.0158
    fp = s["final_pose"]
    assert math.hypot(fp["x"] - x0, fp["y"] - y0) < 0.05


def test_kinematics_off_by_twenty_percent_are_reported_and_the_wheels_stopped(tmp_path, mock_robot):  # noqa: F811
    udp = free_udp_port()
    # true wheels 1.2× the configured 0.1 m: every command moves the robot 1.2× faster
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", "0.5,0.7,165.5",
                       "--wheel-diameter", "0.12")
    r = robotd("run", str(hil_config(tmp_path, robot.path, udp)), "--json", "-q", timeout=120)
    s = json.loads(r.stdout)
    assert r.returncode == 1 and s["reason"] == "fault", s
    assert "faster than commanded" in s["detail"] and "wheel" in s["detail"], s["detail"]
    assert s["stopped"] and s["min_clearance_m"] > 0
    assert robot.wait_heard(lambda h: h and h[-1] == "stop", 5)
    first = next(i for i, c in enumerate(robot.heard) if c.startswith("mogo"))
    # within 1.5 s of the first command (sim.yaml's limits ramp the speed up within 0.05 s; the
    # speed-earned cap holds it at earn_v until the drive has shown it obeys — a 1.2× robot is
    # within the ratio allowed at that crawl, so it earns its speed and the ratio shows after)
    assert mogo_count(robot.heard[first:]) <= 1.5 * 100 + 5


def test_correct_wiring_on_the_hardware_path_never_trips(tmp_path, mock_robot):  # noqa: F811
    udp = free_udp_port()
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", START)
    r = robotd("run", str(lab_config(tmp_path, robot.path, udp)), "--json", "-q", timeout=120)
    s = json.loads(r.stdout)
    assert "motion monitor" not in s.get("detail", ""), s.get("detail")
