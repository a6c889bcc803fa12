"""Load and validate a robotd YAML config (format: configs/annotated.yaml).

Every mistake is a :class:`ConfigError` naming the field path; the CLI prints it
as one line and exits 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robotd.config.plant import PlantParams, parse_plant
from robotd.config.schema import ConfigError, Node
from robotd.control.controller import Controller, ControllerParams
from robotd.control.field import ReferenceField
from robotd.control.limits import Limits
from robotd.control.shapes import Circle, Shape, Superellipse
from robotd.control.world import Pose, World
from robotd.runtime.loop import LoopParams
from robotd.runtime.outliers import GateParams
from robotd.telemetry.bus import DEFAULT_ENDPOINT, BusSettings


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
    plant: PlantParams = field(default_factory=PlantParams)  # the simulated robot of `sim` and `demo`

    def adapter_node(self, which: str) -> Node:
        """A fresh reader over the ``pose_source`` or ``drive`` section, for the adapter to consume."""
        return Node(dict(getattr(self, which)), which)

    def reference_field(self, goal: Pose | None = None) -> ReferenceField:
        g = goal or self.goal
        pot = self.world.potential(g, self.kappa, self.lam, self.rho0)
        return ReferenceField(pot, (g.x, g.y, g.theta), self.a)

    def make_controller(self, goal: Pose | None = None) -> Controller:
        return Controller(self.reference_field(goal), self.controller)


def _pose(n: Node) -> Pose:
    p = Pose.from_deg(n.number("x"), n.number("y"), n.number("theta_deg"))
    n.done()
    return p


def _shape(n: Node, what: str) -> Shape:
    kind = n.string("type", "circle" if what == "obstacle" else "disk", choices=("circle", "disk", "superellipse"))
    cx, cy = n.point("center")
    if kind == "superellipse":
        shape: Shape = Superellipse(cx, cy, n.number("a", gt=0), n.number("b", gt=0), n.integer("n", 2, ge=1, le=10))
    else:
        shape = Circle(cx, cy, n.number("radius", gt=0))
    n.done()
    return shape


def _lambda_setting(f: Node) -> float | None:
    v = f.raw("lambda", "auto")
    if v == "auto":
        return None
    return f.number("lambda", gt=0)


def resolve_lambda(world: World, goal: Pose, kappa: float, setting: float | None, rho0: float | None) -> float:
    if setting is not None or world.is_sphere_world:
        return setting if setting is not None else 10.0
    lam = world.choose_lambda(goal, kappa, rho0)
    if lam is None:
        raise ConfigError("field.lambda", "no λ from 10 to 1e15 keeps the room-to-disk map orientation-preserving "
                                          "here; run `robotd check` and consider field.rho0 or simpler shapes")
    return lam


def parse(data: Any, path: str = "<config>") -> Config:
    top = Node(data, "")
    robot = top.section("robot")
    robot_id = robot.string("id", "robot1")
    radius = robot.number("radius", 0.0, ge=0)
    robot.done()

    w = top.section("world", required=True)
    room = _shape(w.section("room", required=True), "room")
    obs_nodes = w.items("obstacles")
    obstacles = tuple(_shape(o, "obstacle") for o in obs_nodes)
    w.done()
    world = World(room, obstacles, radius, tuple(o.path for o in obs_nodes))

    goal = _pose(top.section("goal", required=True))
    start = _pose(top.section("start")) if top.has("start") else None
    top.raw("start", None)

    f = top.section("field")
    kappa = f.number("kappa", 2.0, ge=1)
    a = f.number("a", 0.5, gt=0, lt=1)
    lam_setting = _lambda_setting(f)
    rho0 = f.number("rho0", gt=0) if f.raw("rho0", "auto") != "auto" else None
    f.done()

    c = top.section("controller")
    arr = c.section("arrival")
    hyb = c.section("hybrid")
    params = ControllerParams(
        k1=c.number("k1", 1.0, gt=0),
        k2=c.number("k2", 10.0, gt=0),
        omega_max=c.number("omega_max", 20.0, gt=0),
        arrive_position_m=arr.number("position_m", 0.02, gt=0),
        arrive_heading_rad=math.radians(arr.number("heading_deg", 3.0, gt=0, le=180)),
        arrive_margin=arr.number("margin", 1.0, gt=0, le=1),
        arrive_window_s=arr.number("window_s", 0.1, ge=0, le=5),
        arrive_settle_s=arr.number("settle_s", 2.0, ge=0),
        arrive_coast_s=arr.number("coast_s", 0.0, ge=0, le=5),
        final_radius_m=arr.number("final_radius_m", 0.0, ge=0),
        final_gain=arr.number("final_gain", 2.0, gt=0),
        hybrid=hyb.boolean("enabled", False),
        a_prime=hyb.number("a_prime", 10.0, gt=0),
        epsilon=hyb.number("epsilon", 0.05, gt=0),
        delta_s=hyb.number("delta_s", 0.5, ge=0),
    )
    if params.hybrid and params.a_prime <= a:
        raise ConfigError("controller.hybrid.a_prime", f"must be greater than field.a = {a:g} (a′ ≫ a)")
    arr.done()
    hyb.done()
    c.done()

    s = top.section("sim")
    sim = SimParams(s.number("dt", 0.01, gt=0, le=0.1), s.number("duration_s", 20.0, gt=0), s.integer("seed", 0, ge=0))
    s.done()

    lim = top.section("limits")
    limits = Limits(
        v_max=lim.number("v_max", 0.5, gt=0),
        omega_max=lim.number("omega_max", 3.0, gt=0),
        accel_max=lim.number("accel_max", 1.0, gt=0),
        alpha_max=lim.number("alpha_max", 8.0, gt=0),
    )
    lim.done()
    lp = top.section("loop")
    loop = LoopParams(
        rate_hz=lp.number("rate_hz", 100.0, ge=1, le=2000),
        pose_timeout_s=lp.number("pose_timeout_s", 0.1, gt=0),
        startup_timeout_s=lp.number("startup_timeout_s", 2.0, gt=0),
        mission_timeout_s=lp.number("mission_timeout_s", 60.0, gt=0),
        resume_after_stale=lp.boolean("resume_after_stale", True),
        stall_window_s=lp.number("stall_window_s", 3.0, ge=0),
        stall_progress_m=lp.number("stall_progress_m", 0.002, gt=0),
        stall_progress_deg=lp.number("stall_progress_deg", 0.5, gt=0),
    )
    lp.done()
    og = top.section("outliers")
    gate: GateParams | None = GateParams(
        v_max=og.number("v_max", 1.5 * limits.v_max + 0.5, gt=0),
        omega_max=og.number("omega_max", 1.5 * limits.omega_max + 2.0, gt=0),
        noise_m=og.number("noise_m", 0.005, ge=0),
        noise_rad=math.radians(og.number("noise_deg", 1.0, ge=0)),
        k_sigma=og.number("k_sigma", 4.0, gt=0),
        confirm=og.integer("confirm_frames", 5, ge=1),
        reacquire=og.integer("reacquire_frames", 25, ge=2),
    )
    if not og.boolean("enabled", True):
        gate = None
    og.done()
    tn = top.section("telemetry")
    endpoints = {}
    for k, dflt in (("listen", [DEFAULT_ENDPOINT]), ("connect", [])):
        v = tn.raw(k, dflt)
        if not isinstance(v, list) or not all(isinstance(e, str) and "/" in e for e in v):
            raise ConfigError(f"telemetry.{k}", f"expected a list of Zenoh endpoints (tcp/127.0.0.1:7447), got {v!r}")
        endpoints[k] = tuple(v)
    zconf = tn.raw("zenoh_config", None)
    if zconf is not None:
        zp = Path(str(zconf))
        if not zp.is_absolute():
            zp = Path(path).parent / zp
        if not zp.is_file():
            raise ConfigError("telemetry.zenoh_config", f"file not found: {zp}")
        zconf = str(zp)
    telemetry = BusSettings(
        enabled=tn.boolean("enabled", True),
        mode=tn.string("mode", "peer", choices=("peer", "client", "router")),
        listen=endpoints["listen"],
        connect=endpoints["connect"],
        zenoh_config=zconf,
        record=tn.boolean("record", True),
        log_dir=tn.string("log_dir", "logs"),
        queue_size=tn.integer("queue_size", 10000, ge=10),
    )
    tn.done()
    plant = parse_plant(top.section("plant"))
    adapters = {}
    for name, default in (("pose_source", "sim"), ("drive", "mock")):
        n = top.section(name)
        raw = dict(n.data)
        raw.setdefault("type", default)
        adapters[name] = raw
    top.done()

    points = {"goal": goal}
    if start is not None:
        points["start"] = start
    probs = world.problems(points)
    if probs:
        raise ConfigError(*probs[0]) if len(probs) == 1 else MultiConfigError(probs)
    lam = resolve_lambda(world, goal, kappa, lam_setting, rho0)
    return Config(path, data, robot_id, world, goal, start, kappa, a, lam, rho0, params, sim, limits, loop,
                  adapters["pose_source"], adapters["drive"], gate, lam_setting, telemetry, plant=plant)


class MultiConfigError(ConfigError):
    """Several independent world problems, one line each."""

    def __init__(self, problems: list[tuple[str, str]]):
        super().__init__(*problems[0])
        self.problems = problems

    def __str__(self) -> str:
        return "\n".join(f"{p}: {m}" for p, m in self.problems)


def load(path: str | Path) -> Config:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("", f"config file not found: {p}") from None
    except OSError as e:
        raise ConfigError("", f"cannot read config {p}: {e.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("", f"{p}: not valid YAML{where}: {getattr(e, 'problem', e)}") from None
    return parse(data, str(p))


def with_goal(cfg: Config, goal: Pose, path: str = "--goal") -> Config:
    """The same config aimed at another goal, checked like the configured one."""
    from dataclasses import replace

    probs = [(path, m) for p, m in cfg.world.problems({"goal": goal}) if p == "goal" or "goal" in m]
    if probs:
        raise ConfigError(*probs[0])
    return replace(cfg, goal=goal, lam=resolve_lambda(cfg.world, goal, cfg.kappa, cfg.lam_setting, cfg.rho0))
