"""`robotd sim` on a room (robotd/offline/sim_room.py): every robot together, each with its own
controller and the peers from `discs_from_states`; the swap that forces two robots to pass."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys

import yaml

from robotd.config import loader
from robotd.offline.sim_room import member_configs, simulate_room

ROOM = yaml.safe_load(open("configs/lab-s3-room.yaml", encoding="utf-8"))


def two_robot_swap(world: dict, a: tuple[float, float], b: tuple[float, float], kappa: float | None = None,
                   **room) -> dict:
    """r1 from a to b, r2 from b to a, head-on (each facing the other)."""
    d = copy.deepcopy(ROOM)
    d["world"] = world
    if kappa is not None:
        d["field"]["kappa"] = kappa
    ang = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
    d["start"] = {"x": a[0], "y": a[1], "theta_deg": ang}
    d["goal"] = {"x": b[0], "y": b[1], "theta_deg": ang}
    back = ang - 180.0 if ang > 0 else ang + 180.0
    d["room"] = {"peers": [{"id": "r2", "radius_m": 0.15, "start": {"x": b[0], "y": b[1], "theta_deg": back},
                            "goal": {"x": a[0], "y": a[1], "theta_deg": back}}], **room}
    return d


def run(data: dict):
    cfg = loader.parse(data, "t.yaml")
    return simulate_room(member_configs(cfg))


def test_three_robots_of_lab_s3_room_arrive_without_touching():
    res = run(ROOM)
    assert res.all_arrived, res.summary()
    assert res.min_separation_m > 0.0
    for r in res.robots:
        assert r.position_error_m <= 0.01 and r.heading_error_deg <= 1.0
        assert r.min_clearance_m > 0.0


def test_head_on_swap_in_a_corridor_like_room_passes_by_the_rule():
    # a 4 m × 1.5 m room: the robots (0.3 m across) must pass each other in it
    corridor = {"room": {"type": "superellipse", "center": [0.0, 0.0], "a": 2.0, "b": 0.75, "n": 2}}
    # κ = 2: the symmetric head-on meeting is a deadlock without the rule (next test); κ = 3, the
    # room config's, happens to resolve this one on its own
    res = run(two_robot_swap(corridor, (-1.3, 0.0), (1.3, 0.0), kappa=2.0))
    assert res.min_separation_m > 0.0
    assert res.all_arrived, res.summary()


def test_without_the_pass_rule_the_head_on_swap_does_not_resolve():
    corridor = {"room": {"type": "superellipse", "center": [0.0, 0.0], "a": 2.0, "b": 0.75, "n": 2}}
    res = run(two_robot_swap(corridor, (-1.3, 0.0), (1.3, 0.0), kappa=2.0,
                             **{"pass": {"keep_right_m": 0, "yield_m": 0}}))
    assert res.min_separation_m > 0.0  # safe either way
    # the rule is what makes them pass (this test fails if it is not needed): without it the two
    # meet at a symmetric saddle and the stall watchdog ends both — a deadlock, but not a wait forever
    assert [r.reason for r in res.robots] == ["stalled", "stalled"]


def test_lab_s3_head_on_swap_passes():
    res = run(two_robot_swap(ROOM["world"], (-1.3, 0.7), (1.3, 0.7)))
    assert res.all_arrived and res.min_separation_m > 0.0, res.summary()


def test_cli_sim_on_a_room_writes_one_log_and_figure(tmp_path):
    corridor = {"room": {"type": "superellipse", "center": [0.0, 0.0], "a": 2.0, "b": 0.75, "n": 2}}
    d = two_robot_swap(corridor, (-1.3, 0.0), (1.3, 0.0))
    d["room"]["peers"].append({"id": "r3", "radius_m": 0.1})  # no start, no goal: a room mission needs both
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(d))
    r = subprocess.run([sys.executable, "-m", "robotd", "sim", str(tmp_path / "bad.yaml"), "--out-dir", str(tmp_path),
                        "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and json.loads(r.stdout)["problems"][0]["field"] == "room.peers[1].goal"
    assert "Traceback" not in r.stderr
    d["room"]["peers"].pop()
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(d))
    r = subprocess.run([sys.executable, "-m", "robotd", "sim", str(tmp_path / "c.yaml"), "--out-dir", str(tmp_path),
                        "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert [x["id"] for x in out["robots"]] == ["r1", "r2"] and out["all_arrived"]
    assert out["figure_png"].endswith(".png") and (tmp_path / out["figure_png"]).exists()
    from mcap.reader import make_reader

    with open(out["log"], "rb") as fh:
        topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
    assert {"robotd/r1/pose/raw", "robotd/r2/pose/raw", "robotd/r2/mission", "robotd/r1/cmd"} <= topics


def test_a_peer_gone_silent_is_kept_out_of_at_its_last_pose_with_the_growing_margin():
    # r2's poses stop reaching r1 at 4 s, mid-swap; r2 drives on (it still hears r1)
    from robotd.control.peers import StaleGrowth

    cfg = loader.parse(two_robot_swap(ROOM["world"], (-1.3, 0.7), (1.3, 0.7)), "t.yaml")
    res = simulate_room(member_configs(cfg), silent={"r2": 4.0})
    assert res.min_separation_m > 0.0  # never touched r2's true motion
    r1, r2 = res.robots
    tr1, tr2 = r1.trajectory, r2.trajectory
    k = next(i for i, t in enumerate(tr2.t) if t > 4.0) - 1  # r2's last pose heard (a tick old)
    fx, fy = tr2.x[k - 1], tr2.y[k - 1]
    g = StaleGrowth()
    speed = math.hypot(tr2.x[k - 1] - tr2.x[k - 11], tr2.y[k - 1] - tr2.y[k - 11]) / (tr2.t[k - 1] - tr2.t[k - 11])
    prev = math.hypot(tr1.x[k] - fx, tr1.y[k] - fy)
    late = []
    for i in range(k + 1, len(tr1.t)):
        radius = 0.35 + g.margin(tr1.t[i] - tr2.t[k - 1], speed)
        d = math.hypot(tr1.x[i] - fx, tr1.y[i] - fy)
        # never into where r2 may be: outside the grown disc, or (engulfed by its growth) not nearer
        assert d >= min(radius, prev) - 2e-3, (tr1.t[i], d, radius, prev)
        if radius >= 0.35 + g.cap_m:
            late.append(d)
        prev = d
    # r1 went round the grown disc (the long way, under the table) and still arrived: the disc,
    # grown to its cap, lay across its way, so the check above was not vacuous
    assert r1.arrived and late and min(late) < 0.35 + g.cap_m + 0.3
