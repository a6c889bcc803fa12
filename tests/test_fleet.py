"""Fleet and mission control over Zenoh: three daemons, one router-mode recorder, on loopback."""

import json
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from helpers import CLI, PortTaken, Procs, on_free_port, scan_stderr

from robotd.telemetry.bus import BusError, BusSettings, open_session
from robotd.telemetry.logread import read_log

ROOT = Path(__file__).resolve().parent.parent
PY = CLI


def wait_line(proc, needle: str, timeout: float = 30) -> str:
    """The first stderr line with ``needle``. A child that died because its port was taken between
    picking and binding raises PortTaken (the caller retries on another port)."""
    line, seen = scan_stderr(proc, needle, timeout)
    if line is not None:
        return line
    text = "".join(seen)
    if "Address already in use" in text:
        proc.wait(timeout=10)
        raise PortTaken(text)
    raise AssertionError(f"{needle!r} not seen; stderr: {text[-500:]!r}")


@pytest.fixture
def procs():
    ps = Procs()
    yield ps
    ps.close()


def start_router(procs, *extra):
    """A router-mode recorder listening on a free loopback port: (port, process)."""
    def start(port):
        rec = procs.start("record", "--mode", "router", "--listen", f"tcp/127.0.0.1:{port}", *extra)
        wait_line(rec, "recording")
        return rec
    return on_free_port(start)


def daemon_cfg(tmp_path, robot, port, zconf=None, crawl=False):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["robot"]["id"] = robot
    d["telemetry"] = {"mode": "client", "connect": [f"tcp/127.0.0.1:{port}"], "record": False}
    d["loop"]["startup_timeout_s"] = 30.0  # mission time: at --speed 5 the default 2 s is 0.4 s of real time
    if crawl:  # 1 mm/s: a mission that cannot end by itself while the test runs (it is aborted)
        d["limits"]["v_max"] = 0.001
        d["loop"]["mission_timeout_s"] = 3600
    if zconf:
        d["telemetry"]["zenoh_config"] = str(zconf)
    p = tmp_path / f"{robot}.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def ask(port, robot, op, payload=None, zconf=None, timeout=5.0):
    """In-process client query; (ok, body) or None when nobody answered."""
    s = open_session(BusSettings(mode="client", listen=(), connect=(f"tcp/127.0.0.1:{port}",),
                                 zenoh_config=str(zconf) if zconf else None))
    try:
        for r in s.get(f"robotd/{robot}/mission/{op}", payload=json.dumps(payload) if payload else None,
                       timeout=timeout):
            body = (r.ok or r.err).payload.to_bytes()
            return (r.ok is not None, json.loads(body))
    finally:
        s.close()
    return None


def until(pred, timeout=30.0):
    """Poll a Zenoh query until ``pred`` holds; each query is itself bounded by its timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
    raise AssertionError("condition not reached")


def mission(port, robot, op, *args, zconf=None):
    extra = ["--zenoh-config", str(zconf)] if zconf else []
    return subprocess.run([*PY, "mission", op, "--robot", robot, *args, "--connect", f"tcp/127.0.0.1:{port}",
                           *extra], capture_output=True, text=True, timeout=60)


def test_fleet_meets_through_a_router_recorder_and_missions_reach_one_robot(tmp_path, procs):
    rec_out = tmp_path / "fleet.mcap"
    port, _ = start_router(procs, "--out", str(rec_out))
    for r in ("r1", "r2", "r3"):
        d = procs.start("serve", str(daemon_cfg(tmp_path, r, port, crawl=r == "r2")), "--speed", "5")
        wait_line(d, "serving")
    for r in ("r1", "r2", "r3"):  # each reachable through the router
        until(lambda r=r: ask(port, r, "status", timeout=1.0))
    r = mission(port, "r2", "start", "--goal", "0,0,0")
    assert r.returncode == 0 and json.loads(r.stdout)["accepted"], r.stderr
    # r2 crawls: its mission is still running whenever the second request arrives, however slow the CLI
    busy = mission(port, "r2", "start", "--goal", "0,0,0")
    assert busy.returncode == 1 and "a mission is running" in busy.stderr
    for bad, why in (({"robot": "r1", "goal": "here"}, "malformed request"),
                     ({"robot": "r1", "goal": [0.4, 0.4, 0]}, "contains the goal pose")):
        ok, body = ask(port, "r1", "start", bad)
        assert not ok and why in body["error"]
    r = mission(port, "r3", "start", "--goal", "0,0,0")
    assert r.returncode == 0 and json.loads(r.stdout)["accepted"], r.stderr
    done = until(lambda: (s := ask(port, "r3", "status", timeout=1.0)) and s[1]["state"] == "idle"
                 and s[1]["last"] and s[1])
    assert done["last"]["arrived"] and done["missions"] == 1
    ab = mission(port, "r2", "abort")
    assert ab.returncode == 0, ab.stderr
    ok, st = ask(port, "r2", "status")
    assert st["state"] == "idle" and st["missions"] == 1
    assert st["last"]["reason"] == "aborted" and st["last"]["stopped"] and not st["last"]["arrived"]
    ok, st = ask(port, "r1", "status")
    assert st["missions"] == 0 and st["state"] == "idle" and st["refusals"] == 2
    live = subprocess.run([*PY, "status", "--connect", f"tcp/127.0.0.1:{port}"], capture_output=True, text=True,
                          timeout=60)
    assert live.returncode == 0 and {"r1: idle", "r2: idle", "r3: idle"} <= set(live.stdout.split("\n"))
    procs.close()
    log = read_log(rec_out)
    assert log.complete and log.robots == ["r1", "r2", "r3"]
    assert log.stream("cmd", "r2") and log.stream("cmd", "r3") and not log.stream("cmd", "r1")
    refusals = [m for _, _, m in log.stream("diagnostics", "r1") if "refused" in m.get("event", "")]
    assert len(refusals) == 2  # refusals are reported on the bus
    assert any("refused" in m.get("event", "") for _, _, m in log.stream("diagnostics", "r2"))  # the busy one


def auth_configs(tmp_path):
    """The shipped lab configs, with the users file made absolute for this test."""
    src = ROOT / "configs" / "zenoh"
    text = (src / "router-auth.json5").read_text().replace('"users.txt"', json.dumps(str(src / "users.txt")))
    router = tmp_path / "router.json5"
    router.write_text(text)
    return router, {u: src / f"{u}.json5" for u in ("robot-r1", "operator", "viewer")}


def test_authentication_and_access_control_on_the_mission_key_space(tmp_path, procs):
    router, users = auth_configs(tmp_path)
    port, _ = start_router(procs, "--zenoh-config", str(router), "--out", str(tmp_path / "lab.mcap"))
    d = procs.start("serve", str(daemon_cfg(tmp_path, "r1", port, users["robot-r1"])), "--speed", "5")
    wait_line(d, "serving")
    until(lambda: ask(port, "r1", "status", zconf=users["operator"], timeout=1.0))
    # no credentials: the session cannot even join, and the CLI says so
    anon = subprocess.run([*PY, "mission", "start", "--robot", "r1", "--goal", "0,0,0", "--connect",
                           f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
    assert anon.returncode == 1 and "reachable but refused the session" in anon.stderr
    with pytest.raises(BusError):
        open_session(BusSettings(mode="client", listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    # authenticated but not allowed on the mission key space
    viewer = subprocess.run([*PY, "mission", "start", "--robot", "r1", "--goal", "0,0,0", "--connect",
                             f"tcp/127.0.0.1:{port}", "--zenoh-config", str(users["viewer"])],
                            capture_output=True, text=True, timeout=60)
    assert viewer.returncode == 1 and "no robot 'r1' answered" in viewer.stderr
    assert ask(port, "r1", "status", zconf=users["operator"])[1]["missions"] == 0  # nothing moved
    ok = subprocess.run([*PY, "mission", "start", "--robot", "r1", "--goal", "0,0,0", "--connect",
                         f"tcp/127.0.0.1:{port}", "--zenoh-config", str(users["operator"])],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr


def test_local_cli_works_unconfigured_on_loopback(tmp_path, procs):
    def start(port):
        d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
        d["telemetry"] = {"listen": [f"tcp/127.0.0.1:{port}"], "record": False}
        p = tmp_path / "solo.yaml"
        p.write_text(yaml.safe_dump(d))
        srv = procs.start("serve", str(p), "--speed", "5")
        wait_line(srv, "serving")

    port, _ = on_free_port(start)
    until(lambda: ask(port, "sim1", "status", timeout=1.0))
    r = subprocess.run([*PY, "mission", "status", "--robot", "sim1", "--connect", f"tcp/127.0.0.1:{port}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["state"] == "idle"
    r = subprocess.run([*PY, "mission", "abort", "--robot", "sim1", "--connect", f"tcp/127.0.0.1:{port}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no mission is running" in r.stderr
