"""The hardware path in simulation: seeded random starts in a config's room (random free positions
and headings), each run by `robotd sim`'s hardware-like plant (drive ticks with sub-tick commands
at the serial line's rate, lag, slip, mocap noise and spikes through the outlier gate, the
daemon's limits and monitors). Reports what issue #11 asks for.

    python bench/bench_hwpath.py                                  # 200 starts, lab-s3, hardware plant
    python bench/bench_hwpath.py --starts 20                      # a short run
    python bench/bench_hwpath.py --set controller.arrival.final_radius_m=0   # without the final approach
    python bench/bench_hwpath.py --set field.<option>=<value> --json        # another field, for comparison

Heading and position errors are the true (simulated) robot's at rest, not the measured ones.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from dataclasses import replace
from pathlib import Path

import yaml

from robotd.config import loader as config
from robotd.config.plant import with_preset
from robotd.offline.sim import simulate_config
from robotd.offline.worldgen import random_free_pose

ROOT = Path(__file__).resolve().parent.parent


def pct(v: list[float], q: float) -> float:
    if not v:
        return math.nan
    v = sorted(v)
    return v[min(len(v) - 1, int(math.ceil(q * len(v))) - 1)]


def override(data: dict, assignment: str) -> None:
    key, _, value = assignment.partition("=")
    *path, last = key.split(".")
    node = data
    for k in path:
        node = node.setdefault(k, {})
    node[last] = yaml.safe_load(value)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "lab-s3.yaml"))
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plant", default="hardware", choices=("ideal", "hardware"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    data = yaml.safe_load(Path(a.config).read_text())
    for s in a.set:
        override(data, s)
    cfg = config.parse(data, a.config)
    plant = with_preset(data.get("plant"), a.plant)
    rng = random.Random(a.seed)
    runs = []
    t0 = time.perf_counter()
    for i in range(a.starts):
        start = random_free_pose(rng, cfg.world, clearance=0.05)
        c = replace(cfg, sim=replace(cfg.sim, seed=a.seed * 100003 + i))
        r = simulate_config(c, plant, start=start)
        runs.append((start, r))
    wall = time.perf_counter() - t0
    arrived = [r for _, r in runs if r.arrived]
    reasons: dict[str, int] = {}
    for _, r in runs:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    he = [r.heading_error_deg for r in arrived]
    pe = [r.position_error_m * 100 for r in arrived]
    t = [r.duration_s for r in arrived]
    out = {
        "config": a.config, "overrides": a.set, "plant": a.plant, "starts": a.starts, "seed": a.seed,
        "arrived_pct": 100.0 * len(arrived) / max(1, len(runs)), "reasons": reasons,
        "collisions": sum(1 for _, r in runs if r.min_clearance_m <= 0 or "collision" in r.detail),
        "heading_err_deg": {"p50": pct(he, 0.5), "p95": pct(he, 0.95), "max": max(he, default=math.nan)},
        "position_err_cm": {"p50": pct(pe, 0.5), "p95": pct(pe, 0.95), "max": max(pe, default=math.nan)},
        "arrival_time_s": {"p50": pct(t, 0.5), "p95": pct(t, 0.95), "max": max(t, default=math.nan)},
        "not_arrived": [{"start": [round(s.x, 4), round(s.y, 4), round(math.degrees(s.theta), 2)],
                         "reason": r.reason, "detail": r.detail} for s, r in runs if not r.arrived][:10],
        "wall_s": wall,
    }
    if a.json:
        print(json.dumps(out))
        return
    extra = ", " + ", ".join(a.set) if a.set else ""
    print(f"{a.starts} random starts in {Path(a.config).name} ({a.plant} plant{extra}),"
          f" {wall:.0f} s wall")
    print(f"  arrived     {out['arrived_pct']:.1f} %   {reasons}   collisions {out['collisions']}")
    for k, unit in (("heading_err_deg", "°"), ("position_err_cm", " cm"), ("arrival_time_s", " s")):
        d = out[k]
        print(f"  {k:15s} p50 {d['p50']:.3f}{unit}  p95 {d['p95']:.3f}{unit}  max {d['max']:.3f}{unit}")
    for f in out["not_arrived"]:
        print(f"  not arrived from {f['start']}: {f['reason']} {f['detail']}", file=sys.stderr)


if __name__ == "__main__":
    main()
