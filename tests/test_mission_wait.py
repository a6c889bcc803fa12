"""`robotd mission start --wait`: blocks with progress, exits with the mission's outcome; Ctrl-C
stops waiting and leaves the mission running. One `robotd serve` on loopback (simulated robot)."""

from __future__ import annotations

import json
import math
import signal

import pytest
import yaml
from zenoh_lab import ROOT, Lab, Proc, get, until

from robotd.config import loader

SIM = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())


@pytest.fixture
def solo(tmp_path):
    lab = Lab(tmp_path)
    try:
        lab.daemon = lab.serve("w1", speed=1.0, mode="peer", listen=[lab.endpoint], record=False)
        lab.client = lab.session(None)
        until(lambda: get(lab.client, "robotd/w1/mission/status", timeout=2.0), what="w1 answering")
        yield lab
    finally:
        lab.close()


def start(lab: Lab, *extra: str) -> Proc:
    return lab.start("mission", "start", "--robot", "w1", "--connect", lab.endpoint, "--wait", *extra)


def test_wait_prints_progress_and_exits_0_on_arrival(solo):
    g = SIM["goal"]
    p = start(solo, "--goal", f"{g['x']},{g['y']},{g['theta_deg']}")
    p.wait_line("accepted by w1")
    code = _wait_exit(p)
    assert code == 0, "".join(p.err)
    out = json.loads(p.out)
    assert out["arrived"] is True and out["mission"] == 1 and out["robot"] == "w1"
    fp = out["final_pose"]
    assert math.hypot(fp["x"] - g["x"], fp["y"] - g["y"]) <= loader.load(ROOT / "configs" / "sim.yaml").controller \
        .arrive_position_m
    (ok, st), = get(solo.client, "robotd/w1/mission/status")
    assert ok and st["state"] == "idle" and st["missions"] == 1
    assert {k: v for k, v in out.items() if k not in ("robot", "mission")} == st["last"]  # the daemon's own verdict
    dist = [float(line.split("dist=")[1].split()[0]) for line in p.err if "dist=" in line]
    assert dist and dist[-1] < dist[0], "".join(p.err)  # progress lines like `robotd run`'s, closing in


def _wait_exit(p: Proc, timeout: float = 120) -> int:
    """The waiting client exits by itself (no terminate): its own exit code."""
    return p.wait(timeout)


def test_wait_exits_1_when_the_mission_is_aborted(solo):
    p = start(solo, "--goal", "0,0,0")
    p.wait_line("accepted by w1")
    (ok, body), = get(solo.client, "robotd/w1/mission/abort", {"robot": "w1"}, timeout=15)
    assert ok and body["aborted"]
    assert _wait_exit(p) == 1
    out = json.loads(p.out)
    assert out["arrived"] is False and out["reason"] == "aborted"
    assert any("did not arrive (aborted" in line for line in p.err)


def test_ctrl_c_stops_waiting_and_leaves_the_mission_running(solo):
    p = start(solo, "--goal", "0,0,0")
    p.wait_line("accepted by w1")
    p.p.send_signal(signal.SIGINT)
    assert _wait_exit(p) == 130
    assert any("still running on w1" in line for line in p.err), "".join(p.err)
    assert "Traceback" not in "".join(p.err)
    (ok, st), = get(solo.client, "robotd/w1/mission/status")
    assert ok and st["state"] == "running" and st["missions"] == 1


def test_a_refused_start_exits_1_at_once(solo):
    p = start(solo, "--goal", "0.4,0.4,0")  # inside the obstacle
    assert _wait_exit(p) == 1
    assert json.loads(p.out)["reason"] == "invalid_goal"
    assert any("robotd: refused:" in line for line in p.err)


def test_wait_gives_up_when_the_robot_goes_silent(solo):
    p = start(solo, "--goal", "0,0,0", "--silence", "3")
    p.wait_line("accepted by w1")
    solo.daemon.p.kill()  # SIGKILL: no last word from the daemon
    solo.daemon.p.wait(30)
    assert _wait_exit(p) == 1
    assert any("nothing heard from w1" in line for line in p.err), "".join(p.err)
