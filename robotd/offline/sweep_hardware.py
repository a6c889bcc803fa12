"""`robotd sweep --plant hardware`: every start on `robotd sim --plant hardware`'s plant, at once.

The order of operations per tick is :func:`robotd.offline.sim.simulate`'s, robot for robot:

1. the plant runs to the tick — each robot's drive events (robotd/plant/batch_drive.py) and the
   mocap frames (robotd/plant/batch_mocap.py) in time order, every frame through the outlier
   gate (robotd/runtime/batch_outliers.py);
2. the true pose: a collision (clearance ≤ 0) ends the run;
3. the monitors in `default_monitors`' order: the motion monitor's speed earning
   (runtime/monitors/batch_motion.py), the mission timeout, the speed probe
   (runtime/monitors/batch_earned.py: each robot's own ``SpeedEarned`` while it probes), the stall watchdog
   (runtime/monitors/batch_stall.py), no pose yet (hold; none after ``loop.startup_timeout_s``
   is a fault), a stale pose (hold, or abort), the measured pose outside free space (fault);
4. the controller on the newest accepted pose, the limits, the probe's step or the cap after it, the last line
   (runtime/monitors/batch_last_line.py), and the command to the drive (or a stop).

A finished robot's stop reaches the board and its wheels spin down (``SimRobot.at_rest``) after
the sweep, all of them at once. Randomness: start j draws from ``random.Random(seed_j)`` exactly
as `robotd sim --seed seed_j` does (``start_seed``), so each start's result is that command's.

Differences from the single-robot loop, all of them documented in docs/sweep.md: the
frozen-pose monitor is not modelled (a mocap with noise never repeats a pose bit for bit), nor
the motion monitor's windowed fault after the probe (the sweep's drive is the configured one); a robot whose pose goes
stale after its first one still updates its controller's arrival window on held ticks; the
controllers of robots whose first pose came at different ticks are kept apart until their
arrival windows line up.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from robotd.config import Config
from robotd.config.plant import PlantParams, drive_kinematics_options, drive_stall_budget, drive_subtick, with_preset
from robotd.control.batch_controller import BatchController
from robotd.control.batch_envelope import BatchEnvelope
from robotd.control.batch_field import BatchField
from robotd.control.batch_limits import apply_limits
from robotd.offline.sweep_clearance import BatchClearance
from robotd.plant.batch_drive import BatchHardware
from robotd.plant.batch_mocap import BatchMocap
from robotd.plant.mocap import SpikeModel
from robotd.plant.wheels import Kinematics
from robotd.runtime.batch_outliers import BatchGate
from robotd.runtime.monitors.batch_earned import BatchEarned
from robotd.runtime.monitors.batch_last_line import BatchLastLine
from robotd.runtime.monitors.batch_motion import BatchMotion
from robotd.runtime.monitors.batch_stall import BatchStall
from robotd.runtime.monitors.motion import MotionParams

TickHook = Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, dict], None]
# how a run ended, before the sweep's classes (see ``run_hardware_sweep``)
END_ARRIVED, END_COLLIDED, END_FAULT, END_TIMEOUT, END_STALLED = range(5)
FAULTS = ("", "no pose within the start-up timeout", "measured pose outside free space", "stale pose (abort)",
          "motion monitor: speed probe")  # the last: the probe's own detail in out["detail"]


def hardware_plant(cfg: Config) -> PlantParams:
    """The plant of `robotd sim CONFIG --plant hardware`: the config's plant section over the hardware preset."""
    return with_preset(cfg.raw.get("plant"), "hardware")


def unsupported(p: PlantParams) -> str | None:
    """Why the sweep cannot model this plant, or None."""
    if p.latency_s > 0:
        return (f"plant.latency_s {p.latency_s:g}: the sweep does not model a command latency yet "
                "(set it to 0, or use `robotd sim --plant hardware` for single starts)")
    return None


def start_seeds(cfg: Config, n: int, plant: PlantParams) -> np.ndarray:
    """The seed of each start's randomness: ``plant.seed`` for all if set, else ``sim.seed + j``."""
    if plant.seed is not None:
        return np.full(n, plant.seed, np.int64)
    return cfg.sim.seed + np.arange(n, dtype=np.int64)


class _Controllers:
    """Batch controllers for robots whose first command came at different ticks (a controller's
    arrival window is one list of per-tick arrays): a new group per first tick, merged into the
    oldest once their windows hold the same ticks."""

    def __init__(self, make: Callable[[], BatchController], window_s: float):
        self.make, self.window_s = make, window_s
        self.groups: list[tuple[BatchController, np.ndarray]] = []  # (controller, members' start ids)
        self.since: list[float] = []

    def start(self, ids: np.ndarray, t: float) -> None:
        if ids.size:
            self.groups.append((self.make(), ids))
            self.since.append(t)

    def compute(self, gid: np.ndarray, x: np.ndarray, y: np.ndarray, th: np.ndarray, t: float):  # noqa: ANN201
        """(rows, v, ω, arrived) of every robot in a group, rows into the batch (sorted by start id)."""
        rows, vs, ws, arr = [], [], [], []
        for ctl, ids in self.groups:
            r = np.searchsorted(gid, ids)
            c = ctl.compute(x[r], y[r], th[r], t)
            rows.append(r)
            vs.append(c.v)
            ws.append(c.omega)
            arr.append(c.arrived)
        self._merge(t)
        if not rows:
            e = np.zeros(0)
            return np.zeros(0, np.int64), e, e, np.zeros(0, bool)
        return np.concatenate(rows), np.concatenate(vs), np.concatenate(ws), np.concatenate(arr)

    def _merge(self, t: float) -> None:
        while len(self.groups) > 1:
            (a, ia), (b, ib) = self.groups[0], self.groups[1]
            wa, wb = a.arrival.window, b.arrival.window
            if (t - self.since[1] < self.window_s + 1e-9 or [s[0] for s in wa] != [s[0] for s in wb]
                    or (a.guard is None) != (b.guard is None)):
                return
            a.arrival.window = [(s, np.concatenate([ra, rb]), np.concatenate([ha, hb]))
                                for (s, ra, ha), (_, rb, hb) in zip(wa, wb)]
            a.arrival.inside_since = np.concatenate([a.arrival.inside_since, b.arrival.inside_since])
            a.arrival.final = np.concatenate([a.arrival.final, b.arrival.final])
            if a.guard is not None:
                a.guard.sigma = np.concatenate([a.guard.sigma, b.guard.sigma])
                a.guard.entered_at = np.concatenate([a.guard.entered_at, b.guard.entered_at])
            a._omega = np.concatenate([a._omega, b._omega])
            self.groups[0] = (a, np.concatenate([ia, ib]))
            del self.groups[1], self.since[1]

    def drop(self, ids: np.ndarray) -> None:
        out, since = [], []
        for (ctl, members), s in zip(self.groups, self.since):
            stay = ~np.isin(members, ids)
            if stay.any():
                ctl.keep(np.flatnonzero(stay))
                out.append((ctl, members[stay]))
                since.append(s)
        self.groups, self.since = out, since


def run_hardware_sweep(cfg: Config, x0: np.ndarray, y0: np.ndarray, th0: np.ndarray, dt: float, duration_s: float,
                       limits, seeds: np.ndarray, plant: PlantParams | None = None,  # noqa: ANN001 — Limits | None
                       on_tick: TickHook | None = None,
                       ) -> dict[str, np.ndarray]:
    """Every start (x0, y0, θ0) as `robotd sim --plant hardware --seed seeds[j]` runs it.

    ``on_tick(t, ids, x, y, θ, i, out)`` sees the true poses of the robots still running after each tick's
    plant step (the sweep's stall and timeout bookkeeping). Returns arrays per start: ``end``
    (END_*; END_STALLED: the stall watchdog), ``fault`` (index into FAULTS), ``t`` (the tick it
    ended), ``x, y, th`` (at rest), ``minc`` (the smallest clearance of the true and the measured poses), ``refused``.
    """
    wall0 = time.perf_counter()
    p = plant or hardware_plant(cfg)
    why = unsupported(p)
    if why:
        raise ValueError(why)
    n = x0.size
    world, loop = cfg.world, cfg.loop
    clearance = BatchClearance(world)
    kin = Kinematics(**drive_kinematics_options(cfg.drive)) if p.quantise else None
    hw = BatchHardware(x0, y0, th0, kin, p.baud, p.lag_s, p.slip, drive_subtick(cfg.drive))
    mocap = (BatchMocap(seeds, p.noise_m, p.noise_deg, SpikeModel() if p.spikes else None)
             if p.mocap_rate_hz > 0 else None)
    gate = BatchGate(n, cfg.outliers) if (cfg.outliers is not None and mocap is not None) else None
    motion_p = cfg.motion if not p.ideal else replace(cfg.motion or MotionParams(), earn_s=0.0)
    motion = BatchMotion(n, motion_p, dt)
    capping = motion_p.enabled and motion_p.earn_s > 0
    # speed is earned: the speed probe, with the configured drive's kinematics as robotd sim gives them
    earned = (BatchEarned(n, motion, Kinematics(**drive_kinematics_options(cfg.drive)), world, limits)
              if capping else None)
    # the drive's link-stall budget, as robotd sim and the daemon's loop give it to the last line (#24)
    last = (BatchLastLine(clearance, n, limits.accel_max, 1.0 / loop.rate_hz, motion_p.lag_s, dt,
                          stall_s=drive_stall_budget(cfg.drive, p))
            if limits is not None else None)
    subtick = drive_subtick(cfg.drive)
    stall = None
    if loop.stall_window_s > 0:
        res = kin.resolution() if (kin is not None and not subtick) else None
        stall = BatchStall(n, cfg.goal, loop.stall_window_s, loop.stall_progress_m, loop.stall_progress_deg,
                           loop.pose_timeout_s,
                           resolution=None if res is None else (res["m_per_s_per_tick"], res["rad_per_s_per_tick"]))
    env = BatchEnvelope(clearance, limits, cfg.envelope_params()) if limits is not None else None
    field = BatchField(cfg.reference_field())
    ctls = _Controllers(lambda: BatchController(field, cfg.controller, env), cfg.controller.arrive_window_s)

    gid = np.arange(n)  # start id of each row still running
    started = np.zeros(n, bool)  # has computed a command (is in a controller group)
    has = np.zeros(n, bool)  # newest accepted pose (t, x, y, θ)
    lt, lx, ly, lth = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    pv, pw, p_at = np.zeros(n), np.zeros(n), np.zeros(n)
    moving = np.zeros(n, bool)
    minc = clearance(hw.x, hw.y)
    out = {"end": np.full(n, END_TIMEOUT, np.int8), "fault": np.zeros(n, np.int8), "t": np.zeros(n),
           "x": np.zeros(n), "y": np.zeros(n), "th": np.zeros(n), "minc": np.zeros(n),
           "refused": np.zeros(n, np.int64), "detail": np.full(n, "", dtype=object)}
    tails: list[dict[str, np.ndarray]] = []
    tail_ids: list[np.ndarray] = []
    tail_t: list[np.ndarray] = []
    frame = 0
    steps = int(round(duration_s / dt))
    t = 0.0

    def finish(rows: np.ndarray, t: float, end: int | np.ndarray, fault: int | np.ndarray = 0) -> None:
        nonlocal gid, has, lt, lx, ly, lth, pv, pw, p_at, moving, minc, started
        if rows.size == 0:
            return
        stop = rows[moving[rows]]
        hw.stop(stop, t)  # the sim's stop on the way out (wheels still moving)
        ids = gid[rows]
        out["end"][ids], out["fault"][ids], out["t"][ids], out["minc"][ids] = end, fault, t, minc[rows]
        if last is not None:
            out["refused"][ids] = last.refused[rows]
        tails.append(hw.take(rows))
        tail_ids.append(ids)
        tail_t.append(np.full(rows.size, t))
        keep = np.setdiff1d(np.arange(gid.size), rows)
        ctls.drop(ids[started[rows]])
        for obj in (hw, motion) + tuple(o for o in (mocap, gate, last, stall, earned) if o is not None):
            obj.keep(keep)
        gid, has, lt, lx, ly, lth = gid[keep], has[keep], lt[keep], lx[keep], ly[keep], lth[keep]
        pv, pw, p_at, moving, minc, started = pv[keep], pw[keep], p_at[keep], moving[keep], minc[keep], started[keep]

    for i in range(steps + 1):
        t = i * dt
        if gid.size == 0:
            break
        allr = np.arange(gid.size)
        # 1. the plant up to the tick: drive events before each frame, the frames through the gate
        while mocap is not None and frame / p.mocap_rate_hz <= t:
            tm = frame / p.mocap_rate_hz
            hw.run_until(allr, tm)
            hw.clock = np.maximum(hw.clock, tm)
            hw.advance(allr)
            mx, my, mth = mocap.measure(allr, hw.x, hw.y, hw.th)
            ok = gate.update(allr, tm, mx, my, mth) if gate is not None else np.ones(allr.size, bool)
            has |= ok
            lt[ok], lx[ok], ly[ok], lth[ok] = tm, mx[ok], my[ok], mth[ok]
            frame += 1
        hw.run_until(allr, t)
        hw.clock = np.maximum(hw.clock, t)
        hw.advance(allr)
        if on_tick is not None:
            on_tick(t, gid, hw.x, hw.y, hw.th, i, out)
        # 2. a collision of the true pose ends the run
        if i > 0:
            c = clearance(hw.x, hw.y)
            minc = np.minimum(minc, c)
            hit = np.flatnonzero(c <= 0.0)
            if hit.size:
                finish(hit, t, END_COLLIDED)
                allr = np.arange(gid.size)
                if gid.size == 0:
                    break
        if mocap is None:
            has[:] = True
            lt[:], lx[:], ly[:], lth[:] = t, hw.x, hw.y, hw.th
        # 3. the monitors, first verdict wins: hold (None below) or end
        motion.check(t, pv, pw, p_at, has, lt, lx, ly, lth)
        verdict = np.zeros(gid.size, np.int8)  # 0 none, 1 hold, 2 end
        ended_fault = np.zeros(gid.size, np.int8)
        if t > duration_s:  # the mission timeout
            verdict[:] = 2
        if earned is not None:  # the speed probe's verdict
            for r, detail in earned.check(np.flatnonzero(verdict == 0), t, pv, pw, p_at, has, lt, lx, ly, lth):
                verdict[r], ended_fault[r] = 2, 4
                out["detail"][gid[r]] = detail
        stalled = np.zeros(gid.size, bool)
        if stall is not None:
            j = np.flatnonzero((verdict == 0) & has)
            stalled[j] = stall.check(j, t, lt[j], lx[j], ly[j], lth[j], pv[j], pw[j])
            verdict[stalled] = 2
        first = (verdict == 0) & ~has
        verdict[first] = np.where(t > loop.startup_timeout_s, 2, 1)
        ended_fault[first & (verdict == 2)] = 1
        stale = (verdict == 0) & has & (t - lt > loop.pose_timeout_s)
        verdict[stale] = 1 if loop.resume_after_stale else 2
        ended_fault[stale & (verdict == 2)] = 3
        judge = np.flatnonzero(verdict == 0)
        if judge.size:
            cm = clearance(lx[judge], ly[judge])
            minc[judge] = np.minimum(minc[judge], cm)
            out_fs = judge[cm <= 0.0]
            verdict[out_fs] = 2
            ended_fault[out_fs] = 2
        # 4. the controller, limits, cap, last line, the drive
        new = np.flatnonzero((verdict == 0) & ~started)
        ctls.start(gid[new], t)
        started[new] = True
        rows, v, w, arrived = ctls.compute(gid, lx, ly, lth, t)
        use = verdict[rows] == 0  # computed on a held tick only to keep the group's window (see module doc)
        rows, v, w, arrived = rows[use], v[use], w[use], arrived[use]
        cmd_v, cmd_w = np.zeros(gid.size), np.zeros(gid.size)
        commanded = np.zeros(gid.size, bool)
        go = ~arrived
        r = rows[go]
        if r.size:
            vv, ww = v[go], w[go]
            if limits is not None:
                vv, ww = apply_limits(limits, vv, ww, pv[r], pw[r], dt)
            if earned is not None:  # speed is earned: the probe's step, or the cap after it (SpeedEarned.cap)
                vv, ww = earned.cap(r, t, vv, ww, pv, pw, p_at, has, lt, lx, ly, lth)
            ok = np.ones(r.size, bool)
            if last is not None:
                ok = ~last.command(r, lt[r], lx[r], ly[r], lth[r], vv, ww)
            rr = r[ok]
            cmd_v[rr], cmd_w[rr] = vv[ok], ww[ok]
            commanded[rr] = True
        send = np.flatnonzero(commanded)
        hw.request(send, t, cmd_v[send], cmd_w[send])
        halt = np.flatnonzero(~commanded & moving)
        hw.stop(halt, t)
        moving[send] = True
        moving[halt] = False
        changed = (cmd_v != pv) | (cmd_w != pw)
        pv, pw = cmd_v, cmd_w
        p_at = np.where(changed, t, p_at)
        # the runs that ended this tick: arrived, or ended by a monitor
        code = np.full(gid.size, -1, np.int8)
        code[verdict == 2] = np.where(ended_fault[verdict == 2] > 0, END_FAULT, END_TIMEOUT)
        code[stalled] = END_STALLED
        code[rows[arrived]] = END_ARRIVED
        done = np.flatnonzero(code >= 0)
        finish(done, t, code[done], ended_fault[done])
    if gid.size:
        finish(np.arange(gid.size), t, END_TIMEOUT)
    if tails:
        rest = hw.join(tails)
        ids, te = np.concatenate(tail_ids), np.concatenate(tail_t)
        rest.run_until(np.arange(ids.size), te + 1.0)  # the stops' characters reach the board
        x, y, th = rest.at_rest(p.latency_s + 12.0 * p.lag_s)
        out["x"][ids], out["y"][ids], out["th"][ids] = x, y, th
    out["wall_s"] = np.array(time.perf_counter() - wall0)
    return out



def hardware_result(cfg: Config, starts, params, progress=None, cps=None):  # noqa: ANN001, ANN201
    """`robotd sweep --plant hardware`: a SweepResult (robotd/offline/sweep.py) of every start, with the
    sweep's own classes on top of the sim's outcome (the critical-point stall and the timeout classes
    of the last window, judged on the true poses at the ticks) and each start's seed."""
    from robotd.offline import sweep as sw

    wall0 = time.perf_counter()
    n = len(starts)
    plant = hardware_plant(cfg)
    seeds = start_seeds(cfg, n, plant)
    cps = sw.spurious_critical_points(cfg) if cps is None else cps
    stall_r, stall_w = sw.stall_defaults(cfg, params)
    cpx = np.array([c.x for c in cps]).reshape(-1, 1)
    cpy = np.array([c.y for c in cps]).reshape(-1, 1)
    dt = params.dt
    steps = int(round(params.duration_s / dt))
    track_from = max(0, min(steps - 1, int(np.floor((params.duration_s - stall_w) / dt + 1e-9)) - 1))
    x, y = starts.x.astype(float), starts.y.astype(float)
    b = sw._Batch(np.arange(n), x.copy(), y.copy(), starts.theta.astype(float), np.zeros(n), np.zeros(n),
                  np.zeros(n), np.full(n, -1, np.int32), np.zeros(n), x.copy(), y.copy(), np.zeros(n), np.zeros(n))
    ended = {"n": 0}

    def on_tick(t, ids, px, py, pth, i, out) -> None:  # noqa: ANN001 — the tick's true poses
        if i > track_from:
            b.tail_turn[ids] += np.abs(sw.wrap(pth - b.th[ids]))
            b.tail_path[ids] += np.hypot(px - b.x[ids], py - b.y[ids])
            if cps:
                d2 = (px - cpx) ** 2 + (py - cpy) ** 2
                k = np.argmin(d2, axis=0)
                within = d2[k, np.arange(k.size)] <= stall_r * stall_r
                k = np.where(within, k, -1).astype(np.int32)
                b.near_since[ids] = np.where(k != b.near_cp[ids], t, b.near_since[ids])
                b.near_cp[ids] = k
        elif i == track_from:
            b.tail_x[ids], b.tail_y[ids] = px, py
        b.x[ids], b.y[ids], b.th[ids] = px, py, pth
        if progress is not None and (i % 25 == 0 or ids.size != ended["n"]):
            ended["n"] = ids.size
            done = np.setdiff1d(np.arange(n), ids)
            e = out["end"][done]
            counts = {"arrived": int(np.count_nonzero(e == END_ARRIVED)),
                      "collided": int(np.count_nonzero(e == END_COLLIDED)),
                      "stalled": int(np.count_nonzero(e == END_STALLED)), "timeout": 0,
                      "faulted": int(np.count_nonzero(e == END_FAULT))}
            progress(sw.Progress(t, params.duration_s, int(ids.size), counts))

    out = run_hardware_sweep(cfg, starts.x, starts.y, starts.theta, dt, params.duration_s, params.limits, seeds,
                             plant, on_tick)
    end = out["end"]
    outcome = np.full(n, sw.TIMEOUT, np.int8)
    outcome[end == END_ARRIVED] = sw.ARRIVED
    outcome[end == END_COLLIDED] = sw.COLLIDED
    outcome[end == END_FAULT] = sw.FAULTED
    outcome[end == END_STALLED] = sw.STALLED
    cp_of = np.full(n, -1, np.int32)
    tclass = np.full(n, -1, np.int8)
    late = np.flatnonzero((end == END_TIMEOUT) | (end == END_STALLED))
    t_end = out["t"]
    near = (b.near_cp >= 0) & (t_end - b.near_since >= stall_w - 1e-9)
    cp_of[late] = np.where(near[late], b.near_cp[late], -1)
    to = np.flatnonzero(end == END_TIMEOUT)
    outcome[to[near[to]]] = sw.STALLED  # by a critical point through the last window: the sweep's stall
    rest = to[~near[to]]
    if rest.size:
        sub = sw._Batch(rest, b.x[rest], b.y[rest], b.th[rest], b.pv[rest], b.pw[rest], b.minc[rest], b.near_cp[rest],
                        b.near_since[rest], b.tail_x[rest], b.tail_y[rest], b.tail_turn[rest], b.tail_path[rest])
        tclass[rest] = sw.classify_timeouts(cfg, sub)
    ended_by = np.array([""] * n, dtype=object)
    ended_by[end == END_STALLED] = "stall watchdog"
    for k in range(1, len(FAULTS)):
        ended_by[(end == END_FAULT) & (out["fault"] == k)] = FAULTS[k]
    probe = (end == END_FAULT) & (out["fault"] == 4)
    ended_by[probe] = out["detail"][probe]  # the probe's fault names the fields
    if progress is not None:
        progress(sw.Progress(float(t_end.max()) if n else 0.0, params.duration_s, 0,
                             {k: int(np.count_nonzero(outcome == j)) for j, k in enumerate(sw.OUTCOMES)}))
    g = cfg.goal
    pe = np.hypot(out["x"] - g.x, out["y"] - g.y)
    he = np.abs(np.degrees(sw.wrap(out["th"] - g.theta)))
    return sw.SweepResult(starts, outcome, t_end, out["x"], out["y"], out["th"], pe, he, out["minc"], cp_of, cps,
                          tclass, params, stall_r, stall_w, time.perf_counter() - wall0, steps,
                          seeds=seeds, ended_by=ended_by, refused=out["refused"])


__all__ = ["hardware_result", "run_hardware_sweep", "hardware_plant", "start_seeds", "unsupported", "FAULTS"]
