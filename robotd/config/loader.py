"""Load and validate a robotd YAML config (format: configs/annotated.yaml).

Every mistake is a :class:`ConfigError` naming the field path; the CLI prints it
as one line and exits 2.
"""

from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robotd.config.paths import input_file_problem, output_dir_problem
from robotd.config.plant import PlantParams, parse_plant
from robotd.config.room import RoomConfig, parse_room, room_problems
from robotd.config.schema import ConfigError, MultiConfigError, Node, problems_of
from robotd.control.controller import Controller, ControllerParams
from robotd.control.envelope import Envelope, EnvelopeParams
from robotd.control.field import ReferenceField
from robotd.control.limits import Limits
from robotd.control.shapes import Circle, Shape, Superellipse
from robotd.control.world import Pose, World
from robotd.runtime.loop import LoopParams
from robotd.runtime.monitors.frozen import FrozenParams
from robotd.runtime.monitors.motion import MotionParams
from robotd.runtime.outliers import GateParams
from robotd.telemetry import bus
from robotd.telemetry.bus import DEFAULT_ENDPOINT, BusSettings
from robotd.telemetry.ros2.graph import Ros2Settings

# What a config may hold, so that loading and a run's work stay bounded (#16.1).
MAX_BYTES = 1 << 20  # a config file
MAX_DEPTH = 32  # nesting of mappings and lists
MAX_NODES = 100_000  # scalars and collections after alias expansion
MAX_SIM_STEPS = 200_000  # sim.duration_s / sim.dt: a sim ends within minutes
COORD_M = 1000.0  # |x|, |y| of any point, m
THETA_DEG_MAX = 3600.0  # |θ| of a pose, degrees (ten turns: a heading written unwrapped still reads)
SIZE_M = (1e-3, 1000.0)  # radii and semi-axes, m
MAX_OBSTACLES = 200

# field.dilation: μ of the early-alignment dipole, and field.dilation_radius: r_c, inside which it
# fades back to the paper's field (docs/math.md §6; the defaults are chosen by bench/bench_dilation.py).
# μ ≥ 1 (below 1 aligns later than the paper); the bound keeps ∂ψ/∂y = μ/|x| on the goal's x-axis,
# hence the feed-forward, tame.
DEFAULT_DILATION = 2.0
DEFAULT_DILATION_RADIUS = 0.05
MAX_DILATION = 10.0


# Bounds the field's maths and the safety margin need (#25; each with its reason in docs/config.md).
# field.a: the switch s_d = exp(a − a/(1−φ)²) hands the robot from the dipole to −∇φ near the
# boundaries; it must have fallen below 1 % by φ = 0.9, i.e. a·(1/0.01 − 1) ≥ ln 100: a ≥ 0.0465.
# Below that the dipole still steers at the walls (a = 1e-9 hit the obstacle in `robotd sim`).
A_MIN = 0.05
# field.lambda: the sharpness of the star-world map's analytic switches. Below 1 they are too soft
# to tell the obstacles apart (lab-s3: 0.1 stalls, 1e-3 never arrives, 1e-300 divides by zero);
# above 1e15 (the top of the automatic choice) they are already steps in double precision.
LAMBDA_RANGE = (1.0, 1e15)
# field.rho0: the model disk's radius, against the room's circumradius R (the automatic value).
# Far from R the map squeezes the room's boundary layer: at 5·10⁵ R lab-s3 drove into a wall.
RHO0_RANGE = (0.5, 10.0)  # × R


def _rho0_bounds(errors: list[tuple[str, str]], rho0: float, room: Shape) -> None:
    r = room.circumradius()
    lo, hi = RHO0_RANGE[0] * r, RHO0_RANGE[1] * r
    if not lo <= rho0 <= hi:
        errors.append(("field.rho0", f"expected {lo:.4g} … {hi:.4g} m ({RHO0_RANGE[0]:g}–{RHO0_RANGE[1]:g}× the room's "
                                     f"circumradius {r:.4g} m), or auto; got {rho0:g}"))


def _final_radius_bound(errors: list[tuple[str, str]], rf: float, world: World, goal: Pose) -> None:
    """Within final_radius_m the robot drives straight along the goal's axis, not the field, and it
    keeps doing so until it is twice that far out: that disk must be free space."""
    if rf <= 0:
        return
    try:
        room_left = world.clearance(goal.x, goal.y)
    except (ArithmeticError, ValueError):
        return  # the goal's own problems are reported by world.problems
    if room_left > 0 and 2 * rf > room_left:
        errors.append(("controller.arrival.final_radius_m",
                       f"{rf:g} m is more than half the goal's clearance ({room_left:.4g} m): the final approach "
                       f"ignores the field out to twice its radius; use at most {room_left / 2:.4g}"))


@dataclass(frozen=True)
class SimParams:
    dt: float = 0.01
    duration_s: float = 20.0
    seed: int = 0


@dataclass(frozen=True)
class Config:
    path: str
    raw: dict[str, Any]
    robot_id: str
    world: World
    goal: Pose
    start: Pose | None
    kappa: float
    a: float
    lam: float  # λ of the star-world map (resolved if the config says auto); unused in sphere worlds
    rho0: float | None  # model-disk radius of the room; None = its circumscribed radius
    controller: ControllerParams
    sim: SimParams
    limits: Limits = field(default_factory=Limits)
    loop: LoopParams = field(default_factory=LoopParams)
    pose_source: dict[str, Any] = field(default_factory=lambda: {"type": "sim"})
    drive: dict[str, Any] = field(default_factory=lambda: {"type": "mock"})
    outliers: GateParams | None = field(default_factory=GateParams)
    lam_setting: float | None = None  # None: λ was chosen automatically
    telemetry: BusSettings = field(default_factory=BusSettings)
    dilation: float = DEFAULT_DILATION  # μ of the early-alignment dipole (docs/math.md §6); 1 = the paper's field
    dilation_radius: float = DEFAULT_DILATION_RADIUS  # r_c, m: the dilation fades out inside it
    motion: MotionParams = field(default_factory=MotionParams)
    plant: PlantParams = field(default_factory=PlantParams)  # the simulated robot of `sim` and `demo`
    ros2: Ros2Settings | None = None  # the top-level `ros2` section: the ROS 2 graph robotd joins (docs/ros2.md)
    frozen: FrozenParams = field(default_factory=FrozenParams)  # the frozen-pose-stream monitor (#25)
    room: RoomConfig | None = None  # the `room` section: the other robots of the room (#29); None = alone

    def adapter_node(self, which: str) -> Node:
        """A fresh reader over the ``pose_source`` or ``drive`` section, for the adapter to consume."""
        return Node(dict(getattr(self, which)), which)

    def reference_field(self, goal: Pose | None = None) -> ReferenceField:
        g = goal or self.goal
        pot = self.world.potential(g, self.kappa, self.lam, self.rho0)
        return ReferenceField(pot, (g.x, g.y, g.theta), self.a, self.dilation, self.dilation_radius)

    def make_controller(self, goal: Pose | None = None, envelope: bool = True) -> Controller:
        """The mission's controller; ``envelope`` False: the paper's law with no braking envelope (the
        unlimited unicycle of the paper's reproductions — the envelope exists for the limits)."""
        env = Envelope(self.world.clearance, self.limits, self.envelope_params()) if envelope else None
        return Controller(self.reference_field(goal), self.controller, env)

    def envelope_params(self) -> EnvelopeParams:
        """The braking envelope's reaction time: one control period plus the drive's lag as the
        motion monitor knows it (monitors.motion.lag_s)."""
        return EnvelopeParams(reaction_s=1.0 / self.loop.rate_hz + self.motion.lag_s)


def _pose(n: Node) -> Pose:
    p = Pose.from_deg(n.number("x", ge=-COORD_M, le=COORD_M), n.number("y", ge=-COORD_M, le=COORD_M),
                      n.number("theta_deg", ge=-THETA_DEG_MAX, le=THETA_DEG_MAX))
    n.done()
    return p


def _shape(n: Node, what: str) -> Shape:
    kind = n.string("type", "circle" if what == "obstacle" else "disk", choices=("circle", "disk", "superellipse"))
    cx, cy = n.point("center", bound=COORD_M)
    lo, hi = SIZE_M
    if kind == "superellipse":
        shape: Shape = Superellipse(cx, cy, n.number("a", ge=lo, le=hi), n.number("b", ge=lo, le=hi),
                                    n.integer("n", 2, ge=1, le=10))
    else:
        shape = Circle(cx, cy, n.number("radius", ge=lo, le=hi))
    n.done()
    return shape


ROBOT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


def _robot_id(robot: Node) -> str:
    """robot.id names a Zenoh key chunk (robotd/<id>/...), a log file and a Zenoh user (robot-<id>):
    only what all three accept — letters, digits, _ and -, starting with a letter or digit, ≤ 64."""
    rid = robot.string("id", "robot1")
    if not ROBOT_ID.fullmatch(rid):
        shown = rid if len(rid) <= 40 else rid[:40] + f"… ({len(rid)} characters)"
        raise ConfigError("robot.id", f"{shown!r} is not a valid robot id: use 1-64 letters, digits, _ or -, "
                                      "starting with a letter or digit (e.g. r1, lab-bot_2)")
    return rid


def endpoint_port_problem(endpoint: str, allow_zero: bool) -> str | None:
    """A Zenoh endpoint's port must be 1…65535 (0 too for a listener: any free port); Zenoh itself
    would refuse 99999 only when the session opens, after `check` said valid (#25)."""
    locator = endpoint.split("#", 1)[0]
    host_port = locator.split("/", 1)[1] if "/" in locator else locator
    if host_port.startswith("["):  # [::1]:7447
        port_text = host_port.rsplit("]", 1)[-1].removeprefix(":")
    else:
        port_text = host_port.rsplit(":", 1)[1] if ":" in host_port else ""
    if not port_text.isdigit() or len(port_text) > 5:
        return f"{endpoint[:80]!r} has no port number; write e.g. tcp/127.0.0.1:7447"
    port, lo = int(port_text), 0 if allow_zero else 1
    if not lo <= port <= 65535:
        return f"port {port} is out of range ({lo}…65535)"
    return None


def _telemetry(tn: Node, path: str, robot_id: str) -> BusSettings:
    mode = tn.string("mode", "peer", choices=("peer", "client", "router"))
    endpoints = {}
    # a client only reaches out to its router: by default it listens nowhere
    for k, dflt in (("listen", [] if mode == "client" else [DEFAULT_ENDPOINT]), ("connect", [])):
        v = tn.raw(k, dflt)
        if not isinstance(v, list) or not all(isinstance(e, str) and "/" in e for e in v):
            shown = repr(v) if len(repr(v)) <= 60 else repr(v)[:57] + "..."
            raise ConfigError(f"telemetry.{k}", f"expected a list of Zenoh endpoints (tcp/127.0.0.1:7447), got {shown}")
        for i, e in enumerate(v):
            eproblem = endpoint_port_problem(e, allow_zero=(k == "listen"))
            if eproblem:
                raise ConfigError(f"telemetry.{k}[{i}]", eproblem)
        endpoints[k] = tuple(v)
    if tn.has("listen") and not endpoints["listen"]:
        raise ConfigError("telemetry.listen", "is empty, and Zenoh would then listen on every interface; give a "
                                              "loopback endpoint (tcp/127.0.0.1:7447, or tcp/127.0.0.1:0 for any "
                                              "free port), or use mode: client to listen nowhere")
    zconf = tn.raw("zenoh_config", None)
    if zconf is not None:
        zp = Path(str(zconf))
        if not zp.is_absolute():
            zp = Path(path).parent / zp
        zfile = input_file_problem(str(zp))
        if zfile:
            raise ConfigError("telemetry.zenoh_config", zfile)
        zproblem = zenoh_config_problem(zp)
        if zproblem:  # before anything parses it: one line, named as this field
            raise ConfigError("telemetry.zenoh_config", zproblem)
        zconf = str(zp)
    settings = BusSettings(
        enabled=tn.boolean("enabled", True),
        mode=mode,
        listen=endpoints["listen"],
        connect=endpoints["connect"],
        zenoh_config=zconf,
        record=tn.boolean("record", True),
        log_dir=tn.string("log_dir", "logs"),
        queue_size=tn.integer("queue_size", 10000, ge=10, le=10_000_000),  # messages held in memory
        allow_network=tn.boolean("allow_network", False),
        foxglove=_foxglove_listen(tn),
        ros2=tn.boolean("ros2", False),
    )
    tn.done()
    problem = bus.exposure_problem(settings)
    if problem is not None:
        raise ConfigError(f"telemetry.{problem[0]}", problem[1])
    if zconf is not None:
        user = bus.credentials(bus.zenoh_config(settings)).get("user") or ""
        if user.startswith("robot-") and user != f"robot-{robot_id}":
            raise ConfigError("telemetry.zenoh_config", f"logs in as {user!r} but robot.id is {robot_id!r}: the "
                                                        "router would drop everything this daemon publishes; use "
                                                        f"the credentials of robot-{robot_id}")
    return settings


def _ros2(n: Node, path: str, robot_id: str) -> Ros2Settings:
    """The top-level ``ros2`` section: the rmw_zenohd router robotd joins as a client (docs/ros2.md).
    A router off this machine is an explicit choice (``allow_network``), as for telemetry."""
    from robotd.telemetry.ros2 import wire

    domain = n.integer("domain_id", 0, ge=0, le=232)  # ROS_DOMAIN_ID's range
    connect = n.raw("connect", ["tcp/127.0.0.1:7447"])
    if not isinstance(connect, list) or not connect or len(connect) > 16 or \
            not all(isinstance(e, str) and "/" in e and len(e) <= 200 for e in connect):
        shown = repr(connect) if len(repr(connect)) <= 60 else repr(connect)[:57] + "..."
        n.problem("ros2.connect", f"expected a list of the router's Zenoh endpoints (tcp/127.0.0.1:7447), got {shown}")
        connect = ["tcp/127.0.0.1:7447"]
    allow = n.boolean("allow_network", False)
    off = [e for e in connect if not bus.is_local(e)]
    if off and not allow:
        n.problem("ros2.connect", f"{off[0][:80]} is not on this machine; robotd stays on loopback unless told "
                                  "otherwise: set ros2.allow_network: true to join that robot's rmw_zenohd")
    ns = n.string("namespace", "/")
    if ns != "/" and not (ns.startswith("/") and wire.valid_topic(ns)):
        n.problem("ros2.namespace", f"{ns[:60]!r} is not a ROS 2 namespace (e.g. / or /lab)")
    node = n.string("node", "robotd_" + re.sub(r"[^A-Za-z0-9_]", "_", robot_id))
    if not wire.NODE_RE.fullmatch(node) or "__" in node or len(node) > 200:
        n.problem("ros2.node", f"{node[:60]!r} is not a ROS 2 node name (letters, digits and _, not starting "
                               "with a digit)")
    zconf = n.raw("zenoh_config", None)
    if zconf is not None:
        zp = Path(str(zconf))
        zp = zp if zp.is_absolute() else Path(path).parent / zp
        problem = f"file not found: {zp}" if not zp.is_file() else zenoh_config_problem(zp)
        if problem:
            n.problem("ros2.zenoh_config", problem)
        zconf = str(zp)
    n.done()
    return Ros2Settings(domain, tuple(connect), ns, node, zconf, allow)


def _lambda_setting(f: Node) -> float | None:
    v = f.raw("lambda", "auto")
    if v == "auto":
        return None
    return f.number("lambda", ge=LAMBDA_RANGE[0], le=LAMBDA_RANGE[1])


def resolve_lambda(world: World, goal: Pose, kappa: float, setting: float | None, rho0: float | None) -> float:
    if setting is not None or world.is_sphere_world:
        return setting if setting is not None else 10.0
    lam = world.choose_lambda(goal, kappa, rho0)
    if lam is None:
        raise ConfigError("field.lambda", "no λ from 10 to 1e15 keeps the room-to-disk map orientation-preserving "
                                          "here; run `robotd check` and consider field.rho0 or simpler shapes")
    return lam


def _frozen_monitor(mon: Node) -> FrozenParams:
    """monitors.frozen: bit-identical poses while the wheels are commanded to move hold them (#25).
    Bounds: window_s ≤ 1 s and travel_m ≤ 10 cm — beyond them a freeze is driven blind further than
    any margin a room leaves (docs/config.md)."""
    m = mon.section("frozen")
    d = FrozenParams()
    params = FrozenParams(
        enabled=m.boolean("enabled", d.enabled),
        window_s=m.number("window_s", d.window_s, gt=0, le=1.0),
        travel_m=m.number("travel_m", d.travel_m, gt=0, le=0.1),
        turn_deg=m.number("turn_deg", d.turn_deg, gt=0, le=45),
        min_frames=m.integer("min_frames", d.min_frames, ge=1, le=100),
        v_min=m.number("v_min", d.v_min, gt=0, le=1.0),
        omega_min=m.number("omega_min", d.omega_min, gt=0, le=10.0),
    )
    m.done()
    return params


def _motion_monitor(mon: Node) -> MotionParams:
    m = mon.section("motion")
    d = MotionParams()
    params = MotionParams(
        enabled=m.boolean("enabled", d.enabled),
        window_s=m.number("window_s", d.window_s, ge=0.05, le=2.0),
        lag_s=m.number("lag_s", d.lag_s, ge=0, le=2.0),
        persist_s=m.number("persist_s", d.persist_s, ge=0, le=5.0),
        stuck_s=m.number("stuck_s", d.stuck_s, gt=0, le=30.0),
        v_min=m.number("v_min", d.v_min, gt=0),
        omega_min=m.number("omega_min", d.omega_min, gt=0),
        ratio_max=m.number("ratio_max", d.ratio_max, gt=1),
        v_noise=m.number("v_noise", d.v_noise, ge=0),
        omega_noise=m.number("omega_noise", d.omega_noise, ge=0),
        earn_s=m.number("earn_s", d.earn_s, ge=0, le=10.0),
        earn_v=m.number("earn_v", d.earn_v, gt=0, le=20),
        earn_omega=m.number("earn_omega", d.earn_omega, gt=0, le=200),
    )
    m.done()
    mon.done()
    return params


def parse(data: Any, path: str = "<config>") -> Config:
    """The validated config; every problem found in one pass is raised together (one line each)."""
    from robotd.config.devices import control_character_problems

    errors: list[tuple[str, str]] = control_character_problems(data)
    try:
        cfg = _parse(data, path, errors)
    except ConfigError as e:
        errors.extend(problems_of(e))
        cfg = None
    except (ArithmeticError, ValueError) as e:  # a number our bounds let through but the maths cannot use
        errors.append(("", f"{path}: values out of the usable range ({type(e).__name__}); check the magnitudes "
                           "of world sizes and field gains"))
        cfg = None
    if cfg is None or errors:
        raise ConfigError(*errors[0]) if len(errors) == 1 else MultiConfigError(errors)
    return cfg


def _parse(data: Any, path: str, errors: list[tuple[str, str]]) -> Config | None:
    top = Node(data, "", errors)
    robot = top.section("robot")
    robot_id = _robot_id(robot)
    radius = robot.number("radius", 0.0, ge=0)
    robot.done()

    before_world = len(errors)
    w = top.section("world", required=True)
    room = _shape(w.section("room", required=True), "room")
    obs_nodes = w.items("obstacles", MAX_OBSTACLES)
    obstacles = tuple(_shape(o, "obstacle") for o in obs_nodes)
    w.done()
    world = World(room, obstacles, radius, tuple(o.path for o in obs_nodes))

    goal = _pose(top.section("goal", required=True))
    start = _pose(top.section("start")) if top.has("start") else None
    top.raw("start", None)
    # bounds derived from the world and the goal only when both read cleanly: a missing room radius
    # is one problem, not also every bound computed from its placeholder
    world_read = len(errors) == before_world

    f = top.section("field")
    kappa = f.number("kappa", 2.0, ge=1)
    a = f.number("a", 0.5, ge=A_MIN, lt=1)
    lam_setting = _lambda_setting(f)
    rho0 = f.number("rho0", gt=0) if f.raw("rho0", "auto") != "auto" else None
    if rho0 is not None and world_read:
        _rho0_bounds(errors, rho0, room)
    dilation = f.number("dilation", DEFAULT_DILATION)
    if not 1.0 <= dilation <= MAX_DILATION:
        raise ConfigError("field.dilation", f"expected a number from 1 (the paper's field) to {MAX_DILATION:g} "
                                            f"(stronger early alignment), got {dilation:g}")
    dilation_radius = f.number("dilation_radius", DEFAULT_DILATION_RADIUS, ge=0)
    f.done()

    c = top.section("controller")
    arr = c.section("arrival")
    hyb = c.section("hybrid")
    params = ControllerParams(
        k1=c.number("k1", 1.0, gt=0, le=100),
        k2=c.number("k2", 10.0, gt=0, le=1000),
        omega_max=c.number("omega_max", 20.0, gt=0, le=1000),
        arrive_position_m=arr.number("position_m", 0.02, gt=0, le=10),
        arrive_heading_rad=math.radians(arr.number("heading_deg", 3.0, gt=0, le=180)),
        arrive_margin=arr.number("margin", 1.0, gt=0, le=1),
        arrive_window_s=arr.number("window_s", 0.1, ge=0, le=5),
        arrive_settle_s=arr.number("settle_s", 2.0, ge=0),
        arrive_coast_s=arr.number("coast_s", 0.0, ge=0, le=5),
        final_radius_m=arr.number("final_radius_m", 0.0, ge=0),
        final_gain=arr.number("final_gain", 2.0, gt=0),
        hybrid=hyb.boolean("enabled", False),
        a_prime=hyb.number("a_prime", 10.0, gt=0, le=1e6),
        epsilon=hyb.number("epsilon", 0.05, gt=0, le=10),
        delta_s=hyb.number("delta_s", 0.5, ge=0, le=100),
    )
    if world_read:
        _final_radius_bound(errors, params.final_radius_m, world, goal)
    if params.hybrid and params.a_prime <= a:
        errors.append(("controller.hybrid.a_prime", f"must be greater than field.a = {a:g} (a′ ≫ a)"))
    arr.done()
    hyb.done()
    c.done()

    s = top.section("sim")
    sim = SimParams(s.number("dt", 0.01, ge=1e-4, le=0.1), s.number("duration_s", 20.0, gt=0, le=3600),
                    s.integer("seed", 0, ge=0, le=2**63 - 1))
    if sim.duration_s / sim.dt > MAX_SIM_STEPS:
        errors.append(("sim.dt", f"sim.duration_s / sim.dt = {sim.duration_s / sim.dt:.3g} steps; at most "
                                 f"{MAX_SIM_STEPS:,}: raise sim.dt or shorten sim.duration_s"))
    s.done()

    lim = top.section("limits")
    limits = Limits(
        v_max=lim.number("v_max", 0.5, gt=0, le=20),
        omega_max=lim.number("omega_max", 3.0, gt=0, le=200),
        accel_max=lim.number("accel_max", 1.0, gt=0, le=1000),
        alpha_max=lim.number("alpha_max", 8.0, gt=0, le=10000),
    )
    lim.done()
    lp = top.section("loop")
    loop = LoopParams(
        rate_hz=lp.number("rate_hz", 100.0, ge=1, le=2000),
        pose_timeout_s=lp.number("pose_timeout_s", 0.1, gt=0, le=10),
        startup_timeout_s=lp.number("startup_timeout_s", 2.0, gt=0, le=600),
        mission_timeout_s=lp.number("mission_timeout_s", 60.0, gt=0, le=86400),
        resume_after_stale=lp.boolean("resume_after_stale", True),
        stall_window_s=lp.number("stall_window_s", 3.0, ge=0),
        stall_progress_m=lp.number("stall_progress_m", 0.002, gt=0),
        stall_progress_deg=lp.number("stall_progress_deg", 0.5, gt=0),
        realtime_priority=lp.integer("realtime_priority", 0, ge=0, le=99),
    )
    lp.done()
    mon_node = top.section("monitors")
    frozen = _frozen_monitor(mon_node)
    motion = _motion_monitor(mon_node)
    og = top.section("outliers")
    gate: GateParams | None = GateParams(
        v_max=og.number("v_max", 1.5 * limits.v_max + 0.5, gt=0, le=100),
        omega_max=og.number("omega_max", 1.5 * limits.omega_max + 2.0, gt=0, le=1000),
        noise_m=og.number("noise_m", 0.005, ge=0, le=1),
        noise_rad=math.radians(og.number("noise_deg", 1.0, ge=0, le=180)),
        k_sigma=og.number("k_sigma", 4.0, gt=0, le=100),
        confirm=og.integer("confirm_frames", 5, ge=1, le=100),
        reacquire=og.integer("reacquire_frames", 25, ge=2, le=1000),
    )
    if not og.boolean("enabled", True):
        gate = None
    og.done()
    telemetry = _telemetry(top.section("telemetry"), path, robot_id)
    if telemetry.enabled and telemetry.record:
        dproblem = output_dir_problem(telemetry.log_dir)
        if dproblem:
            errors.append(("telemetry.log_dir", dproblem))
    plant = parse_plant(top.section("plant"))
    ros2 = _ros2(top.section("ros2"), path, robot_id)  # defaults when absent: node robotd_<id>, loopback router
    room = parse_room(top.section("room"), path, robot_id, radius, load_data) if top.has("room") else None
    adapters = {}
    for name, default in (("pose_source", "sim"), ("drive", "mock")):
        n = top.section(name)
        raw = dict(n.data)
        raw.setdefault("type", default)
        adapters[name] = raw
    top.done()
    if errors:  # the checks below need sound values
        return None

    points = {"goal": goal}
    if start is not None:
        points["start"] = start
    probs = world.problems(points)
    if room is not None:
        probs += room_problems(room, world, robot_id, goal, start)
    if probs:
        raise ConfigError(*probs[0]) if len(probs) == 1 else MultiConfigError(probs)
    lam = resolve_lambda(world, goal, kappa, lam_setting, rho0)
    return Config(path, data, robot_id, world, goal, start, kappa, a, lam, rho0, params, sim, limits, loop,
                  adapters["pose_source"], adapters["drive"], gate, lam_setting, telemetry, dilation,
                  dilation_radius, motion, plant, ros2, frozen, room)


def _foxglove_listen(tn) -> str | None:  # noqa: ANN001 — the telemetry Node
    """telemetry.foxglove: {listen: HOST:PORT} — the live view, off unless the section is there."""
    if not tn.has("foxglove"):
        return None
    from robotd.telemetry.foxglove import DEFAULT_LISTEN, parse_listen

    fn = tn.section("foxglove")
    listen = fn.string("listen", DEFAULT_LISTEN)
    enabled = fn.boolean("enabled", True)
    fn.done()
    parse_listen(listen, "telemetry.foxglove.listen")
    return listen if enabled else None


def zenoh_config_problem(p: Path) -> str | None:
    """Why Zenoh would refuse this config file (one line), or None. Read through :func:`read_text`
    first, so a FIFO or a huge file is refused like a robotd config."""
    import zenoh

    try:
        read_text(p)
    except ConfigError as e:
        return e.message
    try:
        zenoh.Config.from_file(str(p))
    except Exception as e:  # noqa: BLE001 — zenoh raises ZError, but any refusal is the file's fault
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
        why = next((ln[1:].strip() for ln in lines if ln.startswith("=")), lines[0] if lines else type(e).__name__)
        where = next((ln for ln in lines if ln.startswith("-->")), "")
        return f"{p}: not a valid Zenoh JSON5 config{' at ' + where[3:].strip() if where else ''}: " \
               f"{why.split(' at /')[0][:120]}"
    return None


def log_dir_problem(d: Path) -> str | None:
    """Why a log directory cannot be created or written (robotd.config.paths), or None."""
    return output_dir_problem(str(d))


def read_text(p: Path) -> str:
    """The file's text: a regular file of at most MAX_BYTES, valid UTF-8. A FIFO or device is
    refused before it is read (opening non-blocking: a FIFO without a writer does not hang)."""
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError("", f"config file not found: {p}") from None
    except OSError as e:
        raise ConfigError("", f"cannot read config {p}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError("", f"{p} is a directory; give a YAML config file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError("", f"{p} is not a regular file (a FIFO, socket or device); give a YAML config file")
        if st.st_size > MAX_BYTES:
            raise ConfigError("", f"{p} is {st.st_size:,} bytes; a config is at most {MAX_BYTES:,}")
        data = os.read(fd, MAX_BYTES + 1)
    except OSError as e:
        raise ConfigError("", f"cannot read config {p}: {e.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_BYTES:
        raise ConfigError("", f"{p} is over {MAX_BYTES:,} bytes; a config is at most that")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ConfigError("", f"{p}: not UTF-8 text (byte 0x{data[e.start]:02x} at line {line}); "
                              "save it as UTF-8") from None


def _yaml_error(p: Path, e: yaml.YAMLError) -> ConfigError:
    mark = getattr(e, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = str(getattr(e, "problem", None) or e).splitlines()[0][:120]
    return ConfigError("", f"{p}: not valid YAML{where}: {problem}")


def _check_shape(p: Path, text: str) -> yaml.Node | None:
    """Bounded nesting (before the recursive composer sees it) and bounded size after alias expansion
    (an alias bomb is tiny as text and huge as values)."""
    depth = 0
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                line = ev.start_mark.line + 1 if ev.start_mark else 0
                raise ConfigError("", f"{p}: nested more than {MAX_DEPTH} levels deep (line {line})")
        elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
    root = yaml.compose(text, Loader=Yaml12Loader)  # composed once: checked here, then constructed by load_data
    if root is None:
        return None
    size: dict[int, int] = {}  # expanded size of each node, by id: shared nodes are counted once per use
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    on_path: set[int] = set()
    while stack:
        node, children_done = stack.pop()
        k = id(node)
        if isinstance(node, yaml.ScalarNode):
            size[k] = 1
            continue
        kids = [c for pair in node.value for c in pair] if isinstance(node, yaml.MappingNode) else node.value
        if children_done:
            on_path.discard(k)
            size[k] = 1 + sum(size[id(c)] for c in kids)
            if size[k] > MAX_NODES:
                raise ConfigError("", f"{p}: expands to more than {MAX_NODES:,} values (YAML aliases?); "
                                      "write the values out or simplify")
            continue
        if k in size:
            continue
        if k in on_path:
            raise ConfigError("", f"{p}: a YAML alias refers to itself")
        on_path.add(k)
        stack.append((node, True))
        stack.extend((c, False) for c in kids if id(c) not in size)
    return root


class Yaml12Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 core-schema numbers (#25): ``1e-4`` and ``.5e3`` are
    floats (YAML 1.1 wants a dot: ``1.0e-4``), ``0o17`` is octal, and ``1:20`` is the string it
    looks like, not the sexagesimal integer 80 (so a ``vpid: 2:0:5:45`` stays a ``P:I:D:A``)."""


_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
Yaml12Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in (_INT_TAG, _FLOAT_TAG)]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_INT12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT12 = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                      r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
Yaml12Loader.add_implicit_resolver(_INT_TAG, _INT12, list("-+0123456789"))
Yaml12Loader.add_implicit_resolver(_FLOAT_TAG, _FLOAT12, list("-+.0123456789"))


def _int12(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    v = loader.construct_scalar(node)
    if v.startswith(("0o", "0x")):
        return int(v[2:], 8 if v[1] == "o" else 16)
    return int(v, 10)


def _float12(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float:
    v = str(loader.construct_scalar(node))
    low = v.lower()
    if low.endswith(".inf"):
        return -math.inf if low.startswith("-") else math.inf
    if low == ".nan":
        return math.nan
    return float(v)


Yaml12Loader.add_constructor(_INT_TAG, _int12)
Yaml12Loader.add_constructor(_FLOAT_TAG, _float12)


def _duplicate_keys(p: Path, root: yaml.Node | None) -> None:
    """A key given twice in one mapping is refused, naming both lines: YAML says keys are unique,
    and PyYAML silently keeps the last (a second ``goal:`` block would replace the first)."""
    stack: list[tuple[yaml.Node, str]] = [(root, "")] if root is not None else []
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen or isinstance(node, yaml.ScalarNode):
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((c, f"{path}[{i}]") for i, c in enumerate(node.value))
            continue
        lines: dict[str, int] = {}
        for k, v in node.value:
            name = str(k.value)[:60] if isinstance(k, yaml.ScalarNode) else "(a complex key)"
            here = f"{path}.{name}" if path else name
            line = k.start_mark.line + 1 if k.start_mark else 0
            if isinstance(k, yaml.ScalarNode) and name in lines:
                raise ConfigError(here, f"given twice (lines {lines[name]} and {line} of {p}); keep one")
            lines[name] = line
            stack.append((v, here))


def load_data(path: str | Path) -> Any:
    """The config file's YAML document, read within the bounds above (not yet validated)."""
    p = Path(path)
    text = read_text(p)
    try:
        root = _check_shape(p, text)
        _duplicate_keys(p, root)
        if root is None:
            return None
        constructor = Yaml12Loader("")  # a SafeLoader subclass: builds plain values from the checked tree
        try:
            return constructor.construct_document(root)
        finally:
            constructor.dispose()
    except yaml.YAMLError as e:
        raise _yaml_error(p, e) from None
    except (ValueError, OverflowError, RecursionError) as e:  # e.g. an integer of more than 4300 digits
        raise ConfigError("", f"{p}: a value YAML cannot represent ({type(e).__name__}); check the numbers") \
            from None


def load(path: str | Path) -> Config:
    return parse(load_data(path), str(path))


def with_goal(cfg: Config, goal: Pose, path: str = "--goal") -> Config:
    """The same config aimed at another goal, checked like the configured one."""
    from dataclasses import replace

    # "--goal: world.obstacles[0] contains the goal pose (…)": the message keeps what is in the way
    probs = [(path, m if p == "goal" else f"{p} {m}") for p, m in cfg.world.problems({"goal": goal})
             if p == "goal" or "goal" in m]
    if probs:
        raise ConfigError(*probs[0])
    return replace(cfg, goal=goal, lam=resolve_lambda(cfg.world, goal, cfg.kappa, cfg.lam_setting, cfg.rho0))
