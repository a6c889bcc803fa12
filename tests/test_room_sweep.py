"""`robotd sweep --room` (robotd/offline/sweep_room.py): the batch twins of the peer maths against
the scalar code, a small seeded slice of random swaps, the replay config and the CLI's refusals."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.config import loader
from robotd.control.batch_peers import batch_field_discs, batch_peer_derivs
from robotd.control.peers import PassRule, PeerDisc, field_discs, with_peers
from robotd.control.world import Pose
from robotd.offline.sweep_room import ARRIVED, ROBOT, WALL, RoomSweepParams, run_room_sweep, set_config, summary

ROOM = loader.load("configs/lab-s3-room.yaml")
coord = st.floats(-2, 2, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord, st.lists(st.tuples(coord, coord, st.floats(0.1, 0.8)), min_size=1, max_size=4),
       st.booleans())
def test_batch_field_discs_are_the_scalar_ones(x, y, gx, gy, peers, yields):
    rule = PassRule()
    discs = [PeerDisc(cx, cy, r, "r0" if yields else "r9") for cx, cy, r in peers]
    want = field_discs(x, y, gx, gy, "r5", discs, rule)
    a = np.array
    cx, cy, r, m = batch_field_discs(a([x]), a([y]), a([gx]), a([gy]), a([[p[0] for p in peers]]),
                                     a([[p[1] for p in peers]]), a([[p[2] for p in peers]]),
                                     a([[yields] * len(peers)]), rule)
    got = [(cx[0, k], cy[0, k], r[0, k]) for k in range(len(peers)) if m[0, k]]
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g == pytest.approx((w.x, w.y, w.radius), rel=1e-12, abs=1e-12)


def test_batch_potential_with_per_row_goals_and_peers_is_the_scalar_one():
    rng = np.random.default_rng(3)
    P0 = ROOM.world.potential(ROOM.goal, ROOM.kappa, ROOM.lam, ROOM.rho0)
    goals = [(1.2, -0.85), (-1.3, 0.55), (0.9, 1.0)]
    xs, ys = np.array([-1.0, 0.8, -0.5]), np.array([0.4, 0.3, -1.0])
    cx, cy = rng.uniform(-1.5, 1.5, (3, 2)), rng.uniform(-1.1, 1.1, (3, 2))
    cx[:, 0], cy[:, 0] = [0.9, -1.5, 1.5], [-0.2, -0.6, 0.2]
    r = np.full((3, 2), 0.3)
    mask = np.array([[True, False], [True, True], [True, True]])
    gx, gy = np.array([g[0] for g in goals]), np.array([g[1] for g in goals])
    got = batch_peer_derivs(P0, xs, ys, gx, gy, cx, cy, r, mask)
    for i, g in enumerate(goals):
        Pg = ROOM.world.potential(Pose(g[0], g[1], 0.0), ROOM.kappa, ROOM.lam, ROOM.rho0)
        discs = [PeerDisc(cx[i, k], cy[i, k], r[i, k]) for k in range(2) if mask[i, k]]
        want = with_peers(Pg, discs).derivs(float(xs[i]), float(ys[i]))
        assert [float(c[i]) for c in got] == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_a_seeded_slice_of_two_robot_swaps():
    r = run_room_sweep(ROOM, RoomSweepParams(robots=2, sets=8, seed=7, duration_s=30.0))
    assert not (r.outcome == ROBOT).any() and not (r.outcome == WALL).any()
    assert (r.min_separation_m > 0.0).all()
    arrived = (r.outcome == ARRIVED).all(axis=1)
    # 30 s is short for a swap round the table: a set still on its way is a timeout, nothing worse
    assert arrived.sum() >= 6 and r.counts()["timeout"] == 8 - arrived.sum(), r.counts()
    assert r.position_error_m[arrived].max() <= 0.01 and r.heading_error_deg[arrived].max() <= 1.0
    # every set is a swap: each goal is another robot's start
    assert np.allclose(np.sort(r.goals[:, :, 0], axis=1), np.sort(r.starts[:, :, 0], axis=1))
    raw = set_config(ROOM, r, 0)
    cfg = loader.parse(raw, "replay.yaml")  # the replay config is a valid room config
    assert cfg.room.ids == ("r2",) and cfg.start.x == pytest.approx(r.starts[0, 0, 0], abs=1e-6)
    s = summary(ROOM, r, None, "lab-s3-room")
    assert s["robot_robot_contacts"] == 0 and s["sets"] == 8


@pytest.mark.parametrize("args, field", [(["--room", "1"], "--room"), (["--room", "3", "--sets", "0"], "--sets"),
                                         (["--room", "2", "--plant", "warp"], "--plant"),
                                         (["--room", "2", "--plant", "hardware"], "--plant")])
def test_cli_refuses_bad_room_options(args, field, tmp_path):
    r = subprocess.run([sys.executable, "-m", "robotd", "sweep", "configs/lab-s3-room.yaml", *args, "--json",
                        "--out-dir", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert json.loads(r.stdout)["problems"][0]["field"] == field
    assert "Traceback" not in r.stderr
