"""Safety monitors: the checks the loop makes every tick, one small object each.

A monitor looks at the tick (:class:`~robotd.runtime.monitors.base.Tick`) and returns ``None``
(all well) or a :class:`~robotd.runtime.monitors.base.Verdict`: hold the wheels this tick, or end
the mission with a reason and a detail. The loop runs them in order and acts on the first verdict.
"""

from robotd.runtime.monitors.base import Monitor, Tick, Verdict, end, hold
from robotd.runtime.monitors.earned import SpeedEarned
from robotd.runtime.monitors.free_space import FreeSpace
from robotd.runtime.monitors.frozen import FrozenParams, FrozenPose
from robotd.runtime.monitors.last_line import LastLine
from robotd.runtime.monitors.motion import MotionMonitor, MotionParams
from robotd.runtime.monitors.pose_fresh import FirstPose, StalePose
from robotd.runtime.monitors.reacquire import Reacquisition
from robotd.runtime.monitors.stall import Stall
from robotd.runtime.monitors.timeout import MissionTimeout

__all__ = ["Monitor", "Tick", "Verdict", "end", "hold", "FreeSpace", "FirstPose", "StalePose", "MissionTimeout",
           "LastLine", "MotionMonitor", "MotionParams", "Reacquisition", "SpeedEarned", "Stall", "command_cap",
           "command_verdict", "default_monitors", "FrozenPose", "FrozenParams"]


def default_monitors(params, world, motion: MotionParams | None = None, gate=None,  # noqa: ANN001
                     source=None, goal=None, limits=None, kinematics=None,
                     frozen: FrozenParams | None = None) -> list[Monitor]:  # noqa: ANN001
    """The monitors every mission runs, in the order they are checked (LoopParams, World, the
    motion monitor's parameters, the outlier gate if any, the pose source — which may explain a
    missing pose — the goal, for the stall watchdog, the command limits, for the last line, and
    the configured drive's wheel kinematics, for the motion monitor's diagnosis)."""
    # the motion monitor goes first: it must see every tick's command, including the ticks on
    # which a later monitor holds the wheels (it never holds, it only ends a mission)
    mm = MotionMonitor(motion, kinematics)
    mons: list[Monitor] = [mm, MissionTimeout(params.mission_timeout_s)]
    if mm.p.enabled and mm.p.earn_s > 0:
        mons.append(SpeedEarned(mm, world, limits))
    # the stall watchdog before the pose checks: a hold by a stale pose is one of the stalls it names
    if goal is not None and params.stall_window_s > 0:
        mons.append(Stall(goal, params.stall_window_s, params.stall_progress_m, params.stall_progress_deg,
                          params.pose_timeout_s))
    mons.append(FirstPose(params.startup_timeout_s, getattr(source, "diagnose_no_pose", None)))
    if gate is not None:  # before StalePose: a rival track starves the real one, and is decided here
        mons.append(Reacquisition(gate))
    mons += [StalePose(params.pose_timeout_s, params.resume_after_stale), FreeSpace(world)]
    # after the age check: fresh frames of one repeated pose, a freeze it cannot see (an old pose is stale first)
    mons.append(FrozenPose(frozen))
    if limits is not None:  # the last line judges the limited command (see command_verdict)
        lag = (motion or MotionParams()).lag_s
        mons.append(LastLine(world, limits.accel_max, 1.0 / params.rate_hz, lag))
    return mons


def command_cap(monitors: list[Monitor], tick: Tick, v: float, w: float) -> tuple[float, float]:
    """The command after the monitors that shape it (a ``cap(tick, v, ω)`` method: speed is earned)."""
    for mon in monitors:
        cap = getattr(mon, "cap", None)
        if cap is not None:
            v, w = cap(tick, v, w)
    return v, w


def command_verdict(monitors: list[Monitor], tick: Tick, v: float, w: float) -> Verdict | None:
    """The first verdict of the monitors that judge the command about to be sent (those with a
    ``command(tick, v, ω)`` method, e.g. the last line), after the controller and the limits."""
    for mon in monitors:
        judge = getattr(mon, "command", None)
        if judge is not None:
            verdict = judge(tick, v, w)
            if verdict is not None:
                return verdict
    return None
