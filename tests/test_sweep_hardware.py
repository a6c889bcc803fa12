"""`robotd sweep --plant hardware` against `robotd sim --plant hardware`, start by start, and each
batch twin it is made of against the single-robot code it mirrors (random streams, mocap frames,
outlier gate, drive and robot, last line, stall watchdog, speed earning).

The full figure — 100 seeded lab-s3 starts — is `python bench/bench_sweep.py --agree 100`; here a
slice of them chosen to cover every way a run ends (arrived, stalled by the watchdog, a measured
pose outside free space) and a start whose commands the last line refuses.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import robotd

from robotd.config import loader
from robotd.control.world import Pose
from robotd.offline.sim import simulate_config
from robotd.offline.sweep import OUTCOMES, SweepParams, run_sweep, why
from robotd.offline.sweep_clearance import BatchClearance, polyline_distance
from robotd.offline.sweep_hardware import END_ARRIVED, hardware_plant, run_hardware_sweep, start_seeds
from robotd.offline.sweep_starts import Starts, make_starts
from robotd.plant.batch_drive import BatchHardware
from robotd.plant.batch_mocap import BatchMocap
from robotd.plant.batch_random import BatchRandom
from robotd.plant.drive import DriveModel
from robotd.plant.mocap import Mocap, SpikeModel
from robotd.plant.robot import BaseModel, SimRobot, SimulatedTime
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import PoseSample
from robotd.runtime.batch_outliers import BatchGate
from robotd.runtime.monitors.base import Tick
from robotd.runtime.monitors.batch_last_line import BatchLastLine
from robotd.runtime.monitors.batch_stall import BatchStall
from robotd.runtime.monitors.last_line import LastLine
from robotd.runtime.monitors.stall import Stall
from robotd.runtime.outliers import GateParams, OutlierGate

ROOT = Path(__file__).resolve().parent.parent
LAB = ROOT / "configs" / "lab-s3.yaml"
# of make_starts(lab-s3, n=100, seed=1): 82 is stopped by the stall watchdog by a wall, the rest arrive
# but 97: its measured pose left free space (a fault) after the last line refused 44 commands until the
# last line held each command through the drive's link-stall budget (#24); now it refuses 134 and the
# stall watchdog stops it by the wall, in free space. No start of these 100 faults any more.
# Since the speed probe (#24) all 100 arrive (82 and 97 after 10 and 29 refusals), so the slice takes
# two of the 100 near-wall starts that follow them (near_wall=100: the first 100 are unchanged):
# 108's measured pose is outside free space at 0.16 s (a fault), 117 is stopped by the stall watchdog
# by the wall after 50 refusals.
SLICE = [0, 3, 82, 97, 108, 117]
NEAR_WALL = 100


def test_batch_random_is_cpythons_stream_draw_for_draw():
    seeds = [0, 1, 7, 2**32 + 5, 2**40 + 3]
    b, rs = BatchRandom(np.array(seeds)), [random.Random(s) for s in seeds]
    idx = np.arange(len(seeds))
    pick = random.Random(9)
    for _ in range(3000):  # a mix of draws on varying subsets, past several refills of the block
        sub = np.array(sorted(pick.sample(range(len(seeds)), pick.randint(1, len(seeds)))))
        k = pick.randrange(5)
        if k == 0:
            got, want = b.random(sub), [rs[j].random() for j in sub]
        elif k == 1:
            got, want = b.gauss(sub, 0.0, 2.0), [rs[j].gauss(0.0, 2.0) for j in sub]
        elif k == 2:
            got, want = b.randint(sub, 1, 3), [rs[j].randint(1, 3) for j in sub]
        elif k == 3:
            got, want = b.choice(sub, (-1, 1)), [rs[j].choice((-1, 1)) for j in sub]
        else:
            got, want = b.uniform(sub, -3.0, 3.0), [rs[j].uniform(-3.0, 3.0) for j in sub]
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
    assert idx.size == 5


def test_batch_mocap_frames_are_the_scalar_mocaps():
    seeds = list(range(30))
    truth = [(0.1 * j, -0.2, 0.3) for j in seeds]
    ms = [Mocap((lambda j=j: truth[j]), 0.001, 0.3, SpikeModel(), s) for j, s in enumerate(seeds)]
    b = BatchMocap(np.array(seeds), 0.001, 0.3, SpikeModel())
    x, y, th = np.array([t[0] for t in truth]), np.full(30, -0.2), np.full(30, 0.3)
    spiked = 0
    for _ in range(2000):
        got = b.measure(np.arange(30), x, y, th)
        want = np.array([m.measure()[:3] for m in ms])
        for k in range(3):
            np.testing.assert_allclose(got[k], want[:, k], rtol=0, atol=1e-12)
    spiked = sum(m.spiked for m in ms)
    assert spiked > 30 * 10  # the start-up bursts and later spikes were all exercised


def test_batch_gate_makes_the_scalar_gates_decisions_on_hostile_frames():
    rng, n = random.Random(3), 50
    gates, b = [OutlierGate(GateParams()) for _ in range(n)], BatchGate(n)
    x, th = np.zeros(n), np.zeros(n)
    accepted = 0
    for f in range(3000):
        t = f * 0.01
        x += np.array([rng.gauss(0, 0.004) for _ in range(n)])
        th += np.array([rng.gauss(0, 0.02) for _ in range(n)])
        mx = x + np.array([rng.uniform(0.2, 2) if rng.random() < 0.05 else 0.0 for _ in range(n)])
        mth = th + np.array([rng.uniform(-3, 3) if rng.random() < 0.03 else 0.0 for _ in range(n)])
        if f % 500 == 0:
            x += np.where(np.arange(n) % 2 == 0, 1.0, 0.0)  # carried away: rival tracks, re-acquired
        got = b.update(np.arange(n), t, mx, np.zeros(n), mth)
        want = [g.update(PoseSample(t, float(mx[j]), 0.0, float(mth[j]))) is not None for j, g in enumerate(gates)]
        assert got.tolist() == want, f
        accepted += int(got.sum())
    assert sum(g.reacquired for g in gates) > 0 and accepted < n * 3000


def test_batch_drive_and_robot_follow_the_scalar_models_event_for_event():
    n, kin, rng = 12, Kinematics(), random.Random(1)
    sims = []
    for j in range(n):
        c = SimulatedTime()
        r = SimRobot(c, 0.1 * j, 0.0, 0.2, BaseModel(0.15, 0.3, 0.0))
        sims.append((c, r, DriveModel(r, c, kin, 19200, subtick=j % 3 != 0)))
    # the batch cannot mix sub-tick and plain drives: two batches
    parts = {True: np.array([j for j in range(n) if j % 3 != 0]), False: np.array([j for j in range(n) if j % 3 == 0])}
    bs = {k: BatchHardware(0.1 * idx, np.zeros(idx.size), np.full(idx.size, 0.2), kin, 19200, 0.15, 0.3, subtick=k)
          for k, idx in parts.items()}
    for i in range(500):
        t = i * 0.01
        for c, _, d in sims:
            while (td := d.next_event()) is not None and td <= t:
                d.run_until(td)
            c.t = max(c.t, t)
        want = np.array([r.pose() for _, r, _ in sims])
        v = np.array([rng.uniform(-0.5, 0.5) for _ in range(n)])
        w = np.array([rng.uniform(-3, 3) * (rng.random() < 0.7) for _ in range(n)])
        stop = np.array([rng.random() < 0.05 for _ in range(n)])
        for k, idx in parts.items():
            b = bs[k]
            rows = np.arange(idx.size)
            b.run_until(rows, t)
            b.clock = np.maximum(b.clock, t)
            b.advance(rows)
            np.testing.assert_allclose(np.c_[b.x, b.y, b.th], want[idx], rtol=0, atol=1e-12)
            s = stop[idx]
            b.stop(rows[s], t)
            b.request(rows[~s], t, v[idx][~s], w[idx][~s])
        for j, (_, _, d) in enumerate(sims):
            d.stop(t) if stop[j] else d.request(t, float(v[j]), float(w[j]))


def test_near_segments_give_the_full_polylines_distance():
    cfg = loader.load(LAB)
    bc = BatchClearance(cfg.world)
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = cfg.world.bbox()
    x, y = rng.uniform(x0, x1, 40_000), rng.uniform(y0, y1, 40_000)
    (shape, _), near = bc.supers[0], bc.near[0]
    d, known = near.distance(x, y)
    assert known.sum() > 5000
    assert np.array_equal(d[known], polyline_distance(shape, x[known], y[known]))


def test_batch_last_line_refuses_what_the_last_line_refuses():
    cfg = loader.load(LAB)
    world, lim = cfg.world, cfg.limits
    rng = random.Random(5)
    pts = []
    while len(pts) < 1500:  # near the walls and the table, where it matters
        x, y = rng.uniform(-2, 2), rng.uniform(-1.5, 1.5)
        if 0.0 < world.clearance(x, y) < 0.25:
            pts.append((x, y, rng.uniform(-math.pi, math.pi), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)))
    a = np.array(pts)
    b = BatchLastLine(BatchClearance(world), len(pts), lim.accel_max, 0.01, 0.15, 0.01)
    got = b.leaves(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])
    ll = LastLine(world, lim.accel_max, 0.01, 0.15)
    want = np.array([ll.leaves_free_space(*p) is not None for p in pts])
    assert 100 < want.sum() < len(pts) - 100
    assert np.count_nonzero(got != want) <= 2, np.flatnonzero(got != want)  # a graze at the interpolated clearance


def test_batch_stall_ends_where_the_stall_watchdog_ends():
    cfg = loader.load(LAB)
    g = cfg.goal
    rng = random.Random(2)
    n = 12
    scal = [Stall(g, 1.0, 0.002, 0.5, 0.1) for _ in range(n)]
    b = BatchStall(n, g, 1.0, 0.002, 0.5, 0.1)
    x = np.array([rng.uniform(-1, 1) for _ in range(n)])
    speed = np.array([0.02 * (j % 4) for j in range(n)])  # some crawl towards the goal, some stand
    ended = np.zeros(n, bool)
    for i in range(600):
        t = i * 0.01
        x = x + speed * 0.01 * np.sign(g.x - x)
        px = x + np.array([rng.gauss(0, 0.001) for _ in range(n)])
        pt = np.full(n, t - 0.01 * (i % 7 == 0) * 15)  # now and then a stale pose
        live = np.flatnonzero(~ended)
        got = b.check(live, t, pt[live], px[live], np.full(live.size, g.y), np.full(live.size, g.theta + 0.3),
                      np.zeros(live.size), np.zeros(live.size))
        want = [scal[j].check(Tick(t, t, PoseSample(float(pt[j]), float(px[j]), g.y, g.theta + 0.3), (0.0, 0.0)))
                is not None for j in live]
        assert got.tolist() == want, i
        ended[live[got]] = True
    assert 0 < ended.sum() < n


@pytest.fixture(scope="module")
def lab_slice():
    cfg = loader.load(LAB)
    s = make_starts(cfg.world, n=100, seed=1, near_wall=NEAR_WALL)
    sel = np.array(SLICE)
    starts = Starts(s.x[sel], s.y[sel], s.theta_deg[sel], np.arange(sel.size))
    plant = hardware_plant(cfg)
    seeds = start_seeds(cfg, 100 + NEAR_WALL, plant)[sel]  # each keeps its seed from the whole sample
    out = run_hardware_sweep(cfg, starts.x, starts.y, starts.theta, cfg.sim.dt, cfg.sim.duration_s, cfg.limits,
                             seeds, plant)
    return cfg, starts, seeds, plant, out


@pytest.mark.parametrize("k", range(len(SLICE)))
def test_sweep_agrees_with_robotd_sim_plant_hardware_start_by_start(lab_slice, k):
    cfg, starts, seeds, plant, out = lab_slice
    sim = simulate_config(cfg, plant, start=Pose(float(starts.x[k]), float(starts.y[k]), float(starts.theta[k])),
                          seed=int(seeds[k]))
    reason = {0: "arrived", 1: "fault", 2: "fault", 3: "timeout", 4: "stalled"}[int(out["end"][k])]
    assert reason == sim.reason
    assert math.hypot(out["x"][k] - sim.final.x, out["y"][k] - sim.final.y) <= 0.01
    assert math.degrees(abs(math.remainder(out["th"][k] - sim.final.theta, 2 * math.pi))) <= 1.0
    assert out["t"][k] == pytest.approx(sim.duration_s, rel=0.05)
    assert out["refused"][k] == sim.refused
    assert out["minc"][k] == pytest.approx(sim.min_clearance_m, abs=1e-3)


def test_the_slice_covers_every_way_a_run_ends(lab_slice):
    out = lab_slice[4]
    assert {0, 2, 4} <= set(out["end"].tolist()) and (out["end"] == END_ARRIVED).sum() >= 2
    assert out["refused"].max() > 0


def test_sweep_command_on_the_hardware_plant_lists_reruns_with_their_seeds(tmp_path):
    res = robotd("sweep", str(LAB), "--plant", "hardware", "--starts", "3", "--duration", "1", "--json",
                 "--no-plot", "--quiet", "--out-dir", str(tmp_path))
    assert res.returncode == 1, res.stderr  # none arrives in 1 s
    out = json.loads(res.stdout)
    assert out["settings"]["plant"] == "hardware" and sum(out["counts"].values()) == 3
    rerun = out["non_arrivals"][0]["rerun"]
    assert "--plant hardware --seed " in rerun
    j = out["non_arrivals"][0]["index"]
    assert rerun.endswith(f"--seed {j}")  # sim.seed 0 + the start's index


def test_a_plant_the_sweep_cannot_model_is_refused_in_one_line(tmp_path):
    raw = yaml.safe_load(LAB.read_text(encoding="utf-8"))
    raw["plant"] = {"latency_s": 0.02}
    cfg = tmp_path / "lat.yaml"
    cfg.write_text(yaml.safe_dump(raw), encoding="utf-8")
    res = robotd("sweep", str(cfg), "--plant", "hardware", "--starts", "2", "--quiet", "--out-dir", str(tmp_path))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "plant.latency_s" in lines[0] and "Traceback" not in res.stderr


def test_run_sweep_on_the_hardware_plant_explains_every_start_that_did_not_arrive(lab_slice):
    cfg, starts, *_ = lab_slice
    r = run_sweep(cfg, starts, SweepParams(dt=cfg.sim.dt, duration_s=3.0, limits=cfg.limits, plant="hardware"))
    assert r.seeds.tolist() == list(range(len(SLICE)))  # sim.seed + the start's index
    names = [OUTCOMES[int(k)] for k in r.outcome]
    assert "arrived" not in names  # none arrives in 3 s
    whys = [why(r, j) for j in range(len(starts))]
    assert all(whys), whys  # a timeout class, the stall watchdog or the fault
    assert {"faulted", "stalled"} & set(names) or "blocked" in whys
