"""The batch twin of "speed is earned" (robotd/runtime/monitors/batch_earned.py) against the
single-robot monitors it stands for: per robot a MotionMonitor and a SpeedEarned fed every tick as
robotd/offline/sim.py feeds them, against one BatchMotion + BatchEarned fed the same ticks — the
command sent and the probe's verdict must be the same, tick by tick, on every path the probe can
take (trusted, trusted but fast → clipped, a fault naming fields, inconclusive → capped until the
windows agree, limits below the probe's steps → crawl)."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np

from robotd.config import loader
from robotd.config.plant import drive_kinematics_options
from robotd.control.limits import Limits
from robotd.plant.wheels import Kinematics
from robotd.runtime.adapters import PoseSample
from robotd.runtime.monitors.base import Tick
from robotd.runtime.monitors.batch_earned import CAPPED, CRAWL, DONE, BatchEarned
from robotd.runtime.monitors.batch_motion import BatchMotion
from robotd.runtime.monitors.earned import SpeedEarned
from robotd.runtime.monitors.motion import MotionMonitor, MotionParams

LAB = Path(__file__).resolve().parent.parent / "configs" / "lab-s3.yaml"
DT, LAG = 0.01, 0.15
# per robot: (forward gain, turn gain, the controller's (v, ω), poses from this time)
ROBOTS = [(1.0, 1.0, (0.4, 0.8), 0.0),  # right: trusted
          (1.08, 1.0, (0.5, -0.6), 0.0),  # 8 % fast, within the wheel tolerance: trusted, |v| clipped
          (1.0, -1.0, (0.3, 0.5), 0.0),  # turns the wrong way: the probe's fault
          (1.0, 1.0, (0.3, 0.9), 1.2),  # no poses during the probe: inconclusive, capped until the windows agree
          (1.0, 1.0, (-0.3, 0.4), 0.0)]  # the controller wants to back up: the probe's step goes backward


def run(limits: Limits) -> tuple[list, list]:
    cfg = loader.load(LAB)
    kin = Kinematics(**drive_kinematics_options(cfg.drive))
    mp = MotionParams(lag_s=LAG)
    n = len(ROBOTS)
    rng = random.Random(3)
    mons = [MotionMonitor(mp, kin) for _ in range(n)]
    probes = [SpeedEarned(m, cfg.world, limits) for m in mons]
    bm = BatchMotion(n, mp, DT)
    be = BatchEarned(n, bm, kin, cfg.world, limits)
    x, y, th = np.full(n, -0.2), np.linspace(-0.6, 0.6, n), np.zeros(n)  # the middle of the room, facing +x
    tv, tw = np.zeros(n), np.zeros(n)  # the true body speeds (a first-order lag of gain × command)
    pv, pw, p_at = np.zeros(n), np.zeros(n), np.zeros(n)
    ended = np.zeros(n, bool)
    faults, phases = [], []
    a = 1.0 - math.exp(-DT / LAG)
    for i in range(300):
        t = i * DT
        if i:
            tv += a * (np.array([r[0] for r in ROBOTS]) * pv - tv)
            tw += a * (np.array([r[1] for r in ROBOTS]) * pw - tw)
            x, y = x + tv * np.cos(th) * DT, y + tv * np.sin(th) * DT
            th = th + tw * DT
        has = np.array([t >= r[3] for r in ROBOTS])
        lx = x + np.array([rng.gauss(0, 1e-3) for _ in range(n)])
        ly = y + np.array([rng.gauss(0, 1e-3) for _ in range(n)])
        lth = th + np.array([rng.gauss(0, 0.005) for _ in range(n)])
        lt = np.full(n, t)
        live = np.flatnonzero(~ended)
        bm.check(t, pv, pw, p_at, has, lt, lx, ly, lth)
        got = dict(be.check(live, t, pv, pw, p_at, has, lt, lx, ly, lth))
        want_v, want_w = np.zeros(n), np.zeros(n)
        lim_v, lim_w = np.zeros(n), np.zeros(n)
        for j in live.tolist():
            pose = PoseSample(t, float(lx[j]), float(ly[j]), float(lth[j])) if has[j] else None
            tick = Tick(t, t, pose, (float(pv[j]), float(pw[j])), float(p_at[j]))
            assert mons[j].check(tick) is None  # the windowed fault is not modelled: none must trip here
            verdict = probes[j].check(tick)
            assert (verdict is not None) == (j in got), (i, j)
            if verdict is not None:
                assert got[j] == verdict.detail
                faults.append((j, verdict.detail))
                ended[j] = True
                continue
            lim_v[j], lim_w[j] = limits.apply(*ROBOTS[j][2], float(pv[j]), float(pw[j]), DT)
            want_v[j], want_w[j] = probes[j].cap(tick, lim_v[j], lim_w[j])
        go = np.flatnonzero(~ended)
        bv, bw = be.cap(go, t, lim_v[go], lim_w[go], pv, pw, p_at, has, lt, lx, ly, lth)
        np.testing.assert_allclose(bv, want_v[go], rtol=0, atol=1e-12, err_msg=f"tick {i}")
        np.testing.assert_allclose(bw, want_w[go], rtol=0, atol=1e-12, err_msg=f"tick {i}")
        cmd_v, cmd_w = np.zeros(n), np.zeros(n)
        cmd_v[go], cmd_w[go] = want_v[go], want_w[go]
        p_at = np.where((cmd_v != pv) | (cmd_w != pw), t, p_at)
        pv, pw = cmd_v, cmd_w
        phases.append(be.phase.copy())
    return faults, phases, be.gain


def test_the_batch_probe_is_the_single_robot_probe_on_every_path():
    faults, phases, gain = run(Limits(v_max=0.25))  # low enough for the capped wiring bound to bite
    assert gain[1] > 1.03 and (gain[[0, 4]] == 1.0).all()  # the fast drive is clipped
    assert [j for j, _ in faults] == [2] and "drive.left_channel" in faults[0][1]
    seen = np.array(phases)
    assert (seen[-1, [0, 1, 4]] == DONE).all()
    assert (seen[:, 3] == CAPPED).any() and seen[-1, 3] == DONE  # capped, then the windows lifted it


def test_limits_below_the_probes_steps_crawl_as_the_single_robot_monitor_does():
    faults, phases, _ = run(Limits(v_max=0.02, omega_max=0.2))
    assert not faults and (np.array(phases)[1:] == CRAWL).all()  # no probe: every robot crawls from its first command
