"""`robotd run` with the ros2_twist drive and the ros2_pose source against a ROS 2-style mock base
that subscribes the way rmw_zenoh does, through a loopback router standing in for rmw_zenohd.

A "spy" session on the router sees every sample robotd puts on cmd_vel and decodes it with pycdr2
(not robotd's encoder). Waiting is on commands arriving, on the daemon's exit, or on a condition
polled against a deadline; never a sleep as synchronisation."""

from __future__ import annotations

import asyncio
import json
import math
import re
import threading
import time
from pathlib import Path

import pytest
import ros2_router
import yaml
import zenoh
from helpers import CLI, ROOT, free_port, procs, read_stderr_until

from robotd.plant.robot import SimRobot
from robotd.runtime.clock import ScaledClock
from robotd.telemetry.bus import BusSettings, open_session
from robotd.telemetry.ros2 import types, wire
from robotd.telemetry.ros2.graph import Ros2Settings
from robotd_adapters.ros2_base import MockRos2Base

pytest.importorskip("pycdr2")
from ros2_idl import MarkerArray, PoseStamped, Twist, TwistStamped  # noqa: E402

START = (-1.0018, -1.0158, math.radians(11.0))  # lab-s3's start
RATE_HZ = 50.0
CONFIGS = ROOT / "configs"


router = ros2_router.router  # the fixture: rmw_zenohd's stand-in on a free port


class Spy:
    """Everything put on a key expression, with its arrival time (time.monotonic())."""

    def __init__(self, endpoint: str, key: str):
        self.session = open_session(BusSettings(mode="client", listen=(), connect=(endpoint,)))
        self.samples: list[tuple[float, str, bytes, bytes | None]] = []
        self.tokens: list[str] = []
        self._lock = threading.Lock()

        def on(s: zenoh.Sample) -> None:
            with self._lock:
                self.samples.append((time.monotonic(), str(s.key_expr), s.payload.to_bytes(),
                                     None if s.attachment is None else s.attachment.to_bytes()))

        self._sub = self.session.declare_subscriber(key, on)
        self._lv = self.session.liveliness().declare_subscriber(
            "@ros2_lv/**", lambda s: self.tokens.append(str(s.key_expr)) if s.kind == zenoh.SampleKind.PUT else None,
            history=True)

    def close(self) -> None:
        self.session.close()


def config(tmp_path, endpoint: str, **loop) -> str:
    cfg = yaml.safe_load((CONFIGS / "lab-s3.yaml").read_text())
    cfg.pop("start")
    cfg.update(robot={"id": "r1", "radius": 0.15},
               ros2={"domain_id": 0, "connect": [endpoint]},
               pose_source={"type": "ros2_pose", "topic": "/mocap/r1/pose"},
               drive={"type": "ros2_twist", "topic": "/cmd_vel", "wait_s": 2.0},
               telemetry={"listen": ["tcp/127.0.0.1:0"], "log_dir": str(tmp_path), "ros2": loop.pop("ros2", False)},
               loop={"rate_hz": RATE_HZ, "startup_timeout_s": 10.0, **loop})
    p = tmp_path / "r1.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


async def start_robot(endpoint: str, drive: bool = True, pose: bool = True,
                      cmd_topic: str = "/cmd_vel") -> tuple[SimRobot, MockRos2Base | None, MockRos2Base | None]:
    """The robot behind two ROS 2 nodes, as in a lab: the base (cmd_vel) and the mocap driver (pose)."""
    clock = ScaledClock()
    robot = SimRobot(clock, *START)
    s = Ros2Settings(connect=(endpoint,))
    base = mocap = None
    if drive:
        base = MockRos2Base(robot, clock, s, cmd_topic, True, None, node="base")
        await base.start(drive=True, publish_pose=False)
    if pose:
        mocap = MockRos2Base(robot, clock, s, "/unused", True, "/mocap/r1/pose", node="mocap", rate_hz=100.0)
        await mocap.start(drive=False, publish_pose=True)
    return robot, base, mocap


async def run(*args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(*CLI, *args, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE)


async def commands(base: MockRos2Base, n: int, timeout: float = 30.0) -> None:
    """Wait until the base has received ``n`` commands."""
    deadline = time.monotonic() + timeout
    while len(base.received) < n:
        base.commanded.clear()
        await asyncio.wait_for(base.commanded.wait(), max(0.01, deadline - time.monotonic()))


async def finish(p: asyncio.subprocess.Process, timeout: float = 30.0) -> tuple[int, str, str]:
    try:
        out, err = await asyncio.wait_for(p.communicate(), timeout)
    except TimeoutError:
        p.kill()
        await p.communicate()
        raise AssertionError("robotd run did not exit") from None
    return p.returncode, out.decode(), err.decode()


def decode_twists(spy: Spy) -> list[tuple[float, float, float]]:
    """(arrival, v, ω) of every cmd_vel sample, decoded by pycdr2; each with a valid attachment."""
    out = []
    for t, key, payload, att in spy.samples:
        assert key.startswith("0/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_"), key
        assert wire.unpack_attachment(att) is not None
        m = TwistStamped.deserialize(payload)
        out.append((t, m.twist.linear.x, m.twist.angular.z))
    return out


def test_stale_pose_stop_reaches_the_base_within_two_loop_periods(tmp_path, router):
    async def scenario() -> None:
        _, base, mocap = await start_robot(router)
        spy = Spy(router, "0/cmd_vel/**")
        p = await run("run", config(tmp_path, router, pose_timeout_s=0.1, resume_after_stale=False), "--json", "-q")
        try:
            await commands(base, 50)
            assert any(r.v != 0 for r in base.received)
            mocap.pose_paused = True  # the mocap stream stops
            t_last = mocap.last_pose_sent
            code, out, _ = await finish(p)
        finally:
            base.close()
            mocap.close()
            spy.close()
        stale_at = t_last + 0.1
        first_zero = next(r for r in base.received if r.t > t_last and r.v == 0 and r.omega == 0)
        late = first_zero.t - stale_at
        print(f"stop reached the base {late * 1e3:.1f} ms after the pose went stale (budget {2e3 / RATE_HZ:.0f} ms)")
        assert late <= 2 / RATE_HZ, f"the stop reached the base {late * 1e3:.1f} ms after the pose went stale"
        assert all(r.v == 0 and r.omega == 0 for r in base.received if r.t >= first_zero.t)
        summary = json.loads(out)
        assert code == 1 and summary["stopped"] and "stale" in summary["detail"]
        assert base.timeouts == 0  # cmd_vel_timeout never stopped the robot
        twists = decode_twists(spy)
        assert len(twists) == summary["drive"]["published"] and twists[-1][1:] == (0.0, 0.0)

    asyncio.run(scenario())


def test_base_vanishing_is_a_fault_within_half_a_second(tmp_path, router):
    async def scenario() -> None:
        _, base, mocap = await start_robot(router)
        spy = Spy(router, "0/cmd_vel/**")
        p = await run("run", config(tmp_path, router), "--json", "-q")
        try:
            await commands(base, 30)
            t_gone = time.monotonic()
            base.close()  # the base's node and subscription leave the graph
            code, out, err = await finish(p)
        finally:
            mocap.close()
            spy.close()
        summary = json.loads(out)
        assert code == 1 and summary["reason"] == "fault", err
        assert "left the ROS graph" in summary["detail"]
        after = [tw for tw in decode_twists(spy) if tw[0] > t_gone]
        # commands already on their way while the base's tokens left the graph may still be non-zero;
        # from the fault's zero on, only zero
        k = next((i for i, tw in enumerate(after) if tw[1:] == (0.0, 0.0)), None)
        assert k is not None, "no zero published after the base vanished"
        print(f"fault's zero on cmd_vel {(after[k][0] - t_gone) * 1e3:.1f} ms after the base vanished "
              f"({k} commands in flight before it)")
        assert after[k][0] - t_gone <= 0.5, f"fault after {after[k][0] - t_gone:.3f} s"
        assert all(tw[1:] == (0.0, 0.0) for tw in after[k:])  # the wheels' last word is zero

    asyncio.run(scenario())


def test_no_base_at_start_is_one_line_exit_1_and_nothing_on_cmd_vel(tmp_path, router):
    async def scenario() -> None:
        _, _, mocap = await start_robot(router, drive=False)
        spy = Spy(router, "0/**/cmd_vel/**")
        try:
            code, out, err = await finish(await run("run", config(tmp_path, router), "-q"))
            jcode, jout, _ = await finish(await run("run", config(tmp_path, router), "--json", "-q"))
        finally:
            mocap.close()
            spy.close()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 1 and len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith("robotd: error: drive.topic: no subscription to /cmd_vel")
        assert "RMW_IMPLEMENTATION=rmw_zenoh_cpp" in lines[0] and router in lines[0]
        assert jcode == 1 and json.loads(jout)["error"]["field"] == "drive.topic"
        assert spy.samples == []  # nothing was published on cmd_vel
        assert not [t for t in spy.tokens if "/MP/" in t and "cmd_vel" in t]  # not even a publisher declared

    asyncio.run(scenario())


def test_no_router_is_one_line_exit_2(tmp_path):
    cfg = config(tmp_path, f"tcp/127.0.0.1:{free_port()}")

    async def scenario() -> None:
        code, _, err = await finish(await run("run", cfg, "-q"))
        assert code == 2 and err.count("\n") == 1 and "ros2.connect: cannot reach the ROS 2 router" in err, err

    asyncio.run(scenario())


def test_a_base_that_wants_unstamped_twists_is_named(tmp_path, router):
    async def scenario() -> None:
        clock = ScaledClock()
        robot = SimRobot(clock, *START)
        base = MockRos2Base(robot, clock, Ros2Settings(connect=(router,)), "/cmd_vel", False, None, node="base")
        await base.start(drive=True, publish_pose=False)
        _, _, mocap = await start_robot(router, drive=False)
        try:
            code, _, err = await finish(await run("run", config(tmp_path, router), "-q"))
        finally:
            base.close()
            mocap.close()
        assert code == 2 and "drive.stamped: the base subscribes to /cmd_vel as geometry_msgs/msg/Twist" in err, err
        assert base.received == []

    asyncio.run(scenario())


def test_mock_base_drops_samples_without_a_valid_attachment(router):
    async def scenario() -> None:
        _, base, _ = await start_robot(router, pose=False)
        t = types.ros_type(types.TWIST_STAMPED)
        key = wire.topic_key(0, "/cmd_vel", t.dds, t.hash)
        s = open_session(BusSettings(mode="client", listen=(), connect=(router,)))
        try:
            payload = types.encode(types.twist_stamped(0.3, 0.1, time.time(), "base_link"), t.name)
            s.put(key, payload)  # no attachment
            s.put(key, payload, attachment=b"\x01" * 8)  # the pre-0.2.4 / wrong form
            s.put(key, payload, attachment=wire.pack_attachment(1, time.time_ns(), bytes(16)))
            await commands(base, 1)
        finally:
            s.close()
            base.close()
        assert base.dropped == {"no valid attachment": 2}
        assert [(r.v, r.omega, r.seq) for r in base.received] == [(0.3, 0.1, 1)]

    asyncio.run(scenario())


def test_telemetry_ros2_payloads_and_tokens_are_standard(tmp_path, router):
    """robotd as a ROS 2 node: /robotd_r1/{pose,cmd,goal,world}, each decoded by pycdr2."""
    async def scenario() -> None:
        _, base, mocap = await start_robot(router)
        spy = Spy(router, "0/robotd_r1/**")
        p = await run("run", config(tmp_path, router, ros2=True, mission_timeout_s=1.5), "--json", "-q")
        try:
            code, out, err = await finish(p)
        finally:
            base.close()
            mocap.close()
            spy.close()
        assert code == 1 and json.loads(out)["reason"] == "timeout", err
        by_topic: dict[str, list] = {}
        for _, key, payload, att in spy.samples:
            _, topic, dds, h = wire.split_topic_key(key)
            assert wire.unpack_attachment(att) is not None
            name = wire.ros_type_name(dds)
            assert types.ros_type(name).hash == h
            by_topic.setdefault(topic, []).append((name, payload))
        assert set(by_topic) == {"/robotd_r1/pose", "/robotd_r1/cmd", "/robotd_r1/goal", "/robotd_r1/world"}
        decoders = {types.POSE_STAMPED: PoseStamped, types.TWIST_STAMPED: TwistStamped,
                    types.MARKER_ARRAY: MarkerArray}
        for msgs in by_topic.values():
            for name, payload in msgs:
                decoders[name].deserialize(payload)
        goal = PoseStamped.deserialize(by_topic["/robotd_r1/goal"][0][1])
        assert (goal.pose.position.x, goal.pose.position.y) == (0.5, 0.5)
        cmds = [TwistStamped.deserialize(pl).twist for _, pl in by_topic["/robotd_r1/cmd"]]
        assert max(abs(c.linear.x) for c in cmds) <= 0.5 + 1e-9  # after limits (v_max)
        node = [t for t in spy.tokens if "/NN/" in t and t.endswith("/robotd_r1")]
        pubs = [t for t in spy.tokens if "/MP/" in t and "/robotd_r1/%robotd_r1%" in t]
        assert len(node) == 1 and len(pubs) == 4
        for tok in pubs:
            e = wire.parse_token(tok)
            assert e is not None and e.token == tok and re.fullmatch(r"/robotd_r1/(pose|cmd|goal|world)", e.topic)

    asyncio.run(scenario())


def test_mock_base_cli_is_a_router_and_a_base(tmp_path):
    """`robotd mock-base --router`: what a user runs to try `robotd run` with ros2_twist."""
    port = free_port()
    with procs() as ps:
        b = ps.start("mock-base", "--router", "--connect", f"tcp/127.0.0.1:{port}", "--pose-topic", "/mocap/r1/pose",
                     "--start=-1.0018,-1.0158,11", "-q", "--record", str(tmp_path / "base.jsonl"))
        read_stderr_until(b, "ready", 30)
        cfg = config(tmp_path, f"tcp/127.0.0.1:{port}", mission_timeout_s=1.0)
        r = ps.start("run", cfg, "--json", "-q")
        out, err = r.communicate(timeout=60)
        assert r.returncode == 1 and json.loads(out)["reason"] == "timeout", err
        b.terminate()
        b.communicate(timeout=20)
    lines = [json.loads(ln) for ln in (tmp_path / "base.jsonl").read_text().splitlines()]
    cmds, tail = lines[:-1], lines[-1]
    assert len(cmds) >= 40 and any(c["v"] for c in cmds) and cmds[-1]["v"] == 0 and tail["dropped"] == {}
    assert [c["seq"] for c in cmds] == list(range(1, len(cmds) + 1))


def test_demo_through_ros2_arrives_on_the_true_pose(tmp_path):
    """`robotd demo --drive ros2 --pose ros2` (S1): as the serial demo, within 0.5 cm and 1° on the true pose."""
    from helpers import robotd

    r = robotd("demo", "--drive", "ros2", "--pose", "ros2", "--json", "-q", "--out-dir", str(tmp_path),
               cwd=ROOT, timeout=120)
    assert r.returncode == 0, (r.stderr, r.stdout[:600])
    s = json.loads(r.stdout)
    assert s["arrived"] and s["stopped"] and "serial_log" not in s
    assert s["true_position_error_m"] <= 0.005 and s["true_heading_error_deg"] <= 1.0, s
    assert s["ros2_base"]["dropped"] == {} and s["ros2_base"]["cmd_vel_timeouts"] == 0
    assert s["ros2_base"]["last_command"] == {"v": 0.0, "omega": 0.0}
    assert s["ros2_base"]["commands"] == s["drive"]["published"]
    assert s["pose"]["source"]["accepted"] > 100 and s["pose"]["rejected"] >= 10  # spikes through ROS 2 too
    text = robotd("demo", "--drive", "ros2", "--pose", "vicon", "-q", "--no-spikes", "--out-dir", str(tmp_path),
                  cwd=ROOT, timeout=120)
    assert text.returncode == 0 and "ROS 2 commands at the base" in text.stdout, text.stderr
    bad = robotd("demo", "--drive", "can")
    assert bad.returncode == 2 and "--drive: expected serial or ros2" in bad.stderr


def test_no_pose_names_the_topic_and_the_publishers_seen(tmp_path, router):
    async def scenario() -> None:
        _, base, _ = await start_robot(router, pose=False)
        clock = ScaledClock()
        odom = MockRos2Base(SimRobot(clock, *START), clock, Ros2Settings(connect=(router,)), "/unused", True,
                            None, node="wheel_odom")
        await odom.start(drive=False, publish_pose=False)
        liar = odom.part.node("odom_node").publisher("/mocap/r1/pose", types.ros_type(types.ODOMETRY))
        try:
            code, out, err = await finish(await run("run", config(tmp_path, router, startup_timeout_s=1.0),
                                                    "--json", "-q"))
        finally:
            liar.close()
            odom.close()
            base.close()
        s = json.loads(out)
        assert code == 1 and s["reason"] == "fault", err
        assert "no geometry_msgs/msg/PoseStamped arrived on /mocap/r1/pose" in s["detail"]
        assert "/odom_node (nav_msgs/msg/Odometry)" in s["detail"]
        assert s["drive"]["published"] >= 1 and base.last.v == 0 and base.last.omega == 0  # only zeros

    asyncio.run(scenario())


def test_held_wheels_get_zero_at_the_loop_rate_then_motion_resumes(tmp_path, router):
    """While a stale pose holds the wheels, zero keeps going out at the loop rate (a base's cmd_vel_timeout
    is never what stops the robot); fresh poses resume the mission; SIGTERM ends it with zero."""
    async def scenario() -> None:
        _, base, mocap = await start_robot(router)
        p = await run("run", config(tmp_path, router, pose_timeout_s=0.1, resume_after_stale=True), "--json", "-q")
        try:
            await commands(base, 30)
            mocap.pose_paused = True
            t_pause = time.monotonic()
            n = len(base.received)
            await commands(base, n + 40)  # 40 more commands with no pose: 0.8 s at 50 Hz
            held = [r for r in base.received[n:] if r.t > t_pause + 0.1 + 2 / RATE_HZ]
            assert held and all(r.v == 0 and r.omega == 0 for r in held)
            gaps = [b.t - a.t for a, b in zip(held, held[1:], strict=False)]
            assert max(gaps) < 3 / RATE_HZ, f"zero not repeated at the loop rate: gap {max(gaps) * 1e3:.0f} ms"
            mocap.pose_paused = False
            m = len(base.received)
            deadline = time.monotonic() + 10
            while not any(r.v or r.omega for r in base.received[m:]):
                assert time.monotonic() < deadline, "motion did not resume"
                await commands(base, len(base.received) + 1)
            p.terminate()
            code, out, _ = await finish(p)
        finally:
            base.close()
            mocap.close()
        assert code == 143 and json.loads(out)["stopped"]
        assert (base.last.v, base.last.omega) == (0.0, 0.0) and base.timeouts == 0

    asyncio.run(scenario())


def test_unstamped_twist_for_an_older_base(tmp_path, router):
    """`drive.stamped: false`: geometry_msgs/msg/Twist, as pre-Jazzy bases take it (decoded by pycdr2)."""
    async def scenario() -> None:
        clock = ScaledClock()
        robot = SimRobot(clock, *START)
        s = Ros2Settings(connect=(router,))
        base = MockRos2Base(robot, clock, s, "/cmd_vel", False, None, node="base")
        await base.start(drive=True, publish_pose=False)
        mocap = MockRos2Base(robot, clock, s, "/unused", True, "/mocap/r1/pose", node="mocap")
        await mocap.start(drive=False, publish_pose=True)
        spy = Spy(router, "0/cmd_vel/**")
        cfg = yaml.safe_load(Path(config(tmp_path, router, mission_timeout_s=1.0)).read_text())
        cfg["drive"]["stamped"] = False
        (tmp_path / "unstamped.yaml").write_text(yaml.safe_dump(cfg))
        try:
            code, out, err = await finish(await run("run", str(tmp_path / "unstamped.yaml"), "--json", "-q"))
        finally:
            base.close()
            mocap.close()
            spy.close()
        assert code == 1 and json.loads(out)["reason"] == "timeout", err
        assert base.dropped == {} and any(r.v for r in base.received) and base.last.v == 0
        for _, key, payload, _ in spy.samples:
            assert "/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16" in key
            Twist.deserialize(payload)
        assert len(spy.samples) == len(base.received)

    asyncio.run(scenario())


def test_serve_publishes_each_missions_stages_on_the_ros_graph(tmp_path, router):
    """`robotd serve` with telemetry.ros2: every mission started over Zenoh is seen on /robotd_w1/*."""
    from zenoh_lab import Lab

    lab = Lab(tmp_path)
    spy = Spy(router, "0/robotd_w1/**")
    try:
        d = yaml.safe_load((CONFIGS / "sim.yaml").read_text())
        d["robot"]["id"] = "w1"
        d["telemetry"] = {"mode": "peer", "listen": [lab.endpoint], "record": False, "ros2": True}
        d["ros2"] = {"connect": [router]}
        (tmp_path / "w1.yaml").write_text(yaml.safe_dump(d))
        lab.start("serve", str(tmp_path / "w1.yaml")).wait_line("serving")
        g = d["goal"]
        m = lab.start("mission", "start", "--robot", "w1", "--connect", lab.endpoint, "--wait",
                      "--goal", f"{g['x']},{g['y']},{g['theta_deg']}")
        assert m.wait(120) == 0, "".join(m.err)
    finally:
        lab.close()
        spy.close()
    topics = {wire.split_topic_key(k)[1] for _, k, _, _ in spy.samples}
    assert topics == {"/robotd_w1/pose", "/robotd_w1/cmd", "/robotd_w1/goal", "/robotd_w1/world"}
    goal = next(PoseStamped.deserialize(p) for _, k, p, _ in spy.samples if "/robotd_w1/goal/" in k)
    assert (goal.pose.position.x, goal.pose.position.y) == (d["goal"]["x"], d["goal"]["y"])
