"""Hardware-in-the-loop and bench tools: `demo`, `mock-firmware`, `mocap-emit` (and its alias `vicon-emit`)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    SIMULATED_TAG,
    JsonOpt,
    ProgressLine,
    app,
    fail,
    load_config,
    parse_pose,
)
from robotd.cli.daemon import FoxgloveOpt, with_foxglove
from robotd.config.schema import ConfigError
from robotd_adapters.coroware import Kinematics

_KIN = Kinematics()  # the mock robot's defaults are the config's defaults


def check_emitter_options(rate: float, frame0: int, frame_limit: int, **probabilities: float) -> None:
    """The emitters' shared option bounds (vicon-emit, mocap-emit): frames per second, the first
    frame number below the protocol's ``frame_limit`` (Vicon 2³², NatNet/QTM 2³¹), and each fault
    probability 0 … 1 — a mistake is one line naming the option (``spike_prob`` → ``--spike-prob``)."""
    if not 0 < rate <= 100_000:
        raise fail(f"--rate: expected a number > 0 and ≤ 100000, got {rate:g}")
    if not 0 <= frame0 < frame_limit:
        raise fail(f"--frame0: expected 0 … {frame_limit - 1}, got {frame0}")
    for name, p in probabilities.items():
        if not 0 <= p <= 1:
            raise fail(f"--{name.replace('_', '-')}: expected a probability 0 … 1, got {p:g}")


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
    frame0: Annotated[int, typer.Option(help="First frame number (e.g. 1 to play a Tracker restart against a "
                                             "running robotd, 4294967000 to cross the wrap).")] = 1,
    freeze_at: Annotated[float | None, typer.Option(
        help="After this many seconds every frame repeats the last pose (a stuck bridge: fresh frame numbers, "
             "the same values).", show_default=False)] = None,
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
    x, y, th = parse_pose(pose, "--pose")
    check_emitter_options(rate, frame0, 2**32, spike_prob=spike_prob, drop_prob=drop_prob, dup_prob=dup_prob,
                          reorder_prob=reorder_prob, garbage_prob=garbage_prob)
    if freeze_at is not None and not (math.isfinite(freeze_at) and freeze_at >= 0):
        raise fail(f"--freeze-at: expected seconds ≥ 0, got {freeze_at:g}")
    faults = Faults(spike_prob=spike_prob, startup_burst=startup_burst, drop_prob=drop_prob, dup_prob=dup_prob,
                    reorder_prob=reorder_prob, garbage_prob=garbage_prob, extra_objects=extra_objects,
                    freeze_at_s=freeze_at)
    try:
        em = ViconEmitter(lambda: (x, y, math.radians(th)), object_name, (host, port), faults, seed, frame0)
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


@app.command("mocap-emit")
def mocap_emit(
    protocol: Annotated[str, typer.Option(help="vicon (UDP Object Stream, sent --to), natnet (an OptiTrack Motive "
                                               "unicast server on --listen) or qtm (a QTM RT server on --listen).")
                        ] = "vicon",
    to: Annotated[str, typer.Option(help="vicon: destination HOST:PORT (loopback only).")] = "127.0.0.1:51001",
    listen: Annotated[str | None, typer.Option(help="natnet: command port HOST:PORT, data on PORT+1 (default "
                                                    "127.0.0.1:1510); qtm: HOST:PORT (default 127.0.0.1:22223). "
                                                    "Loopback only.", show_default=False)] = None,
    object_name: Annotated[str, typer.Option("--object", help="Object / rigid body / 6DOF body name.")] = "robot1",
    pose: Annotated[str, typer.Option(help="Pose to stream, X,Y,THETA_DEG in the mocap's ground frame (m, deg).")
                    ] = "0,0,0",
    rate: Annotated[float, typer.Option(help="Frames per second.")] = 100.0,
    duration: Annotated[float, typer.Option(help="Seconds to stream (0 = until Ctrl-C).")] = 0.0,
    natnet_version: Annotated[str, typer.Option(help="natnet: NatNet version of the frames (3.0, 3.1, 4.0, 4.1).")
                              ] = "4.1",
    up_axis: Annotated[str, typer.Option(help="natnet: Motive's up axis, y (its default) or z.")] = "y",
    spike_prob: Annotated[float, typer.Option(help="Per-frame probability of a spike event.")] = 0.0,
    startup_burst: Annotated[int, typer.Option(help="Spiked frames at start-up (paper Fig. 9).")] = 0,
    drop_prob: Annotated[float, typer.Option(help="Per-frame drop probability.")] = 0.0,
    dup_prob: Annotated[float, typer.Option(help="Per-frame duplicate probability.")] = 0.0,
    reorder_prob: Annotated[float, typer.Option(help="Per-frame probability of swapping with the next.")] = 0.0,
    garbage_prob: Annotated[float, typer.Option(help="Per-frame probability of an extra garbage packet.")] = 0.0,
    extra_objects: Annotated[int, typer.Option(help="Other objects in every frame.")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of the fault injection.")] = 0,
    frame0: Annotated[int, typer.Option(help="First frame number.")] = 1,
) -> None:
    """Stream a fixed pose as a Vicon Tracker, an OptiTrack Motive (NatNet) or a Qualisys QTM would,
    with optional faults: test a robot's vicon_udp, natnet or qtm source without a mocap system.
    Only loopback addresses; NatNet is served in unicast (never to a multicast group)."""
    import asyncio
    import math

    from robotd.runtime.clock import ScaledClock
    from robotd_adapters.natnet_codec import parse_version
    from robotd_adapters.vicon_emit import Faults
    from robotd_adapters.vicon_udp import parse_hostport

    if protocol == "vicon":
        vicon_emit(to=to, object_name=object_name, pose=pose, rate=rate, duration=duration, spike_prob=spike_prob,
                   startup_burst=startup_burst, drop_prob=drop_prob, dup_prob=dup_prob, reorder_prob=reorder_prob,
                   garbage_prob=garbage_prob, extra_objects=extra_objects, seed=seed, frame0=frame0)
        return
    if protocol not in ("natnet", "qtm"):
        raise fail(f"--protocol: expected vicon, natnet or qtm; got {protocol!r}")
    try:
        host, port = parse_hostport(listen or ("127.0.0.1:1510" if protocol == "natnet" else "127.0.0.1:22223"),
                                    "--listen")
        version = parse_version(natnet_version, "--natnet-version")
    except ConfigError as e:
        raise fail(str(e)) from None
    if up_axis not in ("y", "z"):
        raise fail(f"--up-axis: expected y or z; got {up_axis!r}")
    x, y, th = parse_pose(pose, "--pose")
    check_emitter_options(rate, frame0, 2**31, spike_prob=spike_prob, drop_prob=drop_prob, dup_prob=dup_prob,
                          reorder_prob=reorder_prob, garbage_prob=garbage_prob)
    faults = Faults(spike_prob=spike_prob, startup_burst=startup_burst, drop_prob=drop_prob, dup_prob=dup_prob,
                    reorder_prob=reorder_prob, garbage_prob=garbage_prob, extra_objects=extra_objects)

    async def serve() -> int:
        clock = ScaledClock()
        def truth() -> tuple[float, float, float]:
            return x, y, math.radians(th)

        if protocol == "natnet":
            from robotd_adapters.natnet_emit import NatNetEmitter
            em = NatNetEmitter(truth, object_name, (host, port), faults, seed, frame0, version, up_axis, rate, clock)
        else:
            from robotd_adapters.qtm_emit import QtmEmitter
            em = QtmEmitter(truth, object_name, (host, port), faults, seed, frame0, rate, clock)
        try:
            await em.start()
        except OSError as e:
            raise fail(f"--listen: cannot listen on {host}:{port}: {e.strerror or e}; pick a free port") from None
        what = (f"NatNet {version[0]}.{version[1]} unicast server: command port {em.command_port}, data port "
                f"{em.command_port + 1}" if protocol == "natnet" else f"QTM RT server on TCP {host}:{em.port}")
        typer.echo(f"{what}; streaming {object_name!r} at {rate:g} Hz (Ctrl-C to stop)", err=True)
        try:
            await em.run(clock, rate, duration or None)
        finally:
            em.close()
        return em.sent

    try:
        sent = asyncio.run(serve())
    except ValueError as e:
        raise fail(f"--listen: {e}") from None
    except KeyboardInterrupt:
        sent = None
    if sent is not None:
        typer.echo(f"sent {sent} frames", err=True)


MOCAP_EMULATORS = {"vicon": ("vicon_udp", "a Vicon-style emitter"),
                   "natnet": ("natnet", "an emulated OptiTrack Motive"),
                   "qtm": ("qtm", "an emulated Qualisys QTM")}


def demo_banner(mocap: str) -> str:
    """What is real in the demo (the daemon's adapters) and what is mocked (everything they talk to)."""
    source, emulator = MOCAP_EMULATORS.get(mocap, MOCAP_EMULATORS["vicon"])
    return (f"robotd: simulated robot: the daemon's real {source} and coroware_serial adapters talk to a mock "
            f"CoroWare firmware on a pseudo-terminal and {emulator} on loopback — no hardware is involved")


def serial_count(d: dict, fw) -> str:  # noqa: ANN001 — the drive's diagnostics, the mock firmware
    """One count of serial commands: what the drive sent; what the board received only if different
    (a last command still on the line as the mock closed)."""
    sent = d.get("commands", len(fw.received))
    got = len(fw.received)
    return f"{sent} serial commands" + (f" sent ({got} received by the board)" if got != sent else "")


def drive_line(d: dict) -> str:
    """The drive's diagnostics as a sentence, not a Python dict."""
    faults = d.get("faults") or []
    parts = [str(d.get("firmware", "?")), f"{len(faults)} faults" + (f" ({'; '.join(map(str, faults[:3]))})"
                                                                     if faults else "")]
    parts += [f"{d[k]} {k.replace('_', ' ')}" for k in ("reconnects", "late_replies", "watchdog_stops") if k in d]
    res = d.get("resolution") or {}
    if res:
        parts.append(f"resolution {res.get('m_per_s_per_tick', 0) * 100:.2f} cm/s and "
                     f"{res.get('rad_per_s_per_tick', 0):.3f} rad/s per tick"
                     + (" (sub-tick on)" if res.get("subtick") else ""))
    return ", ".join(parts)


@app.command()
def demo(
    config: Annotated[Path, typer.Argument(help="Scenario (world, goal, start, gains).")] = Path("sim"),
    baud: Annotated[int | None, typer.Option(help="Baud rate of the mock serial line [default: the plant's, "
                                                  "19200].", show_default=False)] = None,
    out_dir: Annotated[Path, typer.Option(help="Where the log goes.")] = Path("logs"),
    spikes: Annotated[bool | None, typer.Option("--spikes/--no-spikes", show_default=False,
                                                help="Mocap spikes as in the paper's Fig. 9: a start-up burst and "
                                                     "0.5 % of frames; the outlier gate must reject them "
                                                     "[default: the plant's, on].")] = None,
    as_json: JsonOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
    foxglove: FoxgloveOpt = None,
    mocap: Annotated[str, typer.Option(help="Mocap protocol between the emulator and the daemon: vicon "
                                            "(vicon_udp), natnet (OptiTrack, unicast) or qtm (Qualisys RT).")
                     ] = "vicon",
    hold: Annotated[bool, typer.Option("--hold", help="With --foxglove: after the mission keep the Foxglove server "
                                                      "up, replaying the run on a loop, until Ctrl-C (exit code: "
                                                      "the mission's).")] = False,
    drive: Annotated[str, typer.Option(help="The daemon's drive: serial (coroware_serial to the mock firmware) or "
                                            "ros2 (ros2_twist to a ROS 2-style mock base; docs/ros2.md).")] = "serial",
    pose: Annotated[str, typer.Option(help="The daemon's pose source: vicon (vicon_udp) or ros2 (ros2_pose, "
                                           "PoseStamped from the mock base).")] = "vicon",
    robots: Annotated[int, typer.Option(help="Robots in the room (2–5): each behind its own daemon loop, mock "
                                             "board and Zenoh session, one Vicon emitter and one router for all; "
                                             "they swap places (docs/room-daemon.md).")] = 1,
) -> None:
    """The daemon's hardware path without hardware, in real time: mock CoroWare firmware on a
    pseudo-terminal and a Vicon-style emitter on loopback (--mocap natnet / qtm: an emulated Motive or
    QTM server; --drive ros2 / --pose ros2: a ROS 2-style mock base over Zenoh), all driven by one
    simulated robot, and the daemon with its real adapters for them (every line says simulated).
    The robot is hardware-like (actuator lag, skid slip, mocap noise and spikes: the config's plant
    section over the hardware preset); the summary gives its true final pose beside the measured
    one. Exit codes as `robotd run`."""
    import asyncio

    from robotd.daemon.demo import MOCAPS, demo_plant, run_demo, true_pose_summary, write_serial_log
    from robotd_adapters.serial_port import check_baud

    if mocap not in MOCAPS:
        raise fail(f"--mocap: expected one of {', '.join(MOCAPS)}; got {mocap!r}")
    cfg = with_foxglove(load_config(config, adapters=False), foxglove)  # the demo brings its own adapters
    if robots != 1:
        room_demo(cfg, config, robots, baud, out_dir, spikes, as_json, quiet, mocap, drive, pose, hold)
    if hold and not cfg.telemetry.foxglove:
        raise fail("--hold: only with --foxglove (it holds the Foxglove server open)")
    if cfg.start is None:
        raise fail(f"{config}: start: missing (the simulated robot needs a start pose)")
    if baud is not None:
        try:
            check_baud(baud, "--baud")
        except ConfigError as e:
            raise fail(str(e)) from None
    for name, value, allowed in (("--drive", drive, ("serial", "ros2")), ("--pose", pose, ("vicon", "ros2"))):
        if value not in allowed:
            raise fail(f"{name}: expected {' or '.join(allowed)}, got {value!r}")
    from robotd.daemon.ros2_demo import banner as ros2_banner
    from robotd.daemon.ros2_demo import drive_line as ros2_drive_line

    def banner() -> str:
        return ros2_banner(drive, pose) if "ros2" in (drive, pose) else demo_banner(mocap)
    progress = ProgressLine(not quiet)
    progress.tag = SIMULATED_TAG  # real adapters, but no real robot: the board and the mocap are mocks
    try:
        plant = demo_plant(cfg)
        baud = baud or plant.baud or 19200
        loop, fw, sig = asyncio.run(run_demo(cfg, baud, on_progress=progress, log_dir=out_dir, plant=plant,
                                             spikes=spikes, mocap_kind=mocap, drive=drive, pose=pose,
                                             on_ready=lambda *_: typer.echo(banner(), err=True)))
    except ConfigError as e:
        raise fail(str(e)) from None
    summary = loop.summary()
    summary["simulated"] = True  # the daemon's real adapters, talking to a simulated robot
    summary.update(true_pose_summary(loop, cfg.goal))
    summary["log"] = loop.log_path
    if getattr(loop, "ros2_base", None) is not None:  # what the ROS 2 mock base saw
        summary["ros2_base"] = loop.ros2_base.diagnostics()
    # the serial log carries the MCAP's time stamp in its name (<robot>-<UTC>.mcap)
    stamp = Path(loop.log_path).stem.removeprefix(f"{cfg.robot_id}-") if loop.log_path else None
    if fw is not None:
        summary["serial_log"] = str(write_serial_log(out_dir, cfg.robot_id, summary, fw, stamp))
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        d = summary["drive"] if "drive" in summary else {}
        measured = (f"measured errors {summary['position_error_m'] * 100:.2f} cm, {summary['heading_error_deg']:.2f}°"
                    if summary["position_error_m"] is not None else "no pose measured")
        typer.echo(f"{summary['reason']}{' — ' + summary['detail'] if 'detail' in summary else ''} after "
                   f"{summary['duration_s']:.2f} s (simulated robot); true errors "
                   f"{summary['true_position_error_m'] * 100:.2f} cm, "
                   f"{summary['true_heading_error_deg']:.2f}° ({measured}); "
                   f"{summary['pose'].get('rejected', 0)} mocap poses "
                   f"rejected; "
                   + (f"{serial_count(d, fw)} at {baud} baud; " if fw is not None else
                      f"{summary['ros2_base']['commands']} ROS 2 commands at the base; ")
                   + f"wheels {'stopped' if summary['stopped'] else 'NOT CONFIRMED STOPPED'}\n"
                   f"  log: {summary['log']} (MCAP; `robotd plot` it)"
                   + (f"\n  serial: {summary['serial_log']}" if fw is not None else "")
                   + (f"\n  drive: {drive_line(d) if fw is not None else ros2_drive_line(d)}" if d else ""))
    code = sig if sig is not None else (0 if summary["arrived"] else 1)
    if hold and sig is None and summary.get("log"):
        hold_foxglove(cfg, summary["log"])
    raise typer.Exit(code)


ROOM_ROBOTS = (2, 5)


def room_demo(cfg, config: Path, n: int, baud: int | None, out_dir: Path, spikes: bool | None,  # noqa: ANN001
              as_json: bool, quiet: bool, mocap: str, drive: str, pose: str, hold: bool) -> None:
    """`robotd demo CONFIG --robots N` (robotd/daemon/room_demo.py); exits 0 when every robot arrived."""
    import asyncio
    from dataclasses import replace

    from robotd.daemon.demo import demo_plant, true_pose_summary, write_serial_log
    from robotd.daemon.room_demo import run_room_demo
    from robotd_adapters.serial_port import check_baud

    if not ROOM_ROBOTS[0] <= n <= ROOM_ROBOTS[1]:
        raise fail(f"--robots: expected {ROOM_ROBOTS[0]} to {ROOM_ROBOTS[1]} (or 1: one robot alone), got {n}")
    for name, value, alone in (("--mocap", mocap, "vicon"), ("--drive", drive, "serial"), ("--pose", pose, "vicon")):
        if value != alone:
            raise fail(f"{name} {value}: the room demo runs {alone} only (drop {name}, or use --robots 1)")
    if hold:
        raise fail("--hold: not with --robots (each robot's log can be replayed with `robotd plot`)")
    if cfg.start is None:
        raise fail(f"{config}: start: missing (the simulated robots need the room's start poses)")
    if baud is not None:
        try:
            check_baud(baud, "--baud")
        except ConfigError as e:
            raise fail(str(e)) from None
    plant = demo_plant(cfg)
    if spikes is not None:
        plant = replace(plant, spikes=spikes)
    progress = RoomProgress(not quiet)
    if not quiet:
        typer.echo(f"robotd: {n} simulated robots in one room: each daemon loop's real vicon_udp and coroware_serial "
                   "adapters talk to its own mock CoroWare firmware on a pseudo-terminal, one Vicon emulator streams "
                   "every body, the peers' poses come over a loopback Zenoh router — no hardware is involved", err=True)
    try:
        run = asyncio.run(run_room_demo(cfg, n, plant, baud or plant.baud or 19200, on_progress=progress,
                                        log_dir=out_dir))
    except ConfigError as e:
        raise fail(str(e)) from None
    progress.done()
    out = []
    for r in run.robots:
        s = r.loop.summary()
        s["robot"] = r.cfg.robot_id
        s["start"], s["goal"] = ({"x": p.x, "y": p.y, "theta_deg": math.degrees(p.theta)}
                                 for p in (r.cfg.start, r.cfg.goal))
        s["simulated"] = True
        s.update(true_pose_summary(r.loop, r.cfg.goal))
        s["log"] = r.loop.log_path
        stamp = Path(s["log"]).stem.removeprefix(f"{r.cfg.robot_id}-") if s["log"] else None
        s["serial_log"] = str(write_serial_log(out_dir, r.cfg.robot_id, s, r.fw, stamp))
        out.append(s)
    summary = {"robots": out, "min_separation_m": run.min_separation_m,
               "closest_pair": list(run.closest) if run.closest else None,
               "arrived": all(s["arrived"] for s in out), "simulated": True}
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        for s in out:
            typer.echo(f"{s['robot']}: {s['reason']}{' — ' + s['detail'] if 'detail' in s else ''} after "
                       f"{s['duration_s']:.2f} s; true errors {s['true_position_error_m'] * 100:.2f} cm, "
                       f"{s['true_heading_error_deg']:.2f}°; wheels "
                       f"{'stopped' if s['stopped'] else 'NOT CONFIRMED STOPPED'}; log {s['log']}")
        typer.echo(f"smallest separation {run.min_separation_m:.3f} m (true centre distance minus both footprints"
                   + (f", {run.closest[0]}–{run.closest[1]})" if run.closest else ")"))
    code = run.signal_code if run.signal_code is not None else (0 if summary["arrived"] else 1)
    raise typer.Exit(code)


class RoomProgress:
    """One stderr line for the whole room: each robot's distance to its goal and state."""

    def __init__(self, show: bool):
        self.show = show and sys.stderr.isatty()
        self.rows: dict[str, str] = {}

    def __call__(self, rid: str, p) -> None:  # noqa: ANN001 — a Progress
        self.rows[rid] = f"{rid} {p.distance_m * 100:5.1f} cm {p.state[:24]}"
        if self.show:
            sys.stderr.write("\r" + " | ".join(self.rows.values()) + "\x1b[K")
            sys.stderr.flush()

    def done(self) -> None:
        if self.show and self.rows:
            sys.stderr.write("\n")


def hold_foxglove(cfg, log_path: str) -> None:  # noqa: ANN001 — Config
    """`demo --hold`: the run, replayed on a loop to the Foxglove server on the same address, until
    Ctrl-C or SIGTERM — so a viewer that connects late still sees the whole mission."""
    import signal
    from dataclasses import replace

    from robotd.telemetry.bus import BusError
    from robotd.telemetry.logread import read_log
    from robotd.telemetry.republish import republish

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)

    def ready(fox) -> None:  # noqa: ANN001 — the FoxgloveBridge
        import sys

        print(f"robotd: holding the Foxglove server at {fox.url}, replaying the run on a loop; Ctrl-C to exit",
              file=sys.stderr, flush=True)  # flushed: a script waits for this line

    settings = replace(cfg.telemetry, listen=("tcp/127.0.0.1:0",))  # the run's Zenoh port may be taken again
    try:
        republish(read_log(log_path), settings, repeat=True, on_ready=ready)
    except KeyboardInterrupt:
        pass
    except (BusError, ConfigError) as e:
        raise fail(f"--hold: {e}", 1) from None
    finally:
        signal.signal(signal.SIGTERM, previous)


@app.command("mock-firmware")
def mock_firmware(
    baud: Annotated[int, typer.Option(help="Baud rate whose timing the replies follow.")] = 19200,
    wheel_diameter: Annotated[float, typer.Option(help="True wheel diameter (m).")] = _KIN.wheel_diameter_m,
    ticks_per_rev: Annotated[int, typer.Option(help="True encoder ticks per wheel revolution.")] = _KIN.ticks_per_rev,
    pid_period: Annotated[float, typer.Option(help="True velocity-PID loop period (s).")] = _KIN.pid_period_s,
    track_width: Annotated[float, typer.Option(help="True track width (m).")] = _KIN.track_width_m,
    track_multiplier: Annotated[float, typer.Option(help="True skid multiplier of the track.")] = _KIN.track_multiplier,
    left_channel: Annotated[int, typer.Option(help="Left side channel (1 or 2; 2 = swapped).")] = _KIN.left_channel,
    sign_1: Annotated[int, typer.Option(help="Sign of channel 1 (+1 or -1).")] = _KIN.sign_1,
    sign_2: Annotated[int, typer.Option(help="Sign of channel 2 (+1 or -1).")] = _KIN.sign_2,
    max_ticks: Annotated[int, typer.Option(help="Largest |mogo value| the board accepts.")] = _KIN.max_ticks,
    lag: Annotated[float, typer.Option(help="Actuator lag of the simulated base (s).")] = 0.0,
    slip: Annotated[float, typer.Option(help="Fraction of the turn rate lost to skid (0..1).")] = 0.0,
    vicon_to: Annotated[str | None, typer.Option(help="Also stream the simulated robot's pose as Vicon "
                                                      "datagrams to HOST:PORT (loopback only).")] = None,
    object_name: Annotated[str, typer.Option("--object", help="Vicon object name.")] = "robot1",
    start: Annotated[str, typer.Option(help="Start pose of the simulated robot, X,Y,THETA_DEG (m, deg).")] = "0,0,0",
    rate: Annotated[float, typer.Option(help="Vicon frames per second.")] = 100.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Do not echo received commands.")] = False,
    freeze_at: Annotated[float | None, typer.Option(
        help="With --vicon-to: this many seconds after the first motion command, freeze the Vicon stream (every "
             "frame repeats the pose of that moment); on exit a `freeze: {json}` line on stderr gives the true pose "
             "then and at rest, and when the first stop arrived.", show_default=False)] = None,
) -> None:
    """A bring-up mock robot: the Serializer/Element firmware on a pseudo-terminal, driving a
    simulated base with its own kinematics (defaults = the config defaults), and with --vicon-to
    its pose streamed as a Vicon Tracker would.

    Prints the pty path on stdout (point drive.port at it); with --vicon-to, point a vicon_udp pose_source's
    bind at that port. Received commands are echoed on stderr. Ctrl-C or SIGTERM stops it (exit 0).
    """
    import asyncio
    import math
    import signal

    from robotd.plant.robot import BaseModel, SimRobot
    from robotd.runtime.clock import ScaledClock
    from robotd_adapters.coroware_mock import MockFirmware
    from robotd_adapters.serial_port import check_baud
    from robotd_adapters.vicon_emit import ViconEmitter
    from robotd_adapters.vicon_udp import parse_hostport

    try:
        check_baud(baud, "--baud")
        dest = parse_hostport(vicon_to, "--vicon-to") if vicon_to is not None else None
    except ConfigError as e:
        raise fail(str(e)) from None
    for name, value, ok in (("--wheel-diameter", wheel_diameter, wheel_diameter > 0),
                            ("--ticks-per-rev", ticks_per_rev, ticks_per_rev >= 1),
                            ("--pid-period", pid_period, pid_period > 0),
                            ("--track-width", track_width, track_width > 0),
                            ("--track-multiplier", track_multiplier, track_multiplier >= 1),
                            ("--left-channel", left_channel, left_channel in (1, 2)),
                            ("--sign-1", sign_1, sign_1 in (1, -1)), ("--sign-2", sign_2, sign_2 in (1, -1)),
                            ("--max-ticks", max_ticks, max_ticks >= 1), ("--lag", lag, lag >= 0),
                            ("--slip", slip, 0 <= slip < 1), ("--rate", rate, 0 < rate <= 1000)):
        if not (ok and math.isfinite(value)):
            raise fail(f"{name}: {value:g} is out of range (see --help)")
    try:
        x, y, th = (float(v) for v in start.split(","))
    except ValueError:
        raise fail(f"--start: expected X,Y,THETA_DEG (e.g. 0.5,0.7,-90), got {start!r}") from None
    if freeze_at is not None and not (dest is not None and math.isfinite(freeze_at) and freeze_at >= 0):
        raise fail("--freeze-at: expected seconds ≥ 0, with --vicon-to")
    kin = Kinematics(wheel_diameter_m=wheel_diameter, ticks_per_rev=ticks_per_rev, pid_period_s=pid_period,
                     track_width_m=track_width, track_multiplier=track_multiplier, left_channel=left_channel,
                     sign_1=sign_1, sign_2=sign_2, max_ticks=max_ticks)

    async def serve() -> None:
        clock = ScaledClock()
        robot = SimRobot(clock, x, y, math.radians(th), BaseModel(lag_s=lag, slip=slip))
        fw = MockFirmware(robot, kin, baud)
        emitter = None
        try:
            if dest is not None:
                try:
                    emitter = ViconEmitter(robot.pose, object_name, dest)
                except ValueError as e:
                    raise fail(f"--vicon-to: {e}") from None
            done = asyncio.Event()
            aio = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                aio.add_signal_handler(sig, done.set)
            await fw.start()
            typer.echo(fw.path)
            sys.stdout.flush()
            tasks = [asyncio.ensure_future(emitter.run(clock, rate))] if emitter is not None else []
            freeze: dict = {}
            if freeze_at is not None:
                tasks.append(asyncio.ensure_future(_freeze_after_motion(fw, emitter, robot, clock, freeze_at, freeze)))
            seen = 0
            while not done.is_set():
                try:
                    await asyncio.wait_for(done.wait(), 0.2)  # wakes to echo what arrived, for display only
                except TimeoutError:
                    pass
                if not quiet:
                    for _, c in fw.received[seen:]:
                        typer.echo(f"  ← {c}", err=True)
                seen = len(fw.received)
            for t in tasks:
                t.cancel()
            if freeze_at is not None:
                typer.echo(f"freeze: {json.dumps(_freeze_report(fw, robot, freeze))}", err=True)
        finally:
            fw.close()
            if emitter is not None:
                emitter.close()

    asyncio.run(serve())


async def _freeze_after_motion(fw, emitter, robot, clock, after_s: float, out: dict) -> None:  # noqa: ANN001
    """Freeze the emitter ``after_s`` after the board first obeyed a motion command (#25)."""
    import asyncio
    import time

    def moving(c: str) -> bool:
        return c.startswith("mogo") and any(v.split(":")[-1] not in ("0", "-0") for v in c.split()[1:])

    while not any(moving(c) for _, c in fw.received):
        await asyncio.sleep(0.005)  # polls the board's record: the mission's start is not ours to hear
    await clock.sleep_until(clock.now() + after_s)
    out["pose"] = list(emitter.freeze())
    out["t"] = time.monotonic()  # the board's record is stamped on this clock


def _freeze_report(fw, robot, freeze: dict) -> dict:  # noqa: ANN001
    """Where the true robot was when the stream froze, where it came to rest, and when the wheels were told to stop."""
    import math

    if "t" not in freeze:
        return {"frozen": False}
    t0 = freeze["t"]
    stops = [t for t, c in fw.received if t >= t0 and (c == "stop" or c.replace(" ", "") == "mogo1:02:0")]
    x, y, th = robot.at_rest()
    fx, fy, _ = freeze["pose"]
    return {"frozen": True, "pose_at_freeze": freeze["pose"], "pose_at_rest": [x, y, th],
            "moved_m": math.hypot(x - fx, y - fy), "first_stop_after_s": (stops[0] - t0) if stops else None,
            "mogo_after_freeze": sum(1 for t, c in fw.received if t >= t0 and c.startswith("mogo"))}
