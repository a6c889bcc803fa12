"""Live Foxglove: `robotd run --foxglove` serves every stream over the Foxglove WebSocket protocol.

The client here is the `websockets` package speaking the Foxglove WebSocket protocol by hand (from
its specification: JSON text frames ``advertise``/``subscribe``, binary ``messageData`` frames), not
foxglove-sdk: the server is checked by something robotd did not write. The protocol's subprotocol
name was ``foxglove.websocket.v1``; current servers speak it as ``foxglove.sdk.v1``.
"""

import asyncio
import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets
import yaml
from helpers import free_port, read_stderr_until
from test_foxglove_schemas import conforms

from robotd.telemetry.bus import BusSettings, open_session
from robotd.telemetry.schemas import STREAMS, schema_for, valid

ROOT = Path(__file__).resolve().parent.parent
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def wait_stderr(proc: subprocess.Popen, needle: str, timeout: float = 30) -> str:
    return read_stderr_until(proc, needle, timeout)


async def watch(url: str, topics: list[str], want: dict[str, int], timeout: float = 30) -> tuple[dict, dict]:
    """Connect, subscribe to ``topics``, collect messages until ``want`` counts are met."""
    got: dict[str, list[dict]] = {t: [] for t in topics}
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        advertised: dict[int, dict] = {}
        sub_topic: dict[int, str] = {}
        subscribed = False

        async def pump() -> None:
            nonlocal subscribed
            async for frame in ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        for ch in msg["channels"]:
                            advertised[ch["id"]] = ch
                        wanted = [ch for ch in advertised.values() if ch["topic"] in topics]
                        if not subscribed and len(wanted) == len(topics):
                            subs = [{"id": i + 1, "channelId": ch["id"]} for i, ch in enumerate(wanted)]
                            sub_topic.update({s["id"]: ch["topic"] for s, ch in zip(subs, wanted)})
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                            subscribed = True
                    continue
                assert frame[0] == MESSAGE_DATA
                sub_id, _ts = struct.unpack_from("<IQ", frame, 1)
                got[sub_topic[sub_id]].append(json.loads(frame[13:]))
                if all(len(got[t]) >= n for t, n in want.items()):
                    return

        await asyncio.wait_for(pump(), timeout)
    return got, advertised


@pytest.fixture
def live_run(tmp_path):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"log_dir": str(tmp_path / "logs"), "listen": [f"tcp/127.0.0.1:{free_port()}"]}
    cfg = tmp_path / "sim.yaml"
    cfg.write_text(yaml.safe_dump(d))
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "robotd.cli", "run", str(cfg), f"--foxglove=127.0.0.1:{port}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = wait_stderr(p, "foxglove: ws://")
        yield p, line.split()[1]
    finally:
        if p.poll() is None:
            p.terminate()
        try:
            p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def test_run_serves_pose_and_scene_to_a_foxglove_client(live_run):
    proc, url = live_run
    assert url.startswith("ws://127.0.0.1:")  # loopback, as asked
    pose, scene = "robotd/sim1/pose/filtered", "robotd/sim1/scene"
    got, advertised = asyncio.run(watch(url, [pose, scene], {pose: 50, scene: 1}))
    # every robotd stream advertised, each with the JSON Schema the MCAP log stores
    topics = {ch["topic"]: ch for ch in advertised.values()}
    assert {f"robotd/sim1/{s}" for s in STREAMS} <= set(topics)
    for topic, ch in topics.items():
        stream = topic.split("/", 2)[2]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert ch["schemaName"] == schema_for(stream)["title"]
        assert json.loads(ch["schema"]) == schema_for(stream)
    for m in got[pose]:
        assert conforms("foxglove.PoseInFrame", m) == [] and valid("pose/filtered", m)
    for m in got[scene]:
        assert conforms("foxglove.SceneUpdate", m) == [] and valid("scene", m)
    xs = [m["pose"]["position"]["x"] for m in got[pose]]
    assert max(xs) - min(xs) > 0.005  # live: the robot is moving under our eyes
    assert proc.poll() is None or proc.returncode == 0


def test_no_client_no_zenoh_subscriber(tmp_path):
    """With nobody watching, the bridge holds no Zenoh subscriber: the loop's publications have
    no extra receiver. A client subscribing adds one; disconnecting removes it."""
    from robotd.telemetry.foxglove import FoxgloveBridge, robot_topics

    s = open_session(BusSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    fox = FoxgloveBridge(s, "127.0.0.1:0", robot_topics("r1"))
    pub = s.declare_publisher("robotd/r1/tick")
    stop = False

    async def publish() -> None:
        k = 0
        while not stop:
            pub.put(json.dumps({"t": k * 0.01, "k": k, "state": "running", "commanded": True}))
            k += 1
            await asyncio.sleep(0.01)  # a 100 Hz publisher, not synchronisation

    async def scenario() -> tuple:
        nonlocal stop
        task = asyncio.ensure_future(publish())
        try:
            await asyncio.sleep(0.2)
            before = (dict(fox._subs), fox.relayed)
            got, _ = await watch(fox.url, ["robotd/r1/tick"], {"robotd/r1/tick": 5})
            during = fox.relayed
            return before, got, during
        finally:
            stop = True
            await task

    try:
        (subs_before, relayed_before), got, during = asyncio.run(scenario())
        assert subs_before == {} and relayed_before == 0
        assert len(got["robotd/r1/tick"]) >= 5 and during >= 5
        deadline = time.monotonic() + 10
        while fox._subs and time.monotonic() < deadline:  # the SDK reports the disconnect on its own thread
            time.sleep(0.02)
        assert fox._subs == {}
    finally:
        fox.stop()
        pub.undeclare()
        s.close()


@pytest.mark.parametrize("listen", ["0.0.0.0:8765", "192.168.1.10:8765", "localhost", "127.0.0.1:99999"])
def test_foxglove_listen_is_loopback_only_and_well_formed(listen):
    from helpers import robotd

    r = robotd("run", str(ROOT / "configs" / "sim.yaml"), f"--foxglove={listen}", "--json")
    assert r.returncode == 2
    assert [p["field"] for p in json.loads(r.stdout)["problems"]] == ["--foxglove"]  # --json: one object
    assert r.stderr.startswith("robotd: error: --foxglove: ") and len(r.stderr.splitlines()) == 1, r.stderr


def test_layout_shows_only_streams_and_fields_robotd_publishes():
    from helpers import robotd

    r = robotd("log", "layout", "--robot", "sim1")
    assert r.returncode == 0, r.stderr
    layout = json.loads(r.stdout)
    found: list[tuple[str, dict]] = []

    def walk(node) -> None:  # noqa: ANN001
        if isinstance(node, dict):
            if node.get("type") == "panel":
                found.append((node["panelType"], node["config"]))
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout)
    kinds = [k for k, _ in found]
    assert kinds.count("ThreeDee") == 1 and kinds.count("Plot") == 3
    topics = {f"robotd/sim1/{s}" for s in STREAMS}
    for kind, cfg in found:
        if kind == "ThreeDee":
            assert {"robotd/sim1/scene", "robotd/sim1/pose/filtered"} <= set(cfg["topics"]) <= topics
        else:
            for series in cfg["paths"]:
                topic, field = series["value"].rsplit(".", 1)
                topic = topic.strip('"')
                assert topic in topics and field in schema_for(topic.split("/", 2)[2])["properties"], series


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.terminate()
        try:
            p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def test_serve_and_republish_serve_foxglove_too(tmp_path, procs):
    d = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    d["telemetry"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"], "record": False}
    cfg = tmp_path / "serve.yaml"
    cfg.write_text(yaml.safe_dump(d))
    srv = subprocess.Popen([sys.executable, "-m", "robotd.cli", "serve", str(cfg),
                            f"--foxglove=127.0.0.1:{free_port()}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(srv)
    url = wait_stderr(srv, "foxglove: ws://").split()[1]
    got, _ = asyncio.run(watch(url, ["robotd/sim1/status"], {"robotd/sim1/status": 2}))
    assert all(m["robot"] == "sim1" and m["state"] == "idle" for m in got["robotd/sim1/status"])
    # a recorded log, republished: its topics come back over Foxglove
    from helpers import robotd

    r = robotd("sim", str(ROOT / "configs" / "sim.yaml"), "--json", "--no-plot", "--out-dir", str(tmp_path))
    log = json.loads(r.stdout)["log"]
    d["telemetry"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]  # the daemon above holds the first port
    rcfg = tmp_path / "replay.yaml"
    rcfg.write_text(yaml.safe_dump(d))
    rep = subprocess.Popen([sys.executable, "-m", "robotd.cli", "replay", log, "--republish", "--speed", "0.5",
                            "--config", str(rcfg), f"--foxglove=127.0.0.1:{free_port()}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(rep)
    url = wait_stderr(rep, "foxglove: ws://").split()[1]
    got, advertised = asyncio.run(watch(url, ["robotd/sim1/cmd"], {"robotd/sim1/cmd": 20}))
    assert "robotd/sim1/scene" in {ch["topic"] for ch in advertised.values()}
    assert all(valid("cmd", m) for m in got["robotd/sim1/cmd"])


def test_bare_foxglove_flag_means_the_default_loopback_address():
    from robotd.cli.daemon import bare_foxglove_flag

    assert bare_foxglove_flag(["run", "c.yaml", "--foxglove", "--speed", "2"]) == [
        "run", "c.yaml", "--foxglove=127.0.0.1:8765", "--speed", "2"]
    assert bare_foxglove_flag(["run", "c.yaml", "--foxglove=[::1]:9000"]) == ["run", "c.yaml", "--foxglove=[::1]:9000"]
