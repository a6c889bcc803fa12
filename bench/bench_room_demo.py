"""`robotd demo CONFIG --robots N --json`, run several times: does every robot arrive (true pose ≤ 1 cm /
≤ 1°), how close did two robots come (true centre distance minus both footprints), how late were the
ticks of N loops sharing one process.

    python bench/bench_room_demo.py [--runs 5] [--robots 3] [--config lab-s3]

Each run is a real-time demo (~25 s for three robots on lab-s3); runs are sequential. The machine's
load shows in the lateness: run it alone.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--config", default="lab-s3")
    a = ap.parse_args()
    ok = 0
    for k in range(a.runs):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.monotonic()
            p = subprocess.run([sys.executable, "-m", "robotd.cli", "demo", a.config, "--robots", str(a.robots),
                                "--json", "--quiet", "--out-dir", out], capture_output=True, text=True, timeout=600)
            wall = time.monotonic() - t0
        d = json.loads(p.stdout)
        rows = []
        good = p.returncode == 0
        for r in d["robots"]:
            e, h = r["true_position_error_m"] * 100, r["true_heading_error_deg"]
            good &= r["arrived"] and e <= 1.0 and h <= 1.0
            rows.append(f"{r['robot']} {r['reason']} {e:.2f} cm {h:.2f}° in {r['duration_s']:.1f} s "
                        f"(lateness p99 {r['loop']['lateness_p99_ms']:.2f} ms)"
                        + ("" if r["arrived"] else f" [{r.get('detail', '')[:100]}]"))
        ok += good
        print(f"run {k + 1}: exit {p.returncode}, min separation {d['min_separation_m']:.3f} m, {wall:.0f} s wall; "
              + "; ".join(rows), flush=True)
    print(f"{ok}/{a.runs} runs with every robot arrived ≤ 1 cm / ≤ 1° on the true pose")


if __name__ == "__main__":
    main()
