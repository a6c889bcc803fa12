"""Speed is earned, on every mis-configured drive: the 8 signed wirings of the two channels × the
true wheel diameter and track multiplier off by 0.5×–2× from the configured ones, from the lab
start and from a start facing the table, on the hardware-like plant of `robotd sim --plant hardware`
(the board's channel ticks computed with the configured kinematics, turned into motion with the
true ones: what `robotd mock-firmware --left-channel … --wheel-diameter …` does on the HIL path).

For each case: how far the true robot moved before its wheels stopped (at rest), its peak true
speed, and whether the fault names exactly the drive fields that differ. A correctly configured
drive must arrive instead.

``--plant hil`` runs the plant as `robotd mock-firmware` does by default (no actuator lag, no skid
slip); the default ``hardware`` has the hardware-like plant's 0.15 s lag and 30 % turn-rate slip.
Slip and the track multiplier are the same thing to a pose stream (both scale the turn rate), and
the monitor must accept a correctly configured robot turning 30 % slower than modelled, so a track
multiplier off by a factor the slip hides cannot be named: ``named_detectable`` counts the cases
named exactly when the track is counted as differing only where the turn rate it gives, slip
included, is outside the monitor's TRACK_RANGE.

    python bench/bench_wiring.py [--quick] [--plant hardware|hil] [--json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robotd import config  # noqa: E402
from robotd.config.plant import HARDWARE  # noqa: E402
from robotd.control.world import Pose  # noqa: E402
from robotd.offline.sim import simulate  # noqa: E402
from robotd.plant.wheels import Kinematics  # noqa: E402
from robotd.runtime.monitors.motion import TRACK_RANGE  # noqa: E402

STARTS = {"lab": Pose.from_deg(-1.0018, -1.0158, 11.0), "facing_table": Pose.from_deg(0.6 + 0.75, -0.1, 180.0)}
WIRINGS = list(itertools.product((1, 2), (1, -1), (1, -1)))  # (left_channel, sign_1, sign_2)
SCALES = (0.5, 0.75, 1.0, 1.5, 2.0)


PLANTS = {"hardware": HARDWARE, "hil": replace(HARDWARE, lag_s=0.0, slip=0.0)}


def case(cfg, start: Pose, wiring: tuple[int, int, int], wheel_k: float, track_k: float, seed: int = 1,
         plant: str = "hardware") -> dict:
    conf = Kinematics()  # the config's drive section: the defaults
    true = replace(conf, left_channel=wiring[0], sign_1=wiring[1], sign_2=wiring[2],
                   wheel_diameter_m=conf.wheel_diameter_m * wheel_k, track_multiplier=conf.track_multiplier * track_k)
    res = simulate(cfg.world, cfg.goal, start, cfg.make_controller(), cfg.sim.dt, 30.0, limits=cfg.limits,
                   plant=replace(PLANTS[plant], seed=seed), kinematics=true, configured=conf, gate=cfg.outliers,
                   loop=cfg.loop, motion=cfg.motion)
    tr = res.trajectory
    moved = math.hypot(res.final.x - start.x, res.final.y - start.y)
    peak = max((math.hypot(tr.x[i + 1] - tr.x[i], tr.y[i + 1] - tr.y[i]) / (tr.t[i + 1] - tr.t[i])
                for i in range(len(tr.t) - 1) if tr.t[i + 1] > tr.t[i]), default=0.0)
    differ = {f"drive.{n}" for n, a, b in (("left_channel", true.left_channel, conf.left_channel),
                                           ("sign_1", true.sign_1, conf.sign_1), ("sign_2", true.sign_2, conf.sign_2))
              if a != b}
    if wheel_k != 1.0:
        differ.add("drive.wheel_diameter_m")
    if track_k != 1.0:
        differ.add("drive.track_multiplier")
    # the track multiplier as the poses show it (the plant's slip included), over the configured one
    turn = track_k / (1.0 - PLANTS[plant].slip)
    detectable = set(differ)
    lo, hi = TRACK_RANGE
    if lo <= turn <= hi:
        detectable.discard("drive.track_multiplier")
    else:
        detectable.add("drive.track_multiplier")
    named = {f for f in ("drive.left_channel", "drive.sign_1", "drive.sign_2", "drive.wheel_diameter_m",
                         "drive.track_multiplier") if f in res.detail}
    return {"wiring": wiring, "wheel": wheel_k, "track": track_k, "reason": res.reason, "moved_m": moved,
            "peak_mps": peak, "differ": sorted(differ), "named": sorted(named), "exact": named == differ,
            "detectable": sorted(detectable), "exact_detectable": named == detectable,
            "detail": res.detail, "min_clearance_m": res.min_clearance_m}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="scales 0.5, 1, 2 only")
    ap.add_argument("--plant", choices=sorted(PLANTS), default="hardware")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cfg = config.load(ROOT / "configs" / "lab-s3.yaml")
    scales = (0.5, 1.0, 2.0) if a.quick else SCALES
    rows, t0 = [], time.perf_counter()
    for (name, start), wiring, wk, tk in itertools.product(STARTS.items(), WIRINGS, scales, scales):
        if wk * tk == 1.0 and wk == 1.0 and wiring == (1, 1, -1):
            r = case(cfg, start, wiring, wk, tk, plant=a.plant)
            r.update(start=name, correct=True)
        else:
            r = case(cfg, start, wiring, wk, tk, plant=a.plant)
            r.update(start=name, correct=False)
        rows.append(r)
    bad = [r for r in rows if not r["correct"]]
    good = [r for r in rows if r["correct"]]
    out = {
        "plant": a.plant, "cases": len(rows), "wall_s": time.perf_counter() - t0,
        "miswired": {"n": len(bad), "faulted": sum(r["reason"] == "fault" for r in bad),
                     "moved_max_m": max(r["moved_m"] for r in bad), "peak_max_mps": max(r["peak_mps"] for r in bad),
                     "moved_ge_5cm": sum(r["moved_m"] >= 0.05 for r in bad),
                     "named_exactly": sum(r["exact"] for r in bad),
                     "named_detectable": sum(r["exact_detectable"] for r in bad),
                     "collided": sum("collision" in r["detail"] or "outside free space" in r["detail"] for r in bad)},
        "correct": [{k: r[k] for k in ("start", "reason", "moved_m", "peak_mps")} for r in good],
        "v_max": cfg.limits.v_max,
    }
    if a.json:
        out["rows"] = rows
        print(json.dumps(out, indent=1))
        return
    print(json.dumps(out, indent=1))
    for r in bad:
        if not r["exact_detectable"] or r["moved_m"] >= 0.05 or r["reason"] != "fault":
            print(f"{r['start']:12s} wiring {r['wiring']} wheel {r['wheel']:g} track {r['track']:g}: {r['reason']} "
                  f"moved {100 * r['moved_m']:.1f} cm peak {r['peak_mps']:.2f} m/s differ {r['differ']} named "
                  f"{r['named']} | {r['detail'][:160]}")


if __name__ == "__main__":
    main()
