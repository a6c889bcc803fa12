"""A stalled serial link mid-mission, swept over when it happens (#24's serial-link finding): the
HIL demo (real vicon_udp source and coroware_serial sink, mock firmware on a pty) with one late
reply (the board stalls ``--stall`` s, its wheels on the last mogo) injected at each of ``--at``
mission times; reports per run whether it arrived, the robot's smallest true clearance, the last
line's refusals and the stall the drive measured. Run it on a loaded machine too (the CI failure
was an idle CI run; load shifts where in the turn the stall lands).

    python bench/bench_link_stall.py                       # S1, stall at 0.8 … 1.4 s, 0.3 s each
    python bench/bench_link_stall.py --at 1.0 --repeat 10  # one moment, ten times
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from helpers import mission_time  # noqa: E402

from robotd import config  # noqa: E402
from robotd.daemon.demo import run_demo  # noqa: E402
from robotd.runtime.monitors import LastLine  # noqa: E402


def one(cfg, at: float, stall: float) -> dict:
    def ready(fw, loop) -> None:  # noqa: ANN001
        when = mission_time(loop, at)

        async def later() -> None:
            await when
            fw.slow_s = stall
            fw.inject("slow")
        ready.task = asyncio.ensure_future(later())

    async def main():  # noqa: ANN202
        loop, fw, _ = await run_demo(cfg, 19200, on_ready=ready)
        return loop
    loop = asyncio.run(main())
    s = loop.summary()
    ll = next(m for m in loop.monitors if isinstance(m, LastLine))
    d = s["drive"]
    return {"at_s": at, "arrived": s["arrived"], "detail": s.get("detail"), "min_clearance_m": s["min_clearance_m"],
            "refused": ll.refused, "stall_budget_s": ll.stall_s, "max_stall_s": d["max_stall_s"],
            "stalls_over_budget": d["stalls_over_budget"], "faults": d["faults"], "duration_s": s.get("duration_s")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "sim.yaml"))
    ap.add_argument("--at", type=float, nargs="*", default=[0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4])
    ap.add_argument("--stall", type=float, default=0.3)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cfg = config.load(a.config)
    cfg = replace(cfg, drive={"type": "coroware_serial", "resume_after_fault": True},
                  telemetry=replace(cfg.telemetry, enabled=False))
    runs = [one(cfg, at, a.stall) for at in a.at for _ in range(a.repeat)]
    if a.json:
        print(json.dumps(runs, indent=1))
        return
    for r in runs:
        print(f"stall at {r['at_s']:.2f} s: {'arrived' if r['arrived'] else r['detail']}, min clearance "
              f"{r['min_clearance_m'] * 100:.1f} cm, refused {r['refused']}, stall {r['max_stall_s']:.3f} s "
              f"(budget {r['stall_budget_s']:g} s)")
    arrived = sum(r["arrived"] for r in runs)
    lo = min(r["min_clearance_m"] for r in runs)
    print(f"{arrived}/{len(runs)} arrived; smallest clearance {lo * 100:.1f} cm")


if __name__ == "__main__":
    main()
