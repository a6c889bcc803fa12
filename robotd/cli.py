"""The `robotd` command. User mistakes print one line and exit 2; no tracebacks."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from robotd import config as config_mod
from robotd.schema import ConfigError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="robotd — drive a differential-drive robot to a goal pose with the Valbuena–Tanner "
    "hybrid potential-field controller.",
)

EXIT_ARRIVED, EXIT_NOT_ARRIVED, EXIT_USAGE = 0, 1, 2


@app.callback()
def _root() -> None:
    """Run `robotd COMMAND --help` for the options of each command."""


def fail(message: str, code: int = EXIT_USAGE) -> typer.Exit:
    for line in message.splitlines():
        typer.echo(f"robotd: error: {line}", err=True)
    return typer.Exit(code)


def load_config(path: Path, **kw) -> config_mod.Config:
    try:
        return config_mod.load(path, **kw)
    except ConfigError as e:
        raise fail(str(e)) from None


def stamp() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


ConfigArg = Annotated[Path, typer.Argument(help="YAML config (see configs/annotated.yaml).", show_default=False)]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object on stdout.")]


@app.command()
def sim(
    config: ConfigArg,
    out_dir: Annotated[Path, typer.Option(help="Where the CSV trajectory and PNG figure go.")] = Path("logs"),
    plot: Annotated[bool, typer.Option(help="Write the PNG figure.")] = True,
    as_json: JsonOpt = False,
) -> None:
    """Simulate the configured mission on an ideal unicycle, as fast as possible.

    Writes <out-dir>/sim-<robot>-<UTC>.csv (t,x,y,theta,v,omega; world frame) and a
    PNG of the path over the φ contours with x, y, θ against time.
    Exit 0 arrived, 1 not arrived, 2 bad config or usage.
    """
    from robotd.sim import simulate

    cfg = load_config(config)
    if cfg.start is None:
        raise fail(f"{config}: start: missing (required by `robotd sim`)")
    from robotd.runtime import log_metadata
    from robotd.telemetry.bus import key
    from robotd.telemetry.recorder import McapLog
    from robotd.telemetry.stages import StageTelemetry

    ctl = cfg.make_controller()
    out_dir.mkdir(parents=True, exist_ok=True)
    base = out_dir / f"sim-{cfg.robot_id}-{stamp()}"
    log = McapLog(base.with_suffix(".mcap"), log_metadata(cfg, "sim"))

    def emit(stream: str, msg: dict, t_wall: float) -> None:
        # simulated time is the log's clock: the same config gives the same file
        ns = int(round(t_wall * 1e9))
        log.write(key(cfg.robot_id, stream), json.dumps(msg, separators=(",", ":")).encode(), ns, ns)

    tel = StageTelemetry(emit, cfg.world, cfg.goal, 0.0)
    try:
        res = simulate(cfg.world, cfg.goal, cfg.start, ctl, cfg.sim.dt, cfg.sim.duration_s, tel)
    finally:
        log.close()
    csv = base.with_suffix(".csv")
    res.trajectory.write_csv(str(csv))
    summary = res.summary()
    summary["trajectory_csv"] = str(csv)
    summary["log"] = str(log.path)
    if plot:
        from robotd import plotting

        tr = res.trajectory
        fig = plotting.trajectory_figure(cfg.world, ctl.field, cfg.goal, tr.t, tr.x, tr.y, tr.theta,
                                         title=f"{Path(config).name}: {res.reason}")
        png = base.with_suffix(".png")
        plotting.save(fig, str(png))
        summary["figure_png"] = str(png)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        f = summary["final_pose"]
        typer.echo(
            f"{res.reason}{' — ' + res.detail if res.detail else ''} after {res.duration_s:.2f} s simulated\n"
            f"  final pose     ({f['x']:.4f}, {f['y']:.4f}, {f['theta_deg']:.2f}°)\n"
            f"  goal           ({cfg.goal.x:g}, {cfg.goal.y:g}, {cfg.goal.theta_deg:g}°)\n"
            f"  errors         {res.position_error_m * 100:.2f} cm, {res.heading_error_deg:.2f}°\n"
            f"  min clearance  {res.min_clearance_m:.4f} m\n"
            f"  trajectory     {csv}\n  log            {log.path}"
            + (f"\n  figure         {summary['figure_png']}" if plot else "")
        )
    raise typer.Exit(EXIT_ARRIVED if res.arrived else EXIT_NOT_ARRIVED)


@app.command()
def check(config: ConfigArg, as_json: JsonOpt = False) -> None:
    """Check a config and its world before running it.

    Validates the config, then checks that the room-to-disk map is orientation-preserving
    (min det Dh > 0) and that φ's only minimum is the goal (other critical points saddles).
    Suggests a κ or λ that passes when one is too small.
    Exit 0 valid, 1 world problems found, 2 bad config.
    """
    from robotd.check import run_check

    cfg = load_config(config)
    r = run_check(cfg)
    if as_json:
        typer.echo(json.dumps(r))
    else:
        lam = f", λ = {r['lambda']:g}, ρ0 = {r['rho0']:.4g}" if r["lambda"] is not None else " (sphere world)"
        lines = [f"{config}: {'valid' if r['valid'] else 'PROBLEMS FOUND'}",
                 f"  field          κ = {r['kappa']:g}{lam}",
                 f"  min det Dh     {r['min_det_dh']:.4g}",
                 "  critical points of φ:"]
        for c in r["critical_points"]:
            lines.append(f"    ({c['x']:8.4f}, {c['y']:8.4f})  {c['kind']}{'  (goal)' if c['goal'] else ''}")
        lines += [f"  problem: {p}" for p in r["problems"]]
        lines.append(f"  checked in {r['duration_s']:.2f} s")
        typer.echo("\n".join(lines))
    raise typer.Exit(0 if r["valid"] else 1)


@app.command()
def field(
    config: ConfigArg,
    out: Annotated[Path, typer.Option(help="PNG file to write.")] = Path("logs/field.png"),
    grid: Annotated[int, typer.Option(help="Grid cells per side for contours and streamlines.")] = 100,
) -> None:
    """Draw φ's contours with the reference field's streamlines over them, the room,
    obstacles and goal frame: what the robot will follow, before running it."""
    from robotd import plotting

    cfg = load_config(config)
    if grid < 10:
        raise fail(f"--grid: expected at least 10, got {grid}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plotting.field_figure(cfg.world, cfg.reference_field(), cfg.goal, grid, title=Path(config).name)
    plotting.save(fig, str(out))
    typer.echo(str(out))


LogArg = Annotated[Path, typer.Argument(help="A robotd MCAP log.", show_default=False)]


def open_log(path: Path):  # noqa: ANN201
    from robotd.telemetry.logread import read_log

    if not path.is_file():
        raise fail(f"log not found: {path}")
    log = read_log(path)
    if not log.messages:
        raise fail(f"{path}: no robotd messages in this file (is it an MCAP log of robotd?)")
    return log


@app.command()
def replay(
    log_file: LogArg,
    config: Annotated[Path | None, typer.Option(help="Recompute with this config instead of the one in the log.")]
    = None,
    robot: Annotated[str | None, typer.Option(help="Robot id, for a log holding several.")] = None,
    republish: Annotated[bool, typer.Option(help="Also republish the log on Zenoh for live viewers.")] = False,
    speed: Annotated[float, typer.Option(help="Republishing speed (with --republish).")] = 1.0,
    as_json: JsonOpt = False,
) -> None:
    """Feed a recorded run's poses through the controller again and compare the commands
    with the recorded ones (max and RMS difference). Exit 0 identical, 1 different, 2 usage."""
    from robotd.replay import config_from_log, recompute

    log = open_log(log_file)
    try:
        cfg = load_config(config) if config else config_from_log(log)
        r = recompute(log, cfg if config else None, robot)
    except ConfigError as e:
        raise fail(str(e)) from None
    if republish:
        from robotd.telemetry.republish import republish as rp

        r["republished"] = rp(log, cfg.telemetry, speed)
    if as_json:
        typer.echo(json.dumps(r))
    else:
        md = r["max_abs_diff"]
        typer.echo(f"{r['commands']} commands recomputed with the config from {r['config']}: "
                   f"{'identical' if r['identical'] else str(r['differing_commands']) + ' differ'}; "
                   f"max |Δv| {md['v']:.3g} m/s, max |Δω| {md['omega']:.3g} rad/s "
                   f"(in {r['duration_s']:.2f} s)")
    raise typer.Exit(0 if r["identical"] else 1)


@app.command()
def plot(
    log_file: LogArg,
    out: Annotated[Path | None, typer.Option(help="PNG to write (default: next to the log).")] = None,
    robot: Annotated[str | None, typer.Option(help="Robot id, for a log holding several.")] = None,
) -> None:
    """Plot a recorded run: path with room, obstacles and goal frame; x, y, θ against time with
    the goal values; v and ω; raw against filtered pose with rejected spikes marked."""
    from robotd import plotting
    from robotd.replay import config_from_log

    log = open_log(log_file)
    try:
        cfg = config_from_log(log)
    except ConfigError as e:
        raise fail(str(e)) from None
    robot = robot or (log.robots[0] if log.robots else None)
    out = out or log_file.with_suffix(".png")
    plotting.save(plotting.log_figure(log, cfg, robot), str(out))
    typer.echo(str(out))


@app.command()
def record(
    keyexpr: Annotated[str, typer.Argument(help="Zenoh key expression to record.")] = "robotd/**",
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable).")] = None,
    mode: Annotated[str, typer.Option(help="Zenoh mode: peer, client or router.")] = "peer",
    out: Annotated[Path | None, typer.Option(help="MCAP file (default logs/record-<UTC>.mcap).")] = None,
    zenoh_config: Annotated[Path | None, typer.Option(help="Zenoh JSON5 config (auth, TLS).")] = None,
    duration: Annotated[float, typer.Option(help="Seconds to record (0 = until Ctrl-C / SIGTERM).")] = 0.0,
) -> None:
    """Record robotd telemetry from Zenoh into MCAP, e.g. from a ground station."""
    import signal
    import threading

    from robotd.telemetry.bus import BusSettings, open_session
    from robotd.telemetry.recorder import Recorder

    if mode not in ("peer", "client", "router"):
        raise fail(f"--mode: expected peer, client or router, got {mode!r}")
    s = BusSettings(mode=mode, listen=tuple(listen or ()), connect=tuple(connect or ()),
                    zenoh_config=str(zenoh_config) if zenoh_config else None)
    out = out or Path("logs") / f"record-{stamp()}.mcap"
    try:
        session = open_session(s)
    except Exception as e:  # noqa: BLE001 — zenoh reports bad endpoints/configs as generic errors
        raise fail(f"cannot open the Zenoh session: {e}") from None
    rec = Recorder(session, keyexpr, out).start()
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    typer.echo(f"recording {keyexpr} to {out}", err=True)
    done.wait(duration or None)
    rec.stop()
    session.close()
    typer.echo(f"{rec.log.messages} messages, {rec.dropped} dropped → {out}", err=True)
    typer.echo(str(out))


@app.command()
def serve(
    config: ConfigArg,
    speed: Annotated[float, typer.Option(help="Clock speed for missions (simulated adapters only).")] = 1.0,
) -> None:
    """Wait for missions over Zenoh (queryables robotd/<id>/mission/start|abort|status).

    Publishes a 1 Hz status heartbeat and, while a mission runs, every stage of the loop;
    records its own key space to MCAP unless telemetry.record is false. Ctrl-C or SIGTERM
    stops any running mission (wheels stopped) and exits 130/143.
    """
    import asyncio

    from robotd.serve import Server

    cfg = load_config(config)
    if speed <= 0:
        raise fail(f"--speed: expected a number > 0, got {speed:g}")
    from robotd.telemetry.bus import BusError

    srv = Server(cfg, speed)

    def ready(s: Server) -> None:
        typer.echo(f"serving robotd/{cfg.robot_id}/mission/{{start,abort,status}}", err=True)

    try:
        code = asyncio.run(srv.serve(ready))
    except BusError as e:
        raise fail(f"telemetry: {e}") from None
    raise typer.Exit(code)


mission_app = typer.Typer(help="Start, abort or query a mission on a `robotd serve` daemon over Zenoh.",
                          no_args_is_help=True)
app.add_typer(mission_app, name="mission")

RobotOpt = Annotated[str, typer.Option("--robot", help="Robot id (the daemon's robot.id).")]
ConnectOpt = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")]
ZconfOpt = Annotated[Path | None, typer.Option(help="Zenoh JSON5 config (credentials, TLS).")]


def _ask(robot: str, op: str, payload: dict | None, connect: list[str] | None, zconf: Path | None,
         timeout: float = 5.0) -> tuple[bool, dict]:
    from robotd.telemetry.bus import BusSettings, open_session

    s = BusSettings(listen=(), connect=tuple(connect or ("tcp/127.0.0.1:7447",)),
                    zenoh_config=str(zconf) if zconf else None, mode="client")
    try:
        session = open_session(s)
    except Exception as e:  # noqa: BLE001 — zenoh: refused connection, bad credentials, bad config
        raise fail(f"cannot reach the Zenoh network at {', '.join(s.connect)}: {e}", EXIT_NOT_ARRIVED) from None
    try:
        replies = list(session.get(f"robotd/{robot}/mission/{op}",
                                   payload=json.dumps(payload) if payload is not None else None, timeout=timeout))
    finally:
        session.close()
    for r in replies:
        if r.ok is not None:
            return True, json.loads(r.ok.payload.to_bytes())
        return False, json.loads(r.err.payload.to_bytes())
    raise fail(f"no robot {robot!r} answered on robotd/{robot}/mission/{op} within {timeout:g} s "
               "(is `robotd serve` running there, and are you allowed to ask it?)", EXIT_NOT_ARRIVED)


def _answer(ok: bool, body: dict) -> None:
    typer.echo(json.dumps(body))
    if not ok:
        typer.echo(f"robotd: refused: {body.get('error', body)}", err=True)
    raise typer.Exit(0 if ok else 1)


@mission_app.command("start")
def mission_start(robot: RobotOpt, goal: Annotated[str, typer.Option(help="X,Y,THETA_DEG in the world frame.")],
                  connect: ConnectOpt = None, zenoh_config: ZconfOpt = None) -> None:
    """Start a mission. Exit 0 accepted, 1 refused or unreachable, 2 usage."""
    x, y, th = parse_goal(goal)
    _answer(*_ask(robot, "start", {"goal": [x, y, th]}, connect, zenoh_config))


@mission_app.command("abort")
def mission_abort(robot: RobotOpt, connect: ConnectOpt = None, zenoh_config: ZconfOpt = None) -> None:
    """Abort the running mission (the daemon stops the wheels first)."""
    _answer(*_ask(robot, "abort", None, connect, zenoh_config, timeout=15.0))


@mission_app.command("status")
def mission_status(robot: RobotOpt, connect: ConnectOpt = None, zenoh_config: ZconfOpt = None) -> None:
    """The daemon's mission state, goal and last summary, as JSON."""
    _answer(*_ask(robot, "status", None, connect, zenoh_config))


@app.command()
def status(
    robot: Annotated[str, typer.Option(help="Robot id, or * for all.")] = "*",
    follow: Annotated[bool, typer.Option(help="Keep printing live state until Ctrl-C.")] = False,
    connect: ConnectOpt = None,
    zenoh_config: ZconfOpt = None,
    wait: Annotated[float, typer.Option(help="Seconds to listen before answering (without --follow).")] = 2.0,
) -> None:
    """Live state from the bus: one line per robot heard (status heartbeat and loop ticks)."""
    import threading
    import time as _time

    from robotd.telemetry.bus import BusSettings, open_session

    s = BusSettings(listen=(), connect=tuple(connect or ("tcp/127.0.0.1:7447",)),
                    zenoh_config=str(zenoh_config) if zenoh_config else None, mode="client")
    try:
        session = open_session(s)
    except Exception as e:  # noqa: BLE001
        raise fail(f"cannot reach the Zenoh network at {', '.join(s.connect)}: {e}", EXIT_NOT_ARRIVED) from None
    seen: dict[str, dict] = {}
    lock = threading.Lock()

    def on(sample) -> None:  # noqa: ANN001
        parts = str(sample.key_expr).split("/")
        with lock:
            d = seen.setdefault(parts[1], {})
            d["/".join(parts[2:])] = json.loads(sample.payload.to_bytes())

    subs = [session.declare_subscriber(f"robotd/{robot}/{k}", on) for k in ("status", "tick", "pose/filtered")]

    def show() -> None:
        with lock:
            for rid, d in sorted(seen.items()):
                st = d.get("status", {}).get("state") or d.get("tick", {}).get("state", "?")
                p = d.get("pose/filtered", {}).get("pose", {}).get("position")
                where = f" at ({p['x']:.3f}, {p['y']:.3f})" if p else ""
                typer.echo(f"{rid}: {st}{where}")

    try:
        if follow:
            while True:
                _time.sleep(1.0)  # refresh period of the display
                show()
        else:
            _time.sleep(wait)  # listening window: heartbeats come at 1 Hz
            show()
    except KeyboardInterrupt:
        pass
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
    if not seen and not follow:
        raise fail("no robot heard on the bus", EXIT_NOT_ARRIVED)


def parse_goal(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise fail(f"--goal: expected X,Y,THETA_DEG (e.g. 0.5,0.5,-134.5), got {text!r}") from None
    return x, y, th


class ProgressLine:
    """One live status line on stderr: rewritten in place on a terminal, a line a second otherwise."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = -1e9

    def __call__(self, p) -> None:
        if not self.enabled:
            return
        if not self.tty and p.t - self.last < 1.0 and p.state == "running":
            return
        self.last = p.t
        line = (f"t={p.t:6.2f}s  dist={p.distance_m:6.3f} m  heading err={p.heading_error_deg:7.2f}°  "
                f"σ={p.sigma:+d}  loop={p.rate_hz:6.1f} Hz  {p.state}")
        sys.stderr.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        if self.tty and p.state != "running":
            sys.stderr.write("\n")
        sys.stderr.flush()


@app.command()
def run(
    config: ConfigArg,
    goal: Annotated[str | None, typer.Option(help="Override the goal pose: X,Y,THETA_DEG (world frame).")] = None,
    speed: Annotated[float, typer.Option(help="Run the clock N× faster (only with simulated adapters).")] = 1.0,
    as_json: JsonOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
) -> None:
    """Run one mission with the configured pose source and drive, then exit.

    The wheels are stopped — and the stop confirmed — on arrival, timeout, stale pose,
    pose outside free space, any adapter or controller fault, SIGINT and SIGTERM.
    Exit 0 arrived, 1 not arrived, 2 bad config or usage, 130/143 after SIGINT/SIGTERM.
    """
    from robotd import runtime
    from robotd.world import Pose

    cfg = load_config(config)
    if speed <= 0:
        raise fail(f"--speed: expected a number > 0, got {speed:g}")
    if goal is not None:
        try:
            cfg = config_mod.with_goal(cfg, Pose.from_deg(*parse_goal(goal)))
        except ConfigError as e:
            raise fail(str(e)) from None
    try:
        summary, code = runtime.run_mission(cfg, speed, ProgressLine(not quiet))
    except ConfigError as e:
        raise fail(str(e)) from None
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        fp = summary["final_pose"]
        lp = summary["loop"]
        pose = f"({fp['x']:.4f}, {fp['y']:.4f}, {fp['theta_deg']:.2f}°)" if fp else "none received"
        typer.echo(
            f"{summary['reason']}{' — ' + summary['detail'] if 'detail' in summary else ''} after "
            f"{summary['duration_s']:.2f} s\n"
            f"  final pose     {pose}\n"
            f"  loop           {lp['rate_hz']:.1f} Hz, {lp['ticks']} ticks, lateness p50/p99/max "
            f"{lp['lateness_p50_ms']:.3f}/{lp['lateness_p99_ms']:.3f}/{lp['lateness_max_ms']:.3f} ms, "
            f"{lp['overruns']} overruns\n"
            f"  wheels         {'stopped (confirmed)' if summary['stopped'] else 'STOP NOT CONFIRMED'}"
        )
    raise typer.Exit(code)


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

    from robotd.clock import ScaledClock
    from robotd.schema import ConfigError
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
    baud: Annotated[int, typer.Option(help="Baud rate of the mock serial line.")] = 19200,
    out_dir: Annotated[Path, typer.Option(help="Where the log goes.")] = Path("logs"),
    spikes: Annotated[bool, typer.Option(help="Mocap spikes as in the paper's Fig. 9: a start-up burst and "
                                              "0.5 % of frames; the outlier gate must reject them.")] = True,
    as_json: JsonOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
) -> None:
    """Hardware-in-the-loop demo, in real time: mock CoroWare firmware on a pseudo-terminal and a
    Vicon-style emitter on loopback, both driven by one simulated robot, and the daemon with the
    real vicon_udp source and coroware_serial sink. Exit codes as `robotd run`."""
    import asyncio

    from robotd_adapters.demo import run_demo, write_serial_log

    cfg = load_config(config)
    if cfg.start is None:
        raise fail(f"{config}: start: missing (the simulated robot needs a start pose)")
    if baud < 300:
        raise fail(f"--baud: expected at least 300, got {baud}")
    progress = ProgressLine(not quiet)
    try:
        from robotd_adapters.vicon_emit import Faults

        faults = Faults(spike_prob=0.005, startup_burst=10) if spikes else None
        loop, fw, sig = asyncio.run(run_demo(cfg, baud, faults=faults, on_progress=progress, log_dir=out_dir))
    except ConfigError as e:
        raise fail(str(e)) from None
    summary = loop.summary()
    summary["log"] = loop.log_path
    summary["serial_log"] = str(write_serial_log(out_dir, cfg.robot_id, summary, fw))
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        d = summary["drive"] if "drive" in summary else {}
        typer.echo(f"{summary['reason']}{' — ' + summary['detail'] if 'detail' in summary else ''} after "
                   f"{summary['duration_s']:.2f} s; errors {summary['position_error_m'] * 100:.2f} cm, "
                   f"{summary['heading_error_deg']:.2f}°; {summary['pose'].get('rejected', 0)} mocap poses "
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


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
