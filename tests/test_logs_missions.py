"""Every log first-class: a `serve` log with three missions and a router-mode `record` log of the same
run both carry each mission's config and goal, replay identical mission by mission and plot; readers
skip forged messages and say so; empty logs and unknown robots or missions are usage errors."""

import json
import math
from pathlib import Path

import pytest
import yaml
from helpers import free_port, robotd
from mcap.reader import make_reader
from test_fleet import Procs, ask, until, wait_line

from robotd.telemetry.bus import BusSettings, open_session
from robotd.telemetry.logread import read_log
from robotd.telemetry.recorder import MISSION_METADATA, McapLog

ROOT = Path(__file__).resolve().parent.parent
GOALS = [(0.0, 0.0, 0.0), (-0.4, -0.3, 90.0), (0.0, -0.5, 180.0)]


@pytest.fixture(scope="module")
def three_missions(tmp_path_factory):
    """`robotd serve` (embedded recorder) joined to a router-mode `robotd record`; three missions, and a
    forged `cmd` without `pose` put on the robot's key by another session during the second one."""
    tmp = tmp_path_factory.mktemp("missions")
    port = free_port()
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["robot"]["id"] = "m1"
    d["telemetry"] = {"mode": "peer", "listen": [f"tcp/127.0.0.1:{free_port()}"],
                      "connect": [f"tcp/127.0.0.1:{port}"], "log_dir": str(tmp / "logs")}
    cfg = tmp / "m1.yaml"
    cfg.write_text(yaml.safe_dump(d))
    router_log = tmp / "router.mcap"
    procs = Procs()
    try:
        rec = procs.start("record", "--mode", "router", "--listen", f"tcp/127.0.0.1:{port}", "--out",
                          str(router_log))
        wait_line(rec, "recording")
        srv = procs.start("serve", str(cfg), "--speed", "4")
        wait_line(srv, "serving")
        until(lambda: ask(port, "m1", "status", timeout=1.0))
        forger = open_session(BusSettings(mode="client", listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
        try:
            for n, goal in enumerate(GOALS, 1):
                ok, body = ask(port, "m1", "start", {"robot": "m1", "goal": list(goal)})
                assert ok, body
                if n == 2:
                    forger.put("robotd/m1/cmd", json.dumps({"t": 1.0, "k": 3, "v": 9.9}))
                    forger.put("robotd/m1/pose/raw", b"\xff not json")
                until(lambda n=n: (s := ask(port, "m1", "status", timeout=1.0)) and s[1]["state"] == "idle"
                      and s[1]["missions"] == n, timeout=60)
        finally:
            forger.close()
        errs = {}
        for name, p in (("serve", srv), ("record", rec)):  # the daemon first, then its router
            p.terminate()
            errs[name] = p.communicate(timeout=30)[1]
        assert srv.returncode == 143 and rec.returncode == 0, errs
        (serve_log,) = (tmp / "logs").glob("m1-serve-*.mcap")
        return {"serve": serve_log, "router": router_log, "tmp": tmp, "record_stderr": errs["record"]}
    finally:
        procs.close()


@pytest.mark.parametrize("which", ["serve", "router"])
def test_each_mission_replays_identical_with_its_own_goal(three_missions, which):
    log = three_missions[which]
    r = robotd("replay", str(log), "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["identical"] and len(out["missions"]) == 3
    for m, goal in zip(out["missions"], GOALS):
        assert m["identical"] and m["commands"] > 50, m
        assert m["goal"] == pytest.approx(list(goal))
    # the recorders skipped the forged messages at the door
    assert out["skipped_invalid"] == {}
    one = robotd("replay", str(log), "--mission", "2", "--json")
    assert one.returncode == 0 and [m["mission"] for m in json.loads(one.stdout)["missions"]] == [2]


@pytest.mark.parametrize("which", ["serve", "router"])
def test_every_mission_has_its_config_and_goal_as_metadata(three_missions, which):
    with open(three_missions[which], "rb") as fh:
        recs = [m for m in make_reader(fh).iter_metadata() if m.name == MISSION_METADATA]
    assert [r.metadata["mission"] for r in recs] == ["1", "2", "3"]
    for r, (x, y, th) in zip(recs, GOALS):
        assert json.loads(r.metadata["goal"]) == pytest.approx([x, y, math.radians(th)])
        assert yaml.safe_load(r.metadata["yaml"])["robot"]["id"] == "m1"


def test_router_recorder_counted_the_forged_messages(three_missions):
    err = three_missions["record_stderr"]
    assert "2 invalid skipped (1 from robotd/m1/cmd, 1 from robotd/m1/pose/raw)" in err, err
    log = read_log(three_missions["router"])
    assert not log.skipped  # nothing invalid was written
    assert all("v" not in m or "pose" in m for _, _, m in log.stream("cmd", "m1"))


@pytest.mark.parametrize("which", ["serve", "router"])
def test_plot_draws_three_missions_with_outcomes(three_missions, which):
    out = three_missions["tmp"] / f"{which}.png"
    r = robotd("plot", str(three_missions[which]), "--out", str(out))
    assert r.returncode == 0 and out.is_file(), r.stderr
    from robotd.offline import plotting
    from robotd.offline.replay import config_for, select

    log = read_log(three_missions[which])
    spans = select(log)
    fig = plotting.log_figure(log, robot="m1", spans=spans, configs=[config_for(log, sp) for sp in spans])
    title = fig._suptitle.get_text()
    assert [f"m1 mission {i}:" in title for i in (1, 2, 3)] == [True] * 3
    path_ax = fig.axes[0]
    assert {ln.get_label() for ln in path_ax.lines} >= {"mission 1", "mission 2", "mission 3"}
    # no line across the gap between missions: the joined series hold NaN breaks
    import numpy as np

    x_ax = fig.axes[1]
    filtered = next(ln for ln in x_ax.lines if ln.get_label() == "filtered")
    assert np.isnan(np.asarray(filtered.get_ydata(), dtype=float)).sum() == 2


def forged_copy(src: Path, dst: Path) -> None:
    """A log as a recorder without validation would have written it: the real messages plus forged ones."""
    log = read_log(src)
    out = McapLog(dst, log.metadata)
    for topic, msgs in log.messages.items():
        for lt, pt, m in msgs:
            out.write(topic, json.dumps(m).encode(), lt, pt)
    t = max(lt for msgs in log.messages.values() for lt, _, _ in msgs)
    out.write("robotd/sim1/cmd", json.dumps({"t": 1.0, "k": 3, "v": 9.9}).encode(), t, t)  # no pose
    out.write("robotd/sim1/cmd", b"{broken", t, t)
    out.write("robotd/sim1/pose/raw", json.dumps({"pose": "here"}).encode(), t, t)
    out.close()


def test_forged_messages_are_skipped_counted_and_reported(tmp_path):
    r = robotd("sim", str(ROOT / "configs" / "sim.yaml"), "--json", "--no-plot", "--out-dir", str(tmp_path))
    forged = tmp_path / "forged.mcap"
    forged_copy(Path(json.loads(r.stdout)["log"]), forged)
    rep = robotd("replay", str(forged), "--json")
    assert rep.returncode == 0, rep.stderr
    out = json.loads(rep.stdout)
    assert out["identical"] and out["skipped_invalid"] == {"robotd/sim1/cmd": 2, "robotd/sim1/pose/raw": 1}
    assert "skipped 3 messages" in rep.stderr and "2 from robotd/sim1/cmd" in rep.stderr
    assert "Traceback" not in rep.stderr
    png = tmp_path / "f.png"
    pl = robotd("plot", str(forged), "--out", str(png))
    assert pl.returncode == 0 and png.is_file() and "skipped 3 messages" in pl.stderr, pl.stderr


def test_empty_log_unknown_robot_and_mission_are_usage_errors(tmp_path):
    empty = tmp_path / "empty.mcap"
    McapLog(empty).close()
    r = robotd("sim", str(ROOT / "configs" / "sim.yaml"), "--json", "--no-plot", "--out-dir", str(tmp_path))
    log = json.loads(r.stdout)["log"]
    cases = [(("replay", str(empty)), "no robotd messages"), (("plot", str(empty)), "no robotd messages"),
             (("replay", log, "--robot", "ghost"), "no robot 'ghost'"),
             (("plot", log, "--robot", "ghost"), "no robot 'ghost'"),
             (("replay", log, "--mission", "4"), "no mission 4"), (("plot", log, "--mission", "4"), "no mission 4")]
    for args, why in cases:
        r = robotd(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert r.stderr.startswith("robotd: error: ") and why in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "empty.png").exists()


def test_plot_with_config_for_a_log_without_one(tmp_path):
    """A late standalone recorder has no config: `plot` says so (exit 2) and takes --config."""
    r = robotd("sim", str(ROOT / "configs" / "sim.yaml"), "--json", "--no-plot", "--out-dir", str(tmp_path))
    src = read_log(json.loads(r.stdout)["log"])
    bare = tmp_path / "bare.mcap"
    out = McapLog(bare)  # no metadata at all
    for topic, msgs in src.messages.items():
        for lt, pt, m in msgs:
            out.write(topic, json.dumps(m).encode(), lt, pt)
    out.close()
    no = robotd("plot", str(bare))
    assert no.returncode == 2 and "pass --config" in no.stderr
    png = tmp_path / "bare.png"
    yes = robotd("plot", str(bare), "--config", str(ROOT / "configs" / "sim.yaml"), "--out", str(png))
    assert yes.returncode == 0 and png.is_file(), yes.stderr
