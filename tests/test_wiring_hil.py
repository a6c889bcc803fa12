"""The speed probe on the hardware path for the cases the old cap got wrong: `robotd run`
(vicon_udp, coroware_serial) against `robotd mock-firmware` with the board's true kinematics.
A correctly wired robot with 0.5× wheels used to crawl to a timeout; one inverted sign from the
lab start used to come out as a forward crawl of ~8 cm. (tests/test_walls_hil.py has the
swapped / issue's robot / both-signs cases.)"""

from __future__ import annotations

import json
import math

import pytest
from helpers import robotd
from test_motion_hil import lab_config
from test_serial_mock_robot import free_udp_port, mock_robot  # noqa: F401 — fixture
from test_walls_hil import FACING_TABLE, FIELDS, FLAGS, LAB, true_speeds

from robotd.plant.wheels import Kinematics

CASES = [
    ("wheels 0.5x, facing the table", FACING_TABLE, {"wheel_diameter_m": 0.05}, {"wheel_diameter_m"}),
    ("sign 1 inverted, lab start", LAB, {"sign_1": -1}, {"sign_1"}),
]


@pytest.mark.parametrize("name,start,truth,expect", CASES, ids=[c[0] for c in CASES])
def test_the_probe_stops_and_names_it(tmp_path, mock_robot, name, start, truth, expect):  # noqa: F811
    udp = free_udp_port()
    args = [a for k, v in truth.items() for a in (FLAGS[k], str(v))]
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", start, *args)
    r = robotd("run", str(lab_config(tmp_path, robot.path, udp)), "--json", "-q", timeout=120)
    s = json.loads(r.stdout)
    assert r.returncode == 1 and s["reason"] == "fault" and "speed probe" in s["detail"], s
    assert {f for f in FIELDS if f"drive.{f}" in s["detail"]} == expect, s["detail"]
    assert s["stopped"]
    assert robot.wait_heard(lambda h: h and h[-1] == "stop", 5)
    x0, y0, _ = (float(v) for v in start.split(","))
    fp = s["final_pose"]
    assert math.hypot(fp["x"] - x0, fp["y"] - y0) < 0.05, fp
    default = Kinematics()
    true = Kinematics(**{f: truth.get(f, getattr(default, f)) for f in FIELDS})
    assert max(true_speeds(robot.heard, true)) <= 0.5  # lab-s3's limits.v_max
