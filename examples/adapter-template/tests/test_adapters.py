"""The template's adapters against robotd's Protocols, their options, and the wire, on loopback."""

from __future__ import annotations

import asyncio
import socket

import pytest
from my_robot_adapters import drive, pose
from my_robot_adapters.fake_robot import FakeRobot

from robotd.config.schema import ConfigError, Node
from robotd.runtime.adapters import AdapterContext, DeviceError, DriveSink, PoseSource, is_simulated
from robotd.runtime.clock import ScaledClock


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ctx() -> AdapterContext:
    return AdapterContext(clock=ScaledClock(), start=None, seed=0, loop_rate_hz=100.0)


def make(factory, options: dict, section: str):  # noqa: ANN001, ANN201
    node = Node(options, section)
    adapter = factory(node, ctx())
    node.done()  # as robotd does: an unknown option is refused
    return adapter


def test_they_implement_robotds_protocols():
    assert isinstance(make(pose.create, {}, "pose_source"), PoseSource)
    assert isinstance(make(drive.create, {}, "drive"), DriveSink)


def test_they_say_they_are_real_hardware():
    """robotd marks a run simulated only when an adapter says so; these talk to a real device."""
    assert not is_simulated(make(pose.create, {}, "pose_source"))
    assert not is_simulated(make(drive.create, {}, "drive"))


@pytest.mark.parametrize("factory, section, options, field", [
    (pose.create, "pose_source", {"bind": "nowhere"}, "pose_source.bind"),
    (pose.create, "pose_source", {"bnd": "127.0.0.1:1"}, "pose_source.bnd"),
    (drive.create, "drive", {"robot": "127.0.0.1:0"}, "drive.robot"),
    (drive.create, "drive", {"attempts": 0}, "drive.attempts"),
])
def test_bad_options_name_their_field(factory, section, options, field):
    with pytest.raises(ConfigError) as e:
        make(factory, options, section)
    assert e.value.path == field


def test_a_robot_that_does_not_answer_is_a_device_error_not_a_hang():
    d = make(drive.create, {"robot": f"127.0.0.1:{free_udp_port()}", "answer_timeout_s": 0.05}, "drive")

    async def go() -> None:
        try:
            await d.open()
        finally:
            await d.close()

    with pytest.raises(DeviceError) as e:
        asyncio.run(go())
    assert e.value.field == "drive.robot" and not e.value.usage


def test_commands_reach_the_robot_and_stop_is_confirmed():
    pose_port, robot_port = free_udp_port(), free_udp_port()
    robot = FakeRobot(("127.0.0.1", robot_port), ("127.0.0.1", pose_port), (0.0, 0.0, 0.0)).start()
    src = make(pose.create, {"bind": f"127.0.0.1:{pose_port}"}, "pose_source")
    d = make(drive.create, {"robot": f"127.0.0.1:{robot_port}"}, "drive")

    async def go() -> tuple:
        await src.open()
        await d.open()
        try:
            await d.send(0.5, 0.0)
            it = src.poses()
            first = await asyncio.wait_for(it.__anext__(), 5)
            while (p := await asyncio.wait_for(it.__anext__(), 5)).x < first.x + 0.05:
                pass  # the robot moves forwards as told
            await d.stop()
            return first, p
        finally:
            await d.close()
            await src.close()

    try:
        first, moved = asyncio.run(go())
        assert moved.x > first.x and robot.stops == 1 and robot.v == 0.0
    finally:
        robot.close()
