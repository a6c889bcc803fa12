"""The hardware-in-the-loop demo: one simulated robot behind both the mock CoroWare
firmware (on a pseudo-terminal) and a Vicon-style emitter (on loopback UDP); the
daemon runs with the real ``vicon_udp`` source and the real ``coroware_serial`` sink."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from robotd.config import Config
from robotd.config.schema import ConfigError
from robotd.plant.robot import SimRobot
from robotd.runtime import assemble as runtime
from robotd.runtime.clock import ScaledClock
from robotd.runtime.loop import ControlLoop, Progress
from robotd_adapters.coroware_mock import MockFirmware
from robotd_adapters.vicon_emit import Faults, ViconEmitter


async def run_demo(cfg: Config, baud: int = 19200, faults: Faults | None = None,
                   on_progress: Callable[[Progress], None] | None = None,
                   on_ready: Callable[[MockFirmware, ControlLoop], None] | None = None,
                   log_dir: Path | None = None) -> tuple[ControlLoop, MockFirmware, int | None]:
    """Run the demo; with ``log_dir`` the run is also published on Zenoh and recorded to MCAP there."""
    clock = ScaledClock()
    assert cfg.start is not None
    robot = SimRobot(clock, cfg.start.x, cfg.start.y, cfg.start.theta)
    drive = {k: v for k, v in cfg.drive.items() if k != "type"} if cfg.drive.get("type") == "coroware_serial" else {}
    cfg = replace(cfg, drive={**drive, "type": "coroware_serial", "port": "(mock)", "baud": baud},
                  pose_source={"type": "vicon_udp", "bind": "127.0.0.1:0", "object": cfg.robot_id})
    from robotd.config.schema import Node
    from robotd_adapters.coroware import kinematics

    kin = kinematics(Node({k: v for k, v in cfg.drive.items() if k not in ("type", "port", "baud")}, "drive"))
    fw = MockFirmware(robot, kin, baud)
    await fw.start()
    cfg = replace(cfg, drive={**cfg.drive, "port": fw.path})
    loop = runtime.build(cfg, clock=clock, on_progress=on_progress, shared={"sim_robot": robot})
    if log_dir is not None:
        tel = replace(cfg.telemetry, log_dir=str(log_dir))
        try:
            runtime.attach_telemetry(loop, replace(cfg, telemetry=tel))
        except ConfigError:  # the usual port is taken (another daemon): a demo can use any
            runtime.attach_telemetry(loop, replace(cfg, telemetry=replace(tel, listen=("tcp/127.0.0.1:0",))))
    src = loop.source

    async def emit() -> None:
        await src.opened.wait()
        em = ViconEmitter(robot.pose, cfg.robot_id, ("127.0.0.1", src.bound[1]), faults)
        try:
            await em.run(clock, 100.0)
        finally:
            em.close()

    task = asyncio.ensure_future(emit())
    if on_ready is not None:
        on_ready(fw, loop)
    try:
        code = await runtime.run_loop(loop)
    finally:
        task.cancel()
        fw.close()
        loop.log_path = runtime.detach_telemetry(loop)
    return loop, fw, code


def write_serial_log(out_dir: Path, robot_id: str, summary: dict, fw: MockFirmware, stamp: str | None = None) -> Path:
    """The serial side of the demo (what the board was told), next to the MCAP log and named with
    its ``stamp``. ``t`` is wall-clock time (s since the epoch), the clock of the MCAP's log times,
    so the two line up; ``t_monotonic`` is the firmware's own reading."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = stamp or time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())
    path = out_dir / f"demo-{robot_id}-{stamp}-serial.jsonl"
    wall_minus_mono = time.time() - time.monotonic()
    with path.open("w", encoding="utf-8") as fh:
        fh.write(json.dumps({"summary": summary}) + "\n")
        for t, cmd in fw.received:
            fh.write(json.dumps({"t": t + wall_minus_mono, "t_monotonic": t, "serial": cmd}) + "\n")
    return path
