"""Speed is earned, on the hardware path: `robotd run` (vicon_udp source, coroware_serial drive)
against `robotd mock-firmware` whose true wiring and wheels differ from the config's defaults.
A representative subset of bench/bench_wiring.py's grid (that one runs every wiring × wheel and
track scale on the simulated plant): the wheels stop within centimetres, no true wheel command
is above limits.v_max, and the fault names exactly the fields that differ. The board's record
gives every command it obeyed; its kinematics turn them into the true body velocities."""

from __future__ import annotations

import json
import math
import re

import pytest
from helpers import robotd
from test_motion_hil import lab_config
from test_serial_mock_robot import free_udp_port, mock_robot  # noqa: F401 — fixture

from robotd.plant.wheels import Kinematics

LAB = "-1.0018,-1.0158,11"
FACING_TABLE = "1.35,-0.1,180"  # 0.75 m from the table's edge, facing it
FIELDS = ("left_channel", "sign_1", "sign_2", "wheel_diameter_m", "track_multiplier")
FLAGS = {"left_channel": "--left-channel", "sign_1": "--sign-1", "sign_2": "--sign-2",
         "wheel_diameter_m": "--wheel-diameter", "track_multiplier": "--track-multiplier"}
# (name, start, the board's truth, the fields the fault names, the largest motion allowed). The
# speed probe (monitors/earned.py) drives a known v, then a known ω, before any real speed: its
# fitted map tells every wiring apart and measures both scales, so the fault names exactly the
# fields that differ, within the 5 cm.
CASES = [
    ("swapped, lab start", LAB, {"left_channel": 2}, {"left_channel"}, 0.05),
    ("issue's robot facing the table", FACING_TABLE, {"sign_2": 1, "wheel_diameter_m": 0.12,
                                                      "track_multiplier": 1.0},
     {"sign_2", "wheel_diameter_m", "track_multiplier"}, 0.05),
    ("both signs, wheels 2x, lab start", LAB, {"sign_1": -1, "sign_2": 1, "wheel_diameter_m": 0.2},
     {"sign_1", "sign_2", "wheel_diameter_m"}, 0.05),
]


def true_speeds(heard: list[str], kin: Kinematics) -> list[float]:
    out = []
    for c in heard:
        m = re.match(r"mogo 1:(-?\d+) 2:(-?\d+)", c)
        if m:
            out.append(abs(kin.from_channels(int(m.group(1)), int(m.group(2)))[0]))
    return out


@pytest.mark.parametrize("name,start,truth,expect,moved_max", CASES, ids=[c[0] for c in CASES])
def test_a_miswired_robot_stops_within_centimetres_and_the_fields_are_named(tmp_path, mock_robot, name, start,  # noqa: F811
                                                                             truth, expect, moved_max):
    udp = free_udp_port()
    args = [a for k, v in truth.items() for a in (FLAGS[k], str(v))]
    robot = mock_robot("--vicon-to", f"127.0.0.1:{udp}", "--object", "sim1", "--start", start, *args)
    r = robotd("run", str(lab_config(tmp_path, robot.path, udp)), "--json", "-q", timeout=120)
    s = json.loads(r.stdout)
    assert r.returncode == 1 and s["reason"] == "fault" and "motion monitor" in s["detail"], s
    assert s["stopped"] and s["min_clearance_m"] > 0
    named = {f for f in FIELDS if f"drive.{f}" in s["detail"]}
    assert named == expect, (named, s["detail"])
    assert robot.wait_heard(lambda h: h and h[-1] == "stop", 5)
    x0, y0, _ = (float(v) for v in start.split(","))
    fp = s["final_pose"]
    assert math.hypot(fp["x"] - x0, fp["y"] - y0) < moved_max, fp
    default = Kinematics()
    true = Kinematics(**{f: truth.get(f, getattr(default, f)) for f in FIELDS})
    assert max(true_speeds(robot.heard, true)) <= 0.5  # lab-s3's limits.v_max
