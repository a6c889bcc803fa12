"""Never hit a wall: `robotd sweep`'s figures for issue #24 — collided, arrived, the timeouts by
class — on lab-s3, paper-s1, sim.yaml and a 10-obstacle world from worldgen, each with the
shipped limits and a tenth of the starts within 2 cm of a boundary on purpose.

    python bench/bench_walls.py [--starts 20000] [--plant ideal|hardware] [--configs lab-s3,...] [--json]

``--plant hardware``: the same on `robotd sim --plant hardware`'s plant (robotd/offline/sweep_hardware.py),
each start seeded as `robotd sim --seed` (its rerun line says which).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robotd.config import loader  # noqa: E402
from robotd.offline.check import run_check  # noqa: E402
from robotd.offline.sweep import SweepParams, run_sweep, summary  # noqa: E402
from robotd.offline.sweep_starts import make_starts  # noqa: E402
from robotd.offline.worldgen import random_free_pose, random_sphere_world  # noqa: E402


def worldgen_config(tmp: Path, n: int = 10, seed: int = 1) -> Path:
    """A 10-obstacle sphere world from worldgen (a 2 m room, robot radius 0.1 m, κ = 2 + n/2 as
    tests/test_random_worlds.py uses, raised until `robotd check` finds no spurious minimum)."""
    rng = random.Random(seed)
    world = random_sphere_world(rng, n, room_radius=2.0, r_range=(0.1, 0.25), gap=0.35)
    goal = random_free_pose(rng, world, 0.3)
    start = random_free_pose(rng, world, 0.3)
    data = {"robot": {"id": "gen10", "radius": 0.1},
            "world": {"room": {"center": [0.0, 0.0], "radius": 2.0},
                      "obstacles": [{"center": [o.x, o.y], "radius": o.r} for o in world.obstacles]},
            "goal": {"x": goal.x, "y": goal.y, "theta_deg": 0.0},
            "start": {"x": start.x, "y": start.y, "theta_deg": 0.0},
            "field": {"kappa": 2.0 + 0.5 * n}, "sim": {"dt": 0.01, "duration_s": 40.0}}
    p = tmp / "gen10.yaml"
    for _ in range(8):
        p.write_text(yaml.safe_dump(data))
        k = run_check(loader.load(p))["suggestions"].get("field.kappa")
        if k is None:
            break
        data["field"]["kappa"] = k
    return p


def sweep(config: Path, n: int, duration: float | None = None, plant: str = "ideal") -> dict:
    cfg = loader.load(config)
    wall = int(round(0.1 * n))
    starts = make_starts(cfg.world, n=n - wall, seed=cfg.sim.seed, near_wall=wall)
    t0 = time.perf_counter()
    res = run_sweep(cfg, starts, SweepParams(dt=cfg.sim.dt, duration_s=duration or cfg.sim.duration_s,
                                             limits=cfg.limits, plant=plant))
    s = summary(res, str(config))
    c = s["counts"]
    return {"config": config.name, "plant": plant, "starts": n, "duration_s": duration or cfg.sim.duration_s,
            "counts": c, "arrived_pct": 100.0 * c["arrived"] / n, "timeouts": s["timeouts"],
            "min_clearance_m": s["min_clearance_m"]["min"], "arrival_p50_s": (s["arrival_time_s"] or {}).get("p50"),
            "non_arrivals": [f"{w['outcome']} {w['why'] or ''} {w['rerun']}" for w in s["non_arrivals"][:30]],
            "wall_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=20000)
    ap.add_argument("--plant", choices=("ideal", "hardware"), default="ideal")
    ap.add_argument("--configs", default="lab-s3,paper-s1,paper-s1@20,sim,gen10",
                    help="which of the runs (name, or name@duration)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    with open("/proc/loadavg") as fh:
        print(f"load average at start: {fh.read().split()[:3]} (2 cores, shared)", file=sys.stderr)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"lab-s3": ROOT / "configs" / "lab-s3.yaml", "paper-s1": ROOT / "configs" / "paper-s1.yaml",
                 "sim": ROOT / "configs" / "sim.yaml"}
        runs = []
        for name in a.configs.split(","):
            base, _, dur = name.partition("@")
            path = worldgen_config(Path(tmp)) if base == "gen10" else paths[base]
            runs.append((path, float(dur) if dur else None))
        for config, duration in runs:
            r = sweep(config, a.starts, duration, a.plant)
            out.append(r)
            if not a.json:
                print(f"{r['config']:14s} {r['plant']:8s} {r['duration_s']:4g} s: {r['counts']}  "
                      f"arrived {r['arrived_pct']:.2f} %  "
                      f"timeouts {({k: v for k, v in r['timeouts'].items() if v})}  min clearance "
                      f"{r['min_clearance_m'] * 1000:.2f} mm  ({r['wall_s']:.0f} s wall)", flush=True)
    if a.json:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
