"""#16.1 and #12.5, case by case: each config the issue found crashing or hanging robotd, through the
CLI as a user runs it — one `robotd: error:` line per problem naming the field, exit 2, no traceback,
within a time bound; and `check` reporting every problem in one pass."""

import json
import os
import time

import pytest
import yaml
from helpers import ROOT, robotd

BOUND_S = 60  # each command; all of these are refused in well under a second on an idle machine


def cfg_from(tmp_path, base="sim.yaml", **edits):
    data = yaml.safe_load((ROOT / "configs" / base).read_text())
    for dotted, v in edits.items():
        node = data
        *head, last = dotted.split("__")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = v
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def refused(path, field, cmd="check", *more):
    t0 = time.monotonic()
    r = robotd(cmd, str(path), *more, timeout=BOUND_S)
    assert time.monotonic() - t0 < BOUND_S
    assert r.returncode == 2, (r.returncode, r.stdout[-300:], r.stderr[-600:])
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines and all(ln.startswith("robotd: error: ") for ln in lines), r.stderr
    assert any(ln.startswith(f"robotd: error: {field}") for ln in lines), r.stderr
    assert all(len(ln) < 600 for ln in lines)
    return lines


@pytest.mark.parametrize("edits, field", [
    ({"controller__k1": 10**400}, "controller.k1: expected a finite number"),
    ({"world__obstacles": [{"center": [0.4, 0.4], "radius": 1e-300}]}, "world.obstacles[0].radius"),
    ({"world__room": {"center": [0, 0], "radius": 1e300}}, "world.room.radius"),
    ({"sim__dt": 1e-9}, "sim.dt"),
    ({"sim__dt": 1e-4, "sim__duration_s": 3600}, "sim.dt: sim.duration_s / sim.dt"),
    ({"pose_source__rate_hz": 1e7}, "pose_source.rate_hz"),
    ({"outliers__confirm_frames": 1e9}, "outliers.confirm_frames"),
    ({"telemetry__log_dir": "/dev/null/x"}, "telemetry.log_dir"),
    ({"drive__record": "/nonexistent-dir/calls.jsonl"}, "drive.record"),
    ({"loop__mission_timeout_s": float("inf")}, "loop.mission_timeout_s: expected a finite number"),
    ({"goal__x": "0.5" * 10000}, "goal.x: expected a finite number, got '0.50.5"),
])
def test_issue_configs_are_refused_in_one_line(tmp_path, edits, field):
    refused(cfg_from(tmp_path, **edits), field)


def test_a_huge_value_is_shown_short(tmp_path):
    (line,) = refused(cfg_from(tmp_path, controller__k1=10**400), "controller.k1")
    assert "digits" in line and len(line) < 200


def test_kappa_huge_on_a_star_world_is_refused_or_checked(tmp_path):
    r = robotd("check", str(cfg_from(tmp_path, "lab-s3.yaml", field__kappa=1e6)), timeout=BOUND_S)
    assert r.returncode in (1, 2) and "Traceback" not in r.stderr, r.stderr


def test_alias_bomb_is_refused_quickly(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    text = (ROOT / "configs" / "sim.yaml").read_text().replace("robot:\n", "robot:\n  junk: *i\n")
    p = tmp_path / "bomb.yaml"
    p.write_text(bomb + text)
    (line,) = refused(p, "")
    assert "expands to more than" in line


def test_deep_nesting_non_utf8_fifo_directory_and_big_file(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("robot: " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert "nested more than" in refused(deep, "")[0]
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes((ROOT / "configs" / "sim.yaml").read_bytes().replace(b"S1 mission", b"S1 \xe9mission"))
    assert "not UTF-8" in refused(bad, "")[0]
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    assert "not a regular file" in refused(fifo, "")[0]  # and it returns: nothing waits for a writer
    assert "is a directory" in refused(tmp_path, "")[0]
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    assert "a config is at most" in refused(big, "")[0]


def test_unreadable_file_is_one_error_line(tmp_path):
    p = cfg_from(tmp_path)
    p.chmod(0)
    try:
        if os.access(p, os.R_OK):
            pytest.skip("running as root: permissions do not stop reading")
        assert "cannot read config" in refused(p, "", "sim")[0]
    finally:
        p.chmod(0o644)


def test_bad_zenoh_config_is_named_as_such(tmp_path):
    z = tmp_path / "z.json5"
    z.write_text("garbage {{{\n")
    (line,) = refused(cfg_from(tmp_path, telemetry__zenoh_config=str(z)), "telemetry.zenoh_config")
    assert "not a valid Zenoh JSON5 config" in line


def test_check_reports_every_problem_in_one_pass_including_the_adapters(tmp_path):
    p = cfg_from(tmp_path, limits__v_maxx=1, loop__rate_hz=1e9,
                 pose_source={"type": "vicon_udp", "object": "r", "bind": "nohost", "colour": 1},
                 drive={"type": "coroware_serial", "port": "/dev/does-not-exist", "wheel_diameter": 0.1,
                        "sign_2": 0, "ticks_per_rev": 624.0})
    lines = refused(p, "limits.v_maxx")
    fields = [ln[len("robotd: error: "):].split(":")[0] for ln in lines]
    assert fields == ["limits.v_maxx", "loop.rate_hz", "pose_source.bind", "pose_source.colour", "drive.sign_2",
                      "drive.wheel_diameter"], lines
    assert "did you mean wheel_diameter_m?" in lines[-1]
    r = robotd("check", str(p), "--json", timeout=BOUND_S)
    out = json.loads(r.stdout)
    assert r.returncode == 2 and [q["field"] for q in out["problems"]] == fields


def test_check_validates_the_drive_like_run_and_opens_nothing(tmp_path):
    """A coroware drive on a FIFO: opening it would block; `check` returns at once, and valid."""
    fifo = tmp_path / "port"
    os.mkfifo(fifo)
    p = cfg_from(tmp_path, drive={"type": "coroware_serial", "port": str(fifo), "ticks_per_rev": 624.0})
    r = robotd("check", str(p), timeout=BOUND_S)
    assert r.returncode == 0, r.stderr
    # the typo `run` refuses, `check` refuses too
    p = cfg_from(tmp_path, drive={"type": "coroware_serial", "port": str(fifo), "wheel_diameter": 0.1})
    refused(p, "drive.wheel_diameter")


def test_run_warns_when_the_world_fails_check(tmp_path):
    data = yaml.safe_load((ROOT / "tests" / "data" / "cluttered-kappa2.yaml").read_text())
    data["start"] = {"x": 0.5, "y": 0.0, "theta_deg": 0.0}
    data["pose_source"] = {"type": "sim"}
    data["drive"] = {"type": "mock"}
    data["telemetry"] = {"enabled": False}
    data.setdefault("loop", {})["mission_timeout_s"] = 0.5
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    r = robotd("run", str(p), "--json", "-q", "--speed", "20", timeout=BOUND_S)
    assert r.returncode in (0, 1), r.stderr
    out = json.loads(r.stdout)
    assert out["warnings"] and "robotd check" in out["warnings"][0]
    assert any(ln.startswith("robotd: warning: world: ") for ln in r.stderr.splitlines()), r.stderr


def test_an_overflow_in_the_maths_is_one_line_not_a_traceback(tmp_path):
    """κ = 1e6 passes the loader (the field section has no upper bound today) and overflows φ when
    `field` draws it: the CLI's last resort turns it into one line, exit 1."""
    p = cfg_from(tmp_path, "paper-s1.yaml", field__kappa=1e6)
    r = robotd("field", str(p), "--out", str(tmp_path / "f.png"), timeout=BOUND_S)
    assert r.returncode in (1, 2) and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotd: error: "), r.stderr
