"""A newcomer's first hour (issue #28): nothing simulated silently, one source for a run's numbers,
every CONFIG argument takes a shipped name, old and new Foxglove clients, figures for a paper."""

from __future__ import annotations

import asyncio
import json
import re
from pathlib import Path

import pytest
import websockets
import yaml
from helpers import ROOT, free_port, robotd

from robotd.telemetry.bus import BusSettings, open_session

# --- say what is real ----------------------------------------------------------------------------


def scenario_without_adapters(tmp_path, **telemetry):  # noqa: ANN001, ANN201
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    del d["pose_source"], d["drive"]
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": ["tcp/127.0.0.1:0"], **telemetry}
    p = tmp_path / "scenario.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


JOURNAL_LEVEL = re.compile(r"^robotd: (?:info|notice|warning|error): ", re.M)


def test_run_on_a_scenario_without_adapters_needs_sim_and_moves_nothing(tmp_path):
    cfg = scenario_without_adapters(tmp_path)
    r = robotd("run", str(cfg), "-q", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotd: error: pose_source: not in "), lines
    assert "--sim" in lines[0] and "robotd sim" in lines[0] and "robotd demo" in lines[0]
    assert not list(tmp_path.glob("**/*.mcap"))  # refused before telemetry started
    j = robotd("run", str(cfg), "--json", "-q", cwd=tmp_path)
    out = json.loads(j.stdout)
    assert j.returncode == 2 and out["exit_code"] == 2 and out["problems"][0]["field"] == "pose_source"


def test_a_simulated_run_says_so_first_in_every_progress_line_in_its_summary_and_json(tmp_path):
    cfg = scenario_without_adapters(tmp_path)
    r = robotd("run", str(cfg), "--sim", "--speed", "10", cwd=tmp_path)
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr  # arrival is not the point here
    # stderr is a pipe here: the journal form, each line with its level (docs/service.md)
    err = [JOURNAL_LEVEL.sub("", ln) for ln in r.stderr.strip().splitlines()]
    assert err[0] == "simulated run: pose_source (sim), drive (mock) — no hardware is driven", err
    progress = [ln for ln in err if ln.startswith("t=")]
    assert progress and all(ln.endswith("[simulated]") for ln in progress), progress
    assert r.stdout.splitlines()[0].endswith("(simulated: no hardware was driven)"), r.stdout
    j = robotd("run", str(cfg), "--sim", "--speed", "10", "--json", "-q", cwd=tmp_path)
    assert json.loads(j.stdout)["simulated"] is True


def sim_yaml(tmp_path) -> Path:  # noqa: ANN001
    """configs/sim.yaml (it names the sim and mock adapters) on a Zenoh port of its own."""
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": ["tcp/127.0.0.1:0"]}
    p = tmp_path / "sim.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_a_config_that_names_its_adapters_runs_without_sim_and_still_says_simulated(tmp_path):
    j = robotd("run", str(sim_yaml(tmp_path)), "--speed", "10", "--json", "-q", cwd=tmp_path)
    assert j.returncode in (0, 1) and "Traceback" not in j.stderr, j.stderr
    assert json.loads(j.stdout)["simulated"] is True
    assert JOURNAL_LEVEL.sub("", j.stderr).startswith("simulated run:"), j.stderr


def test_calibrate_on_a_simulated_pose_source_says_so_before_asking_anything(tmp_path):
    r = robotd("calibrate", "sim", "--mocap", "0.5,0.5", "--mocap", "-0.5,0.5", input="", cwd=tmp_path,
               timeout=120)
    first = r.stderr.splitlines()[0]
    assert first.startswith("robotd: simulated") and "pose_source (sim)" in first, r.stderr
    assert "put the robot" not in first


def test_serve_on_a_scenario_without_adapters_needs_sim_as_run_does(tmp_path):
    cfg = scenario_without_adapters(tmp_path)
    r = robotd("serve", str(cfg), cwd=tmp_path, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotd: error: pose_source: not in "), lines
    assert "its missions would drive a simulated robot" in lines[0] and "--sim" in lines[0], lines
    j = robotd("serve", str(cfg), "--log-format", "json", cwd=tmp_path, timeout=60)
    objs = [json.loads(ln) for ln in j.stderr.strip().splitlines()]
    assert j.returncode == 2 and len(objs) == 1, j.stderr  # one JSON object, nothing else
    assert objs[0]["level"] == "error" and objs[0]["field"] == "pose_source" and objs[0]["exit_code"] == 2
    assert not list(tmp_path.glob("**/*.mcap"))  # refused before the bus or the recorder started


def test_serve_with_sim_serves_and_says_its_missions_are_simulated(tmp_path):
    from zenoh_lab import Proc

    cfg = scenario_without_adapters(tmp_path)
    d = Proc("serve", str(cfg), "--sim", "--log-format", "json", cwd=tmp_path)
    try:
        assert json.loads(d.wait_line("serving"))["event"].startswith("serving robotd/sim1/mission/")
        line = json.loads(d.wait_line("simulated adapters"))  # before any mission
        assert line["event"] == "simulated adapters: pose_source (sim), drive (mock) — no hardware is driven", line
    finally:
        code = d.stop()
    assert code == 143, "".join(d.err)  # SIGTERM, as documented


def test_a_reload_that_drops_the_adapters_is_refused_without_sim(tmp_path):
    """SIGHUP cannot turn a served robot into a simulated one: the old config stays."""
    import signal

    from zenoh_lab import Proc

    cfg = sim_yaml(tmp_path)
    d = Proc("serve", str(cfg), "--log-format", "json", cwd=tmp_path)
    try:
        d.wait_line("serving")
        scenario = yaml.safe_load(cfg.read_text())
        del scenario["pose_source"], scenario["drive"]
        cfg.write_text(yaml.safe_dump(scenario))
        d.p.send_signal(signal.SIGHUP)
        refused = json.loads(d.wait_line("config reload refused"))
        assert "pose_source: not in the new config" in refused["reason"] and "--sim" in refused["reason"], refused
    finally:
        code = d.stop()
    assert code == 143, "".join(d.err)


def test_service_refuses_a_config_whose_serve_would_need_sim(tmp_path):
    """The unit runs `robotd serve CONFIG` without --sim: for a scenario it would never start."""
    r = robotd("service", "show", "lab-s3", cwd=tmp_path, timeout=60)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("robotd: error: pose_source: not in lab-s3") and "--sim" in r.stderr, r.stderr


# a third-party adapter package (not robotd's, found only through its entry points): one source
# that says it is simulated, as a lab's own simulator would
THIRD_PARTY_SOURCE = """
from robotd.runtime.adapters import PoseSample

class LabSimSource:
    simulated = True  # a stand-in for the mocap: robotd must say so

    def __init__(self, clock):
        self.clock = clock

    async def open(self):
        pass

    async def poses(self):
        while True:
            yield PoseSample(self.clock.now(), 0.5, 0.5, 0.0)
            await self.clock.sleep(0.01)

    async def close(self):
        pass

def create(options, ctx):
    return LabSimSource(ctx.clock)
"""


def third_party_package(tmp_path) -> dict:  # noqa: ANN001
    """The environment of a subprocess that sees a third-party adapter distribution on PYTHONPATH."""
    import os

    site = tmp_path / "site"
    dist = site / "lab_sim_adapters-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-sim-adapters\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[robotd.pose_sources]\nlab_sim = lab_sim_adapters:create\n")
    (site / "lab_sim_adapters.py").write_text(THIRD_PARTY_SOURCE)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))}


def test_calibrate_recognises_a_third_party_simulated_adapter(tmp_path):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["pose_source"] = {"type": "lab_sim"}
    d["drive"] = {"type": "coroware_serial", "port": str(tmp_path / "no-such-tty")}  # real: not named simulated
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    r = robotd("calibrate", str(p), "--mocap", "0.5,0.5", "--mocap", "-0.5,0.5", input="", cwd=tmp_path,
               env=third_party_package(tmp_path), timeout=120)
    first = r.stderr.splitlines()[0]
    assert first.startswith("robotd: simulated calibration: pose_source (lab_sim) —"), r.stderr
    assert "drive" not in first.split("—")[0]  # the real drive is not called simulated


# --- Foxglove: the current and the legacy subprotocol ------------------------------------------------


@pytest.fixture
def bridge():
    from robotd.telemetry.foxglove import FoxgloveBridge, robot_topics

    s = open_session(BusSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    fox = FoxgloveBridge(s, "127.0.0.1:0", robot_topics("r1"))
    try:
        yield fox
    finally:
        fox.stop()
        s.close()


async def server_info(url: str, subprotocols: list[str]) -> tuple[str, dict, int]:
    """Connect offering ``subprotocols`` (the `websockets` package, not foxglove-sdk); the
    subprotocol chosen, the first (serverInfo) message and how many channels were advertised."""
    async with websockets.connect(url, subprotocols=subprotocols, open_timeout=10) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        adv = json.loads(await asyncio.wait_for(ws.recv(), 10))
        return ws.subprotocol, info, len(adv.get("channels", []))


@pytest.mark.parametrize("offered", [["foxglove.websocket.v1"], ["foxglove.sdk.v1"],
                                     ["foxglove.sdk.v1", "foxglove.websocket.v1"]])
def test_old_and_new_foxglove_clients_are_both_served(bridge, offered):
    chosen, info, channels = asyncio.run(server_info(bridge.url, offered))
    assert chosen == offered[0]  # what the client asked for, so it accepts the handshake
    assert info["op"] == "serverInfo" and channels >= 10


def test_a_client_offering_neither_subprotocol_is_refused_with_400(bridge):
    async def attempt() -> None:
        async with websockets.connect(bridge.url, subprotocols=["something.else"], open_timeout=10):
            pass

    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        asyncio.run(attempt())
    assert e.value.response.status_code == 400


def test_the_legacy_subprotocol_rewrite_leaves_current_clients_untouched():
    from robotd.telemetry.foxglove_legacy import rewrite_request, rewrite_response

    current = b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    assert rewrite_request(current) == (current, False)
    legacy = b"GET / HTTP/1.1\r\nHost: x\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n\r\n"
    head, was = rewrite_request(legacy)
    assert was and head.endswith(b"\r\n\r\n") and b"foxglove.sdk.v1" in head and b"websocket.v1" not in head
    resp = rewrite_response(b"HTTP/1.1 101 Switching Protocols\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
    assert re.search(rb"Sec-WebSocket-Protocol: foxglove\.websocket\.v1\r\n\r\n$", resp)


# --- every CONFIG argument takes a shipped name -----------------------------------------------------


def config_commands() -> list[list[str]]:
    """Every command (and sub-command) of the typer app with a CONFIG argument, as argv prefixes."""
    import typer

    from robotd.cli import app

    found: list[list[str]] = []

    def walk(cmd, path: list[str]) -> None:  # noqa: ANN001 — a command or group of typer's click
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        elif any(p.param_type_name == "argument" and p.name == "config" for p in cmd.params):
            found.append(path)

    walk(typer.main.get_command(app), [])
    return found


def test_the_walk_finds_the_commands_that_take_a_config():
    names = {" ".join(c) for c in config_commands()}
    assert {"sim", "check", "field", "sweep", "run", "serve", "calibrate", "demo"} <= names, names


@pytest.mark.parametrize("command", [" ".join(c) for c in config_commands()])
def test_every_config_argument_takes_a_shipped_name(tmp_path, command):
    # a shipped config the loader refuses: every command must find it by name and refuse it for
    # its content (exit 2, the field named), never "config file not found"; nothing starts
    r = robotd(*command.split(), "paper-s1-as-printed", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "not found" not in r.stderr and "world.obstacles[0]:" in r.stderr, r.stderr
    r = robotd(*command.split(), "no-such-config", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "config file not found: no-such-config" in r.stderr and "lab-s3" in r.stderr


def test_check_takes_a_shipped_name(tmp_path):
    r = robotd("check", "lab-s3", cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and r.stdout.startswith("lab-s3: valid"), (r.stdout, r.stderr)


def test_demo_hold_keeps_foxglove_up_after_the_mission_until_ctrl_c(tmp_path):
    import signal
    import subprocess

    from helpers import CLI, read_stderr_until

    port = free_port()
    p = subprocess.Popen([*CLI, "demo", f"--foxglove=127.0.0.1:{port}", "--hold", "-q", "--out-dir",
                          str(tmp_path / "logs")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=tmp_path)
    try:
        line = read_stderr_until(p, "robotd: holding the Foxglove server at", 120)
        assert f"ws://127.0.0.1:{port}" in line, line
        assert p.poll() is None  # the mission is over, the server is still there

        async def late_viewer() -> int:
            """A legacy client connecting after the mission still gets the run's poses."""
            async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"],
                                          open_timeout=10) as ws:
                channels: dict[str, int] = {}
                while "robotd/sim1/pose/filtered" not in channels:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                    if msg["op"] == "advertise":
                        channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": 1, "channelId": channels["robotd/sim1/pose/filtered"]}]}))
                n = 0
                while n < 20:
                    frame = await asyncio.wait_for(ws.recv(), 10)
                    n += isinstance(frame, bytes) and frame[0] == 0x01
                return n

        assert asyncio.run(late_viewer()) >= 20
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 0 and "Traceback" not in err, err  # the mission's exit code: arrived
        assert out.startswith("arrived after"), out
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


def test_hold_needs_foxglove(tmp_path):
    r = robotd("demo", "--hold", cwd=tmp_path)
    assert r.returncode == 2 and "--hold: only with --foxglove" in r.stderr


# --- one source of truth for a run's numbers ----------------------------------------------------------


def plot_title(log_path: str) -> str:
    from robotd.offline import plotting
    from robotd.offline.replay import config_for
    from robotd.telemetry.logread import read_log

    log = read_log(log_path)
    spans = log.missions(log.robots[0])
    fig = plotting.log_figure(log, robot=log.robots[0], spans=spans, configs=[config_for(log, sp) for sp in spans])
    title = fig._suptitle.get_text()
    import matplotlib.pyplot as plt

    plt.close(fig)
    return title


TITLE = re.compile(r"arrived after ([\d.]+) s, errors ([\d.]+) cm, ([\d.]+)°")


def test_demo_text_json_and_plot_title_give_the_same_numbers(tmp_path):
    j = robotd("demo", "--json", "-q", "--out-dir", str(tmp_path / "a"), cwd=tmp_path, timeout=120)
    assert j.returncode == 0, j.stderr
    s = json.loads(j.stdout)
    dur, cm, deg = TITLE.search(plot_title(s["log"])).groups()
    assert (dur, cm, deg) == (f"{s['duration_s']:.2f}", f"{s['position_error_m'] * 100:.2f}",
                              f"{s['heading_error_deg']:.2f}"), (plot_title(s["log"]), s)
    for e in s.get("events", []):  # mission times, within the mission
        assert 0 <= float(e.split("s ", 1)[0][2:]) <= s["duration_s"], e

    t = robotd("demo", "-q", "--out-dir", str(tmp_path / "b"), cwd=tmp_path, timeout=120)
    assert t.returncode == 0, t.stderr
    head = t.stdout.splitlines()[0]
    m = re.search(r"after ([\d.]+) s .*measured errors ([\d.]+) cm, ([\d.]+)°\); .*?(\d+) serial commands"
                  r"(?: sent \((\d+) received by the board\))?", head)
    assert m, head
    log = re.search(r"log: (\S+\.mcap)", t.stdout).group(1)
    assert TITLE.search(plot_title(log)).groups() == m.groups()[:3]  # --out-dir was absolute: so are these
    serial = re.search(r"serial: (\S+\.jsonl)", t.stdout).group(1)
    lines = Path(serial).read_text().splitlines()
    received = len(lines) - 1  # the first line is the summary
    assert received == int(m.group(5) or m.group(4)), (head, received)
    assert "{'" not in t.stdout  # sentences, not a Python dict


# --- figures for a paper ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spiky_log(tmp_path_factory):
    """`robotd sim --plant hardware`: mocap spikes (a start-up burst, then 0.5 % of frames) in the log."""
    out = tmp_path_factory.mktemp("sim")
    r = robotd("sim", "sim", "--plant", "hardware", "--no-plot", "--json", "--out-dir", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["log"]


def test_spikes_are_markers_that_do_not_set_the_axis_limits(spiky_log):
    import math

    from robotd.offline import plotting
    from robotd.offline.replay import config_for
    from robotd.telemetry.logread import read_log

    log = read_log(spiky_log)
    spans = log.missions("sim1")
    # the filtered heading's range, straight from the log's quaternions (not from the plot code)
    th = [math.degrees(2 * math.atan2(m["pose"]["orientation"]["z"], m["pose"]["orientation"]["w"]))
          for _, _, m in log.messages["robotd/sim1/pose/filtered"]]
    rej = [math.degrees(2 * math.atan2(m["pose"]["orientation"]["z"], m["pose"]["orientation"]["w"]))
           for _, _, m in log.messages["robotd/sim1/pose/rejected"]]
    assert rej, "the hardware plant's spikes reached the log"
    fig = plotting.log_figure(log, robot="sim1", spans=spans, configs=[config_for(log, sp) for sp in spans])
    theta_ax = next(a for a in fig.axes if a.get_ylabel() == "θ [deg]")
    lo, hi = theta_ax.get_ylim()
    span = max(th) - min(th)
    assert hi - lo <= 1.3 * span + 2, (lo, hi, min(th), max(th))  # the filtered curve fills the panel
    labels = {t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts()}
    assert {"filtered", "raw", "rejected", "goal"} <= labels, labels
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_every_glyph_on_the_map_has_a_legend_and_phi_a_colour_bar(tmp_path):
    import matplotlib.pyplot as plt

    from robotd.config import loader
    from robotd.offline import plotting

    cfg = loader.load(ROOT / "configs" / "lab-s3.yaml")  # a robot radius: dotted C-space outlines
    fig = plotting.field_figure(cfg.world, cfg.reference_field(), cfg.goal, 40)
    texts = " | ".join(t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts())
    for glyph in ("room wall", "obstacle", "limit for the robot centre", "frame x-axis", "frame y-axis",
                  "reference field F"):
        assert glyph in texts, (glyph, texts)
    assert any("φ" in a.get_ylabel() for a in fig.axes[1:]), "a colour bar labelled φ"
    plt.close(fig)


@pytest.mark.parametrize("ext, magic", [("png", b"\x89PNG"), ("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_figures_by_extension_at_200_dpi_by_default(tmp_path, ext, magic):
    out = tmp_path / f"field.{ext}"
    r = robotd("field", "paper-s1", "--grid", "20", "--out", str(out), cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes().startswith(magic)
    if ext == "png":
        from PIL import Image  # Pillow reads the PNG's pHYs chunk: not our code

        dpi = Image.open(out).info["dpi"]
        assert round(dpi[0]) == 200, dpi
        r = robotd("field", "paper-s1", "--grid", "20", "--dpi", "72", "--out", str(out), cwd=tmp_path)
        assert round(Image.open(out).info["dpi"][0]) == 72


def test_a_figure_extension_we_do_not_write_is_one_line_exit_2(tmp_path):
    r = robotd("field", "paper-s1", "--out", str(tmp_path / "f.jpg"), cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.strip() == (f"robotd: error: --out: expected a file name ending in .png, "
                                                      f".pdf or .svg, got '{tmp_path / 'f.jpg'}'")
    for cmd in (["field", "--help"], ["plot", "--help"]):
        h = robotd(*cmd).stdout
        assert "PDF or SVG" in h and "--dpi" in h, h


# --- adapt it to your robot: the template adapter package -------------------------------------------

TEMPLATE = ROOT / "examples" / "adapter-template"


@pytest.fixture(scope="module")
def template_installed():
    """examples/adapter-template installed into this venv (editable, as its README says), and
    removed again afterwards if it was not there before."""
    import subprocess
    import sys
    from importlib.metadata import PackageNotFoundError, version

    try:
        version("my-robot-adapters")
        before = True
    except PackageNotFoundError:
        before = False
    if not before:
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                            "-e", str(TEMPLATE)], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    try:
        yield
    finally:
        if not before:
            subprocess.run([sys.executable, "-m", "pip", "uninstall", "-q", "-y", "my-robot-adapters"],
                           capture_output=True, timeout=300)


def template_config(tmp_path, pose_port: int, robot_port: int, **extra) -> Path:  # noqa: ANN001
    d = yaml.safe_load((TEMPLATE / "example.yaml").read_text())
    d["pose_source"]["bind"] = f"127.0.0.1:{pose_port}"
    d["drive"]["robot"] = f"127.0.0.1:{robot_port}"
    for section, opts in extra.items():
        d[section].update(opts)
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": ["tcp/127.0.0.1:0"]}
    p = tmp_path / "my-robot.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_the_template_passes_its_own_tests(template_installed, tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(TEMPLATE / "tests")],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:]


def test_robotd_check_validates_the_template_adapters_options(template_installed, tmp_path):
    ok = robotd("check", str(template_config(tmp_path, 51010, 51011)), cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    bad = robotd("check", str(template_config(tmp_path, 51010, 51011, pose_source={"bnd": "x"},
                                              drive={"attempts": 0})), cwd=tmp_path)
    assert bad.returncode == 2, bad.stderr
    assert "robotd: error: pose_source.bnd: unknown field (did you mean bind?" in bad.stderr, bad.stderr
    assert "robotd: error: drive.attempts: expected" in bad.stderr, bad.stderr


def test_a_mission_runs_through_the_template_adapters(template_installed, tmp_path):
    import subprocess
    import sys

    from test_serial_mock_robot import free_udp_port

    pose_port, robot_port = free_udp_port(), free_udp_port()
    robot = subprocess.Popen([sys.executable, "-m", "my_robot_adapters.fake_robot", "--listen",
                              f"127.0.0.1:{robot_port}", "--pose-to", f"127.0.0.1:{pose_port}",
                              "--start", "0.5,0.7,-90"], stdout=subprocess.PIPE, text=True)
    try:
        assert robot.stdout.readline().startswith("fake robot on")
        r = robotd("run", str(template_config(tmp_path, pose_port, robot_port)), "--json", "-q", cwd=tmp_path,
                   timeout=120)
        s = json.loads(r.stdout)
        assert r.returncode == 0 and s["arrived"] and s["stopped"], (s.get("detail"), r.stderr)
        assert s["simulated"] is False and "simulated" not in r.stderr  # real adapters, as far as robotd knows
        assert s["drive"]["commands"] > 100 and s["position_error_m"] < 0.01
    finally:
        robot.terminate()
        robot.communicate(timeout=20)


# --- the small ones -----------------------------------------------------------------------------------


@pytest.fixture
def lab(tmp_path):
    from zenoh_lab import Lab

    lab = Lab(tmp_path)
    try:
        yield lab
    finally:
        lab.close()


def test_serve_console_says_when_a_mission_starts_is_refused_and_ends(lab):
    from zenoh_lab import until

    daemon = lab.serve("c1", speed=10.0, mode="peer", listen=[lab.endpoint], record=False)
    until(lambda: robotd("mission", "status", "--robot", "c1", "--connect", lab.endpoint,
                         timeout=60).returncode == 0, what="the daemon answers")
    refused = robotd("mission", "start", "--robot", "c1", "--goal", "0.4,0.4,0", "--connect", lab.endpoint,
                     timeout=60)
    assert refused.returncode == 1
    # the refusal reads as a sentence naming what is in the way, on both sides
    assert "world.obstacles[0] contains the goal pose (0.4, 0.4)" in refused.stderr, refused.stderr
    line = daemon.wait_line("refused")
    assert "mission start refused (invalid_goal): goal: world.obstacles[0] contains the goal pose" in line, line
    ok = robotd("mission", "start", "--robot", "c1", "--goal", "0,0,0", "--connect", lab.endpoint, "--wait",
                timeout=120)
    assert ok.returncode == 0, ok.stderr
    # stderr is a pipe: the journal's text form, the sentence behind its level
    assert "robotd: info: mission 1 started: goal (0, 0, 0°)" in daemon.wait_line("started")
    ended = daemon.wait_line("ended")
    assert re.search(r"robotd: info: mission 1 ended: arrived after [\d.]+ s, errors [\d.]+ cm, [\d.]+°; "
                     r"wheels stopped", ended), ended


def test_mission_start_with_nothing_listening_names_robotd_serve(tmp_path):
    r = robotd("mission", "start", "--robot", "r1", "--goal", "0,0,0", "--connect",
               f"tcp/127.0.0.1:{free_port()}", timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "no `robotd serve` is running there" in r.stderr and "start `robotd serve CONFIG`" in r.stderr, r.stderr


def test_log_help_lists_every_log_command():
    h = robotd("log", "--help").stdout
    assert "recover" in h and "layout" in h, h


def test_a_device_that_fails_to_open_leaves_no_empty_mcap(tmp_path):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["drive"] = {"type": "coroware_serial", "port": str(tmp_path / "no-such-tty")}
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": ["tcp/127.0.0.1:0"]}
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    r = robotd("run", str(p), "--json", "-q", cwd=tmp_path, timeout=60)
    s = json.loads(r.stdout)
    assert r.returncode == 2 and s["error"]["field"] == "drive.port", (r.stderr, s)
    assert "log" not in s and not list(tmp_path.glob("**/*.mcap")), list(tmp_path.glob("**/*.mcap"))


def test_annotated_yaml_fields_are_ones_robotd_accepts():
    """The annotated config (the reference tests/test_field_names.py reads the schema from) loads as it is."""
    from robotd.config import loader

    assert loader.load(ROOT / "configs" / "annotated.yaml").robot_id


# --- a house a newcomer can read -------------------------------------------------------------------


def test_docs_cli_md_is_the_generated_reference():
    from robotd.cli.reference import markdown

    assert (ROOT / "docs" / "cli.md").read_text() == markdown(), \
        "docs/cli.md is stale: python -m robotd.cli.reference > docs/cli.md"


def test_every_json_field_docs_cli_md_names_appears_in_a_run(tmp_path):
    text = (ROOT / "docs" / "cli.md").read_text()
    run_part = text.split("`robotd run --json` prints the same", 1)[1].split("`robotd demo --json` adds", 1)[0]
    # present only when they apply: why it ended, events, warnings, a device error and its parts, a
    # drive's counters (the mock keeps none); test_a_device_that_fails_to_open… sees `error`
    sometimes = {"detail", "events", "warnings", "error", "field", "message", "fix", "drive"}
    fields = {f for f in re.findall(r"`([a-z_0-9]+)`", run_part)} - sometimes
    r = robotd("run", str(sim_yaml(tmp_path)), "--speed", "10", "--json", "-q", cwd=tmp_path, timeout=120)
    s = json.loads(r.stdout)
    present = set(s) | set(s["loop"]) | set(s["final_pose"] or {})
    assert fields and fields <= present, fields - present
    for f in ("arrived", "reason", "final_pose", "position_error_m", "heading_error_deg", "min_clearance_m",
              "duration_s", "log"):
        assert f in s


def readme_blocks() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    return [b.strip().splitlines() for b in re.findall(r"```sh\n(.*?)```", text, re.S)]


def test_the_readme_test_command_is_the_one_ci_runs():
    first = readme_blocks()[0]
    assert first[:2] == ["pip install -e . && robotd demo",
                         "pip install -e '.[test]' && ruff check . && python3 -m pytest -q"]
    assert (ROOT / ".ci" / "run").read_text().count('TEST_COMMAND="' + first[1] + '"') == 1


def test_every_readme_command_runs_as_written_from_a_fresh_folder(tmp_path):
    """Each `&&`-part of each README command block, in order, through bash, in a fresh folder (in the
    clone for `pip`/`ruff`, as the README says). Nothing is skipped:

    - `pip install …` runs as written plus `--dry-run`: pip reads the README's requirement, builds
      the project's metadata and resolves every dependency against this venv (which `.ci/run`
      installed with exactly that line) — it must find them all and would install robotd;
    - `python3 -m pytest -q` is this suite: test_the_readme_test_command_is_the_one_ci_runs checks the
      README's line is `.ci/run`'s command verbatim, so CI running this test ran it;
    - `robotd run` does not need port 7447: with telemetry.listen left at its default it moves to
      the next free port and says so. The test holds 7447 itself (when free) so that path runs."""
    import os
    import socket
    import subprocess
    import sys

    # the README's `robotd`, `pip` and `python3` are the ones installed with this interpreter
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    ran = []
    for block in readme_blocks():
        for line in block:
            for part in (p.strip() for p in line.split("&&")):
                if part == "python3 -m pytest -q":
                    test_the_readme_test_command_is_the_one_ci_runs()
                    ran.append(part)
                    continue
                held = None
                if part.startswith("robotd run"):
                    held = socket.socket()
                    try:
                        held.bind(("127.0.0.1", 7447))
                        held.listen()
                    except OSError:  # taken already (a shared host): the run must move all the same
                        held.close()
                        held = None
                cmd = part + " --dry-run" if part.startswith("pip install") else part
                cwd = ROOT if part.startswith(("pip ", "ruff ")) else tmp_path
                try:
                    r = subprocess.run(["bash", "-c", cmd], cwd=cwd, capture_output=True, text=True, timeout=600,
                                       env=env)
                finally:
                    if held is not None:
                        held.close()
                assert r.returncode == 0, (part, r.stdout[-2000:], r.stderr[-2000:])
                assert "Traceback" not in r.stderr, (part, r.stderr)
                if part.startswith("pip install"):
                    assert "Would install robotd-" in r.stdout and "ERROR" not in r.stderr, (part, r.stdout[-500:])
                if held is not None:
                    assert "7447 is taken" in r.stderr and "listens on tcp/127.0.0.1:74" in r.stderr, r.stderr
                ran.append(part)
    assert "robotd demo" in ran and "robotd check lab-s3" in ran, ran
    assert sum(p.startswith("pip install") for p in ran) == 2 and any(p.startswith("robotd run") for p in ran), ran
    assert list(tmp_path.glob("logs/corobot-*.mcap")) and (tmp_path / "lab-s3.pdf").read_bytes()[:4] == b"%PDF"


def test_a_run_with_an_explicit_listen_that_is_taken_is_refused_not_moved(tmp_path):
    """Only a port robotd chose moves: a taken telemetry.listen the config names is exit 2 naming it."""
    import socket

    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        cfg = scenario_without_adapters(tmp_path)
        d = yaml.safe_load(cfg.read_text())
        d["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
        cfg.write_text(yaml.safe_dump(d))
        r = robotd("run", str(cfg), "--sim", "--speed", "10", "-q", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "robotd: error: telemetry.listen:" in r.stderr and "is taken" not in r.stderr, r.stderr


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

HEADER_LINE = st.builds(lambda n, v: f"{n}: {v}".encode("latin-1"),
                        st.sampled_from(["Host", "Sec-WebSocket-Protocol", "sec-websocket-protocol", "Upgrade", "X"]),
                        st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=60))


@settings(max_examples=300, deadline=None)
@given(st.lists(HEADER_LINE, max_size=8))
def test_the_subprotocol_rewrite_never_raises_and_keeps_every_other_header(lines):
    """Hostile or odd upgrade requests (any header values, repeated or odd-case protocol headers):
    the rewrite returns a head that still ends the HTTP head, keeps every
    other header line as it was, and offers the current name only when the client offered the
    legacy one alone."""
    from robotd.telemetry.foxglove_legacy import CURRENT, LEGACY, _offered, rewrite_request

    head = b"\r\n".join([b"GET / HTTP/1.1", *lines]) + b"\r\n\r\n"
    out, legacy = rewrite_request(head)
    offered = _offered(head)
    assert out.endswith(b"\r\n\r\n")
    assert legacy == (LEGACY in offered and CURRENT not in offered)
    others = [ln for ln in lines if not ln.lower().startswith(b"sec-websocket-protocol:")]
    kept = out.split(b"\r\n")
    assert all(ln in kept for ln in others)
    if legacy:
        assert _offered(out) == [CURRENT]
    else:
        assert out == head


def test_a_hostile_connection_is_dropped_and_the_next_viewer_still_served(bridge):
    import socket

    with socket.create_connection(("127.0.0.1", bridge.port), timeout=10) as s:
        s.sendall(b"X" * 20000)  # no HTTP head in 16 KiB: not a WebSocket client
        s.settimeout(10)
        try:
            assert s.recv(100) == b""  # closed by the relay, nothing forwarded
        except ConnectionResetError:
            pass  # closed with some of our junk unread: a reset is the same answer
    chosen, info, _ = asyncio.run(server_info(bridge.url, ["foxglove.websocket.v1"]))
    assert chosen == "foxglove.websocket.v1" and info["op"] == "serverInfo"


def test_the_first_commands_exit_as_documented(tmp_path):
    """The exit codes docs/cli.md gives for the commands a newcomer meets first, each produced."""
    assert robotd("configs", cwd=tmp_path).returncode == 0
    r = robotd("configs", "paper-s9", cwd=tmp_path)
    assert r.returncode == 2 and "paper-s1" in r.stderr
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    r = robotd("plot", str(empty), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.startswith("robotd: error: "), r.stderr
    d = yaml.safe_load((ROOT / "configs" / "paper-s1.yaml").read_text())
    d.setdefault("sim", {})["duration_s"] = 0.5  # far too short to arrive: not arrived is exit 1
    p = tmp_path / "short.yaml"
    p.write_text(yaml.safe_dump(d))
    r = robotd("sim", str(p), "--no-plot", "--json", "--out-dir", str(tmp_path), cwd=tmp_path)
    assert r.returncode == 1 and json.loads(r.stdout)["reason"] == "timeout", r.stdout
    text = (ROOT / "docs" / "cli.md").read_text()
    for documented in ("Exit 0 arrived, 1 not arrived, 2 bad config or usage", "Exit 0 valid, 1 world problems found"):
        assert documented in text, documented
