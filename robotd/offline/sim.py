"""The closed-loop simulation behind `robotd sim` (the plant models live in ``robotd.plant``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from robotd.config import Config
from robotd.config.plant import PlantParams, drive_kinematics_options, drive_stall_budget, drive_subtick
from robotd.control.angles import wrap
from robotd.control.controller import Controller
from robotd.control.limits import Limits
from robotd.control.world import Pose, World
from robotd.plant.drive import DriveModel
from robotd.plant.mocap import Mocap, SpikeModel
from robotd.plant.robot import BaseModel, SimRobot, SimulatedTime
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import PoseSample
from robotd.runtime.loop import LoopParams
from robotd.runtime.monitors import (
    FreeSpace,
    FrozenParams,
    LastLine,
    Stall,
    Tick,
    command_cap,
    command_verdict,
    default_monitors,
)
from robotd.runtime.monitors.motion import MotionParams
from robotd.runtime.outliers import GateParams, OutlierGate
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
    measured: Pose | None = None  # the last pose the controller used, when it was not the true one
    zero_commands: int = 0  # drive commands of 0 ticks while the loop asked for motion
    drive_commands: int = 0  # commands the drive model sent (mogo and stop)
    refused: int = 0  # commands the last-line monitor refused (held)


    def summary(self) -> dict:
        return {
            "arrived": self.arrived,
            "reason": self.reason,
            "final_pose": {"x": self.final.x, "y": self.final.y, "theta_deg": math.degrees(self.final.theta)},
            "position_error_m": self.position_error_m,
            "heading_error_deg": self.heading_error_deg,
            "min_clearance_m": self.min_clearance_m,
            "duration_s": self.duration_s,
        } | ({"detail": self.detail} if self.detail else {}) | ({"refused": self.refused} if self.refused else {}) | (
            {} if self.measured is None else {
            "measured_pose": {"x": self.measured.x, "y": self.measured.y,
                              "theta_deg": math.degrees(self.measured.theta)}})


def pose_errors(goal: Pose, x: float, y: float, th: float) -> tuple[float, float]:
    """(position error in m, heading error in degrees, wrapped)."""
    return math.hypot(x - goal.x, y - goal.y), abs(math.degrees(wrap(th - goal.theta)))


def simulate(
    world: World, goal: Pose, start: Pose, controller: Controller, dt: float, duration_s: float,
    telemetry: StageTelemetry | None = None, *, limits: Limits | None = None, plant: PlantParams | None = None,
    kinematics: Kinematics | None = None, gate: GateParams | None = None, loop: LoopParams | None = None,
    seed: int = 0, subtick: bool = True, motion: MotionParams | None = None, configured: Kinematics | None = None,
    frozen: FrozenParams | None = None, stall_s: float = 0.0,
) -> SimResult:
    """Run the controller at period dt against a simulated robot, as the daemon would.

    Defaults (no limits, ideal plant, no monitors): the ideal unicycle with a zero-order hold and
    the true pose at every tick — the paper's model. ``limits`` applies the daemon's command
    limits; ``plant`` a hardware-like robot (``robotd.config.plant``: the drive's ticks with
    sub-tick diffusion and the serial line's command rate, latency, lag, slip, mocap frames with
    noise and spikes through the outlier gate ``gate``; ``subtick``: the drive's sub-tick commands);
    ``configured``: the drive kinematics the config believes in, when the robot's true ones
    (``kinematics``) differ — a mis-wired or mis-measured drive; ``loop`` runs the daemon's safety
    monitors (stall watchdog, stale pose, free space, and the motion monitor with ``motion``) with the
    mission timeout ``duration_s``.

    A collision of the true pose (clearance ≤ 0) ends the run as a fault: the field is undefined
    beyond the boundaries, and a real robot would have hit something.
    """
    plant = plant or PlantParams()
    clock = SimulatedTime()
    robot = SimRobot(clock, start.x, start.y, start.theta, BaseModel(plant.lag_s, plant.slip, plant.latency_s))
    if plant.quantise and kinematics is None:
        kinematics = Kinematics()
    drive = DriveModel(robot, clock, (configured or kinematics) if plant.quantise else None, plant.baud, subtick,
                       true_kin=kinematics if configured is not None else None)
    mocap = None
    if plant.mocap_rate_hz > 0:
        mocap = Mocap(robot.pose, plant.noise_m, plant.noise_deg, SpikeModel() if plant.spikes else None,
                      seed if plant.seed is None else plant.seed)
    og = OutlierGate(gate) if (gate is not None and mocap is not None) else None
    if plant.ideal:
        # the ideal plant's drive does exactly what it is told: there is no speed to earn (and the
        # sweep's ideal plant, which has no motion monitor, stays the same closed loop)
        motion = replace(motion or MotionParams(), earn_s=0.0)
    monitors = (default_monitors(replace(loop, mission_timeout_s=duration_s), world, motion=motion, goal=goal,
                                 limits=limits, kinematics=configured or kinematics, frozen=frozen) if loop else [])
    for mon in monitors:
        if isinstance(mon, Stall):
            mon.resolution = drive.command_floor
        if isinstance(mon, LastLine):  # the drive's link-stall budget, as the daemon's loop sets it
            mon.budget_stall(stall_s)
    free = next((m for m in monitors if isinstance(m, FreeSpace)), None)

    x, y, th = start.x, start.y, start.theta
    traj = Trajectory()
    min_clear = world.clearance(x, y)
    steps = int(round(duration_s / dt))
    reason, detail = "timeout", ""
    t = 0.0
    controller.reset()
    tel = telemetry
    if tel is not None:
        tel.mission(0.0, 0.0, "running")
    latest: PoseSample | None = None
    frame = 0  # mocap frames are at frame / rate, on simulated time
    prev, prev_at = (0.0, 0.0), 0.0
    moving = False
    used: PoseSample | None = None

    def run_plant_until(t_end: float) -> None:
        nonlocal latest, frame
        while True:
            tm = frame / plant.mocap_rate_hz if mocap is not None else math.inf
            td = drive.next_event()
            td = math.inf if td is None else td
            if min(tm, td) > t_end:
                break
            if td <= tm:
                drive.run_until(td)
                continue
            clock.t = max(clock.t, tm)
            mx, my, mth, _ = mocap.measure()
            sample = PoseSample(tm, mx, my, mth)
            ok = og.update(sample) if og is not None else sample
            if tel is not None:
                tel.pose(sample, None if og is None else ok is not None)
            if ok is not None:
                latest = ok
            frame += 1
        clock.t = max(clock.t, t_end)

    for i in range(steps + 1):
        t = i * dt
        run_plant_until(t)
        x, y, th = robot.pose()
        if i > 0:
            c = world.clearance(x, y)
            min_clear = min(min_clear, c)
            if c <= 0.0:
                reason, detail = "fault", f"collision at ({x:.3f}, {y:.3f})"
                traj.append(t, x, y, th, 0.0, 0.0, traj.sigma[-1] if traj.sigma else 1)
                break
        if mocap is None:
            latest = PoseSample(t, x, y, th)
            if tel is not None:
                tel.pose(latest, None)
        verdict = None
        tick = Tick(t, t, latest, prev, prev_at)
        for mon in monitors:
            verdict = mon.check(tick)
            if verdict is not None:
                break
        cmd = None
        if verdict is None and latest is not None:
            used = latest
            cmd = controller.compute(latest.x, latest.y, latest.theta, t)
        state = "running"
        if verdict is not None and verdict.state is not None:
            reason, detail = verdict.reason, verdict.detail
            state = verdict.state.value
        elif cmd is not None and cmd.arrived:
            reason, state = "arrived", "arrived"
        commanded = cmd is not None and not cmd.arrived
        v = w = 0.0
        if commanded:
            limited = limits.apply(cmd.v, cmd.omega, *prev, dt) if limits is not None else (cmd.v, cmd.omega)
            v, w = command_cap(monitors, tick, *limited)  # speed is earned
            if command_verdict(monitors, tick, v, w) is not None:  # the last line refused it: hold
                commanded, v, w = False, 0.0, 0.0
        if commanded:
            drive.request(t, v, w)
            moving = True
        elif moving:
            drive.stop(t)
            moving = False
        traj.append(t, x, y, th, v, w, cmd.sigma if cmd is not None else (traj.sigma[-1] if traj.sigma else 1))
        if tel is not None:
            tel.tick(i, t, t, 0.0, 0.0, 0.0 if latest is None else t - latest.t, state, commanded)
            if commanded:
                tel.cmd(i, t, t, latest, cmd, v, w, prev, limited)
            tel.periodic(t, None, lambda: {})
        if (v, w) != prev:
            prev, prev_at = (v, w), t  # handed to the drive model at t
        if state != "running":
            break
    if moving:
        drive.stop(t)
    drive.run_until(t + 1.0)  # the stop's characters reach the board (the clock is not read after this)
    rest = robot.at_rest()  # where the true robot stops once its wheels have spun down
    if free is not None:
        min_clear = min(min_clear, free.min_clearance)
    x, y, th = rest
    pe, he = pose_errors(goal, x, y, th)
    if tel is not None:
        state = {"arrived": "arrived", "timeout": "aborted", "stalled": "aborted"}.get(reason, "faulted")
        tel.mission(t, t, state, reason, detail, final_pose={"x": x, "y": y, "theta_deg": math.degrees(th)},
                    position_error_m=pe, heading_error_deg=he)  # what `robotd sim` reports
    res = SimResult(reason == "arrived", reason, Pose(x, y, th), pe, he, min_clear, t, traj, detail)
    if used is not None and not plant.ideal:
        res.measured = Pose(used.x, used.y, used.theta)
    res.zero_commands, res.drive_commands = drive.zero_commands, drive.commands
    res.refused = sum(m.refused for m in monitors if isinstance(m, LastLine))
    return res


def simulate_config(cfg: Config, plant: PlantParams | None = None, telemetry: StageTelemetry | None = None,
                    start: Pose | None = None, seed: int | None = None) -> SimResult:
    """`robotd sim` of a config: its limits, monitors, outlier gate, drive kinematics and plant
    (``plant`` overrides the config's), from ``start`` (default the config's)."""
    return simulate(cfg.world, cfg.goal, start or cfg.start, cfg.make_controller(), cfg.sim.dt, cfg.sim.duration_s,
                    telemetry, limits=cfg.limits, plant=plant or cfg.plant,
                    kinematics=Kinematics(**drive_kinematics_options(cfg.drive)), gate=cfg.outliers, loop=cfg.loop,
                    seed=cfg.sim.seed if seed is None else seed, subtick=drive_subtick(cfg.drive),
                    motion=cfg.motion, frozen=cfg.frozen,
                    stall_s=drive_stall_budget(cfg.drive, plant or cfg.plant))
