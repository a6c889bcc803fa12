"""`robotd sweep`: thousands of starts of one world simulated at once, each classified.

Every start runs the closed loop of ``robotd sim`` — controller, limits (as the daemon's loop
applies them), plant, collision check — step for step, but as arrays over the whole batch
(robotd/control/batch_*.py). A start leaves the batch the step it finishes, so the cost of a
step follows the robots still moving.

Outcomes: ``arrived`` (the controller's arrival tolerance), ``collided`` (clearance ≤ 0, the
sim's fault), and at the end of the duration either ``stalled`` — the robot spent the last
``stall_window_s`` within ``stall_radius_m`` of one of φ's critical points other than the goal
(from ``robotd check``'s search) — or ``timeout``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robotd.config import Config
from robotd.control.batch_angles import wrap
from robotd.control.batch_controller import BatchController
from robotd.control.batch_envelope import BatchEnvelope
from robotd.control.batch_field import BatchField
from robotd.control.batch_limits import apply_limits
from robotd.control.limits import Limits
from robotd.offline.check import CriticalPoint, critical_points
from robotd.offline.sweep_clearance import BatchClearance
from robotd.offline.sweep_plant import make_plant
from robotd.offline.sweep_starts import Starts
from robotd.runtime.monitors.batch_last_line import BatchLastLine

OUTCOMES = ("arrived", "collided", "stalled", "timeout", "faulted")
ARRIVED, COLLIDED, STALLED, TIMEOUT, FAULTED = range(5)  # faulted: a monitor ended it (hardware plant)
# Why a timeout did not arrive, judged on the same last window as the stall rule (first match wins):
# by the goal through the whole window but never inside the arrival rule; not moving (against a
# boundary, say); turning full circles; still getting nearer (more than 1 cm over the window: a
# longer --duration would see it arrive); none of these.
TIMEOUT_CLASSES = ("arrival_boundary", "blocked", "circling", "crawling", "wandering")
SIM_REASON = {"arrived": "arrived", "collided": "fault", "stalled": "timeout", "timeout": "timeout", "faulted": "fault"}


@dataclass(frozen=True)
class SweepParams:
    dt: float = 0.01
    duration_s: float = 20.0
    limits: Limits | None = field(default_factory=Limits)  # None: commands go to the plant unlimited
    plant: str = "ideal"
    stall_radius_m: float | None = None  # None: 10 % of the room's half-size
    stall_window_s: float | None = None  # None: the last quarter of the duration


@dataclass
class Progress:
    t: float
    duration_s: float
    active: int
    counts: dict[str, int]


@dataclass
class SweepResult:
    starts: Starts
    outcome: np.ndarray  # index into OUTCOMES
    t_end: np.ndarray  # arrival / collision / end time, s
    x: np.ndarray  # final pose
    y: np.ndarray
    theta: np.ndarray
    position_error_m: np.ndarray
    heading_error_deg: np.ndarray
    min_clearance_m: np.ndarray
    critical_point: np.ndarray  # index into critical_points for stalled starts, −1 otherwise
    critical_points: list[CriticalPoint]
    timeout_class: np.ndarray  # index into TIMEOUT_CLASSES for timeout starts, −1 otherwise
    params: SweepParams
    stall_radius_m: float
    stall_window_s: float
    wall_s: float
    steps: int
    # the hardware plant's: each start's seed (`robotd sim --seed`), what ended it when a monitor
    # did ("stall watchdog", a fault), the commands the last line refused
    seeds: np.ndarray | None = None
    ended_by: np.ndarray | None = None
    refused: np.ndarray | None = None

    def counts(self) -> dict[str, int]:
        return {name: int(np.count_nonzero(self.outcome == k)) for k, name in enumerate(OUTCOMES)}


def stall_defaults(cfg: Config, params: SweepParams) -> tuple[float, float]:
    x0, x1, y0, y1 = cfg.world.bbox()
    radius = params.stall_radius_m if params.stall_radius_m is not None else 0.1 * max(x1 - x0, y1 - y0) / 2
    window = params.stall_window_s if params.stall_window_s is not None else 0.25 * params.duration_s
    return radius, window


def spurious_critical_points(cfg: Config) -> list[CriticalPoint]:
    """φ's critical points other than the goal, found as ``robotd check`` finds them."""
    pot = cfg.world.potential(cfg.goal, cfg.kappa, cfg.lam, cfg.rho0)
    return [c for c in critical_points(pot, cfg.world, (cfg.goal.x, cfg.goal.y)) if not c.is_goal]


@dataclass(slots=True)
class _Batch:
    """The robots still moving: one array element each, and ``idx``, their rows in the result."""

    idx: np.ndarray
    x: np.ndarray
    y: np.ndarray
    th: np.ndarray
    pv: np.ndarray  # the previous (limited) command, for the acceleration limits
    pw: np.ndarray
    minc: np.ndarray  # minimum clearance so far
    near_cp: np.ndarray  # critical point within the stall radius, −1 none
    near_since: np.ndarray  # since when, s
    tail_x: np.ndarray  # the pose at the start of the last window, and the motion over it
    tail_y: np.ndarray
    tail_turn: np.ndarray  # Σ|Δθ|
    tail_path: np.ndarray  # Σ|Δs|

    def keep(self, keep: np.ndarray) -> None:
        for name in self.__slots__:
            setattr(self, name, getattr(self, name)[keep])


def run_sweep(cfg: Config, starts: Starts, params: SweepParams,
              progress: Callable[[Progress], None] | None = None,
              cps: list[CriticalPoint] | None = None) -> SweepResult:
    if params.plant == "hardware":  # an event-driven loop of its own (robotd/offline/sweep_hardware.py)
        from robotd.offline.sweep_hardware import hardware_result

        return hardware_result(cfg, starts, params, progress, cps)
    wall0 = time.perf_counter()
    world, goal, dt = cfg.world, cfg.goal, params.dt
    clearance = BatchClearance(world)
    lim = params.limits
    # the braking envelope comes with the limits, as in `robotd sim` and the daemon
    env = BatchEnvelope(clearance, lim, cfg.envelope_params()) if lim is not None else None
    ctl = BatchController(BatchField(cfg.reference_field()), cfg.controller, env)
    plant = make_plant(params.plant, cfg)
    # the last line judges every limited command, as in `robotd sim` and the daemon (the speed-earned
    # cap has nothing to do on the ideal plant: `robotd sim` turns it off there, the drive obeys)
    last = (BatchLastLine(clearance, len(starts), lim.accel_max, 1.0 / cfg.loop.rate_hz, cfg.motion.lag_s, dt)
            if lim is not None else None)
    cps = spurious_critical_points(cfg) if cps is None else cps
    stall_r, stall_w = stall_defaults(cfg, params)
    cpx = np.array([c.x for c in cps]).reshape(-1, 1)
    cpy = np.array([c.y for c in cps]).reshape(-1, 1)

    n = len(starts)
    out = {k: np.zeros(n) for k in ("t", "x", "y", "th", "minc")}
    outcome = np.full(n, TIMEOUT, np.int8)
    cp_of = np.full(n, -1, np.int32)
    counts = dict.fromkeys(OUTCOMES, 0)
    x, y = starts.x.astype(float), starts.y.astype(float)
    b = _Batch(np.arange(n), x, y, starts.theta, np.zeros(n), np.zeros(n), clearance(x, y),
               np.full(n, -1, np.int32), np.zeros(n), x.copy(), y.copy(), np.zeros(n), np.zeros(n))
    tclass = np.full(n, -1, np.int8)

    def finish(mask: np.ndarray, t: float, kind: int | np.ndarray) -> np.ndarray:
        """Record the robots in ``mask`` as ended; they leave the batch. Returns who stays."""
        j = b.idx[mask]
        out["t"][j], out["x"][j], out["y"][j], out["th"][j] = t, b.x[mask], b.y[mask], b.th[mask]
        out["minc"][j] = b.minc[mask]
        outcome[j] = kind
        keep = np.flatnonzero(~mask)
        b.keep(keep)
        ctl.keep(keep)
        plant.keep(keep)
        if last is not None:
            last.keep(keep)
        return keep

    steps = int(round(params.duration_s / dt))
    # The stall rule looks at the last window only: track the critical points from the last
    # pose at or before its start (a robot already by one then counts from there, which is all
    # the rule asks of it).
    track_from = max(0, min(steps - 1, int(math.floor((params.duration_s - stall_w) / dt + 1e-9)) - 1))
    i = 0
    for i in range(steps + 1):
        t = i * dt
        if b.idx.size == 0:
            break
        cmd = ctl.compute(b.x, b.y, b.th, t)
        v, w = cmd.v, cmd.omega
        if cmd.arrived.any():
            counts["arrived"] += int(cmd.arrived.sum())
            keep = finish(cmd.arrived, t, ARRIVED)
            v, w = v[keep], w[keep]
        if i == steps or b.idx.size == 0:
            break
        if lim is not None:
            v, w = apply_limits(lim, v, w, b.pv, b.pw, dt)
            refused = last.command(np.arange(v.size), np.full(v.size, t), b.x, b.y, b.th, v, w)
            if refused.any():  # held this tick: the wheels get 0, and 0 is what was sent
                v, w = np.where(refused, 0.0, v), np.where(refused, 0.0, w)
            b.pv, b.pw = v, w
        if i == track_from:
            b.tail_x, b.tail_y = b.x.copy(), b.y.copy()
        x0, y0, th0 = b.x, b.y, b.th
        b.x, b.y, b.th = plant.step(b.x, b.y, b.th, v, w, dt)
        if i >= track_from:
            b.tail_turn = b.tail_turn + np.abs(wrap(b.th - th0))
            b.tail_path = b.tail_path + np.hypot(b.x - x0, b.y - y0)
        c = clearance(b.x, b.y)
        b.minc = np.minimum(b.minc, c)
        if cps and i >= track_from:
            d2 = (b.x - cpx) ** 2 + (b.y - cpy) ** 2
            k = np.argmin(d2, axis=0)
            within = d2[k, np.arange(k.size)] <= stall_r * stall_r
            k = np.where(within, k, -1).astype(np.int32)
            b.near_since = np.where(k != b.near_cp, (i + 1) * dt, b.near_since)
            b.near_cp = k
        hit = c <= 0.0
        if hit.any():
            counts["collided"] += int(hit.sum())
            finish(hit, (i + 1) * dt, COLLIDED)
        if progress is not None:
            progress(Progress((i + 1) * dt, params.duration_s, int(b.idx.size), counts))
    if b.idx.size:
        # the rest ran out of time: stalled if they stayed by a critical point through the window
        t_end = i * dt
        stalled = (b.near_cp >= 0) & (t_end - b.near_since >= stall_w - 1e-9)
        cp_of[b.idx[stalled]] = b.near_cp[stalled]
        counts["stalled"] += int(stalled.sum())
        counts["timeout"] += int((~stalled).sum())
        tclass[b.idx] = np.where(stalled, -1, classify_timeouts(cfg, b))
        finish(np.ones(b.idx.size, bool), t_end, np.where(stalled, STALLED, TIMEOUT))
    if progress is not None:
        progress(Progress(i * dt, params.duration_s, 0, counts))

    pe = np.hypot(out["x"] - goal.x, out["y"] - goal.y)
    he = np.abs(np.degrees(wrap(out["th"] - goal.theta)))
    return SweepResult(starts, outcome, out["t"], out["x"], out["y"], out["th"], pe, he, out["minc"], cp_of, cps,
                       tclass, params, stall_r, stall_w, time.perf_counter() - wall0, steps)


def classify_timeouts(cfg: Config, b: _Batch) -> np.ndarray:
    """TIMEOUT_CLASSES index of each robot still in the batch at the end (see TIMEOUT_CLASSES)."""
    p, g = cfg.controller, cfg.goal
    r_end = np.hypot(b.x - g.x, b.y - g.y)
    r_tail = np.hypot(b.tail_x - g.x, b.tail_y - g.y)
    by_goal = 2.0 * max(p.arrive_position_m, p.final_radius_m)
    near_goal = (r_end <= by_goal) & (r_tail <= by_goal)  # the whole window by the goal, never arriving
    blocked = b.tail_path < 0.01
    circling = b.tail_turn >= 2.0 * math.pi
    crawling = r_tail - r_end > 0.01
    return np.select([near_goal, blocked, circling, crawling], [0, 1, 2, 3], 4).astype(np.int8)


def _pct(a: np.ndarray) -> dict[str, float] | None:
    if a.size == 0:
        return None
    p = np.percentile(a, [50, 90, 99])
    return {"p50": float(p[0]), "p90": float(p[1]), "p99": float(p[2]), "max": float(a.max())}


def start_dict(r: SweepResult, j: int) -> dict:
    s = r.starts
    return {"x": float(s.x[j]), "y": float(s.y[j]), "theta_deg": float(s.theta_deg[j])}


def start_arg(r: SweepResult, j: int) -> str:
    """X,Y,THETA_DEG for `robotd sim --start`, every float in its shortest exact form."""
    d = start_dict(r, j)
    return f"{d['x']!r},{d['y']!r},{d['theta_deg']!r}"


def worst_starts(r: SweepResult, k: int = 5) -> list[int]:
    """Up to k of each class, worst first: collisions (smallest clearance first), stalls and
    timeouts (smallest clearance first), then the slowest arrivals."""
    out: list[int] = []
    for kind in (COLLIDED, FAULTED, STALLED, TIMEOUT):
        j = np.flatnonzero(r.outcome == kind)
        out += j[np.argsort(r.min_clearance_m[j], kind="stable")][:k].tolist()
    j = np.flatnonzero(r.outcome == ARRIVED)
    out += j[np.argsort(-r.t_end[j], kind="stable")][:k].tolist()
    return out


MAX_LISTED = 1000  # non-arrivals listed one by one in the summary (all of them, up to this many)


def why(r: SweepResult, j: int) -> str | None:
    """The timeout class of start j (None for the other outcomes)."""
    k = int(r.timeout_class[j])
    if k < 0 and r.ended_by is not None and r.ended_by[j]:
        return str(r.ended_by[j])
    return TIMEOUT_CLASSES[k] if k >= 0 else None


def rerun(r: SweepResult, j: int, config_path: str) -> str:
    """The `robotd sim` line that reruns start j (on the hardware plant with its seed)."""
    line = f"robotd sim {config_path} --start {start_arg(r, j)}"
    if r.params.plant == "hardware":
        line += " --plant hardware" + ("" if r.seeds is None else f" --seed {int(r.seeds[j])}")
    return line


def non_arrivals(r: SweepResult, config_path: str) -> list[dict]:
    """Every start that did not arrive, with why and the line that reruns it (collided, stalled, timeout)."""
    out = []
    for kind in (COLLIDED, FAULTED, STALLED, TIMEOUT):
        j = np.flatnonzero(r.outcome == kind)
        for i in j[np.argsort(r.min_clearance_m[j], kind="stable")].tolist():
            out.append({"index": i, "outcome": OUTCOMES[kind], "why": why(r, i), "start": start_dict(r, i),
                        "min_clearance_m": float(r.min_clearance_m[i]),
                        "rerun": rerun(r, i, config_path)})
    return out[:MAX_LISTED]


def summary(r: SweepResult, config_path: str) -> dict:
    arrived = r.outcome == ARRIVED
    worst = []
    for j in worst_starts(r):
        cp = int(r.critical_point[j])
        worst.append({
            "index": j, "outcome": OUTCOMES[int(r.outcome[j])], "why": why(r, j), "start": start_dict(r, j),
            "duration_s": float(r.t_end[j]), "min_clearance_m": float(r.min_clearance_m[j]),
            "final_pose": {"x": float(r.x[j]), "y": float(r.y[j]), "theta_deg": math.degrees(float(r.theta[j]))},
            "critical_point": None if cp < 0 else {"x": r.critical_points[cp].x, "y": r.critical_points[cp].y,
                                                   "kind": r.critical_points[cp].kind},
            "rerun": rerun(r, j, config_path),
        })
    stalls: dict[int, int] = {}
    for cp in r.critical_point[r.critical_point >= 0].tolist():
        stalls[cp] = stalls.get(cp, 0) + 1
    p = r.params
    return {
        "starts": len(r.starts),
        "counts": r.counts(),
        "arrival_time_s": _pct(r.t_end[arrived]),
        "heading_error_deg": _pct(r.heading_error_deg[arrived]),
        "position_error_m": _pct(r.position_error_m[arrived]),
        "min_clearance_m": {"min": float(r.min_clearance_m.min()), "p1": float(np.percentile(r.min_clearance_m, 1)),
                            "p50": float(np.percentile(r.min_clearance_m, 50))} if len(r.starts) else None,
        "critical_points": [{"x": c.x, "y": c.y, "kind": c.kind, "stalled": stalls.get(k, 0)}
                            for k, c in enumerate(r.critical_points)],
        "timeouts": {name: int(np.count_nonzero(r.timeout_class == k)) for k, name in enumerate(TIMEOUT_CLASSES)},
        "worst": worst,
        "non_arrivals": non_arrivals(r, config_path),
        "settings": {"dt": p.dt, "duration_s": p.duration_s, "limits": p.limits is not None, "plant": p.plant,
                     "stall_radius_m": r.stall_radius_m, "stall_window_s": r.stall_window_s},
        "wall_s": r.wall_s,
    }


CSV_HEADER = ("index,position,x0,y0,theta0_deg,outcome,t_end_s,x,y,theta_deg,position_error_m,heading_error_deg,"
              "min_clearance_m,critical_x,critical_y")


def write_csv(r: SweepResult, path: str) -> None:
    s = r.starts
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(CSV_HEADER + "\n")
        th_deg = np.degrees(r.theta)
        for j in range(len(s)):
            cp = int(r.critical_point[j])
            cpxy = f"{r.critical_points[cp].x:.6g},{r.critical_points[cp].y:.6g}" if cp >= 0 else ","
            fh.write(f"{j},{int(s.position[j])},{float(s.x[j])!r},{float(s.y[j])!r},{float(s.theta_deg[j])!r},"
                     f"{OUTCOMES[int(r.outcome[j])]},{r.t_end[j]:.6g},{r.x[j]:.9g},{r.y[j]:.9g},{th_deg[j]:.9g},"
                     f"{r.position_error_m[j]:.6g},{r.heading_error_deg[j]:.6g},{r.min_clearance_m[j]:.6g},{cpxy}\n")
