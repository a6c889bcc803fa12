"""Telemetry: Zenoh bus → MCAP recorder, crash safety, replay, plot."""

import contextlib
import json
import math
import signal
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
from helpers import ANY_LOOPBACK, coloured_share, png_content, procs, read_stderr_until, robotd
from mcap.reader import make_reader

from robotd.telemetry.logread import read_log
from robotd.telemetry.recorder import stream_of
from robotd.telemetry.schemas import schema_for

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / "configs" / "sim.yaml"


def cfg_file(tmp_path, **telemetry):
    data = yaml.safe_load(SIM.read_text())
    data["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": [ANY_LOOPBACK], **telemetry}
    # start-up is mission time: at --speed 10 the default 2 s is 0.2 s of a loaded machine's real time
    data["loop"]["startup_timeout_s"] = 30.0
    p = tmp_path / "sim.yaml"
    p.write_text(yaml.safe_dump(data))
    return p



@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    r = robotd("run", str(cfg_file(tmp)), "--speed", "10", "--json", "-q")
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def test_recorded_run_reads_back_with_schemas_counts_and_order(recorded_run):
    path = recorded_run["log"]
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes  # clean stop: summary and index
        counts: dict[str, int] = {}
        last: dict[str, int] = {}
        validators = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert msg.log_time >= last.get(channel.topic, 0)  # per channel, in order
            last[channel.topic] = msg.log_time
            # the schema stored with the channel is the published one for its stream, not whatever the
            # recorder wrote; messages are checked against the published one
            published = schema_for(stream_of(channel.topic))
            assert schema.name == published["title"] and json.loads(schema.data) == published, channel.topic
            v = validators.setdefault(channel.topic, jsonschema.Draft7Validator(published))
            v.validate(json.loads(msg.data))
    ticks = recorded_run["loop"]["ticks"]
    assert counts["robotd/sim1/tick"] == ticks
    commanded = sum(1 for _, _, m in read_log(path).stream("tick") if m["commanded"])
    assert counts["robotd/sim1/cmd"] == commanded > 0.9 * ticks
    assert counts["robotd/sim1/scene"] >= 1 and counts["robotd/sim1/pose/filtered"] > ticks
    assert {"robotd/sim1/mission", "robotd/sim1/loop", "robotd/sim1/diagnostics"} <= set(counts)
    assert {"robotd/sim1/pose/raw", "robotd/sim1/scene", "robotd/sim1/tick", "robotd/sim1/cmd"} <= set(validators)


def test_replay_of_a_daemon_run_gives_identical_commands(recorded_run):
    r = robotd("replay", recorded_run["log"], "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["identical"] and out["commands"] > 100 and out["max_abs_diff"]["omega"] == 0.0


def test_replay_of_a_sim_run_is_identical_and_a_changed_gain_is_not(tmp_path):
    r = robotd("sim", str(ROOT / "configs" / "paper-s2-hybrid.yaml"), "--json", "--no-plot", "--out-dir",
               str(tmp_path))
    log = json.loads(r.stdout)["log"]
    same = robotd("replay", log, "--json")
    assert same.returncode == 0 and json.loads(same.stdout)["identical"]
    data = yaml.safe_load((ROOT / "configs" / "paper-s2-hybrid.yaml").read_text())
    data["controller"]["k2"] = 12.0
    p = tmp_path / "k2.yaml"
    p.write_text(yaml.safe_dump(data))
    other = robotd("replay", log, "--config", str(p), "--json")
    assert other.returncode == 1
    out = json.loads(other.stdout)
    assert not out["identical"] and out["max_abs_diff"]["omega_raw"] > 0 and out["rms_diff"]["omega_raw"] > 0


@contextlib.contextmanager
def daemon_past(tmp_path, t_min):
    """A `robotd run` child whose progress has passed mission time ``t_min``; reaped on the way out."""
    with procs() as ps:
        proc = ps.start("run", str(cfg_file(tmp_path)), "--json")
        t = 0.0
        while t < t_min:
            line = read_stderr_until(proc, "t=")
            t = float(line.split("t=")[1].split("s")[0])
        yield proc, t


def test_sigkill_loses_at_most_about_a_second(tmp_path):
    with daemon_past(tmp_path, 2.0) as (proc, t_seen):
        proc.kill()
        proc.wait(timeout=30)
    (path,) = (tmp_path / "logs").glob("*.mcap")
    log = read_log(path)
    assert not log.complete  # no summary after a SIGKILL …
    ticks = log.stream("tick")
    assert ticks  # … but everything up to the last chunk reads back
    assert t_seen - ticks[-1][2]["t"] <= 1.0
    assert log.config_yaml() is not None


def test_sigterm_writes_summary_and_index(tmp_path):
    with daemon_past(tmp_path, 1.0) as (proc, _):
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 143
    s = json.loads(out)
    with open(s["log"], "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes and summary.statistics.message_count > 0
    assert read_log(s["log"]).complete


def test_plot_has_the_expected_axes_and_series(recorded_run):
    from robotd.offline import plotting
    from robotd.offline.replay import config_from_log

    log = read_log(recorded_run["log"])
    fig = plotting.log_figure(log, config_from_log(log), "sim1")
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels == ["y [m]", "x [m]", "y [m]", "θ [deg]", "v [m/s]", "ω [rad/s]"]
    path_ax, x_ax = fig.axes[0], fig.axes[1]
    assert "path (filtered)" in [ln.get_label() for ln in path_ax.lines]
    assert {"raw", "filtered", "goal"} <= {ln.get_label() for ln in x_ax.lines}
    goal_line = next(ln for ln in x_ax.lines if ln.get_label() == "goal")
    assert goal_line.get_ydata()[0] == 0.0  # S1 goal x
    assert len(fig.axes[4].lines[0].get_xdata()) > 100  # v series


def test_plot_cli_writes_a_figure_with_drawn_content(recorded_run, tmp_path):
    out = tmp_path / "p.png"
    r = robotd("plot", recorded_run["log"], "--out", str(out))
    assert r.returncode == 0, r.stderr
    px = png_content(out)
    # six panels of series: ink over much of the image in many colours (empty axes: ~6 % ink,
    # 3 colours, none of it in colour), coloured curves in at least five of the six panel areas
    assert px["drawn"] > 0.07 and px["colours"] >= 6 and px["coloured"] > 0.003, {
        k: px[k] for k in ("drawn", "colours", "coloured")}
    rgb, h, w = px["rgb"], px["height"], px["width"]
    # the path on the left in colour; on the right five stacked time panels (x, y, θ in colour,
    # v and ω in black and orange), each with a curve drawn inside its plot area
    assert coloured_share(rgb, slice(0, h), slice(0, w // 2)) > 0.001  # a thin path: ~0.2 % of the half
    bands = [slice(int(h * (0.06 + 0.18 * k)), int(h * (0.06 + 0.18 * (k + 1)))) for k in range(5)]
    right = slice(int(w * 0.58), int(w * 0.98))
    ink = [float((rgb[b, right].min(axis=-1) < 128).mean()) for b in bands]  # dark or coloured pixels
    assert all(s > 0.01 for s in ink), ink
    assert sum(coloured_share(rgb, b, right) > 0.001 for b in bands[:3]) == 3
    r = robotd("plot", str(tmp_path / "missing.mcap"))
    assert r.returncode == 2 and "log not found" in r.stderr


def test_replay_pose_source_reruns_a_recorded_mission(recorded_run, tmp_path):
    data = yaml.safe_load(SIM.read_text())
    data["pose_source"] = {"type": "replay", "file": recorded_run["log"]}
    # a start pose the recording never had: poses from anywhere but the file would show it
    data["start"] = {"x": -0.5, "y": 0.5, "theta_deg": 90.0}
    data["telemetry"] = {"listen": [ANY_LOOPBACK], "log_dir": str(tmp_path / "logs")}
    data["loop"]["startup_timeout_s"] = 30.0  # mission time, at --speed 10
    p = tmp_path / "replay.yaml"
    p.write_text(yaml.safe_dump(data))
    r = robotd("run", str(p), "--speed", "10", "--json", "-q")
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads(r.stdout)
    assert s["arrived"] and s["stopped"] and s["pose"]["received"] > 100

    def poses(path):
        out = []
        for _, _, m in read_log(path).stream("pose/raw"):
            pos, q = m["pose"]["position"], m["pose"]["orientation"]
            out.append((pos["x"], pos["y"], 2 * math.atan2(q["z"], q["w"])))
        return out

    original, replayed = np.array(poses(recorded_run["log"])), np.array(poses(s["log"]))
    assert len(replayed) == s["pose"]["received"] <= len(original)
    # the loop saw the recorded poses, in order, from the recorded start — not the configured one
    diff = replayed - original[: len(replayed)]
    diff[:, 2] = np.angle(np.exp(1j * diff[:, 2]))
    assert np.abs(diff).max() < 1e-9
    assert np.abs(replayed[0, :2] - (0.5, 0.7)).max() < 1e-9


def test_the_bus_feeds_its_recorder_once_and_other_sessions_get_the_same_samples(tmp_path):
    """#27: the daemon's recorder is fed in-process and its subscription takes only other sessions'
    samples; the wire carries a key only while someone subscribes; the daemon's own session only
    while ``Bus.in_session`` says so. Checked against another session's subscriber and the mcap
    library's reader: every sample once, the same bytes and attachment, a forged one still refused."""
    import queue
    import threading

    import zenoh
    from helpers import PortTaken, on_free_port

    from robotd.telemetry.bus import Bus, BusError, BusSettings, open_session, read_wall_attachment
    from robotd.telemetry.recorder import Recorder

    def daemon_session(port: int):  # noqa: ANN202
        try:
            return open_session(BusSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        except BusError as e:
            raise PortTaken from e

    port, a = on_free_port(daemon_session)
    b = open_session(BusSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        bus = Bus(a, "t1")
        bus.in_session = []
        rec = Recorder(a, "robotd/t1/**", tmp_path / "t1.mcap").start(bus)
        remote: queue.Queue = queue.Queue()
        local: queue.Queue = queue.Queue()

        def keep(q: queue.Queue):  # noqa: ANN202
            return lambda s: q.put((str(s.key_expr), s.payload.to_bytes(), read_wall_attachment(s.attachment)))

        sub_b = b.declare_subscriber("robotd/t1/tick", keep(remote))
        sub_a = a.declare_subscriber("robotd/t1/tick", keep(local))
        # wait until b's subscription has reached the daemon's session (Zenoh's matching status)
        probe = a.declare_publisher("robotd/t1/tick", allowed_destination=zenoh.Locality.REMOTE)
        matched = threading.Event()
        listener = probe.declare_matching_listener(lambda st: matched.set() if st.matching else None)
        assert probe.matching_status.matching or matched.wait(10), "the other session's subscriber never matched"
        listener.undeclare()
        probe.undeclare()
        sent = []
        for k in range(40):
            if k == 20:
                bus.in_session.append(lambda: True)  # e.g. a Foxglove client started watching
            msg = {"t": k * 0.01, "k": k, "lateness_ms": 0.1, "compute_ms": 0.05, "pose_age_ms": None,
                   "state": "running", "commanded": k % 2 == 0}
            bus.publish("tick", msg, 1_700_000_000.0 + k)
            sent.append(msg)
        got = [remote.get(timeout=10) for _ in range(40)]
        assert [json.loads(p) for _, p, _ in got] == sent
        assert {t for t, _, _ in got} == {"robotd/t1/tick"}
        assert [w for _, _, w in got] == [int((1_700_000_000.0 + k) * 1e9) for k in range(40)]
        mine = [local.get(timeout=10) for _ in range(20)]
        assert [json.loads(p)["k"] for _, p, _ in mine] == list(range(20, 40))  # only while watched
        assert local.empty()
        # another session on the robot's key space: recorded when valid, refused when not
        pb = b.declare_publisher("robotd/t1/tick")
        pb.put(b'{"nope": 1}')
        b.put("robotd/t1/diagnostics", json.dumps({"t": 1.0, "event": "from b"}))
        rec.stop(expect=42, timeout=10)
        pb.undeclare()
        sub_a.undeclare()
        sub_b.undeclare()
        bus.close()
    finally:
        b.close()
        a.close()
    assert rec.received == 42 and rec.invalid == {"robotd/t1/tick": 1}
    with open(tmp_path / "t1.mcap", "rb") as f:
        msgs = [(ch.topic, json.loads(m.data), m.publish_time) for _, ch, m in make_reader(f).iter_messages()]
    ticks = [(d, pt) for t, d, pt in msgs if t == "robotd/t1/tick"]
    assert [d for d, _ in ticks] == sent  # each once, as sent
    assert [pt for _, pt in ticks] == [int((1_700_000_000.0 + k) * 1e9) for k in range(40)]
    assert [d for t, d, _ in msgs if t == "robotd/t1/diagnostics"] == [{"t": 1.0, "event": "from b"}]
    validator = jsonschema.Draft7Validator(schema_for("tick"))
    assert all(validator.is_valid(d) for d, _ in ticks)
