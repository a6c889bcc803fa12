"""A seeded slice of bench/bench_wiring.py's grid (8 wirings × true wheel diameter and track
multiplier 0.5×–2× × the lab start and a start facing the table, on the hardware-like plant):
every mis-configured drive is stopped within 5 cm, never above limits.v_max, and the fault names
exactly the fields that differ (the track counted as differing where the turn rate it gives,
the plant's skid slip included, is outside what the monitor must accept — see the bench)."""

from __future__ import annotations

import itertools
import random
import sys

import pytest
from helpers import ROOT

sys.path.insert(0, str(ROOT / "bench"))
import bench_wiring  # noqa: E402 — the bench's own case runner, so test and bench measure the same thing

from robotd import config  # noqa: E402
from robotd.config.plant import HARDWARE  # noqa: E402
from robotd.runtime.monitors.motion import TRACK_RANGE  # noqa: E402

GRID = [(s, w, wk, tk) for s, w, wk, tk in itertools.product(bench_wiring.STARTS, bench_wiring.WIRINGS,
                                                               bench_wiring.SCALES, bench_wiring.SCALES)
        if (w, wk, tk) != ((1, 1, -1), 1.0, 1.0)]
SLICE = random.Random(24).sample(GRID, 14)


@pytest.fixture(scope="module")
def cfg():
    return config.load(ROOT / "configs" / "lab-s3.yaml")


@pytest.mark.parametrize("start,wiring,wheel,track", SLICE, ids=[f"{s}-{w}-{wk}-{tk}" for s, w, wk, tk in SLICE])
def test_a_misconfigured_drive_is_stopped_and_named(cfg, start, wiring, wheel, track):
    r = bench_wiring.case(cfg, bench_wiring.STARTS[start], wiring, wheel, track, seed=3)
    assert r["peak_mps"] <= cfg.limits.v_max, r
    lo, hi = TRACK_RANGE
    turn = track / (1.0 - HARDWARE.slip)  # the track multiplier as the poses show it, over the configured
    if min(abs(turn / lo - 1.0), abs(turn / hi - 1.0)) < 0.1:
        # within 10 % of the monitor's range edge the probe's ~5 % error decides whether the track is
        # named (the bench counts these too): here only that the drive was stopped in time
        assert r["reason"] == "fault" and r["moved_m"] < 0.05, r
        return
    if r["detectable"]:
        assert r["reason"] == "fault" and r["exact_detectable"], (r["named"], r["detectable"], r["detail"])
        assert r["moved_m"] < 0.05, r
    else:  # only a track the slip hides: the robot turns as the config says, and arrives
        assert r["reason"] == "arrived", r
