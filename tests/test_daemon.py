"""The daemon's loop and safety layer with the simulated adapters (the mock records every call)."""

import asyncio
import json
import math
import os
import select
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from helpers import free_port, robotd

from robotd import config
from robotd.runtime import assemble as runtime
from robotd.runtime.adapters import PoseSample
from robotd.runtime.mission import State

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / "configs" / "sim.yaml"


def cfg(**loop):
    c = config.load(SIM)
    return replace(c, loop=replace(c.loop, **loop)) if loop else c


def run(loop, *tasks):
    async def main():
        extra = [asyncio.ensure_future(t) for t in tasks]
        try:
            await loop.run()
        finally:
            for t in extra:
                t.cancel()
    asyncio.run(main())


def kinds(sink):
    return [c[1] for c in sink.calls]


def test_mission_arrives_and_ends_with_a_confirmed_stop():
    loop = runtime.build(cfg(), speed=10)
    run(loop)
    s = loop.summary()
    assert s["arrived"] and s["stopped"] and loop.mission.state is State.ARRIVED
    assert kinds(loop.sink)[-1] == "stop"
    assert s["position_error_m"] <= 0.02 and s["min_clearance_m"] > 0


def test_stale_pose_stops_within_one_tick_after_the_timeout():
    c = cfg(mission_timeout_s=1.4)
    loop = runtime.build(c, speed=1)

    async def kill_stream():
        await loop.clock.sleep_until(1.0)
        loop.source.paused = True

    run(loop, kill_stream())
    last_pose_t = max(t for t, k, *_ in loop.sink.calls if k == "send")  # sends use fresh poses only
    stops = [t for t, k, *_ in loop.sink.calls if k == "stop" and t > 1.0]
    assert stops, kinds(loop.sink)[-5:]
    period = 1 / c.loop.rate_hz
    # the last pose used was measured at most one pose period before the last send
    # (+5 ms: the stopping tick may itself wake a little late on a loaded machine)
    assert stops[0] - last_pose_t <= c.loop.pose_timeout_s + period + 0.005
    assert all(k == "stop" for t, k, *_ in loop.sink.calls if t >= stops[0])
    assert loop.summary()["reason"] == "timeout" and loop.summary()["stopped"]
    assert any("stale pose" in e for _, e in loop.events)


class ScriptedSource:
    """A stand-in for a mocap stream: yields the given poses, one per period, then optionally raises."""

    simulated = True

    def __init__(self, clock, poses, period=0.01, then_raise=None):
        self.clock, self.script, self.period, self.then_raise = clock, poses, period, then_raise

    async def open(self):
        pass

    async def close(self):
        pass

    async def poses(self):
        t = self.clock.now()
        for x, y, th in self.script:
            yield PoseSample(self.clock.now(), x, y, th)
            t += self.period
            await self.clock.sleep_until(t)
        if self.then_raise:
            raise self.then_raise
        await asyncio.Event().wait()


def test_pose_inside_an_obstacle_stops_and_faults():
    loop = runtime.build(cfg(), speed=4)
    loop.source = ScriptedSource(loop.clock, [(0.5, 0.7, 0.0)] * 5 + [(0.4, 0.4, 0.0)])
    loop.gate = None  # the jump would be rejected as a spike; here the free-space check is under test
    run(loop)
    assert loop.mission.state is State.FAULTED and "outside free space" in loop.mission.detail
    assert kinds(loop.sink)[-1] == "stop" and loop.summary()["stopped"]


def test_exception_in_the_controller_stops_and_faults():
    loop = runtime.build(cfg(), speed=4)
    real = loop.controller.compute
    n = [0]

    def flaky(*a):
        n[0] += 1
        if n[0] > 20:
            raise ZeroDivisionError("boom")
        return real(*a)

    loop.controller.compute = flaky
    run(loop)
    assert loop.mission.state is State.FAULTED and "ZeroDivisionError: boom" in loop.mission.detail
    assert kinds(loop.sink).count("send") == 20 and kinds(loop.sink)[-1] == "stop"


def test_drive_fault_stops_and_faults():
    loop = runtime.build(cfg(), speed=4)
    loop.sink.fail_on_send = OSError("serial port vanished")
    run(loop)
    assert loop.mission.state is State.FAULTED and "drive: OSError" in loop.mission.detail
    assert kinds(loop.sink) and kinds(loop.sink)[-1] == "stop"


def test_pose_source_fault_stops_and_faults():
    loop = runtime.build(cfg(), speed=4)
    loop.source = ScriptedSource(loop.clock, [(0.5, 0.7, -1.57)] * 10, then_raise=ConnectionError("socket closed"))
    run(loop)
    assert loop.mission.state is State.FAULTED and "pose source: ConnectionError" in loop.mission.detail
    assert kinds(loop.sink)[-1] == "stop"


def test_no_pose_at_all_is_a_fault_and_nothing_moves():
    loop = runtime.build(cfg(startup_timeout_s=0.2), speed=4)
    loop.source = ScriptedSource(loop.clock, [])
    run(loop)
    assert loop.mission.state is State.FAULTED and "no pose" in loop.mission.detail
    assert "send" not in kinds(loop.sink)



def write_cfg(tmp_path, **top):
    data = yaml.safe_load(SIM.read_text())
    data["telemetry"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"], "log_dir": str(tmp_path / "logs")}
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(data.get(k), dict):
            data[k].update(v)
        else:
            data[k] = v
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return p



def recorded(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def test_sigterm_stops_the_wheels_and_exits_143(tmp_path):
    rec = tmp_path / "calls.jsonl"
    p = write_cfg(tmp_path, drive={"type": "mock", "record": str(rec)})
    proc = subprocess.Popen([sys.executable, "-m", "robotd.cli", "run", str(p), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the first progress line means the loop is running and commanding the wheels
        ready, _, _ = select.select([proc.stderr], [], [], 30)
        assert ready, "no progress line"
        assert "running" in proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, err
    s = json.loads(out)
    assert s["stopped"] is True and s["reason"] == "aborted" and "SIGTERM" in s["detail"]
    calls = recorded(rec)
    assert "send" in [c[1] for c in calls] and calls[-1][1] == "stop"


def nearest(path, p):
    return min(math.hypot(p[0] - q[0], p[1] - q[1]) for q in path)


def test_run_real_time_and_accelerated_arrive_on_the_same_path(tmp_path):
    paths = []
    for speed in ("1", "20"):
        rec = tmp_path / f"calls-{speed}.jsonl"
        p = write_cfg(tmp_path, drive={"type": "mock", "record": str(rec)})
        r = robotd("run", str(p), "--json", "--speed", speed, "-q")
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["arrived"] and s["stopped"] and s["loop"]["ticks"] > 100
        assert s["position_error_m"] <= 0.02 and s["min_clearance_m"] > 0
        paths.append([(c[4], c[5]) for c in recorded(rec)])
    real, fast = paths
    assert max(nearest(real, p) for p in fast[::5]) < 0.01


@pytest.mark.parametrize("top, expect", [
    ({"drive": {"type": "warp_drive"}},
     "drive.type: unknown drive sink 'warp_drive'; installed: coroware_serial, mock"),
    ({"pose_source": {"type": "sim", "rate_hz": "fast"}}, "pose_source.rate_hz: expected a finite number, got 'fast'"),
    ({"pose_source": {"type": "sim", "ratehz": 100}}, "pose_source.ratehz: unknown field"),
    ({"loop": {"rate_hz": "100"}}, "loop.rate_hz: expected a finite number, got '100'"),
    ({"world": {"room": {"center": [0, 0]}}}, "world.room.radius: missing (required)"),
])
def test_config_mistakes_are_one_line_exit_2(tmp_path, top, expect):
    r = robotd("run", str(write_cfg(tmp_path, **top)), "--json")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith(f"robotd: error: {expect}")


def test_speed_refused_unless_every_adapter_is_simulated(monkeypatch):
    from robotd_adapters import sim

    class RealDrive(sim.MockDrive):
        simulated = False

    monkeypatch.setattr(sim, "MockDrive", RealDrive)
    with pytest.raises(config.ConfigError, match="--speed: only allowed when every adapter is simulated; drive"):
        runtime.build(cfg(), speed=5)
    assert not runtime.build(cfg(), speed=1).sink.simulated


def test_goal_override_is_validated():
    r = robotd("run", str(SIM), "--goal", "0.4,0.4,0")
    assert r.returncode == 2 and "--goal: contains the goal pose (0.4, 0.4)" in r.stderr
    r = robotd("run", str(SIM), "--goal", "nonsense")
    assert r.returncode == 2 and "expected X,Y,THETA_DEG" in r.stderr


if os.name != "posix":  # pragma: no cover
    pytest.skip("POSIX signals", allow_module_level=True)
