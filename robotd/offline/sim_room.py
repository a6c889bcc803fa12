"""`robotd sim` on a room config: every robot of the room together in one process (issue #29).

Each robot is what its daemon would be: its own controller (its goal, its footprint), its own
plant (the ideal unicycle or the hardware-like robot: drive ticks, lag, slip, latency, mocap noise
through the outlier gate), its own safety monitors, and the peers as the daemon's tracker would
give them — each peer's last *accepted* pose (what it publishes on ``pose/filtered``) turned into
discs by :func:`robotd.control.peers.discs_from_states`, the function the daemon calls too.

Outcomes per robot: ``arrived``; ``blocked`` (no progress while a peer stood in the way for longer
than ``BLOCKED_S``, naming it); ``stalled`` / ``timeout`` / ``fault`` as in the single-robot sim;
``collided-with-robot`` (two true footprints touched) and ``collided-with-wall`` (clearance ≤ 0).
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass, field, replace

from robotd.config import Config
from robotd.config.loader import resolve_lambda
from robotd.config.plant import PlantParams, drive_kinematics_options, drive_subtick
from robotd.config.schema import ConfigError
from robotd.control.controller import Controller
from robotd.control.peers import PeerDisc, PeerState, discs_from_states, peer_clearance
from robotd.control.world import Pose
from robotd.offline.sim import Trajectory, pose_errors
from robotd.plant.drive import DriveModel
from robotd.plant.mocap import Mocap, SpikeModel
from robotd.plant.robot import BaseModel, SimRobot, SimulatedTime
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import PoseSample
from robotd.runtime.monitors import Stall, Tick, command_cap, command_verdict, default_monitors
from robotd.runtime.outliers import OutlierGate
from robotd.telemetry.stages import StageTelemetry

SPEED_S = 0.1  # a peer's speed: its displacement over its poses of the last this long
NEAR_M = 0.3  # a peer whose disc is this close is "in the way" when a robot makes no progress
BLOCKED_S = 15.0  # waiting this long for peers in the way ends the mission blocked


def member_configs(cfg: Config) -> list[Config]:
    """The config of every robot of the room: this robot's, then each peer's — the same world,
    field, controller and limits, with the peer's id, footprint, goal and start (and λ resolved for
    its goal). Raises ConfigError naming a peer without a goal or start."""
    if cfg.room is None or not cfg.room.peers:
        raise ConfigError("room", "no room.peers: this config's robot is alone (use plain `robotd sim`)")
    from robotd.config.room import RoomRobot

    out = [cfg]
    mine = RoomRobot(cfg.robot_id, cfg.world.robot_radius, cfg.goal, cfg.start, "robot")
    for p in cfg.room.peers:
        for what in ("goal", "start"):
            if getattr(p, what) is None:
                raise ConfigError(f"{p.path}.{what}", f"missing (required by `robotd sim` on a room: where {p.id} "
                                                      f"starts and where it goes)")
        world = replace(cfg.world, robot_radius=p.radius_m)
        lam = resolve_lambda(world, p.goal, cfg.kappa, cfg.lam_setting, cfg.rho0)
        room = replace(cfg.room, peers=(mine, *(q for q in cfg.room.peers if q.id != p.id)))
        out.append(replace(cfg, robot_id=p.id, world=world, goal=p.goal, start=p.start, lam=lam, room=room))
    return out


@dataclass
class MemberResult:
    id: str
    reason: str  # arrived | blocked | stalled | timeout | fault | collided-with-robot | collided-with-wall
    detail: str
    final: Pose
    position_error_m: float
    heading_error_deg: float
    min_clearance_m: float
    duration_s: float
    trajectory: Trajectory

    @property
    def arrived(self) -> bool:
        return self.reason == "arrived"

    def summary(self) -> dict:
        return {"id": self.id, "arrived": self.arrived, "reason": self.reason,
                "final_pose": {"x": self.final.x, "y": self.final.y, "theta_deg": math.degrees(self.final.theta)},
                "position_error_m": self.position_error_m, "heading_error_deg": self.heading_error_deg,
                "min_clearance_m": self.min_clearance_m, "duration_s": self.duration_s} | (
                {"detail": self.detail} if self.detail else {})


@dataclass
class RoomResult:
    robots: list[MemberResult]
    min_separation_m: float  # smallest centre distance − both footprints over the run (true poses)
    duration_s: float

    @property
    def all_arrived(self) -> bool:
        return all(r.arrived for r in self.robots)

    def summary(self) -> dict:
        return {"all_arrived": self.all_arrived, "min_separation_m": self.min_separation_m,
                "duration_s": self.duration_s, "robots": [r.summary() for r in self.robots]}


@dataclass
class Member:
    """One robot of the room: the body of ``robotd.offline.sim.simulate``, one tick at a time."""

    cfg: Config
    plant: PlantParams
    tel: StageTelemetry | None = None  # this robot's stages in the room's one MCAP
    silent_after: float | None = None  # its poses stop reaching the others after this (a test's dead link)
    controller: Controller = field(init=False)
    traj: Trajectory = field(default_factory=Trajectory)

    def __post_init__(self) -> None:
        cfg, plant = self.cfg, self.plant
        s = cfg.start
        self.clock = SimulatedTime()
        self.robot = SimRobot(self.clock, s.x, s.y, s.theta, BaseModel(plant.lag_s, plant.slip, plant.latency_s))
        kin = Kinematics(**drive_kinematics_options(cfg.drive))
        self.drive = DriveModel(self.robot, self.clock, kin if plant.quantise else None, plant.baud,
                                drive_subtick(cfg.drive))
        self.mocap = None
        if plant.mocap_rate_hz > 0:
            seed = (cfg.sim.seed if plant.seed is None else plant.seed) + zlib.crc32(cfg.robot_id.encode()) % 1000
            self.mocap = Mocap(self.robot.pose, plant.noise_m, plant.noise_deg,  # each robot its own noise
                               SpikeModel() if plant.spikes else None, seed)
        self.gate = OutlierGate(cfg.outliers) if (cfg.outliers is not None and self.mocap is not None) else None
        motion = replace(cfg.motion, earn_s=0.0) if plant.ideal else cfg.motion
        self.monitors = default_monitors(replace(cfg.loop, mission_timeout_s=cfg.sim.duration_s), cfg.world,
                                         motion=motion, goal=cfg.goal, limits=cfg.limits, kinematics=kin,
                                         frozen=cfg.frozen)
        for mon in self.monitors:
            if isinstance(mon, Stall):
                mon.resolution = self.drive.command_floor
        self.controller = cfg.make_controller().in_room(cfg.robot_id, cfg.room.pass_rule if cfg.room else None)
        self.controller.reset()
        self.latest: PoseSample | None = None
        self.frame = 0
        self.prev, self.prev_at = (0.0, 0.0), 0.0
        self.moving = False
        self.done: tuple[str, str] | None = None
        self.t_end = 0.0
        self.min_clear = cfg.world.clearance(s.x, s.y)
        self.recent: deque[tuple[float, float, float]] = deque()  # accepted poses of the last SPEED_S
        self.waited = 0.0  # time spent stalled with a peer in the way
        self._said: PeerState | None = None  # the last state the others heard
        if self.tel is not None:
            self.tel.mission(0.0, 0.0, "running")

    # what the daemon publishes on pose/filtered and a peer's tracker turns into a PeerState
    def state(self) -> PeerState | None:
        p = self.latest
        if p is None:
            return None
        if self.silent_after is not None and p.t > self.silent_after:
            return self._said  # the others keep its last pose; its disc grows with the age
        self._said = self._state(p)
        return self._said

    def _state(self, p: PoseSample) -> PeerState:
        speed = 0.0
        if self.recent and p.t > self.recent[0][0]:
            t0, x0, y0 = self.recent[0]
            speed = math.hypot(p.x - x0, p.y - y0) / (p.t - t0)
        return PeerState(self.cfg.robot_id, p.x, p.y, p.t, speed, self.cfg.world.robot_radius)

    def run_plant_until(self, t_end: float) -> None:
        plant, mocap, drive, clock = self.plant, self.mocap, self.drive, self.clock
        while True:
            tm = self.frame / plant.mocap_rate_hz if mocap is not None else math.inf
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
            ok = self.gate.update(sample) if self.gate is not None else sample
            if self.tel is not None:
                self.tel.pose(sample, None if self.gate is None else ok is not None)
            if ok is not None:
                self._accept(ok)
            self.frame += 1
        clock.t = max(clock.t, t_end)

    def _accept(self, p: PoseSample) -> None:
        self.latest = p
        r = self.recent
        r.append((p.t, p.x, p.y))
        while len(r) > 2 and r[1][0] <= p.t - SPEED_S:
            r.popleft()

    def true_pose(self) -> tuple[float, float, float]:
        return self.robot.pose()

    def finish(self, t: float, reason: str, detail: str = "") -> None:
        self.done, self.t_end = (reason, detail), t
        if self.moving:
            self.drive.stop(t)
            self.moving = False
        if self.tel is not None:
            x, y, th = self.robot.pose()
            state = "arrived" if reason == "arrived" else "aborted" if reason in ("stalled", "blocked",
                                                                                   "timeout") else "faulted"
            pe, he = pose_errors(self.cfg.goal, x, y, th)
            self.tel.mission(t, t, state, reason, detail, final_pose={"x": x, "y": y, "theta_deg": math.degrees(th)},
                             position_error_m=pe, heading_error_deg=he)

    def tick(self, i: int, t: float, peers: list[PeerDisc]) -> None:
        cfg = self.cfg
        if self.done is not None:
            self.run_plant_until(t)  # a stopped robot still spins down, and its daemon still publishes its pose
            if self.mocap is None:
                self._accept(PoseSample(t, *self.robot.pose()))
            return
        self.run_plant_until(t)
        x, y, th = self.robot.pose()
        if i > 0:
            c = cfg.world.clearance(x, y)
            self.min_clear = min(self.min_clear, c)
            if c <= 0.0:
                self.traj.append(t, x, y, th, 0.0, 0.0, 1)
                self.finish(t, "collided-with-wall", f"collision at ({x:.3f}, {y:.3f})")
                return
        if self.mocap is None:
            self._accept(PoseSample(t, x, y, th))
            if self.tel is not None:
                self.tel.pose(self.latest, None)
        latest = self.latest
        tick = Tick(t, t, latest, self.prev, self.prev_at)
        verdict = None
        for k, mon in enumerate(self.monitors):
            verdict = mon.check(tick)
            if verdict is not None and isinstance(mon, Stall) and latest is not None:
                near = [d for d in peers if peer_clearance([d], latest.x, latest.y) < NEAR_M]
                if near:  # waiting for a peer is not a stall — up to BLOCKED_S
                    self.waited += mon.window_s
                    if self.waited < BLOCKED_S:
                        fresh = Stall(cfg.goal, mon.window_s, mon.progress_m, math.degrees(mon.progress),
                                      mon.pose_timeout_s, mon.smooth_s)
                        fresh.resolution = mon.resolution
                        self.monitors[k] = fresh
                        verdict = None
                        continue
                    who = min(near, key=lambda d: peer_clearance([d], latest.x, latest.y))
                    self.traj.append(t, x, y, th, 0.0, 0.0, 1)
                    self.finish(t, "blocked", f"blocked by {who.id} at ({who.x:.2f}, {who.y:.2f}) for "
                                              f"{self.waited:.0f} s: {verdict.detail}")
                    return
            if verdict is not None:
                break
        cmd = None
        if verdict is None and latest is not None:
            cmd = self.controller.compute(latest.x, latest.y, latest.theta, t, peers=peers)
        if verdict is not None and verdict.state is not None:
            self.traj.append(t, x, y, th, 0.0, 0.0, 1)
            self.finish(t, verdict.reason, verdict.detail)
            return
        if cmd is not None and cmd.arrived:
            self.traj.append(t, x, y, th, 0.0, 0.0, cmd.sigma)
            self.finish(t, "arrived")
            return
        v = w = 0.0
        commanded = cmd is not None
        if commanded:
            limited = cfg.limits.apply(cmd.v, cmd.omega, *self.prev, cfg.sim.dt)
            v, w = command_cap(self.monitors, tick, *limited)
            if command_verdict(self.monitors, tick, v, w) is not None:
                commanded, v, w = False, 0.0, 0.0
        if commanded:
            self.drive.request(t, v, w)
            self.moving = True
        elif self.moving:
            self.drive.stop(t)
            self.moving = False
        self.traj.append(t, x, y, th, v, w, cmd.sigma if cmd is not None else 1)
        if self.tel is not None and commanded:
            self.tel.cmd(i, t, t, latest, cmd, v, w, self.prev, limited)
        if (v, w) != self.prev:
            self.prev, self.prev_at = (v, w), t

    def result(self) -> MemberResult:
        self.drive.run_until(self.t_end + 1.0)
        x, y, th = self.robot.at_rest()
        pe, he = pose_errors(self.cfg.goal, x, y, th)
        reason, detail = self.done or ("timeout", "")
        free = [m for m in self.monitors if hasattr(m, "min_clearance")]
        mc = min([self.min_clear] + [m.min_clearance for m in free])
        return MemberResult(self.cfg.robot_id, reason, detail, Pose(x, y, th), pe, he, mc, self.t_end, self.traj)


def simulate_room(cfgs: list[Config], plant: PlantParams | None = None,
                  telemetry: list[StageTelemetry] | None = None,
                  silent: dict[str, float] | None = None) -> RoomResult:
    """Every robot of ``cfgs`` (``member_configs``) ticked together at the first config's rate
    until each has ended; each robot's peers are the others' last accepted poses. ``silent``: robot
    id → time after which its poses no longer reach the others (it drives on)."""
    tels = telemetry or [None] * len(cfgs)
    silent = silent or {}
    members = [Member(c, plant or c.plant, tel, silent.get(c.robot_id)) for c, tel in zip(cfgs, tels)]
    dt, duration = cfgs[0].sim.dt, cfgs[0].sim.duration_s
    min_sep = math.inf
    steps = int(round(duration / dt))
    t = 0.0
    radii = [c.world.robot_radius for c in cfgs]
    for i in range(steps + 1):
        t = i * dt
        states = [m.state() for m in members]
        for k, m in enumerate(members):
            others = [s for j, s in enumerate(states) if j != k and s is not None]
            room = m.cfg.room
            discs = discs_from_states(others, t, radii[k], room.margin_m, room.stale_growth) if room else []
            m.tick(i, t, discs)
        poses = [m.true_pose() for m in members]
        for a in range(len(members)):
            for b in range(a):
                sep = math.hypot(poses[a][0] - poses[b][0], poses[a][1] - poses[b][1]) - radii[a] - radii[b]
                min_sep = min(min_sep, sep)
                if sep <= 0.0:
                    for k, other in ((a, b), (b, a)):
                        if members[k].done is None or members[k].done[0] == "arrived":
                            members[k].finish(t, "collided-with-robot",
                                              f"touched {cfgs[other].robot_id} at ({poses[k][0]:.3f}, "
                                              f"{poses[k][1]:.3f})")
        if all(m.done is not None for m in members):
            break
    for m in members:
        if m.done is None:
            m.finish(t, "timeout", f"not arrived after {duration:g} s")
    return RoomResult([m.result() for m in members], min_sep, t)
