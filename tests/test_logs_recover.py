"""Crash-readable logs: a daemon SIGKILLed mid-mission leaves a log that `robotd log recover` makes whole;
the standard seeking reader (mcap's make_reader(...).iter_messages()) then reads all of it."""

import json
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from helpers import free_port, robotd
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent


def slow_mission(tmp_path: Path) -> Path:
    """S1 with a 5 cm/s speed limit: still running after 10 s."""
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["limits"]["v_max"] = 0.05
    d["loop"]["mission_timeout_s"] = 60
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": [f"tcp/127.0.0.1:{free_port()}"]}
    p = tmp_path / "slow.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def run_and_kill(cfg: Path, t_kill: float) -> tuple[Path, float]:
    """Run a mission; SIGKILL once its progress line says t ≥ t_kill. Returns (log, wall time of the kill)."""
    proc = subprocess.Popen([sys.executable, "-m", "robotd.cli", "run", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        t = 0.0
        while t < t_kill:
            ready, _, _ = select.select([proc.stderr], [], [], 30)
            assert ready, "no progress line"
            line = proc.stderr.readline()
            assert line, "the daemon ended early"
            if "t=" in line:
                t = float(line.split("t=")[1].split("s")[0])
        killed_at = time.time()
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    (log,) = (cfg.parent / "logs").glob("*.mcap")
    return log, killed_at


def standard_read(path: Path) -> tuple[int, int]:
    """Every message through the seeking reader: (count, newest log time in ns)."""
    n, last = 0, 0
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None
        for _, _, msg in reader.iter_messages():
            n += 1
            last = max(last, msg.log_time)
    return n, last


@pytest.mark.parametrize("t_kill", [3.0, 10.0])
def test_sigkill_then_recover_loses_at_most_half_a_second(tmp_path, t_kill):
    log, killed_at = run_and_kill(slow_mission(tmp_path), t_kill)
    with open(log, "rb") as fh, pytest.raises(Exception):  # noqa: B017, PT011 — whatever the reader raises
        list(make_reader(fh).iter_messages())  # what users' tools hit today
    r = robotd("log", "recover", str(log), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert not out["complete"] and Path(out["out"]).is_file()
    n, last_ns = standard_read(Path(out["out"]))
    assert n == out["messages"] > 100 * (t_kill - 1)  # ~ ticks + poses + commands per second
    lost = killed_at - last_ns / 1e9
    assert lost <= 0.5, f"{lost:.3f} s lost"
    # the recovered log is a robotd log like any other: it replays
    rep = robotd("replay", out["out"], "--json")
    assert rep.returncode == 0 and json.loads(rep.stdout)["identical"], rep.stderr


def test_recover_in_place_and_on_a_complete_or_foreign_file(tmp_path):
    log, _ = run_and_kill(slow_mission(tmp_path), 1.5)
    r = robotd("log", "recover", str(log), "--in-place")
    assert r.returncode == 0, r.stderr
    assert log.with_name(log.name + ".torn").is_file()
    standard_read(log)
    again = robotd("log", "recover", str(log), "--json")
    assert again.returncode == 0 and json.loads(again.stdout)["complete"] is True
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    bad = robotd("log", "recover", str(junk))
    assert bad.returncode == 2 and bad.stderr.startswith("robotd: error: ") and "Traceback" not in bad.stderr
    missing = robotd("log", "recover", str(tmp_path / "nope.mcap"))
    assert missing.returncode == 2 and "not found" in missing.stderr
