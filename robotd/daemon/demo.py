"""The hardware-in-the-loop demo: one simulated robot behind both the mock CoroWare
firmware (on a pseudo-terminal) and a Vicon-style emitter (on loopback UDP); the
daemon runs with the real ``vicon_udp`` source and the real ``coroware_serial`` sink.

The robot is the config's plant read over the ``hardware`` preset (``robotd.config.plant``):
actuator lag, skid slip and latency in :class:`~robotd.plant.robot.SimRobot`, mocap noise and
spikes in :class:`~robotd.plant.mocap.Mocap` — the models `robotd sim --plant hardware` uses."""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from robotd.config import Config
from robotd.config.plant import PlantParams, with_preset
from robotd.config.schema import ConfigError
from robotd.daemon import assemble as runtime
from robotd.daemon.rig import attach_demo_telemetry, make_rig, serial_options, start_board, stream_vicon
from robotd.runtime.clock import ScaledClock
from robotd.runtime.loop import ControlLoop, Progress
from robotd_adapters.coroware_mock import MockFirmware
from robotd_adapters.vicon_emit import Faults


def demo_plant(cfg: Config) -> PlantParams:
    """The demo's robot: the config's plant section over the hardware-like preset."""
    return with_preset(cfg.raw.get("plant"), "hardware")


async def run_demo(cfg: Config, baud: int | None = None, faults: Faults | None = None,
                   on_progress: Callable[[Progress], None] | None = None,
                   on_ready: Callable[[MockFirmware, ControlLoop], None] | None = None,
                   log_dir: Path | None = None, plant: PlantParams | None = None,
                   spikes: bool | None = None, mocap_kind: str = "vicon", drive: str = "serial",
                   pose: str = "vicon") -> tuple[ControlLoop, MockFirmware | None, int | None]:
    """Run the demo; with ``log_dir`` the run is also published on Zenoh and recorded to MCAP there.
    ``plant`` defaults to :func:`demo_plant`; ``baud`` to the plant's (19200 if it has none);
    ``spikes`` overrides the plant's mocap spikes. The robot is ``loop.robot`` afterwards.
    ``mocap_kind`` picks the mocap protocol between emulator and daemon: ``vicon`` (vicon_udp),
    ``natnet`` (OptiTrack, unicast) or ``qtm`` (Qualisys RT over TCP).
    ``drive="ros2"`` / ``pose="ros2"``: the daemon's ``ros2_twist`` / ``ros2_pose`` against a ROS 2-style
    mock base behind a loopback router (adapters/ros2_base.py; no firmware then: None is returned)."""
    if drive == "ros2" or pose == "ros2":
        from robotd.daemon.ros2_demo import run_ros2_demo

        if mocap_kind != "vicon":
            raise ConfigError("--mocap", f"{mocap_kind} with --drive/--pose ros2 is not supported; the ROS 2 demo's "
                                         "mocap is vicon or ros2 (--pose)")
        return await run_ros2_demo(cfg, drive, pose, on_progress, log_dir, plant or demo_plant(cfg), spikes,
                                   baud, on_ready)
    clock = ScaledClock()
    assert cfg.start is not None
    plant = plant or demo_plant(cfg)
    if spikes is not None:
        plant = replace(plant, spikes=spikes)
    baud = baud or plant.baud or 19200
    rig = make_rig(clock, cfg.start, plant, cfg.sim.seed)
    robot, mocap, rate = rig.robot, rig.mocap, rig.rate_hz
    cfg = replace(cfg, pose_source={"type": "vicon_udp", "bind": "127.0.0.1:0", "object": cfg.robot_id,
                                    "frame_rate_hz": rate})
    server = await _mocap_server(mocap_kind, mocap.pose, cfg.robot_id, faults, clock, rate)
    if server is not None:
        cfg = replace(cfg, pose_source=server.pose_source)
    fw, drv = await start_board(rig, serial_options(cfg), baud)
    cfg = replace(cfg, drive=drv)
    try:
        loop = runtime.build(cfg, clock=clock, on_progress=on_progress, shared={"sim_robot": robot})
    except BaseException:  # a config the loop refuses (loop.realtime_priority): no pty left open
        fw.close()
        if server is not None:
            server.close()
        raise
    loop.robot, loop.plant, loop.mocap = robot, plant, mocap
    loop.mocap_server = server  # the emulated NatNet / QTM server (None for Vicon), for tests to talk through
    attach_demo_telemetry(loop, cfg, log_dir)

    async def emit() -> None:
        if server is not None:  # natnet / qtm: the server streams to whoever connected
            try:
                await server.run(clock, rate)
            finally:
                server.close()
            return
        await stream_vicon([(cfg.robot_id, mocap.pose)], [loop.source], clock, rate, faults)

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


MOCAPS = ("vicon", "natnet", "qtm")


async def _mocap_server(kind: str, truth: Callable[[], tuple[float, float, float]], name: str,
                        faults: Faults | None, clock: ScaledClock, rate: float):  # noqa: ANN202
    """The emulated NatNet / QTM server on loopback (None for Vicon, which the daemon binds for);
    ``.pose_source`` is the daemon's config section pointing at it."""
    if kind == "vicon":
        return None
    if kind == "natnet":
        from robotd_adapters.natnet_emit import NatNetEmitter
        em = NatNetEmitter(truth, name, ("127.0.0.1", 0), faults, clock=clock, rate_hz=rate)
        await em.start()
        em.pose_source = {"type": "natnet", "server": f"127.0.0.1:{em.command_port}", "rigid_body": name,
                          "local": "127.0.0.1:0"}
        return em
    if kind == "qtm":
        from robotd_adapters.qtm_emit import QtmEmitter
        em = QtmEmitter(truth, name, ("127.0.0.1", 0), faults, clock=clock, rate_hz=rate)
        await em.start()
        em.pose_source = {"type": "qtm", "host": f"127.0.0.1:{em.port}", "body": name}
        return em
    raise ConfigError("--mocap", f"expected one of {', '.join(MOCAPS)}; got {kind!r}")


def true_pose_summary(loop: ControlLoop, goal) -> dict:  # noqa: ANN001 — a Pose
    """What the demo knows and a robot does not: where the simulated robot really came to rest."""
    x, y, th = loop.robot.at_rest()
    dx, dy = x - goal.x, y - goal.y
    dth = math.atan2(math.sin(th - goal.theta), math.cos(th - goal.theta))
    p = loop.plant
    return {"true_pose": {"x": x, "y": y, "theta_deg": math.degrees(th)},
            "true_position_error_m": math.hypot(dx, dy), "true_heading_error_deg": abs(math.degrees(dth)),
            "plant": {"model": p.model, "lag_s": p.lag_s, "slip": p.slip, "latency_s": p.latency_s,
                      "mocap_rate_hz": p.mocap_rate_hz or 100.0, "noise_m": p.noise_m, "noise_deg": p.noise_deg,
                      "spikes": p.spikes, "spiked_frames": loop.mocap.spiked}}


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
