"""The `room:` section (robotd/config/room.py): defaults, a room file, every bad field named, and
`robotd check` refusing two goals closer than both footprints + the margin, naming both robots."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
import yaml

from robotd.config import loader
from robotd.config.schema import ConfigError, problems_of

BASE = yaml.safe_load(open("configs/lab-s3-room.yaml", encoding="utf-8"))


def with_room(**room) -> dict:
    d = copy.deepcopy(BASE)
    d["room"] = room
    return d


def problems(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(ConfigError) as e:
        loader.parse(data, "t.yaml")
    return problems_of(e.value)


def test_no_room_is_alone_and_the_room_config_reads():
    assert loader.load("configs/lab-s3.yaml").room is None
    r = loader.load("configs/lab-s3-room.yaml").room
    assert r.ids == ("r2", "r3") and r.margin_m == 0.05 and r.peer_timeout_s == 0.3
    assert r.unknown_peer == "hold" and r.separation_hold_m == 0.1 and r.priority == "id"
    assert r.peer("r2").goal.x == -1.3


@pytest.mark.parametrize("room, field", [
    ({"peers": [{"id": "r2", "radius_m": -1}]}, "room.peers[0].radius_m"),
    ({"peers": [{"id": "bad id!", "radius_m": 0.1}]}, "room.peers[0].id"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}], "unknown_peer": "ignore"}, "room.unknown_peer"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}], "priority": "random"}, "room.priority"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}], "margin_m": 5}, "room.margin_m"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}], "peer_timeout_s": 0}, "room.peer_timeout_s"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}], "stale_growth": {"cap_m": -1}}, "room.stale_growth.cap_m"),
    ({"peers": [{"id": "r2", "radius_m": 0.1, "colour": 1}]}, "room.peers[0].colour"),
    ({"peers": [{"id": "r1", "radius_m": 0.15}]}, "room.peers"),
    ({"peers": [{"id": "r2", "radius_m": 0.1}, {"id": "r2", "radius_m": 0.1}]}, "room.peers[1].id"),
    ({"peers": [{"id": "r2", "radius_m": 0.15, "goal": {"x": 1.25, "y": 0.6, "theta_deg": 0}}]}, "room.peers[0].goal"),
    ({"peers": [{"id": "r2", "radius_m": 0.15, "goal": {"x": 0.1, "y": -0.1, "theta_deg": 0}}]}, "world.obstacles[0]"),
])
def test_bad_room_fields_are_named(room, field):
    assert field in [p for p, _ in problems(with_room(**room))]


def test_room_file_lists_every_robot(tmp_path):
    (tmp_path / "room.yaml").write_text(yaml.safe_dump({"robots": [
        {"id": "r1", "radius_m": 0.15}, {"id": "r2", "radius_m": 0.2}, {"id": "r3", "radius_m": 0.1}]}))
    d = with_room(file="room.yaml")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(d))
    r = loader.load(tmp_path / "c.yaml").room
    assert r.ids == ("r2", "r3") and r.peer("r2").radius_m == 0.2
    (tmp_path / "room.yaml").write_text(yaml.safe_dump({"robots": [{"id": "r1", "radius_m": 0.3}]}))
    with pytest.raises(ConfigError) as e:
        loader.load(tmp_path / "c.yaml")
    assert "robots[0].radius_m" in str(e.value) and "robot.radius" in str(e.value)
    d = with_room(file="missing.yaml")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as e:
        loader.load(tmp_path / "c.yaml")
    assert str(e.value).startswith("room.file:")


def test_check_refuses_two_goals_too_close_naming_both(tmp_path):
    d = with_room(peers=[{"id": "r2", "radius_m": 0.15, "goal": {"x": 1.2, "y": 0.6, "theta_deg": 0}}])
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    r = subprocess.run([sys.executable, "-m", "robotd", "check", str(p), "--json"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, r.stderr
    out = json.loads(r.stdout)
    assert out["problems"][0]["field"] == "room.peers[0].goal"
    assert "r2's goal" in out["problems"][0]["message"] and "r1's" in out["problems"][0]["message"]
    assert "Traceback" not in r.stderr
