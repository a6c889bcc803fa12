"""Feed a recorded run's poses through the controller again and compare the commands.

Every ``cmd`` record holds the pose the loop used, the mission time, the command before
and after the limits and the previous command the limits saw, so the recomputation is
exact: the same code and config give identical commands, and a changed gain or a code
change shows up as a difference, tick by tick.
"""

from __future__ import annotations

import json
import math
import time

import yaml

from robotd.config import Config
from robotd.config import loader as config_mod
from robotd.control.world import Pose
from robotd.telemetry.logread import Log


def config_from_log(log: Log) -> Config:
    text = log.config_yaml()
    if text is None:
        raise config_mod.ConfigError("", f"{log.path}: no config stored in the log; pass --config")
    cfg = config_mod.parse(yaml.safe_load(text), f"{log.path}:robotd.config")
    return _with_logged_goal(cfg, log)


def _with_logged_goal(cfg: Config, log: Log) -> Config:
    goal = log.metadata.get("robotd.run", {}).get("goal")
    if goal:
        x, y, th = json.loads(goal)
        if (x, y, th) != (cfg.goal.x, cfg.goal.y, cfg.goal.theta):
            cfg = config_mod.with_goal(cfg, Pose(x, y, th))
    return cfg


def recompute(log: Log, cfg: Config | None = None, robot: str | None = None) -> dict:
    t0 = time.perf_counter()
    source = "log"
    if cfg is None:
        cfg = config_from_log(log)
    else:
        source = cfg.path
        cfg = _with_logged_goal(cfg, log)
    kind = log.metadata.get("robotd.run", {}).get("kind", "run")
    ctl = cfg.make_controller()
    dt = 1.0 / cfg.loop.rate_hz
    cmds = [m for _, _, m in log.stream("cmd", robot)]
    cmds.sort(key=lambda m: m["k"])
    worst = {"v": 0.0, "omega": 0.0, "v_raw": 0.0, "omega_raw": 0.0}
    sq = dict.fromkeys(worst, 0.0)
    differing = 0
    for m in cmds:
        p = m["pose"]
        c = ctl.compute(p["x"], p["y"], p["theta"], m["t"])
        if c.arrived:
            v_raw = w_raw = v = w = 0.0
        else:
            v_raw, w_raw = c.v, c.omega
            v, w = (v_raw, w_raw) if kind == "sim" else cfg.limits.apply(v_raw, w_raw, *m["prev"], dt)
        diff = {"v": v - m["v"], "omega": w - m["omega"],
                "v_raw": v_raw - m["v_raw"], "omega_raw": w_raw - m["omega_raw"]}
        if any(d != 0.0 for d in diff.values()):
            differing += 1
        for k, d in diff.items():
            worst[k] = max(worst[k], abs(d))
            sq[k] += d * d
    n = max(len(cmds), 1)
    return {
        "commands": len(cmds),
        "config": source,
        "identical": differing == 0 and bool(cmds),
        "differing_commands": differing,
        "max_abs_diff": worst,
        "rms_diff": {k: math.sqrt(v / n) for k, v in sq.items()},
        "duration_s": time.perf_counter() - t0,
    }
