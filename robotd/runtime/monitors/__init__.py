"""Safety monitors: the checks the loop makes every tick, one small object each.

A monitor looks at the tick (:class:`~robotd.runtime.monitors.base.Tick`) and returns ``None``
(all well) or a :class:`~robotd.runtime.monitors.base.Verdict`: hold the wheels this tick, or end
the mission with a reason and a detail. The loop runs them in order and acts on the first verdict.
"""

from robotd.runtime.monitors.base import Monitor, Tick, Verdict, end, hold
from robotd.runtime.monitors.free_space import FreeSpace
from robotd.runtime.monitors.pose_fresh import FirstPose, StalePose
from robotd.runtime.monitors.stall import Stall
from robotd.runtime.monitors.timeout import MissionTimeout

__all__ = ["Monitor", "Tick", "Verdict", "end", "hold", "FreeSpace", "FirstPose", "StalePose", "MissionTimeout",
           "Stall", "default_monitors"]


def default_monitors(params, world, goal=None) -> list[Monitor]:  # noqa: ANN001 — LoopParams, World, Pose
    """The monitors every mission runs, in the order they are checked (the stall watchdog, when
    given the goal, before the pose checks: a hold by a stale pose is one of the stalls it names)."""
    out: list[Monitor] = [MissionTimeout(params.mission_timeout_s)]
    if goal is not None and params.stall_window_s > 0:
        out.append(Stall(goal, params.stall_window_s, params.stall_progress_m, params.stall_progress_deg,
                         params.pose_timeout_s))
    return out + [FirstPose(params.startup_timeout_s), StalePose(params.pose_timeout_s, params.resume_after_stale),
                  FreeSpace(world)]
