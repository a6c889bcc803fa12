"""Hardware-in-the-loop and bench tools: `demo`, `mock-firmware`, `vicon-emit`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    JsonOpt,
    ProgressLine,
    app,
    fail,
    load_config,
    parse_goal,
)
from robotd.config.schema import ConfigError


@app.command("vicon-emit")
def vicon_emit(
    to: Annotated[str, typer.Option(help="Destination HOST:PORT (loopback only).")] = "127.0.0.1:51001",
    object_name: Annotated[str, typer.Option("--object", help="Vicon object name.")] = "robot1",
    pose: Annotated[str, typer.Option(help="Pose to stream, X,Y,THETA_DEG in the mocap frame (m, deg).")] = "0,0,0",
    rate: Annotated[float, typer.Option(help="Frames per second.")] = 100.0,
    duration: Annotated[float, typer.Option(help="Seconds to stream (0 = until Ctrl-C).")] = 0.0,
    spike_prob: Annotated[float, typer.Option(help="Per-frame probability of a spike event.")] = 0.0,
    startup_burst: Annotated[int, typer.Option(help="Spiked frames at start-up (paper Fig. 9).")] = 0,
    drop_prob: Annotated[float, typer.Option(help="Per-frame drop probability.")] = 0.0,
    dup_prob: Annotated[float, typer.Option(help="Per-frame duplicate probability.")] = 0.0,
    reorder_prob: Annotated[float, typer.Option(help="Per-frame probability of swapping with the next.")] = 0.0,
    garbage_prob: Annotated[float, typer.Option(help="Per-frame probability of an extra garbage datagram.")] = 0.0,
    extra_objects: Annotated[int, typer.Option(help="Other objects in every frame.")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of the fault injection.")] = 0,
) -> None:
    """Stream Vicon-style UDP Object Stream datagrams of a fixed pose, with optional faults.

    Test a robot's vicon_udp source without a mocap system. Only loopback destinations.
    """
    import asyncio
    import math

    from robotd.config.schema import ConfigError
    from robotd.runtime.clock import ScaledClock
    from robotd_adapters.vicon_emit import Faults, ViconEmitter
    from robotd_adapters.vicon_udp import parse_hostport

    try:
        host, port = parse_hostport(to, "--to")
    except ConfigError as e:
        raise fail(str(e)) from None
    x, y, th = parse_goal(pose)
    if rate <= 0:
        raise fail(f"--rate: expected a number > 0, got {rate:g}")
    faults = Faults(spike_prob=spike_prob, startup_burst=startup_burst, drop_prob=drop_prob, dup_prob=dup_prob,
                    reorder_prob=reorder_prob, garbage_prob=garbage_prob, extra_objects=extra_objects)
    try:
        em = ViconEmitter(lambda: (x, y, math.radians(th)), object_name, (host, port), faults, seed)
    except ValueError as e:
        raise fail(f"--to: {e}") from None
    typer.echo(f"streaming {object_name!r} at {rate:g} Hz to {host}:{port} (Ctrl-C to stop)", err=True)
    try:
        asyncio.run(em.run(ScaledClock(), rate, duration or None))
    except KeyboardInterrupt:
        pass
    finally:
        em.close()
    typer.echo(f"sent {em.sent} datagrams, {len(em.spiked)} spiked frames", err=True)


@app.command()
def demo(
    config: Annotated[Path, typer.Argument(help="Scenario (world, goal, start, gains).")] = Path("configs/sim.yaml"),
    baud: Annotated[int | None, typer.Option(help="Baud rate of the mock serial line [default: the plant's, "
                                                  "19200].", show_default=False)] = None,
    out_dir: Annotated[Path, typer.Option(help="Where the log goes.")] = Path("logs"),
    spikes: Annotated[bool | None, typer.Option("--spikes/--no-spikes", show_default=False,
                                                help="Mocap spikes as in the paper's Fig. 9: a start-up burst and "
                                                     "0.5 % of frames; the outlier gate must reject them "
                                                     "[default: the plant's, on].")] = None,
    as_json: JsonOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
) -> None:
    """Hardware-in-the-loop demo, in real time: mock CoroWare firmware on a pseudo-terminal and a
    Vicon-style emitter on loopback, both driven by one simulated robot, and the daemon with the
    real vicon_udp source and coroware_serial sink. The robot is hardware-like (actuator lag, skid
    slip, mocap noise and spikes: the config's plant section over the hardware preset); the summary
    gives its true final pose beside the measured one. Exit codes as `robotd run`."""
    import asyncio

    from robotd_adapters.demo import demo_plant, run_demo, true_pose_summary, write_serial_log

    cfg = load_config(config)
    if cfg.start is None:
        raise fail(f"{config}: start: missing (the simulated robot needs a start pose)")
    if baud is not None and baud < 300:
        raise fail(f"--baud: expected at least 300, got {baud}")
    progress = ProgressLine(not quiet)
    try:
        plant = demo_plant(cfg)
        baud = baud or plant.baud or 19200
        loop, fw, sig = asyncio.run(run_demo(cfg, baud, on_progress=progress, log_dir=out_dir, plant=plant,
                                             spikes=spikes))
    except ConfigError as e:
        raise fail(str(e)) from None
    summary = loop.summary()
    summary.update(true_pose_summary(loop, cfg.goal))
    summary["log"] = loop.log_path
    summary["serial_log"] = str(write_serial_log(out_dir, cfg.robot_id, summary, fw))
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        d = summary["drive"] if "drive" in summary else {}
        measured = (f"measured errors {summary['position_error_m'] * 100:.2f} cm, {summary['heading_error_deg']:.2f}°"
                    if summary["position_error_m"] is not None else "no pose measured")
        typer.echo(f"{summary['reason']}{' — ' + summary['detail'] if 'detail' in summary else ''} after "
                   f"{summary['duration_s']:.2f} s; true errors {summary['true_position_error_m'] * 100:.2f} cm, "
                   f"{summary['true_heading_error_deg']:.2f}° ({measured}); "
                   f"{summary['pose'].get('rejected', 0)} mocap poses "
                   f"rejected; {len(fw.received)} serial commands at {baud} baud; "
                   f"wheels {'stopped' if summary['stopped'] else 'NOT CONFIRMED STOPPED'}\n"
                   f"  log: {summary['log']} (MCAP; `robotd plot` it)\n  serial: {summary['serial_log']}"
                   f"{'  ' + str(d) if d else ''}")
    code = sig if sig is not None else (0 if summary["arrived"] else 1)
    raise typer.Exit(code)


@app.command("mock-firmware")
def mock_firmware(
    baud: Annotated[int, typer.Option(help="Baud rate whose timing the replies follow.")] = 19200,
) -> None:
    """Serve the mock Serializer/Element firmware on a pseudo-terminal and print its path.

    Point a coroware_serial drive (drive.port) at that path. Ctrl-C to stop; every command
    received is printed.
    """
    import asyncio

    from robotd_adapters.coroware import Kinematics
    from robotd_adapters.coroware_mock import MockFirmware

    async def serve() -> None:
        fw = MockFirmware(None, Kinematics(), baud)
        await fw.start()
        typer.echo(fw.path)
        seen = 0
        try:
            while True:
                await asyncio.sleep(0.2)  # polling the record for display only
                for _, c in fw.received[seen:]:
                    typer.echo(f"  ← {c}", err=True)
                seen = len(fw.received)
        finally:
            fw.close()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        pass
