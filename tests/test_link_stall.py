"""A stalled serial link must not take the robot out of free space (#24, the serial-link finding).

The mechanism (a CI run ended "pose (0.469, 0.884) is outside free space"): a board whose reply
is late reads nothing else until it has answered, so its wheels hold the last ``mogo`` for the
whole stall — the ``stop`` the host writes on its reply timeout waits behind the late reply. On
the S1 path that last command was a fast tight turn (0.68 m/s, −10 rad/s) with the robot 8 cm
from the room's wall; a skid-steer base turns 30 % less than told, so the held arc is a wider
circle, and 0.3 s of it turned the robot round to face the wall.

Judged here against an independent model: the simulated base (first-order lag, slip) is driven
through the stall and the stop, and its true path is measured against the S1 circles directly."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import yaml
from helpers import robotd
from hypothesis import example, given, settings
from hypothesis import strategies as st

from robotd import config
from robotd.config.plant import HARDWARE, IDEAL, STALL_BUDGET_S, drive_stall_budget
from robotd.plant.robot import BaseModel, SimRobot, SimulatedTime
from robotd.runtime.adapters import PoseSample
from robotd.runtime.monitors import LastLine, Tick, default_monitors
from robotd_adapters.coroware import CorowareSerialSink, Kinematics
from robotd_adapters.coroware_mock import MockFirmware

ROOT = Path(__file__).resolve().parent.parent
CFG = config.load(ROOT / "configs" / "sim.yaml")  # the S1 room: r = 1 m, obstacle at (0.4, 0.4), r = 0.2 m


def s1_clearance(x: float, y: float) -> float:
    """The S1 free space's clearance from the circles themselves (not World.clearance)."""
    return min(1.0 - math.hypot(x, y), math.hypot(x - 0.4, y - 0.4) - 0.2)


def held_through_a_stall(x: float, y: float, th: float, v: float, w: float, stall_s: float,
                         slip: float, lag_s: float = 0.15) -> float:
    """The smallest true clearance of a base that was doing (v, ω), is told (v, ω) once more, keeps
    it for ``stall_s`` (the board stalled: nothing else is read) and is then told to stop."""
    clock = SimulatedTime()
    robot = SimRobot(clock, x, y, th, BaseModel(lag_s, slip, 0.0))
    robot.cmd = robot.actual = (v, w)  # in steady motion on that command
    low = s1_clearance(x, y)
    end = stall_s + 8 * lag_s  # the stop, then the wheels spin down
    while clock.t < end:
        if clock.t >= stall_s and robot.cmd != (0.0, 0.0):
            robot.command(0.0, 0.0)  # the stall ends: the board reads our stop
        clock.t = round(clock.t + 0.002, 9)
        low = min(low, s1_clearance(*robot.pose()[:2]))
    return low


def daemon_last_line() -> LastLine:
    """The last line as the daemon builds it for S1 over a CoroWare drive (the loop hands it the
    drive's stall budget when the drive opens, robotd/runtime/loop.py)."""
    mons = default_monitors(CFG.loop, CFG.world, CFG.motion, limits=CFG.limits)
    ll = next(m for m in mons if isinstance(m, LastLine))
    ll.budget_stall(CorowareSerialSink("(unused)", 19200, Kinematics()).stall_budget_s)
    return ll


# the failing CI run's last command before the stall, from its log: pose, (v, ω)
CI_POSE, CI_CMD = (0.466, 0.677, math.radians(172.1)), (0.680, -10.04)


def test_the_ci_failure_is_a_command_held_through_a_stall():
    # the mechanism, on the independent model: the mock's 0.3 s late reply plus its wire time and a
    # loaded host (the sink measured 0.31-0.36 s) of the held turn, and the robot leaves free space
    assert held_through_a_stall(*CI_POSE, *CI_CMD, stall_s=0.32, slip=HARDWARE.slip) < 0.0
    # it is the turn the base executes: the commanded circle (no slip) fits in free space however long
    assert held_through_a_stall(*CI_POSE, *CI_CMD, stall_s=1.0, slip=0.0) > 0.03
    # told in time (no stall) it would not have: the stall is what made the command dangerous
    assert held_through_a_stall(*CI_POSE, *CI_CMD, stall_s=0.0, slip=HARDWARE.slip) > 0.03
    # the last line as it was (no stall budget, the commanded curvature only) let it through
    old = LastLine(CFG.world, CFG.limits.accel_max, 1.0 / CFG.loop.rate_hz, CFG.motion.lag_s, turn_loss=0.0)
    assert old.leaves_free_space(*CI_POSE, *CI_CMD) is None
    # the daemon's last line now refuses it, naming the budget
    ll = daemon_last_line()
    tick = Tick(0.0, 0.0, PoseSample(0.0, *CI_POSE), (0.0, 0.0))
    verdict = ll.command(tick, *CI_CMD)
    assert verdict is not None and "drive.stall_budget_s" in verdict.detail
    # and the same command far from any wall still goes
    assert ll.command(Tick(0.0, 0.0, PoseSample(0.0, -0.3, -0.3, 0.0), (0.0, 0.0)), *CI_CMD) is None


@settings(max_examples=150, deadline=None)
@given(r=st.floats(0.45, 0.97), phi=st.floats(-math.pi, math.pi), th=st.floats(-math.pi, math.pi),
       v=st.floats(0.05, 1.0), w=st.floats(-20.0, 20.0), slip=st.floats(0.0, 0.3),
       stall=st.floats(0.0, STALL_BUDGET_S))
@example(r=math.hypot(0.466, 0.677), phi=math.atan2(0.677, 0.466), th=CI_POSE[2], v=CI_CMD[0], w=CI_CMD[1],
         slip=0.3, stall=0.3)
def test_a_command_the_last_line_lets_through_survives_a_stall_within_the_budget(r, phi, th, v, w, slip, stall):
    x, y = r * math.cos(phi), r * math.sin(phi)
    if s1_clearance(x, y) < 0.01:  # starts inside the pose-noise margin follow another rule (last_line.py)
        return
    ll = daemon_last_line()
    if ll.command(Tick(0.0, 0.0, PoseSample(0.0, x, y, th), (v, w)), v, w) is not None:
        return  # refused: the wheels are held instead
    assert held_through_a_stall(x, y, th, v, w, stall, slip) > 0.0


def test_the_hardware_plant_budgets_the_drive_s_stall_as_the_daemon_does():
    assert drive_stall_budget({"type": "coroware_serial"}, IDEAL) == 0.0  # commands arrive every tick
    assert drive_stall_budget({"type": "mock"}, HARDWARE) == STALL_BUDGET_S
    assert drive_stall_budget({"type": "coroware_serial", "stall_budget_s": 0.5}, HARDWARE) == 0.5
    assert drive_stall_budget({"type": "coroware_serial", "reply_timeout_s": 0.6}, HARDWARE) == 0.6


def test_a_stalled_board_holds_the_last_mogo_and_hears_nothing_until_it_answers():
    """The board model the budget is for (adapters/coroware_mock.py): the wheels keep the stalled
    command until the stall ends, our stop runs then, and no mogo reaches the board before the
    re-synchronisation has stopped the wheels — no stale command is executed after it."""
    async def main():
        fw = MockFirmware(None)
        await fw.start()
        sink = CorowareSerialSink(fw.path, 19200, Kinematics(), reply_timeout_s=0.1, resume_after_fault=True,
                                  watchdog_s=0.0)
        try:
            await sink.open()
            fw.slow_s = 0.3
            fw.inject("slow")
            changes: list[tuple[float, tuple[int, int]]] = []
            loop = asyncio.get_running_loop()
            t0 = loop.time()
            set_wheels = fw._set_wheels

            def record(c1: int, c2: int) -> None:
                changes.append((loop.time() - t0, (c1, c2)))
                set_wheels(c1, c2)
            fw._set_wheels = record
            await sink.send(0.5, 1.0)
            deadline = loop.time() + 5.0
            while not (sink.faults and sink.ready):  # the fault, then the re-synchronisation
                assert loop.time() < deadline, "no fault and resync"
                await sink.send(0.5, 1.0)  # the loop keeps asking for motion meanwhile
                await asyncio.sleep(0.01)
            return changes, list(fw.commands), sink.diagnostics()
        finally:
            await sink.close()
            fw.close()

    changes, told, diag = asyncio.run(main())
    moving = [t for t, c in changes if c != (0, 0)]
    stopped = [t for t, c in changes if c == (0, 0)]
    assert moving and stopped
    held = stopped[0] - moving[0]
    assert held >= 0.3  # the stalled mogo ran for the whole stall: the stop waited behind it
    # after the stalled mogo: the recovery's stop, the handshake and its stop — no mogo in between
    i = told.index("fw", 1)
    after_stall = told[told.index(next(c for c in told if c.startswith("mogo"))) + 1: i + 1]
    assert after_stall == ["stop", "fw"], told
    assert told[i + 1] == "stop"
    assert diag["max_stall_s"] >= 0.3 and diag["stall_budget_s"] == STALL_BUDGET_S


def test_a_stall_budget_shorter_than_the_reply_timeout_is_refused(tmp_path):
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["drive"] = {"type": "coroware_serial", "port": "/dev/null", "stall_budget_s": 0.05}
    cfg["telemetry"] = {"enabled": False}
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    r = robotd("run", str(path), "-q", timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("robotd: error:")]
    assert len(errors) == 1 and errors[0].startswith("robotd: error: drive.stall_budget_s: 0.05 s is shorter"), r.stderr
    assert "use at least 0.1" in errors[0]
