"""`robotd sweep` speed: N starts × D simulated seconds at dt, ideal plant, limits on.

    python bench/bench_sweep.py                       # the full targets: 10,000 × 20 s, S1 and lab-s3,
                                                      # growth over 1k / 10k / 100k, scalar ratio
    python bench/bench_sweep.py --duration 2 --growth 1000,10000   # short, on a busy machine

Each case runs in its own process, so its peak RSS is its own. For each it prints wall and CPU
time, the peak RSS, the mean batch size (finished starts leave it), and the scalar closed loop
(controller + limits + unicycle step + clearance, as `robotd sim` runs it) timed on a sample of
the same starts and extrapolated to all of them — also `simulate` itself (it keeps the
trajectory) and the `robotd sim --start` command per start (process start, MCAP log included).
Targets (issue #13, idle 2-core machine): ≤ 5 s for S1 and ≤ 15 s for lab-s3 at 10,000 × 20 s, dt = 0.01.

On the hardware plant (`--plant hardware`, issue #24: ≤ 60 s for lab-s3 × 10,000 starts at its
sim.duration_s) and the start-by-start agreement with `robotd sim --plant hardware`:

    python bench/bench_sweep.py --plant hardware --configs lab-s3 --starts 10000 --duration 60 --scalar-sample 0
    python bench/bench_sweep.py --agree 100         # 100 seeded lab-s3 starts: class, pose, time

A short run (--duration below 20) is extrapolated to 20 s by the per-step cost of its *full*
batch — an upper bound, since in a full-length run finished starts leave the batch.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = {"S1": ROOT / "configs" / "paper-s1.yaml", "lab-s3": ROOT / "configs" / "lab-s3.yaml"}


def one_case(config: str, n: int, duration: float, dt: float, scalar_sample: int, plant: str = "ideal") -> dict:
    from robotd.config import loader
    from robotd.offline.sweep import SweepParams, run_sweep
    from robotd.offline.sweep_starts import make_starts
    from robotd.plant.unicycle import unicycle_step

    cfg = loader.load(config)
    starts = make_starts(cfg.world, n=n, seed=1)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    active: list[int] = []
    c0, w0 = time.process_time(), time.perf_counter()
    res = run_sweep(cfg, starts, SweepParams(dt=dt, duration_s=duration, limits=cfg.limits, plant=plant),
                    progress=lambda p: active.append(p.active))
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    out = {"config": Path(config).name, "starts": n, "duration_s": duration, "dt": dt, "wall_s": wall, "cpu_s": cpu,
           "steps": len(active), "mean_batch": sum(active) / max(len(active), 1), "counts": res.counts(),
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
           "rss_before_mb": rss0 / 1024}
    if scalar_sample:
        w0, c0 = time.perf_counter(), time.process_time()
        steps_run = 0
        for j in range(min(scalar_sample, n)):
            ctl = cfg.make_controller()
            x, y, th = float(starts.x[j]), float(starts.y[j]), math.radians(float(starts.theta_deg[j]))
            prev = (0.0, 0.0)
            for i in range(int(round(duration / dt)) + 1):
                cmd = ctl.compute(x, y, th, i * dt)
                steps_run += 1
                if cmd.arrived:
                    break
                prev = cfg.limits.apply(cmd.v, cmd.omega, *prev, dt)
                x, y, th = unicycle_step(x, y, th, *prev, dt)
                if cfg.world.clearance(x, y) <= 0.0:
                    break
        per_start = (time.perf_counter() - w0) / min(scalar_sample, n)
        out["ratio_cpu"] = (time.process_time() - c0) / min(scalar_sample, n) * n / cpu
        out["scalar_s_per_start"] = per_start
        out["scalar_extrapolated_s"] = per_start * n
        out["ratio"] = per_start * n / wall
        # `simulate` itself (trajectory kept, no telemetry), and the `robotd sim` command per start
        from robotd.control.world import Pose
        from robotd.offline.sim import simulate

        w0 = time.perf_counter()
        for j in range(min(scalar_sample, n)):
            start = Pose(float(starts.x[j]), float(starts.y[j]), math.radians(float(starts.theta_deg[j])))
            simulate(cfg.world, cfg.goal, start, cfg.make_controller(envelope=False), dt, duration)
        out["simulate_ratio"] = (time.perf_counter() - w0) / min(scalar_sample, n) * n / wall
        w0 = time.perf_counter()
        k = min(3, n)
        with tempfile.TemporaryDirectory() as tmp:
            for j in range(k):
                start = f"{float(starts.x[j])!r},{float(starts.y[j])!r},{float(starts.theta_deg[j])!r}"
                subprocess.run([sys.executable, "-m", "robotd.cli", "sim", config, "--start", start, "--no-plot",
                                "--json", "--out-dir", tmp], capture_output=True, timeout=600)
        out["cli_s_per_start"] = (time.perf_counter() - w0) / k
        out["cli_ratio"] = out["cli_s_per_start"] * n / wall
    return out


def agree(n: int, config: str = str(CONFIGS["lab-s3"])) -> None:
    """n seeded starts of the config swept on the hardware plant, each against `robotd sim --plant
    hardware --start … --seed …` run in-process: class, final pose (1 cm / 1°), time (5 %)."""
    from robotd.config import loader
    from robotd.control.world import Pose
    from robotd.offline.sim import simulate_config
    from robotd.offline.sweep_hardware import hardware_plant, run_hardware_sweep, start_seeds
    from robotd.offline.sweep_starts import make_starts

    cfg = loader.load(config)
    wall = int(round(0.1 * n))  # a tenth within 2 cm of a boundary, as `robotd sweep` draws them
    st = make_starts(cfg.world, n=n - wall, seed=1, near_wall=wall)
    plant = hardware_plant(cfg)
    seeds = start_seeds(cfg, len(st), plant)
    w0 = time.perf_counter()
    out = run_hardware_sweep(cfg, st.x, st.y, st.theta, cfg.sim.dt, cfg.sim.duration_s, cfg.limits, seeds, plant)
    sweep_s = time.perf_counter() - w0
    names = {0: "arrived", 1: "fault", 2: "fault", 3: "timeout", 4: "stalled"}
    dpos, dth, dt_rel, classes, bad = [], [], [], {}, []
    w0 = time.perf_counter()
    for j in range(len(st)):
        r = simulate_config(cfg, plant, start=Pose(float(st.x[j]), float(st.y[j]), float(st.theta[j])),
                            seed=int(seeds[j]))
        got = names[int(out["end"][j])]
        classes[r.reason] = classes.get(r.reason, 0) + 1
        dpos.append(math.hypot(out["x"][j] - r.final.x, out["y"][j] - r.final.y))
        dth.append(math.degrees(abs(math.remainder(out["th"][j] - r.final.theta, 2 * math.pi))))
        dt_rel.append(abs(out["t"][j] - r.duration_s) / max(r.duration_s, 1e-9))
        if got != r.reason or dpos[-1] > 0.01 or dth[-1] > 1.0 or dt_rel[-1] > 0.05:
            bad.append((j, got, r.reason, dpos[-1], dth[-1], out["t"][j], r.duration_s))
    sims_s = time.perf_counter() - w0
    print(f"{len(st)} seeded starts of {Path(config).name} (a tenth within 2 cm of a boundary): sim reasons {classes}")
    print(f"  class equal {len(st) - sum(1 for b in bad if b[1] != b[2])}/{len(st)}; final pose |Δ| max "
          f"{max(dpos) * 1000:.4f} mm, heading max {max(dth):.4f}°; time |Δ|/t max {max(dt_rel) * 100:.3f} %")
    print(f"  outside the tolerance: {bad or 'none'}")
    print(f"  sweep {sweep_s:.1f} s wall for all; robotd sim in-process {sims_s:.1f} s for all (machine shared)")


def run(config: str, n: int, duration: float, dt: float, scalar_sample: int, plant: str = "ideal") -> dict:
    cmd = [sys.executable, __file__, "--one", config, str(n), str(duration), str(dt), str(scalar_sample), plant]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, check=True)
    return json.loads(p.stdout)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--one", nargs=6, help=argparse.SUPPRESS)
    ap.add_argument("--plant", choices=("ideal", "hardware"), default="ideal")
    ap.add_argument("--configs", default="S1,lab-s3", help="which of S1, lab-s3")
    ap.add_argument("--agree", type=int, default=0,
                    help="only: N seeded lab-s3 starts against robotd sim --plant hardware")
    ap.add_argument("--starts", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--scalar-sample", type=int, default=50, help="starts timed with the scalar loop")
    ap.add_argument("--growth", default="1000,10000,100000", help="N values for the growth table (S1 and lab-s3)")
    args = ap.parse_args()
    if args.one:
        c, n, d, dt, s, plant = args.one
        print(json.dumps(one_case(c, int(n), float(d), float(dt), int(s), plant)))
        return
    if args.agree:
        agree(args.agree)
        return
    chosen = {k: v for k, v in CONFIGS.items() if k in args.configs.split(",")}
    with open("/proc/loadavg") as fh:
        print(f"load average at start: {fh.read().split()[:3]} (2 cores; other engineers share them)")
    full = round(20.0 / args.dt)
    for name, path in chosen.items():
        r = run(str(path), args.starts, args.duration, args.dt, args.scalar_sample, args.plant)
        per_step = r["wall_s"] / max(r["steps"], 1)
        est = "" if args.duration >= 20 else f"  → 20 s at this batch: ≤ {per_step * full:.1f} s"
        print(f"{name:7s} {r['starts']} × {r['duration_s']:g} s: wall {r['wall_s']:.2f} s (CPU {r['cpu_s']:.2f} s), "
              f"peak RSS {r['peak_rss_mb']:.0f} MB, mean batch {r['mean_batch']:.0f}, {r['counts']}{est}")
        if not args.scalar_sample:
            continue
        print(f"        scalar loop {r['scalar_s_per_start'] * 1e3:.1f} ms/start on {args.scalar_sample} starts → "
              f"{r['scalar_extrapolated_s']:.0f} s for all: sweep is {r['ratio']:.0f}× faster (CPU time: "
              f"{r['ratio_cpu']:.0f}×); "
              f"{r['simulate_ratio']:.0f}× than `simulate`, {r['cli_ratio']:.0f}× than one `robotd sim` per start "
              f"({r['cli_s_per_start']:.2f} s each)")
    for name, path in chosen.items():
        for n in (int(v) for v in args.growth.split(",") if v):
            r = run(str(path), n, args.duration, args.dt, 0, args.plant)
            print(f"growth {name:7s} N={n:>6}: wall {r['wall_s']:.2f} s, CPU {r['cpu_s']:.2f} s, "
                  f"{r['cpu_s'] * 1e6 / max(r['steps'] * r['mean_batch'], 1):.3f} µs CPU per start-step (mean batch "
                  f"{r['mean_batch']:.0f}), peak RSS {r['peak_rss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
