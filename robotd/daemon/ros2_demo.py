"""The HIL demo through ROS 2: `robotd demo CONFIG --drive ros2 --pose ros2`.

One simulated, hardware-like robot (the same plant as the serial demo) behind a ROS 2-style mock
base (adapters/ros2_base.py) on a loopback Zenoh router standing in for ``rmw_zenohd``; the daemon
runs its real ``ros2_twist`` sink and/or ``ros2_pose`` source against it. Either half may stay on
the serial firmware / Vicon emitter of the ordinary demo.
"""

from __future__ import annotations

import asyncio
import re
import socket
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import zenoh

from robotd.config import Config
from robotd.config.plant import PlantParams
from robotd.config.schema import ConfigError
from robotd.daemon import assemble as runtime
from robotd.daemon.rig import attach_demo_telemetry, make_rig, serial_options, start_board, stream_vicon
from robotd.runtime.clock import ScaledClock
from robotd.runtime.loop import ControlLoop, Progress
from robotd.telemetry.bus import BusError
from robotd.telemetry.ros2.graph import Ros2Settings
from robotd_adapters.coroware_mock import MockFirmware
from robotd_adapters.ros2_base import MockRos2Base, start_router


def loopback_router(attempts: int = 5) -> tuple[zenoh.Session, str]:
    """A router on a free loopback port (another process may take a port between our probe and the
    router's bind: then try another)."""
    err: Exception | None = None
    for _ in range(attempts):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        endpoint = f"tcp/127.0.0.1:{port}"
        try:
            return start_router(endpoint), endpoint
        except BusError as e:  # the port was taken between pick and listen: another one
            err = e
    raise ConfigError("ros2.connect", f"no loopback port for the demo's router: {err}")


def node_name(robot_id: str) -> str:
    return "robotd_" + re.sub(r"[^A-Za-z0-9_]", "_", robot_id)


async def run_ros2_demo(cfg: Config, drive: str, pose: str, on_progress: Callable[[Progress], None] | None,
                        log_dir: Path | None, plant: PlantParams, spikes: bool | None, baud: int | None,
                        on_ready: Callable[[MockFirmware | None, ControlLoop], None] | None = None,
                        ) -> tuple[ControlLoop, MockFirmware | None, int | None]:
    clock = ScaledClock()
    assert cfg.start is not None
    if spikes is not None:
        plant = replace(plant, spikes=spikes)
    rig = make_rig(clock, cfg.start, plant, cfg.sim.seed)
    robot, mocap, rate = rig.robot, rig.mocap, rig.rate_hz
    router, endpoint = loopback_router()
    ours = replace(cfg.ros2 or Ros2Settings(node=node_name(cfg.robot_id)), connect=(endpoint,), allow_network=False)
    stamped = bool(cfg.drive.get("stamped", True)) if cfg.drive.get("type") == "ros2_twist" else True
    pose_topic = f"/mocap/{re.sub(r'[^A-Za-z0-9_]', '_', cfg.robot_id)}/pose"
    base = MockRos2Base(robot, clock, replace(ours, node="base"), "/cmd_vel", stamped, pose_topic, mocap.pose, rate)
    fw = None
    try:
        await base.start(drive=drive == "ros2", publish_pose=pose == "ros2")
        if drive == "ros2":
            drv = {"type": "ros2_twist", "topic": "/cmd_vel", "stamped": stamped}
        else:
            fw, drv = await start_board(rig, serial_options(cfg), baud or plant.baud or 19200)
        src = {"type": "ros2_pose", "topic": pose_topic} if pose == "ros2" else \
            {"type": "vicon_udp", "bind": "127.0.0.1:0", "object": cfg.robot_id}
        cfg = replace(cfg, ros2=ours, drive=drv, pose_source=src)
        loop = runtime.build(cfg, clock=clock, on_progress=on_progress, shared={"sim_robot": robot})
        loop.robot, loop.plant, loop.mocap, loop.ros2_base = robot, plant, mocap, base
        attach_demo_telemetry(loop, cfg, log_dir)
        task = None
        if pose != "ros2":
            task = asyncio.ensure_future(stream_vicon([(cfg.robot_id, mocap.pose)], [loop.source], clock, rate))
        if on_ready is not None:
            on_ready(fw, loop)
        try:
            code = await runtime.run_loop(loop)
        finally:
            if task is not None:
                task.cancel()
            loop.log_path = runtime.detach_telemetry(loop)
    finally:
        if fw is not None:
            fw.close()
        base.close()
        router.close()
    return loop, fw, code


def banner(drive: str, pose: str) -> str:
    """What is real in the ROS 2 demo (the daemon's adapters) and what is mocked (everything they talk to)."""
    real = [("ros2_pose" if pose == "ros2" else "vicon_udp"), ("ros2_twist" if drive == "ros2" else "coroware_serial")]
    mocks = ["a ROS 2-style mock base behind a loopback Zenoh router"]
    if drive != "ros2":
        mocks.append("a mock CoroWare firmware on a pseudo-terminal")
    if pose != "ros2":
        mocks.append("a Vicon emulator on loopback")
    return (f"robotd: simulated robot: the daemon's real {' and '.join(real)} adapters talk to {' and '.join(mocks)}"
            " — no hardware is involved")


def drive_line(d: dict) -> str:
    """ros2_twist's diagnostics as a sentence."""
    return (f"{d.get('published', 0)} {d.get('type', '?')} published on {d.get('topic', '?')} "
            f"({d.get('zeros', 0)} of them zero while stopped), base {', '.join(d.get('base') or ['?'])}")
