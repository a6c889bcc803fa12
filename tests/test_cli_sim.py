"""`robotd sim` and config validation, through the installed console script."""

import json
from pathlib import Path

import pytest
import yaml
from helpers import coloured_share, png_content, robotd

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"



def test_sim_json_is_one_object_and_files_are_written(tmp_path):
    r = robotd("sim", str(CONFIGS / "paper-s1.yaml"), "--json", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= {"arrived", "reason", "final_pose", "position_error_m", "heading_error_deg",
                        "min_clearance_m", "duration_s"}
    assert out["arrived"] is True and out["reason"] == "arrived"
    assert set(out["final_pose"]) == {"x", "y", "theta_deg"}
    csv = Path(out["trajectory_csv"])
    assert csv.read_text().splitlines()[0] == "t,x,y,theta,v,omega"
    px = png_content(out["figure_png"])
    # a path over φ contours and three time series: ink over much of it in many colours (empty axes:
    # ~6 % ink, 3 colours, none in colour), coloured content in the path panel and in the time series
    assert px["drawn"] > 0.07 and px["colours"] >= 6, (px["drawn"], px["colours"])
    rgb, w = px["rgb"], px["width"]
    assert coloured_share(rgb, cols=slice(0, w // 2)) > 0.01 and coloured_share(rgb, cols=slice(w // 2, w)) > 0.005


def test_sim_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert robotd("sim", str(CONFIGS / "paper-s2-hybrid.yaml"), "--json", "--no-plot",
                      "--out-dir", str(d)).returncode == 0
    (ca,), (cb,) = a.glob("*.csv"), b.glob("*.csv")
    assert ca.read_bytes() == cb.read_bytes()


def test_as_printed_s1_is_refused_with_the_reason():
    r = robotd("sim", str(CONFIGS / "paper-s1-as-printed.yaml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "world.obstacles[0]: contains the start pose (0.5, 0.7)" in r.stderr
    assert "not strictly inside the room" in r.stderr


def bad(tmp_path, mutate):
    data = yaml.safe_load((CONFIGS / "paper-s1.yaml").read_text())
    mutate(data)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    return robotd("sim", str(p))


@pytest.mark.parametrize("mutate, expect", [
    (lambda d: d["controller"].update(k1=-1), "controller.k1: expected a number > 0, got -1"),
    (lambda d: d["field"].update(a=1.5), "field.a: expected a number < 1, got 1.5"),
    (lambda d: d["field"].update(kappa="two"), "field.kappa: expected a finite number, got 'two'"),
    (lambda d: d["goal"].pop("theta_deg"), "goal.theta_deg: missing (required)"),
    (lambda d: d["world"]["obstacles"][0].update(radus=0.2), "world.obstacles[0].radus: unknown field"),
    (lambda d: d.update(goal={"x": 0.4, "y": 0.4, "theta_deg": 0}), "world.obstacles[0]: contains the goal pose"),
    (lambda d: d.update(start={"x": 2, "y": 0, "theta_deg": 0}), "start: pose (2, 0) is outside the room"),
    (lambda d: d["robot"].update(radius=0.2), "world.obstacles[0]: is within the robot radius of the start pose"),
    (lambda d: d["controller"].update(hybrid={"enabled": True, "a_prime": 0.3}),
     "controller.hybrid.a_prime: must be greater than field.a"),
])
def test_bad_config_one_clear_line_exit_2(tmp_path, mutate, expect):
    r = bad(tmp_path, mutate)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert expect in lines[0]
    assert "Traceback" not in r.stderr
    # one line per problem, each naming its field
    assert all(line.startswith("robotd: error: ") and ": " in line[15:] for line in lines)


def test_missing_file_and_bad_yaml(tmp_path):
    r = robotd("sim", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "config file not found" in r.stderr
    p = tmp_path / "x.yaml"
    p.write_text("world: [\n")
    r = robotd("sim", str(p))
    assert r.returncode == 2 and "not valid YAML at line" in r.stderr


def test_not_arrived_exits_1(tmp_path):
    data = yaml.safe_load((CONFIGS / "paper-s1.yaml").read_text())
    data["sim"]["duration_s"] = 1.0
    p = tmp_path / "short.yaml"
    p.write_text(yaml.safe_dump(data))
    r = robotd("sim", str(p), "--json", "--no-plot", "--out-dir", str(tmp_path))
    assert r.returncode == 1 and json.loads(r.stdout)["reason"] == "timeout"
