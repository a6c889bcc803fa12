"""The closed-loop simulation behind `robotd sim` (the plant models live in ``robotd.plant``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robotd.control.angles import wrap
from robotd.control.controller import Controller
from robotd.control.world import Pose, World
from robotd.plant.unicycle import unicycle_step
from robotd.runtime.adapters import PoseSample
from robotd.telemetry.stages import StageTelemetry


@dataclass
class Trajectory:
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    omega: list[float] = field(default_factory=list)
    sigma: list[int] = field(default_factory=list)

    def append(self, t: float, x: float, y: float, th: float, v: float, w: float, sigma: int) -> None:
        self.t.append(t)
        self.x.append(x)
        self.y.append(y)
        self.theta.append(th)
        self.v.append(v)
        self.omega.append(w)
        self.sigma.append(sigma)

    def write_csv(self, path: str) -> None:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("t,x,y,theta,v,omega\n")
            for row in zip(self.t, self.x, self.y, self.theta, self.v, self.omega):
                fh.write(",".join(f"{v:.9g}" for v in row) + "\n")


@dataclass
class SimResult:
    arrived: bool
    reason: str  # arrived | timeout | aborted | fault
    final: Pose
    position_error_m: float
    heading_error_deg: float
    min_clearance_m: float
    duration_s: float
    trajectory: Trajectory
    detail: str = ""

    def summary(self) -> dict:
        return {
            "arrived": self.arrived,
            "reason": self.reason,
            "final_pose": {"x": self.final.x, "y": self.final.y, "theta_deg": math.degrees(self.final.theta)},
            "position_error_m": self.position_error_m,
            "heading_error_deg": self.heading_error_deg,
            "min_clearance_m": self.min_clearance_m,
            "duration_s": self.duration_s,
        }


def pose_errors(goal: Pose, x: float, y: float, th: float) -> tuple[float, float]:
    """(position error in m, heading error in degrees, wrapped)."""
    return math.hypot(x - goal.x, y - goal.y), abs(math.degrees(wrap(th - goal.theta)))


def simulate(
    world: World, goal: Pose, start: Pose, controller: Controller, dt: float, duration_s: float,
    telemetry: StageTelemetry | None = None,
) -> SimResult:
    """Run the controller against the ideal unicycle with a zero-order hold of period dt.

    A collision (clearance ≤ 0) ends the run as a fault: the field is undefined
    beyond the boundaries, and a real robot would have hit something.
    """
    x, y, th = start.x, start.y, start.theta
    traj = Trajectory()
    min_clear = world.clearance(x, y)
    steps = int(round(duration_s / dt))
    reason = "timeout"
    detail = ""
    t = 0.0
    controller.reset()
    tel = telemetry
    if tel is not None:
        tel.mission(0.0, 0.0, "running")
    for i in range(steps + 1):
        t = i * dt
        cmd = controller.compute(x, y, th, t)
        traj.append(t, x, y, th, cmd.v, cmd.omega, cmd.sigma)
        if tel is not None:
            pose = PoseSample(t, x, y, th)
            tel.pose(pose, None)
            tel.tick(i, t, t, 0.0, 0.0, 0.0, "arrived" if cmd.arrived else "running", not cmd.arrived)
            if not cmd.arrived:
                prev = (traj.v[-2], traj.omega[-2]) if len(traj.v) > 1 else (0.0, 0.0)
                tel.cmd(i, t, t, pose, cmd, cmd.v, cmd.omega, prev)
            tel.periodic(t, None, lambda: {})
        if cmd.arrived:
            reason = "arrived"
            break
        if i == steps:
            break
        x, y, th = unicycle_step(x, y, th, cmd.v, cmd.omega, dt)
        c = world.clearance(x, y)
        min_clear = min(min_clear, c)
        if c <= 0.0:
            reason, detail = "fault", f"collision at ({x:.3f}, {y:.3f})"
            t = (i + 1) * dt
            traj.append(t, x, y, th, 0.0, 0.0, cmd.sigma)
            break
    pe, he = pose_errors(goal, x, y, th)
    if tel is not None:
        state = {"arrived": "arrived", "timeout": "aborted"}.get(reason, "faulted")
        tel.mission(t, t, state, reason, detail)
    return SimResult(reason == "arrived", reason, Pose(x, y, th), pe, he, min_clear, t, traj, detail)
