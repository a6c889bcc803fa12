"""``loop.realtime_priority``: the loop's thread, and only it, runs SCHED_FIFO for the mission, as
the kernel reports it; a system that refuses it is one error line naming the field, before any
device opens."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import threading
from dataclasses import replace

import pytest
from helpers import CLI, ROOT

from robotd import config
from robotd.daemon.demo import run_demo

FIFO_OK = hasattr(os, "SCHED_FIFO")


def _may_raise_priority() -> bool:
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError:
        return False
    os.sched_setscheduler(0, *old)
    return True


@pytest.mark.skipif(not FIFO_OK or not _may_raise_priority(), reason="this user may not use SCHED_FIFO")
def test_the_loop_thread_runs_fifo_for_the_mission_and_the_recorder_does_not(tmp_path):
    seen: list[tuple[int, int, int]] = []  # (policy, priority, recorder's policy) as the kernel says
    fifo_threads: set[int] = set()  # every thread of the process the kernel runs FIFO, mid-mission
    cfg = config.load(ROOT / "configs/sim.yaml")
    cfg = replace(cfg, loop=replace(cfg.loop, rate_hz=200.0, realtime_priority=10))
    before = os.sched_getscheduler(0)

    async def main():  # noqa: ANN202
        def on_progress(_p) -> None:  # noqa: ANN001 — called on the loop's thread, between ticks
            rec = loop_box[0].telemetry_parts[2]
            seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                         os.sched_getscheduler(rec._thread.native_id)))
            for tid in os.listdir("/proc/self/task"):  # Zenoh's and the SDK's threads too
                try:
                    if os.sched_getscheduler(int(tid)) == os.SCHED_FIFO:
                        fifo_threads.add(int(tid))
                except ProcessLookupError:
                    pass

        loop_box: list = []
        return await run_demo(cfg, 19200, log_dir=tmp_path, on_progress=on_progress,
                              on_ready=lambda _fw, loop: loop_box.append(loop))

    loop, _, code = asyncio.run(main())
    assert code is None and loop.mission.reason == "arrived"
    in_mission = seen[:-1]  # the last call comes after the mission, from run()'s end
    assert len(in_mission) >= 4
    assert all(s == (os.SCHED_FIFO, 10, before) for s in in_mission), set(in_mission)
    assert fifo_threads == {threading.get_native_id()}  # the loop's thread, and nothing it started
    assert os.sched_getscheduler(0) == before  # given back when the mission ended
    assert loop.summary()["loop"]["scheduling"] == "fifo:10"


def test_the_default_changes_nothing(tmp_path):
    cfg = config.load(ROOT / "configs/sim.yaml")
    assert cfg.loop.realtime_priority == 0
    policies: list[int] = []
    loop, _, code = asyncio.run(run_demo(cfg, 19200, on_progress=lambda _p: policies.append(os.sched_getscheduler(0))))
    assert code is None and loop.mission.reason == "arrived"
    assert set(policies) == {os.sched_getscheduler(0)} and loop.summary()["loop"]["scheduling"] == "normal"


def _unprivileged() -> list[str] | None:
    """A command prefix under which the kernel refuses SCHED_FIFO (tried), or None."""
    if not FIFO_OK:
        return None
    if os.geteuid() != 0:
        return None if _may_raise_priority() else []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    # root without CAP_SYS_NICE, as a lab PC's normal user is
    prefix = [setpriv, "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    r = subprocess.run([*prefix, sys.executable, "-c", probe], capture_output=True, timeout=60)
    return prefix if r.returncode != 0 and b"PermissionError" in r.stderr else None


@pytest.mark.skipif(not FIFO_OK or _unprivileged() is None, reason="cannot run without the right to SCHED_FIFO")
@pytest.mark.parametrize("command", ["demo", "run", "serve"])
def test_a_refused_priority_is_one_line_naming_the_field_and_no_device_opens(tmp_path, command):
    cfg = tmp_path / "rt.yaml"
    cfg.write_text((ROOT / "configs/lab-s3.yaml").read_text() + "\nloop: {realtime_priority: 10}\n")
    prefix = _unprivileged()
    sim = ["--sim"] if command in ("run", "serve") else []  # lab-s3 has no pose_source / drive: simulated only if asked
    r = subprocess.run([*prefix, *CLI, command, str(cfg), *sim], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("robotd: error: loop.realtime_priority: SCHED_FIFO priority 10 was refused")
    assert "loop.realtime_priority: 0" in lines[0] and "t=" not in r.stderr  # no mission ran
    assert not list(tmp_path.glob("**/*.mcap"))  # nor did telemetry start
    if command == "serve":  # serve has no --json
        return
    j = subprocess.run([*prefix, *CLI, command, str(cfg), *sim, "--json"], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert j.returncode == 2
    out = json.loads(j.stdout)
    assert out["exit_code"] == 2 and "loop.realtime_priority" in json.dumps(out)


@pytest.mark.skipif(not FIFO_OK, reason="no SCHED_FIFO here")
def test_a_priority_the_system_takes_back_runs_the_mission_at_normal_priority_and_says_so(monkeypatch):
    # build() found it allowed; by the mission's start it is not (the OS stands in: the call fails)
    cfg = config.load(ROOT / "configs/sim.yaml")
    cfg = replace(cfg, loop=replace(cfg.loop, realtime_priority=10))
    real = os.sched_setscheduler
    monkeypatch.setattr("robotd.daemon.assemble.LoopPriority.problem", lambda self: None)

    def refuse(pid, policy, param):  # noqa: ANN001, ANN202
        if policy == getattr(os, "SCHED_FIFO", -1):
            raise PermissionError(1, "Operation not permitted")
        return real(pid, policy, param)

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    loop, _, code = asyncio.run(run_demo(cfg, 19200))
    s = loop.summary()
    assert code is None and s["arrived"] and s["loop"]["scheduling"] == "normal"
    assert any("loop.realtime_priority: SCHED_FIFO refused (Operation not permitted)" in e for e in s["events"])


def test_the_priority_is_range_checked(tmp_path):
    from helpers import robotd

    for bad, says in (("100", "≤ 99"), ("-1", "≥ 0"), ("2.5", "integer")):
        p = tmp_path / "c.yaml"
        p.write_text((ROOT / "configs/lab-s3.yaml").read_text() + f"\nloop: {{realtime_priority: {bad}}}\n")
        r = robotd("check", str(p))
        assert r.returncode == 2 and "loop.realtime_priority" in r.stderr and says in r.stderr, r.stderr
