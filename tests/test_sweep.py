"""`robotd sweep` against the scalar closed loop, start by start; stalls at a spurious minimum;
the command as a user runs it."""

from __future__ import annotations

import csv
import json
import math
import random
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import robotd

from robotd.config import loader
from robotd.control.world import Pose
from robotd.offline.check import run_check
from robotd.offline.sim import simulate
from robotd.offline.sweep import OUTCOMES, SIM_REASON, SweepParams, run_sweep
from robotd.offline.sweep_starts import make_starts
from robotd.offline.worldgen import random_free_pose, random_sphere_world
from robotd.plant.unicycle import unicycle_step
from robotd.runtime.adapters import PoseSample
from robotd.runtime.monitors.base import Tick
from robotd.runtime.monitors.last_line import LastLine

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
CLUTTERED = ROOT / "tests" / "data" / "cluttered-kappa2.yaml"
DT, DURATION = 0.01, 20.0


def ten_obstacle_config():
    w = random_sphere_world(random.Random(1), 10, r_range=(0.05, 0.12), gap=0.04)
    g = random_free_pose(random.Random(2), w, 0.1)
    return loader.parse({
        "world": {"room": {"center": [0.0, 0.0], "radius": 1.0},
                  "obstacles": [{"center": [o.x, o.y], "radius": o.r} for o in w.obstacles]},
        "goal": {"x": g.x, "y": g.y, "theta_deg": g.theta_deg},
        "field": {"kappa": 7.0},
    })


def scalar_run(cfg, start: Pose, limits, cps, stall_r: float, stall_w: float) -> dict:
    """The reference: `simulate`'s loop from the scalar pieces, with the limits applied as the
    daemon's loop applies them (previous command = the last limited one), and the stall rule
    read off the trajectory's last ``stall_w`` seconds; the last line judges each limited command
    (a refused one holds the wheels: 0 is sent), as in `robotd sim`."""
    ctl = cfg.make_controller()
    world = cfg.world
    last = LastLine(world, limits.accel_max, 1.0 / cfg.loop.rate_hz, cfg.motion.lag_s) if limits else None
    x, y, th = start.x, start.y, start.theta
    prev = (0.0, 0.0)
    steps = int(round(DURATION / DT))
    reason, t = "timeout", 0.0
    tail: list[tuple[float, float, float]] = []
    for i in range(steps + 1):
        t = i * DT
        cmd = ctl.compute(x, y, th, t)
        if cmd.arrived:
            reason = "arrived"
            break
        if i == steps:
            break
        v, w = cmd.v, cmd.omega
        if limits is not None:
            v, w = limits.apply(v, w, *prev, DT)
            if last.command(Tick(t, t, PoseSample(t, x, y, th), prev), v, w) is not None:
                v = w = 0.0
        prev = (v, w)
        x, y, th = unicycle_step(x, y, th, v, w, DT)
        if (i + 1) * DT >= DURATION - stall_w - 1e-9:
            tail.append(((i + 1) * DT, x, y))
        if world.clearance(x, y) <= 0.0:
            reason, t = "fault", (i + 1) * DT
            break
    stalled_at = None
    if reason == "timeout" and cps:
        near = {min(range(len(cps)), key=lambda k: math.hypot(px - cps[k].x, py - cps[k].y)) for _, px, py in tail}
        k = near.pop() if len(near) == 1 else None
        if k is not None and all(math.hypot(px - cps[k].x, py - cps[k].y) <= stall_r for _, px, py in tail):
            stalled_at = k
    return {"reason": reason, "x": x, "y": y, "theta": th, "t": t, "stalled_at": stalled_at}


CASES = {
    "S1": lambda: loader.load(CONFIGS / "paper-s1.yaml"),
    "10 obstacles": ten_obstacle_config,
    "lab-s3": lambda: loader.load(CONFIGS / "lab-s3.yaml"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_sweep_agrees_with_the_scalar_closed_loop_on_200_starts(name):
    cfg = CASES[name]()
    starts = make_starts(cfg.world, n=200, seed=13)
    res = run_sweep(cfg, starts, SweepParams(dt=DT, duration_s=DURATION, limits=cfg.limits))
    classes = set()
    for j in range(len(starts)):
        start = Pose(float(starts.x[j]), float(starts.y[j]), math.radians(float(starts.theta_deg[j])))
        ref = scalar_run(cfg, start, cfg.limits, res.critical_points, res.stall_radius_m, res.stall_window_s)
        got = OUTCOMES[int(res.outcome[j])]
        classes.add(got)
        assert SIM_REASON[got] == ref["reason"], (j, got, ref)
        if got == "stalled":
            assert res.critical_point[j] == ref["stalled_at"], j
        elif got == "timeout":
            assert ref["stalled_at"] is None, j
        if got == "arrived":
            assert math.hypot(res.x[j] - ref["x"], res.y[j] - ref["y"]) <= 1e-3, j
            dth = math.degrees(abs(math.remainder(res.theta[j] - ref["theta"], 2 * math.pi)))
            assert dth <= 0.1, j
            assert res.t_end[j] == pytest.approx(ref["t"], abs=1e-9)
    assert "arrived" in classes


def test_sweep_without_limits_agrees_with_simulate():
    """`robotd sim`'s own loop (no limits in it yet) against the sweep with limits off."""
    cfg = loader.load(CLUTTERED)
    starts = make_starts(cfg.world, n=60, seed=4)
    res = run_sweep(cfg, starts, SweepParams(dt=DT, duration_s=DURATION, limits=None))
    seen = set()
    for j in range(len(starts)):
        start = Pose(float(starts.x[j]), float(starts.y[j]), math.radians(float(starts.theta_deg[j])))
        sim = simulate(cfg.world, cfg.goal, start, cfg.make_controller(envelope=False), DT, DURATION)
        got = OUTCOMES[int(res.outcome[j])]
        seen.add(got)
        assert SIM_REASON[got] == sim.reason, j
        assert math.hypot(res.x[j] - sim.final.x, res.y[j] - sim.final.y) <= 1e-3, j
        assert res.min_clearance_m[j] == pytest.approx(sim.min_clearance_m, abs=1e-9)
    assert {"arrived", "stalled"} <= seen


def test_stalls_at_the_spurious_minimum_check_reports_and_none_with_the_suggested_kappa():
    cfg = loader.load(CLUTTERED)
    report = run_check(cfg)
    minima = [c for c in report["critical_points"] if c["kind"] == "minimum" and not c["goal"]]
    assert len(minima) == 1
    starts = make_starts(cfg.world, n=400, seed=2)
    res = run_sweep(cfg, starts, SweepParams(dt=DT, duration_s=DURATION))
    stalled = res.outcome == OUTCOMES.index("stalled")
    assert stalled.sum() >= 20
    where = {(round(res.critical_points[k].x, 6), round(res.critical_points[k].y, 6))
             for k in res.critical_point[stalled].tolist()}
    assert where == {(round(minima[0]["x"], 6), round(minima[0]["y"], 6))}
    # every stalled robot ended by that minimum
    d = np.hypot(res.x[stalled] - minima[0]["x"], res.y[stalled] - minima[0]["y"])
    assert np.all(d <= res.stall_radius_m)

    kappa = report["suggestions"]["field.kappa"]
    data = yaml.safe_load(CLUTTERED.read_text())
    data["field"]["kappa"] = kappa
    fixed = loader.parse(data)
    res2 = run_sweep(fixed, starts, SweepParams(dt=DT, duration_s=DURATION))
    assert res2.counts()["stalled"] == 0
    assert res2.counts()["arrived"] > res.counts()["arrived"]


def test_stall_needs_the_whole_window_by_the_critical_point():
    """A robot that reached the spurious minimum's neighbourhood at t_e and stayed: stalled if the
    run ends at least one window after t_e, timeout if it ends just before."""
    cfg = loader.load(CLUTTERED)
    res = run_sweep(cfg, make_starts(cfg.world, n=100, seed=2), SweepParams(duration_s=DURATION))
    j = int(np.flatnonzero(res.outcome == OUTCOMES.index("stalled"))[0])
    cp, r = res.critical_points[int(res.critical_point[j])], res.stall_radius_m
    s = res.starts
    one = type(s)(s.x[j:j + 1], s.y[j:j + 1], s.theta_deg[j:j + 1], np.zeros(1, int))
    # when it entered for good, from the scalar loop
    ctl = cfg.make_controller()
    x, y, th = float(one.x[0]), float(one.y[0]), float(one.theta[0])
    prev, t_enter = (0.0, 0.0), None
    for i in range(int(DURATION / DT)):
        cmd = ctl.compute(x, y, th, i * DT)
        prev = cfg.limits.apply(cmd.v, cmd.omega, *prev, DT)
        x, y, th = unicycle_step(x, y, th, *prev, DT)
        inside = math.hypot(x - cp.x, y - cp.y) <= r
        t_enter = None if not inside else (t_enter if t_enter is not None else (i + 1) * DT)
    assert t_enter is not None and t_enter < DURATION - 4.0
    window = 3.0
    for dur, want in ((t_enter + window + 0.05, "stalled"), (t_enter + window - 0.05, "timeout")):
        got = run_sweep(cfg, one, SweepParams(duration_s=dur, stall_window_s=window), cps=res.critical_points)
        assert OUTCOMES[int(got.outcome[0])] == want, dur


def test_finished_starts_leave_the_batch():
    cfg = loader.load(CONFIGS / "paper-s1.yaml")
    active = []
    res = run_sweep(cfg, make_starts(cfg.world, n=300, seed=1), SweepParams(duration_s=DURATION),
                    progress=lambda p: active.append(p.active))
    assert active[0] <= 300 and active[-1] == 0
    assert all(b <= a for a, b in zip(active, active[1:]))
    # nobody is simulated past the step it finished
    assert len(active) <= round(float(res.t_end.max()) / DT) + 2


def test_hybrid_sweep_agrees_with_scalar_on_s2():
    """eq. 6: per-start guard state, some starts inside the reverse region."""
    cfg = loader.load(CONFIGS / "paper-s2-hybrid.yaml")
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(0.02, 0.3, 30), make_starts(cfg.world, n=30, seed=5).x])
    ys = np.concatenate([rng.uniform(-0.2, 0.2, 30), make_starts(cfg.world, n=30, seed=5).y])
    from robotd.offline.sweep_starts import Starts, in_free_space

    ok = in_free_space(cfg.world, xs, ys)
    th = rng.uniform(-180, 180, xs.size)[ok]
    starts = Starts(xs[ok], ys[ok], th, np.arange(int(ok.sum())))
    res = run_sweep(cfg, starts, SweepParams(dt=DT, duration_s=10.0, limits=cfg.limits))
    global DURATION
    saved, DURATION = DURATION, 10.0
    try:
        for j in range(len(starts)):
            start = Pose(float(starts.x[j]), float(starts.y[j]), math.radians(float(starts.theta_deg[j])))
            ref = scalar_run(cfg, start, cfg.limits, [], 0.0, 0.0)
            got = OUTCOMES[int(res.outcome[j])]
            assert SIM_REASON[got] == ref["reason"], j
            if got == "arrived":
                assert math.hypot(res.x[j] - ref["x"], res.y[j] - ref["y"]) <= 1e-3, j
    finally:
        DURATION = saved


# --- the command --------------------------------------------------------------------------

def test_sweep_json_csv_figure_and_rerun_with_sim_start(tmp_path):
    r = robotd("sweep", str(CLUTTERED), "--starts", "120", "--seed", "3", "--no-limits", "--json",
               "--out-dir", str(tmp_path))
    assert r.returncode == 1, r.stderr  # some starts stall: not every start arrived
    out = json.loads(r.stdout)
    assert out["starts"] == 120 and sum(out["counts"].values()) == 120
    assert out["counts"]["stalled"] > 0
    assert set(out["arrival_time_s"]) == {"p50", "p90", "p99", "max"}
    assert Path(out["figure_png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(Path(out["summary_json"]).read_text())["counts"] == out["counts"]
    rows = list(csv.DictReader(Path(out["csv"]).open()))
    assert len(rows) == 120 and {row["outcome"] for row in rows} <= set(OUTCOMES)
    # the worst start, rerun by the line the summary gives, ends the same way. `robotd sim` gains
    # the limits in another change; until then it matches the sweep without them: accept either,
    # each computed here for that one start.
    worst = next(w for w in out["worst"] if w["outcome"] == "stalled")
    args = worst["rerun"].split()[1:]
    assert args[:2] == ["sim", str(CLUTTERED)]
    s = robotd(*args, "--json", "--no-plot", "--out-dir", str(tmp_path))
    sim = json.loads(s.stdout)
    cfg = loader.load(CLUTTERED)
    j = worst["index"]
    from robotd.offline.sweep_starts import Starts

    one = Starts(np.array([worst["start"]["x"]]), np.array([worst["start"]["y"]]),
                 np.array([worst["start"]["theta_deg"]]), np.zeros(1, int))
    assert rows[j]["x0"] == repr(worst["start"]["x"])
    matches = []
    for lim in (None, cfg.limits):
        ref = run_sweep(cfg, one, SweepParams(dt=DT, duration_s=DURATION, limits=lim))
        outcome = OUTCOMES[int(ref.outcome[0])]
        # `robotd sim` runs the daemon's stall watchdog: a start the sweep classes as stalled at a
        # critical point ends there "stalled", a few seconds into its crawl towards the point
        if outcome == "stalled" and sim["reason"] == "stalled":
            matches.append(math.hypot(sim["final_pose"]["x"] - ref.x[0], sim["final_pose"]["y"] - ref.y[0]) <= 0.02)
        else:
            matches.append(SIM_REASON[outcome] == sim["reason"] and math.hypot(
                sim["final_pose"]["x"] - ref.x[0], sim["final_pose"]["y"] - ref.y[0]) <= 1e-3)
    assert any(matches), (matches, sim["reason"], sim.get("detail"))
    assert s.returncode == (0 if sim["reason"] == "arrived" else 1)
    if matches[0] and sim["reason"] != "stalled":  # the sim without limits: the very start the sweep reported
        assert sim["reason"] == "timeout"
        assert math.hypot(sim["final_pose"]["x"] - worst["final_pose"]["x"],
                          sim["final_pose"]["y"] - worst["final_pose"]["y"]) <= 1e-3
    assert "sweep" in r.stderr  # progress on stderr


def test_sweep_grid_all_arrive_exit_0_and_quiet(tmp_path):
    r = robotd("sweep", str(CONFIGS / "paper-s1.yaml"), "--grid", "4,4", "--headings", "3", "--duration", "10",
               "--no-plot", "-q", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stderr == ""
    rows = list(csv.DictReader(next(tmp_path.glob("sweep-*.csv")).open()))
    assert {float(row["theta0_deg"]) for row in rows} == {0.0, 120.0, -120.0}
    assert len({row["position"] for row in rows}) == len(rows) // 3


@pytest.mark.parametrize("args, expect", [
    (["--grid", "3"], "--grid: expected NX,NY"),
    (["--starts", "0"], "--starts: expected at least 1, got 0"),
    (["--starts", "10", "--grid", "3,3"], "--starts, --grid: both given; give one of them"),
    (["--plant", "magic"], "--plant: unknown plant 'magic'"),
    (["--headings", "0"], "--headings: expected at least 1"),
    (["--dt", "0.5"], "--dt: expected a period in (0, 0.1] s"),
    (["--duration", "-1"], "--duration: expected a number of seconds > 0"),
])
def test_sweep_usage_errors_one_line_exit_2(tmp_path, args, expect):
    r = robotd("sweep", str(CONFIGS / "paper-s1.yaml"), *args, "--json", "--out-dir", str(tmp_path))
    assert r.returncode == 2
    assert json.loads(r.stdout)["exit_code"] == 2  # --json: one object, even for a refusal
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotd: error: ") and expect in lines[0], r.stderr
    assert "; " in lines[0]  # what is wrong; the fix
    assert not list(tmp_path.glob("sweep-*"))


def test_sweep_unwritable_out_dir(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = robotd("sweep", str(CONFIGS / "paper-s1.yaml"), "--starts", "5", "--out-dir", str(blocker / "sub"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("robotd: error: --out-dir: cannot write")


@pytest.mark.parametrize("start, expect", [
    ("0.5,0.7", "--start: expected X,Y,THETA_DEG, got '0.5,0.7'; e.g. --start 0.5,0.7,-90"),
    ("0.4,0.4,0", "--start: world.obstacles[0] contains the start pose (0.4, 0.4); give a start in free space"),
    ("2,0,0", "--start: pose (2, 0) is outside the room; give a start in free space"),
])
def test_sim_start_is_checked(tmp_path, start, expect):
    r = robotd("sim", str(CONFIGS / "paper-s1.yaml"), "--start", start, "--out-dir", str(tmp_path))
    assert r.returncode == 2 and r.stderr.strip() == f"robotd: error: {expect}"


def test_sim_start_replaces_the_configured_start(tmp_path):
    data = yaml.safe_load((CONFIGS / "paper-s1.yaml").read_text())
    del data["start"]
    p = tmp_path / "nostart.yaml"
    p.write_text(yaml.safe_dump(data))
    r = robotd("sim", str(p), "--start", "-0.5,-0.5,45", "--json", "--no-plot", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    first = Path(json.loads(r.stdout)["trajectory_csv"]).read_text().splitlines()[1].split(",")
    assert [float(v) for v in first[1:4]] == pytest.approx([-0.5, -0.5, math.radians(45)])


def test_progress_bar_on_a_terminal(tmp_path):
    """On a terminal stderr carries a live bar; the run still ends normally with the summary on stdout."""
    import os
    import subprocess
    import threading

    from helpers import CLI

    master, slave = os.openpty()
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                b = os.read(master, 4096)
            except OSError:  # EIO: the child closed its end
                return
            if not b:
                return
            chunks.append(b)

    p = subprocess.Popen([*CLI, "sweep", str(CONFIGS / "paper-s1.yaml"), "--starts", "100", "--duration", "3",
                          "--no-plot", "--out-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        out, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        reader.join(timeout=10)
        os.close(master)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode in (0, 1)
    assert "sweep" in err and "━" in err and "moving" in err
    assert out.startswith("100 starts × 3 s")


def test_ctrl_c_exits_130_and_leaves_nothing(tmp_path):
    import select
    import signal
    import subprocess

    from helpers import CLI

    p = subprocess.Popen([*CLI, "sweep", str(CONFIGS / "lab-s3.yaml"), "--starts", "20000", "--duration", "60",
                          "--out-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # wait for the first progress line: the simulation is running
        ready, _, _ = select.select([p.stderr], [], [], 120)
        assert ready, "no progress line within 120 s"
        assert p.stderr.readline().startswith("robotd sweep: t=")
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130
    assert err.strip().splitlines()[-1] == "robotd: error: interrupted; nothing written"
    assert "Traceback" not in err and out == ""
    assert list(tmp_path.iterdir()) == []


def test_grid_with_no_free_cell_is_refused(tmp_path):
    data = yaml.safe_load((CONFIGS / "paper-s1.yaml").read_text())
    data["world"]["obstacles"] = [{"center": [sx * 0.5, sy * 0.5], "radius": 0.25} for sx in (-1, 1) for sy in (-1, 1)]
    data["start"] = {"x": 0.0, "y": 0.5, "theta_deg": 0.0}
    data["goal"] = {"x": 0.0, "y": 0.0, "theta_deg": 0.0}
    p = tmp_path / "blocked.yaml"
    p.write_text(yaml.safe_dump(data))
    r = robotd("sweep", str(p), "--grid", "2,2", "--out-dir", str(tmp_path / "out"))
    assert r.returncode == 2
    assert r.stderr.strip() == ("robotd: error: --grid: no cell centre of the 2×2 grid lies in free space; "
                                "use a finer grid")
    assert not (tmp_path / "out").exists()
