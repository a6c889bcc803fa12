"""`robotd demo lab-s3 --robots 3 --json` (#29): three loops, three mock boards on ptys, one Vicon
emitter for three bodies, one router — the robots swap places and arrive. Judged on the simulated
robots' true poses, with each robot's MCAP read back by the `mcap` library (not robotd's reader)."""

from __future__ import annotations

import json
import math

from helpers import robotd
from mcap.reader import make_reader


def test_three_robots_swap_places_and_arrive_on_their_true_poses(tmp_path):
    p = robotd("demo", "lab-s3", "--robots", "3", "--json", "--quiet", "--out-dir", str(tmp_path), timeout=300)
    d = json.loads(p.stdout)  # one JSON object
    assert p.returncode == 0, [(r["robot"], r["reason"], r.get("detail"), r["loop"]["lateness_p99_ms"])
                               for r in d["robots"]]
    robots = d["robots"]
    assert [r["robot"] for r in robots] == ["corobot-1", "corobot-2", "corobot-3"]
    for k, r in enumerate(robots):
        assert r["arrived"] and r["simulated"] and r["stopped"], r
        assert r["true_position_error_m"] <= 0.01 and r["true_heading_error_deg"] <= 1.0, r
        # a swap: its goal is where the next robot started, more than a metre from its own start
        nxt = robots[(k + 1) % 3]
        assert r["goal"] == nxt["start"]
        assert math.hypot(r["goal"]["x"] - r["start"]["x"], r["goal"]["y"] - r["start"]["y"]) > 1.0
        assert all(v["heard"] > 100 and v["dropped"] == 0 for v in r["room"]["peers"].values()), r["room"]
        with open(r["log"], "rb") as fh:
            topics = {}
            for _, ch, _ in make_reader(fh).iter_messages():
                topics[ch.topic] = topics.get(ch.topic, 0) + 1
        assert topics.get(f"robotd/{r['robot']}/pose/filtered", 0) > 100
        assert topics.get(f"robotd/{r['robot']}/room", 0) > 10
        assert sum(1 for _ in open(r["serial_log"])) > 10
    # the smallest separation over the run cannot exceed the final one (an independent formula on
    # the true final poses), and no two robots touched
    final = min(math.hypot(a["true_pose"]["x"] - b["true_pose"]["x"], a["true_pose"]["y"] - b["true_pose"]["y"])
                - 0.3 for i, a in enumerate(robots) for b in robots[:i])
    assert 0.0 < d["min_separation_m"] <= final + 1e-9


def test_room_demo_usage_errors_are_one_line_and_one_json_object():
    p = robotd("demo", "lab-s3", "--robots", "9", "--json")
    assert p.returncode == 2
    assert json.loads(p.stdout)["problems"][0]["field"] == "--robots"
    assert p.stderr.strip().count("\n") == 0 and "--robots" in p.stderr
    p = robotd("demo", "lab-s3", "--robots", "3", "--mocap", "natnet")
    assert p.returncode == 2 and "vicon only" in p.stderr and "Traceback" not in p.stderr
