"""`robotd sweep CONFIG --room N`: many random multi-robot swaps simulated at once (issue #29).

A *set* is N robots (ids r1 … rN, each with the config's footprint) put down at random in the free
space, pairwise apart, each sent to another's start (a random derangement: every robot must get out
of someone's way and into someone's place) with a random goal heading. All sets run together as
arrays over sets × robots: each row is one robot with its own goal and the N − 1 robots of its set
as peers, through the batch twins of robotd/control/peers.py (robotd/control/batch_peers.py) — the
daemon's maths. The peers are the others' poses one tick old, as the room simulator gives them.

Per robot: ``arrived`` (the controller's arrival rule), ``collided-with-robot`` (two true footprints
touch), ``collided-with-wall`` (clearance ≤ 0), ``blocked`` (no progress while a peer stood in the
way for more than BLOCKED_S), ``stalled`` (no progress for the stall window, no peer in the way),
``timeout``. A set is ``arrived`` when every robot arrived, else the worst class of its robots.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from robotd.config import Config
from robotd.config.room import RoomConfig
from robotd.control.batch_angles import wrap
from robotd.control.batch_controller import BatchController
from robotd.control.batch_envelope import BatchEnvelope
from robotd.control.batch_field import BatchField
from robotd.control.batch_limits import apply_limits
from robotd.control.batch_peers import batch_field_discs, batch_peer_derivs
from robotd.control.envelope import HIT_M, PROBE_M
from robotd.control.limits import Limits
from robotd.offline.sim_room import BLOCKED_S, NEAR_M
from robotd.offline.sweep_clearance import BatchClearance
from robotd.offline.sweep_plant import make_plant
from robotd.offline.sweep_starts import random_positions

CLASSES = ("arrived", "blocked", "stalled", "collided-with-robot", "collided-with-wall", "timeout")
ARRIVED, BLOCKED, STALLED, ROBOT, WALL, TIMEOUT = range(6)
WORST_FIRST = (ROBOT, WALL, BLOCKED, STALLED, TIMEOUT)  # a set's class: the first of these among its robots
START_CLEARANCE_M = 0.08  # starts (and so goals) this far inside free space: room for the final approach


@dataclass(frozen=True)
class RoomSweepParams:
    robots: int = 2
    sets: int = 200
    seed: int = 0
    dt: float = 0.01
    duration_s: float = 60.0
    limits: Limits | None = field(default_factory=Limits)
    plant: str = "ideal"
    stall_window_s: float = 3.0
    progress_m: float = 0.002
    progress_deg: float = 0.5


@dataclass
class RoomSweepResult:
    starts: np.ndarray  # (sets, robots, 3): x, y, θ
    goals: np.ndarray
    outcome: np.ndarray  # (sets, robots) index into CLASSES
    t_end: np.ndarray
    position_error_m: np.ndarray  # at the end (arrival, collision, …)
    heading_error_deg: np.ndarray
    min_separation_m: np.ndarray  # (sets,): centre distance − both footprints, smallest over the run
    min_clearance_m: np.ndarray  # (sets, robots)
    params: RoomSweepParams
    wall_s: float
    steps: int

    def set_class(self) -> np.ndarray:
        out = np.full(self.outcome.shape[0], ARRIVED, np.int8)
        for k in reversed(WORST_FIRST):
            out = np.where((self.outcome == k).any(axis=1), k, out)
        return out

    def counts(self) -> dict[str, int]:
        sc = self.set_class()
        return {name: int(np.count_nonzero(sc == k)) for k, name in enumerate(CLASSES)}


def derangement(rng: np.random.Generator, n: int) -> np.ndarray:
    while True:
        p = rng.permutation(n)
        if not (p == np.arange(n)).any():
            return p


def make_sets(cfg: Config, robots: int, sets: int, rng: np.random.Generator, room: RoomConfig
              ) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals), each (sets, robots, 3): starts in free space with START_CLEARANCE_M to spare
    and pairwise further apart than both footprints + the margin + 5 cm; goals a derangement of
    the starts with random headings."""
    w = cfg.world
    sep = 2.0 * w.robot_radius + room.margin_m + 0.05
    starts = np.zeros((sets, robots, 3))
    goals = np.zeros((sets, robots, 3))
    clear = BatchClearance(w)
    for s in range(sets):
        pts: list[tuple[float, float]] = []
        while len(pts) < robots:
            x, y = random_positions(w, 4 * robots, rng)
            ok = clear(x, y) >= START_CLEARANCE_M
            for px, py in zip(x[ok], y[ok]):
                if len(pts) < robots and all(math.hypot(px - qx, py - qy) >= sep for qx, qy in pts):
                    pts.append((float(px), float(py)))
        p = np.array(pts)
        starts[s, :, :2] = p
        starts[s, :, 2] = rng.uniform(-math.pi, math.pi, robots)
        goals[s, :, :2] = p[derangement(rng, robots)]
        goals[s, :, 2] = rng.uniform(-math.pi, math.pi, robots)
    return starts, goals


class _RowsPotential:
    """The static potential with this tick's per-row goals and peer discs (``batch_derivs``)."""

    def __init__(self, P):  # noqa: ANN001 — a SphereWorldPotential or StarWorldPotential
        self.P = P
        self.args: tuple = ()

    def batch_derivs(self, x: np.ndarray, y: np.ndarray):  # noqa: ANN201
        return batch_peer_derivs(self.P, x, y, *self.args)


class _RowsField(BatchField):
    """The reference field with a goal per row (the room sweep's robots go to different places)."""

    def __init__(self, cfg: Config):
        f = cfg.reference_field()
        self.field = f
        self.potential = _RowsPotential(f.potential)
        self.a, self.dilation, self.dilation_radius = f.a, f.dilation, f.dilation_radius
        self._identity = False

    def set_rows(self, gx: np.ndarray, gy: np.ndarray, gth: np.ndarray) -> None:
        self.gx, self.gy, self.gtheta = gx, gy, gth
        self._c, self._s = np.cos(gth), np.sin(gth)


class _RowsEnvelope(BatchEnvelope):
    """The braking envelope with each row's peers in its clearance (``BatchEnvelope.limit`` with a
    row-aware sphere tracer)."""

    def __init__(self, static, limits: Limits, params):  # noqa: ANN001
        super().__init__(static, limits, params)
        self.static = static
        self.peers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def clear(self, x: np.ndarray, y: np.ndarray, rows: np.ndarray) -> np.ndarray:
        c = self.static(x, y)
        cx, cy, r = self.peers
        d = np.hypot(x[:, None] - cx[rows], y[:, None] - cy[rows]) - r[rows]
        return np.minimum(c, d.min(axis=1))

    def limit(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, v: np.ndarray) -> np.ndarray:
        p = self.p
        T, a = p.reaction_s, self.a
        rows = np.arange(x.size)
        c = self.clear(x, y, rows)
        room_c = np.maximum(c - p.margin_m, 0.0)
        cap_c = np.where(c - p.margin_m > 0.0, a * (np.sqrt(T * T + 2.0 * room_c / a) - T), 0.0)
        near = np.flatnonzero((c < self.reach) & (v != 0.0) & (cap_c < np.abs(v)))
        if near.size == 0:
            return v
        vn = v[near]
        sgn = np.where(vn > 0.0, 1.0, -1.0)
        ux, uy = sgn * np.cos(theta[near]), sgn * np.sin(theta[near])
        d = self._trace(x[near], y[near], ux, uy, near, p.trace_steps)
        room = d - p.margin_m
        vmax = np.where(room > 0.0, a * (np.sqrt(T * T + 2.0 * np.maximum(room, 0.0) / a) - T), 0.0)
        out = v.copy()
        out[near] = np.where(np.abs(vn) <= vmax, vn, sgn * vmax)
        return out

    def _trace(self, x, y, ux, uy, rows, steps: int) -> np.ndarray:  # noqa: ANN001
        """``batch_trace`` with the rows carried along (each row's own peers)."""
        reach = self.reach
        s = np.zeros(x.shape)
        c0 = self.clear(x, y, rows)
        touch = np.flatnonzero(c0 <= HIT_M)
        blocked = np.zeros(x.shape, bool)
        if touch.size:
            c1 = self.clear(x[touch] + PROBE_M * ux[touch], y[touch] + PROBE_M * uy[touch], rows[touch])
            blocked[touch[c1 <= c0[touch]]] = True
            s[touch[c1 > c0[touch]]] = PROBE_M
        live = np.flatnonzero(~blocked)
        for _ in range(steps):
            if live.size == 0:
                break
            sl = s[live]
            c = self.clear(x[live] + sl * ux[live], y[live] + sl * uy[live], rows[live])
            done = c <= HIT_M
            s[live[done]] = np.where(c[done] > 0.0, sl[done], np.maximum(0.0, sl[done] + c[done]))
            go = ~done
            s[live[go]] = sl[go] + c[go]
            live = live[go]
            far = s[live] >= reach
            s[live[far]] = reach
            live = live[~far]
        return s


def run_room_sweep(cfg: Config, params: RoomSweepParams,
                   progress: Callable[[float, int], None] | None = None) -> RoomSweepResult:
    wall0 = time.perf_counter()
    room = cfg.room or RoomConfig(peers=())
    n, S, dt = params.robots, params.sets, params.dt
    rng = np.random.default_rng(params.seed)
    starts, goals = make_sets(cfg, n, S, rng, room)
    M = S * n
    R = cfg.world.robot_radius
    X, Y, TH = starts[:, :, 0].ravel().copy(), starts[:, :, 1].ravel().copy(), starts[:, :, 2].ravel().copy()
    GX, GY, GTH = goals[:, :, 0].ravel(), goals[:, :, 1].ravel(), goals[:, :, 2].ravel()
    k_of = np.arange(M) % n
    base = np.arange(M) - k_of
    others = np.array([[j for j in range(n) if j != k] for k in range(n)])  # (n, n−1)
    peer_idx = base[:, None] + others[k_of]  # (M, n−1): the rows of the same set's other robots
    ids = [f"r{k + 1}" for k in range(n)]
    # room.priority: id — the smaller id has priority; a robot yields to every peer with priority
    yields = np.array([[ids[j] < ids[k] for j in range(n) if j != k] for k in range(n)])[k_of]
    static = BatchClearance(cfg.world)
    lim = params.limits
    fld = _RowsField(cfg)
    env = _RowsEnvelope(static, lim, cfg.envelope_params()) if lim is not None else None
    ctl = BatchController(fld, cfg.controller, env)
    plant = make_plant(params.plant, cfg)
    growth, margin, rule = room.stale_growth, room.margin_m, room.pass_rule

    outcome = np.full(M, TIMEOUT, np.int8)
    t_end = np.zeros(M)
    speed = np.zeros(M)
    minc = static(X, Y)
    min_sep = np.full(S, np.inf)
    best_d = np.hypot(X - GX, Y - GY)
    best_h = np.abs(wrap(TH - GTH))
    best_t = np.zeros(M)
    anchor_x, anchor_y = X.copy(), Y.copy()
    waited = np.zeros(M)
    act = np.arange(M)
    pv = np.zeros(M)
    pw = np.zeros(M)
    prog_h = math.radians(params.progress_deg)
    steps = int(round(params.duration_s / dt))

    def finish(mask: np.ndarray, t: float, kind: int) -> None:
        nonlocal act, pv, pw
        rows = act[mask]
        outcome[rows], t_end[rows] = kind, t
        keep = np.flatnonzero(~mask)
        act, pv, pw = act[keep], pv[keep], pw[keep]
        ctl.keep(keep)
        plant.keep(keep)

    i = 0
    for i in range(steps + 1):
        t = i * dt
        if act.size == 0:
            break
        pi = peer_idx[act]
        px, py = X[pi], Y[pi]
        # the peers' discs: both footprints + margin + the stale margin of a pose one tick old
        rad = 2.0 * R + margin + np.minimum(growth.cap_m, dt * np.maximum(speed[pi], growth.speed_floor_mps))
        x, y = X[act], Y[act]
        fcx, fcy, fr, fm = batch_field_discs(x, y, GX[act], GY[act], px, py, rad, yields[act], rule)
        fld.set_rows(GX[act], GY[act], GTH[act])
        fld.potential.args = (GX[act], GY[act], fcx, fcy, fr, fm)
        if env is not None:
            env.peers = (px, py, rad)
        cmd = ctl.compute(x, y, TH[act], t)
        v, w = cmd.v, cmd.omega
        if cmd.arrived.any():
            keep = ~cmd.arrived
            finish(cmd.arrived, t, ARRIVED)
            v, w = v[keep], w[keep]
        if i == steps or act.size == 0:
            break
        v = np.nan_to_num(v)
        w = np.nan_to_num(w)
        if lim is not None:
            v, w = apply_limits(lim, v, w, pv, pw, dt)
            pv, pw = v, w
        x0, y0 = X[act], Y[act]
        nx, ny, nth = plant.step(x0, y0, TH[act], v, w, dt)
        X[act], Y[act], TH[act] = nx, ny, nth
        speed[act] = np.hypot(nx - x0, ny - y0) / dt
        tn = (i + 1) * dt
        c = static(nx, ny)
        minc[act] = np.minimum(minc[act], c)
        # robot–robot: every pair of a set, true poses (arrived robots stand where they stopped)
        XS, YS = X.reshape(S, n), Y.reshape(S, n)
        for a in range(n):
            for b in range(a):
                min_sep = np.minimum(min_sep, np.hypot(XS[:, a] - XS[:, b], YS[:, a] - YS[:, b]) - 2.0 * R)
        pd = np.hypot(nx[:, None] - X[peer_idx[act]], ny[:, None] - Y[peer_idx[act]]) - 2.0 * R
        touch = (pd <= 0.0).any(axis=1)
        if touch.any():
            finish(touch, tn, ROBOT)
            c, nx, ny, nth = c[~touch], nx[~touch], ny[~touch], nth[~touch]
        hit = c <= 0.0
        if hit.any():
            finish(hit, tn, WALL)
            nx, ny, nth = nx[~hit], ny[~hit], nth[~hit]
        # progress: nearer the goal, better heading, or moved on; else a stall — or a wait for a peer
        d = np.hypot(nx - GX[act], ny - GY[act])
        h = np.abs(wrap(nth - GTH[act]))
        moved = np.hypot(nx - anchor_x[act], ny - anchor_y[act]) > 10.0 * params.progress_m
        better = (d <= best_d[act] - params.progress_m) | (h <= best_h[act] - prog_h) | moved
        rows = act[better]
        best_d[rows] = np.minimum(best_d[rows], d[better])
        best_h[rows] = np.minimum(best_h[rows], h[better])
        best_t[rows], anchor_x[rows], anchor_y[rows] = tn, nx[better], ny[better]
        late = tn - best_t[act] >= params.stall_window_s
        if late.any():
            pd = np.hypot(nx[:, None] - X[peer_idx[act]], ny[:, None] - Y[peer_idx[act]]) - (
                2.0 * R + margin)
            in_way = late & (pd.min(axis=1) < NEAR_M)
            rows = act[in_way]
            waited[rows] += params.stall_window_s
            best_t[rows] = tn
            blocked = in_way & (waited[act] >= BLOCKED_S)
            stalled = late & ~in_way
            if blocked.any():
                finish(blocked, tn, BLOCKED)
                stalled = stalled[~blocked]
            if stalled.any():
                finish(stalled, tn, STALLED)
        if progress is not None and i % 100 == 0:
            progress(tn, int(act.size))
    t_end[act] = i * dt
    pe = np.hypot(X - GX, Y - GY).reshape(S, n)
    he = np.degrees(np.abs(wrap(TH - GTH))).reshape(S, n)
    return RoomSweepResult(starts, goals, outcome.reshape(S, n), t_end.reshape(S, n), pe, he, min_sep,
                           minc.reshape(S, n), params, time.perf_counter() - wall0, i)


def set_config(cfg: Config, r: RoomSweepResult, s: int) -> dict:
    """A room config that replays set ``s`` with `robotd sim`: r1 is the config's robot, r2 … its peers."""
    raw = copy.deepcopy(cfg.raw)
    st, gl = r.starts[s], r.goals[s]

    def pose(p: np.ndarray) -> dict:
        return {"x": round(float(p[0]), 6), "y": round(float(p[1]), 6), "theta_deg": round(math.degrees(p[2]), 4)}

    raw.setdefault("robot", {})["id"] = "r1"
    raw["start"], raw["goal"] = pose(st[0]), pose(gl[0])
    room = dict(raw.get("room") or {})
    room.pop("file", None)
    room["peers"] = [{"id": f"r{k + 1}", "radius_m": cfg.world.robot_radius, "start": pose(st[k]),
                      "goal": pose(gl[k])} for k in range(1, st.shape[0])]
    raw["room"] = room
    raw.setdefault("sim", {})["duration_s"] = r.params.duration_s
    return raw


def summary(cfg: Config, r: RoomSweepResult, out_dir: Path | None, config_path: str, keep: int = 20) -> dict:
    """Counts per set class, the errors of the arrived, and for each other set (up to ``keep``) its
    robots' classes and the `robotd sim` line that replays it (its room config written to out_dir)."""
    sc = r.set_class()
    S = sc.size
    arrived = sc == ARRIVED
    ok = arrived & (r.position_error_m.max(axis=1) <= 0.01) & (r.heading_error_deg.max(axis=1) <= 1.0)
    others = []
    for s in np.flatnonzero(~arrived)[:keep]:
        item = {"set": int(s), "class": CLASSES[sc[s]],
                "robots": [{"id": f"r{k + 1}", "class": CLASSES[r.outcome[s, k]], "t_end_s": float(r.t_end[s, k]),
                            "position_error_m": float(r.position_error_m[s, k])} for k in range(r.outcome.shape[1])],
                "min_separation_m": float(r.min_separation_m[s])}
        if out_dir is not None:
            p = out_dir / f"room-set-{s}.yaml"
            p.write_text(yaml.safe_dump(set_config(cfg, r, s), sort_keys=False), encoding="utf-8")
            item["replay"] = f"robotd sim {p} --plant {r.params.plant}"
        others.append(item)
    return {
        "config": config_path, "robots": r.params.robots, "sets": S, "seed": r.params.seed, "plant": r.params.plant,
        "duration_s": r.params.duration_s, "counts": r.counts(),
        "all_arrived_within_1cm_1deg": int(ok.sum()), "all_arrived_pct": 100.0 * float(ok.sum()) / max(S, 1),
        "robot_robot_contacts": int((r.outcome == ROBOT).sum()), "wall_collisions": int((r.outcome == WALL).sum()),
        "min_separation_m": float(r.min_separation_m.min()) if S else None,
        "max_position_error_m_arrived": float(r.position_error_m[arrived].max()) if arrived.any() else None,
        "max_heading_error_deg_arrived": float(r.heading_error_deg[arrived].max()) if arrived.any() else None,
        "wall_s": r.wall_s, "not_arrived": others,
    }
