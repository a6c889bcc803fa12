"""The paper's dipole field against the dilated (early-alignment) one, side by side.

    python bench/bench_dilation.py [--n 200] [--seed 11] [--fields 1,2@0.05] [--config configs/lab-s3.yaml]
                                   [--plant ideal|hardware] [--arrive-cm 2 --arrive-deg 5] [--duration 60]

Each field is μ[@r_c] (field.dilation, field.dilation_radius in m); 1 is the paper's field, and
the default list compares it with the shipped default.

Random free starts (positions and headings, seeded) in the config's room, each simulated on
the ideal unicycle (robotd.offline.sim.simulate) with the config's `limits` applied between
controller and plant as the daemon does; `--plant hardware` puts actuator lag, skid slip and
mocap noise between them instead (errors then are of the true pose). Per field: arrival %, heading and position error at
arrival (p50/p95/max), arrival time (p50/p95), min clearance, collisions — then the shipped
scenarios S1, S2 (hybrid) and S3 from their own starts. The arrival tolerance defaults to the
config's; `--arrive-cm/--arrive-deg` tighten it (the heading error at arrival can never exceed
the tolerance, so a tight one is where the fields differ).

The full run (200 starts × 2 fields) takes minutes on a loaded 2-core machine; `--n 20` is a
quick look.
"""

from __future__ import annotations

import argparse
import math
import random
import time
from dataclasses import dataclass, replace
from pathlib import Path

from robotd.config import loader as config
from robotd.control.controller import Command, Controller
from robotd.control.limits import Limits
from robotd.control.world import Pose
from robotd.offline.sim import SimResult, Trajectory, pose_errors, simulate
from robotd.offline.worldgen import random_free_pose
from robotd.plant.robot import BaseModel, SimRobot

ROOT = Path(__file__).resolve().parent.parent


class LimitedController:
    """The controller followed by the daemon's limits (`robotd sim` does not apply them yet)."""

    def __init__(self, ctl: Controller, limits: Limits, dt: float):
        self.ctl, self.limits, self.dt = ctl, limits, dt
        self.field = ctl.field
        self.prev = (0.0, 0.0)

    def reset(self) -> None:
        self.ctl.reset()
        self.prev = (0.0, 0.0)

    def compute(self, x: float, y: float, theta: float, t: float) -> Command:
        cmd = self.ctl.compute(x, y, theta, t)
        if cmd.arrived:
            self.prev = (0.0, 0.0)
            return cmd
        v, w = self.limits.apply(cmd.v, cmd.omega, *self.prev, self.dt)
        self.prev = (v, w)
        return replace(cmd, v=v, omega=w)


@dataclass(frozen=True)
class HardwareLike:
    """What `--plant hardware` adds to the ideal unicycle: the numbers issue #11 measured by hand
    on the demo (first-order actuator lag, skid slip of the turn rate, mocap noise)."""

    lag_s: float = 0.15
    slip: float = 0.3
    noise_m: float = 0.001
    noise_deg: float = 0.3


class _SimTime:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def run_hardware_like(cfg: config.Config, start: Pose, plant: HardwareLike, seed: int,
                      duration: float | None = None) -> SimResult:
    """The loop of `simulate`, but the controller sees a noisy pose of a SimRobot (lag, slip); the
    errors reported are of the robot's true pose when the controller declared arrival."""
    clock = _SimTime()
    robot = SimRobot(clock, start.x, start.y, start.theta, BaseModel(plant.lag_s, plant.slip))
    ctl = LimitedController(cfg.make_controller(), cfg.limits, cfg.sim.dt)
    ctl.reset()
    rng = random.Random(seed)
    sn, sa = plant.noise_m, math.radians(plant.noise_deg)
    dt, steps = cfg.sim.dt, int(round((duration or cfg.sim.duration_s) / cfg.sim.dt))
    min_clear = cfg.world.clearance(start.x, start.y)
    reason, detail = "timeout", ""
    for i in range(steps + 1):
        clock.t = i * dt
        x, y, th = robot.pose()
        cmd = ctl.compute(x + rng.gauss(0, sn), y + rng.gauss(0, sn), th + rng.gauss(0, sa), clock.t)
        if cmd.arrived:
            reason = "arrived"
            break
        robot.command(cmd.v, cmd.omega)
        c = cfg.world.clearance(*robot.pose()[:2]) if i < steps else min_clear
        min_clear = min(min_clear, c)
        if c <= 0.0:
            reason, detail = "fault", "collision"
            break
    x, y, th = robot.pose()
    pe, he = pose_errors(cfg.goal, x, y, th)
    return SimResult(reason == "arrived", reason, Pose(x, y, th), pe, he, min_clear, clock.t, Trajectory(), detail)


def run(cfg: config.Config, start: Pose, duration: float | None = None,
        plant: HardwareLike | None = None, seed: int = 0) -> SimResult:
    if plant is not None:
        return run_hardware_like(cfg, start, plant, seed, duration)
    ctl = LimitedController(cfg.make_controller(), cfg.limits, cfg.sim.dt)
    return simulate(cfg.world, cfg.goal, start, ctl, cfg.sim.dt, duration or cfg.sim.duration_s)


def pct(xs: list[float], p: float) -> float:
    if not xs:
        return math.nan
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(math.ceil(p / 100.0 * len(xs))) - 1)]


def parse_fields(spec: str) -> list[tuple[float, float]]:
    out = []
    for item in spec.split(","):
        mu, _, rc = item.partition("@")
        out.append((float(mu), float(rc) if rc else 0.0))
    return out


def label(mu: float, rc: float) -> str:
    return "paper μ=1" if mu == 1.0 else f"μ={mu:g} r_c={100 * rc:g}cm"


@dataclass
class Row:
    field: tuple[float, float]
    results: list[SimResult]

    def line(self) -> str:
        rs = self.results
        arr = [r for r in rs if r.arrived]
        he = [r.heading_error_deg for r in arr]
        pe = [100 * r.position_error_m for r in arr]
        ts = [r.duration_s for r in arr]
        coll = sum(1 for r in rs if r.min_clearance_m <= 0)
        worst = min(r.min_clearance_m for r in rs)
        return (f"{label(*self.field):17s} arrived {100 * len(arr) / len(rs):5.1f} % ({len(arr)}/{len(rs)})  "
                f"heading° p50 {pct(he, 50):5.2f} p95 {pct(he, 95):5.2f} max {max(he, default=math.nan):5.2f}  "
                f"position cm p50 {pct(pe, 50):4.2f} p95 {pct(pe, 95):4.2f} max {max(pe, default=math.nan):4.2f}  "
                f"time s p50 {pct(ts, 50):5.2f} p95 {pct(ts, 95):5.2f}  "
                f"min clearance {worst:.3f} m  collisions {coll}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "configs" / "lab-s3.yaml"))
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--fields", default=f"1,{config.DEFAULT_DILATION:g}@{config.DEFAULT_DILATION_RADIUS:g}")
    ap.add_argument("--arrive-cm", type=float, default=None)
    ap.add_argument("--arrive-deg", type=float, default=None)
    ap.add_argument("--duration", type=float, default=None, help="mission timeout, s (default: the config's)")
    ap.add_argument("--clearance", type=float, default=0.05, help="least clearance of a random start, m")
    ap.add_argument("--plant", choices=("ideal", "hardware"), default="ideal",
                    help="hardware: actuator lag 0.15 s, 30 %% skid slip, mocap noise 1 mm / 0.3° (true pose reported)")
    ap.add_argument("--lag", type=float, default=HardwareLike.lag_s, help="hardware plant: actuator lag, s")
    ap.add_argument("--slip", type=float, default=HardwareLike.slip, help="hardware plant: turn-rate slip, 0..1")
    ap.add_argument("--noise-mm", type=float, default=1000 * HardwareLike.noise_m, help="hardware plant: mocap σ, mm")
    ap.add_argument("--noise-deg", type=float, default=HardwareLike.noise_deg, help="hardware plant: mocap σ, °")
    args = ap.parse_args()
    base = config.load(args.config)
    ctl = base.controller
    if args.arrive_cm is not None:
        ctl = replace(ctl, arrive_position_m=args.arrive_cm / 100.0)
    if args.arrive_deg is not None:
        ctl = replace(ctl, arrive_heading_rad=math.radians(args.arrive_deg))
    base = replace(base, controller=ctl)
    rng = random.Random(args.seed)
    starts = [random_free_pose(rng, base.world, args.clearance) for _ in range(args.n)]
    plant = (HardwareLike(args.lag, args.slip, args.noise_mm / 1000.0, args.noise_deg)
             if args.plant == "hardware" else None)
    print(f"{Path(args.config).name}: {args.n} random free starts (seed {args.seed}), {plant or 'ideal plant'}, "
          "limits applied, "
          f"arrival {100 * ctl.arrive_position_m:g} cm / {math.degrees(ctl.arrive_heading_rad):g}°, "
          f"timeout {args.duration or base.sim.duration_s:g} s")
    fields = parse_fields(args.fields)
    for mu, rc in fields:
        cfg = replace(base, dilation=mu, dilation_radius=rc)
        t0 = time.perf_counter()
        row = Row((mu, rc), [run(cfg, s, args.duration, plant, args.seed + k) for k, s in enumerate(starts)])
        print(row.line() + f"  [{time.perf_counter() - t0:.0f} s wall]", flush=True)
        failed = [(s, r) for s, r in zip(starts, row.results) if not r.arrived]  # noqa: B905
        for s, r in failed[:5]:
            print(f"    not arrived from ({s.x:.3f}, {s.y:.3f}, {math.degrees(s.theta):.1f}°): {r.reason} "
                  f"{r.detail} at {100 * r.position_error_m:.2f} cm / {r.heading_error_deg:.2f}°")
    print("shipped scenarios from their own starts:")
    for name in ("paper-s1.yaml", "paper-s2-hybrid.yaml", "lab-s3.yaml"):
        sc = config.load(ROOT / "configs" / name)
        sc = replace(sc, controller=replace(sc.controller, arrive_position_m=ctl.arrive_position_m,
                                            arrive_heading_rad=ctl.arrive_heading_rad)
                     ) if args.arrive_cm is not None or args.arrive_deg is not None else sc
        cells = []
        for mu, rc in fields:
            r = run(replace(sc, dilation=mu, dilation_radius=rc), sc.start, args.duration, plant, args.seed)
            cells.append(f"{label(mu, rc)}: {r.reason} {r.duration_s:5.2f} s, {100 * r.position_error_m:.2f} cm, "
                         f"{r.heading_error_deg:.2f}°, clearance {r.min_clearance_m:.3f} m")
        print(f"  {name:22s} " + " | ".join(cells))
    print(f"(machine load average at the end: {' '.join(Path('/proc/loadavg').read_text().split()[:3])})")


if __name__ == "__main__":
    main()
