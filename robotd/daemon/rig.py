"""The demos' test rig: one simulated, hardware-like robot, the mocap that measures it and the mock
board it answers behind — what `robotd demo` (serial and ROS 2) and `robotd demo --robots N` each
set up per robot, written once.

The robot is :class:`~robotd.plant.robot.SimRobot` over the plant's actuator lag, skid slip and
latency; the mocap :class:`~robotd.plant.mocap.Mocap` adds the plant's noise and spikes; the board
is the mock CoroWare firmware on a pseudo-terminal (adapters/coroware_mock.py).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from robotd.config import Config
from robotd.config.plant import PlantParams, kinematics_options
from robotd.config.schema import ConfigError, Node
from robotd.control.world import Pose
from robotd.daemon import assemble as runtime
from robotd.plant.mocap import Mocap, SpikeModel
from robotd.plant.robot import BaseModel, SimRobot
from robotd.plant.wheels import Kinematics
from robotd.runtime.clock import Clock
from robotd.runtime.loop import ControlLoop
from robotd_adapters.coroware_mock import MockFirmware
from robotd_adapters.vicon_emit import Faults, ViconEmitter


@dataclass
class Rig:
    robot: SimRobot
    mocap: Mocap
    plant: PlantParams
    rate_hz: float  # the mocap's frame rate


def make_rig(clock: Clock, start: Pose, plant: PlantParams, seed: int) -> Rig:
    """The simulated robot at ``start`` and its mocap (``seed``: the noise's, unless the plant fixes one)."""
    robot = SimRobot(clock, start.x, start.y, start.theta, BaseModel(plant.lag_s, plant.slip, plant.latency_s))
    mocap = Mocap(robot.pose, plant.noise_m, plant.noise_deg, SpikeModel() if plant.spikes else None,
                  seed if plant.seed is None else plant.seed)
    return Rig(robot, mocap, plant, plant.mocap_rate_hz or 100.0)


def serial_options(cfg: Config) -> dict:
    """The config's coroware_serial options (wheel geometry, signs…) without type, port and baud; {} for
    another drive (the demo then drives a CoroWare base with the default geometry)."""
    if cfg.drive.get("type") != "coroware_serial":
        return {}
    return {k: v for k, v in cfg.drive.items() if k not in ("type", "port", "baud")}


async def start_board(rig: Rig, opts: dict, baud: int) -> tuple[MockFirmware, dict]:
    """The mock firmware behind the rig's robot, started; and the daemon's drive section for it."""
    kin = Kinematics(**kinematics_options(Node(opts, "drive")))
    fw = MockFirmware(rig.robot, kin, baud)
    await fw.start()
    return fw, {**opts, "type": "coroware_serial", "port": fw.path, "baud": baud}


def attach_demo_telemetry(loop: ControlLoop, cfg: Config, log_dir: Path | None) -> None:
    """Publish and record the run into ``log_dir`` (nothing without one); the usual port taken (another
    daemon): a demo can listen on any."""
    if log_dir is None:
        return
    tel = replace(cfg.telemetry, log_dir=str(log_dir))
    try:
        runtime.attach_telemetry(loop, replace(cfg, telemetry=tel))
    except ConfigError:
        runtime.attach_telemetry(loop, replace(cfg, telemetry=replace(tel, listen=("tcp/127.0.0.1:0",))))


async def stream_vicon(bodies: list[tuple[str, Callable[[], tuple[float, float, float]]]], sources: list,
                       clock: Clock, rate_hz: float, faults: Faults | None = None) -> ViconEmitter:
    """One Vicon emitter streaming every body (name, truth) in each frame to every daemon's vicon_udp
    source, once they have bound their ports; until cancelled. ``faults`` apply to the first body."""
    for src in sources:
        await src.opened.wait()
    (name, truth), rest = bodies[0], bodies[1:]
    em = ViconEmitter(truth, name, ("127.0.0.1", sources[0].bound[1]), faults)
    for other, t in rest:
        em.add_body(other, t)
    for src in sources[1:]:
        em.add_destination(("127.0.0.1", src.bound[1]))
    try:
        await em.run(clock, rate_hz)
    finally:
        em.close()
    return em


def cancel(task: asyncio.Task | None) -> None:
    if task is not None:
        task.cancel()
