"""The daemon: `run` (one mission) and `serve` (missions over Zenoh)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from robotd import config as config_mod
from robotd.cli.common import (
    SIMULATED_TAG,
    ConfigArg,
    JsonOpt,
    ProgressLine,
    app,
    fail,
    load_config,
    parse_goal,
    simulated_sections,
)
from robotd.cli.journal import EventLog, LogFormatOpt, check_format
from robotd.config.schema import ConfigError

FOXGLOVE_DEFAULT = "127.0.0.1:8765"
FoxgloveOpt = Annotated[str | None, typer.Option(
    "--foxglove", metavar="[=HOST:PORT]",
    help="Serve every stream live to Foxglove over WebSocket (loopback; default 127.0.0.1:8765); "
         "overrides telemetry.foxglove.")]


def bare_foxglove_flag(argv: list[str]) -> list[str]:
    """``--foxglove`` alone means the default address: typer's options take a value or none, not
    either, so a bare flag is given its value before parsing (``--foxglove=HOST:PORT`` picks one)."""
    return [f"--foxglove={FOXGLOVE_DEFAULT}" if a == "--foxglove" else a for a in argv]


def with_foxglove(cfg, foxglove: str | None):  # noqa: ANN001, ANN201 — Config
    """The config with ``--foxglove`` applied (validated: loopback only)."""
    from dataclasses import replace

    from robotd.telemetry.foxglove import parse_listen

    if foxglove is None:
        return cfg
    try:
        parse_listen(foxglove, "--foxglove")
    except ConfigError as e:
        raise fail(str(e)) from None
    return replace(cfg, telemetry=replace(cfg.telemetry, foxglove=foxglove))


@app.command()
def serve(
    config: ConfigArg,
    speed: Annotated[float, typer.Option(help="Clock speed for missions (simulated adapters only).")] = 1.0,
    foxglove: FoxgloveOpt = None,
    log_format: LogFormatOpt = "auto",
    sim: Annotated[bool, typer.Option("--sim", help="Serve on purpose with the simulated pose source and drive "
                                                    "that a config without pose_source / drive gets.")] = False,
) -> None:
    """Wait for missions over Zenoh (queryables robotd/<id>/mission/start|abort|status).

    As with `robotd run`, a config without a pose_source or drive section would drive a
    simulated robot: that needs --sim (refused otherwise, exit 2, before anything is opened).

    Publishes a 1 Hz status heartbeat and, while a mission runs, every stage of the loop;
    records its own key space to MCAP unless telemetry.record is false. Ctrl-C or SIGTERM
    stops any running mission (wheels stopped) and exits 130/143. SIGHUP reads the config
    again between missions. Under systemd (Type=notify) it reports ready, status and
    watchdog pings (docs/service.md).
    """
    import asyncio

    from robotd.daemon.serve import Server

    check_format(log_format)
    cfg = with_foxglove(load_config(config), foxglove)
    if speed <= 0:
        raise fail(f"--speed: expected a number > 0, got {speed:g}")
    from robotd.daemon.assemble import start_foxglove
    from robotd.runtime.systemd import Notifier, Service
    from robotd.telemetry.bus import BusError

    def reload():  # noqa: ANN202 — SIGHUP: the same file, with this command line's overrides again
        from dataclasses import replace

        from robotd.config import loader

        new = loader.load(cfg.path)
        missing = [name for name in ("pose_source", "drive") if name not in new.raw]
        if missing and not sim:  # as at start: no simulated missions unless served with --sim
            raise ConfigError(missing[0], "not in the new config, so its missions would drive a simulated robot; "
                                          "serve was started without --sim")
        return replace(new, telemetry=replace(new.telemetry, foxglove=cfg.telemetry.foxglove)) if foxglove else new

    log = EventLog(log_format, cfg.robot_id)
    check_sim_flag(cfg, config, sim, "its missions", log)
    service = Service(Notifier(log=log))
    sims = simulated_sections(cfg)
    srv = Server(cfg, speed, log=log, service=service if service.enabled else None, reload=reload)
    # missions as they start, are refused, end: an event line on a journal, as before on a terminal
    srv.say = ((lambda level, line: log(level, line)) if log.lines
               else (lambda level, line: typer.echo(f"robotd: {line}", err=True)))
    live: list = []

    def ready(s: Server) -> None:
        if cfg.telemetry.enabled:
            live.append(start_foxglove(s.bus.session, cfg.telemetry, cfg.robot_id,
                                       (lambda line: log("info", line, "foxglove")) if log.json else None))
            if live[-1] is not None:  # its subscriptions are on the daemon's session (Bus.in_session)
                s.bus.in_session.append(live[-1].watching)
        what = f"serving robotd/{cfg.robot_id}/mission/{{start,abort,status}}"
        if log.lines:  # a journal or a pipe: an event line with its level
            log("info", what, "serving")
        else:  # a terminal: as it always was
            typer.echo(what, err=True)
        if sims:  # said once, before any mission: these missions drive no hardware
            srv.say("info", f"simulated adapters: {', '.join(sims)} — no hardware is driven")

    try:
        code = asyncio.run(srv.serve(ready))
    except BusError as e:  # a router that does not answer is a device that does not respond (1)
        raise fail(f"telemetry.{e.field}: {e}", 1 if e.field == "connect" else 2) from None
    except ConfigError as e:
        raise fail(str(e)) from None
    finally:
        service.notifier.close()
        for fox in live:
            if fox is not None:
                fox.stop()
    raise typer.Exit(code)




def check_sim_flag(cfg, config, sim: bool, what: str = "this run", log: EventLog | None = None) -> None:  # noqa: ANN001
    """Refuse to simulate silently: a config that leaves out pose_source / drive needs --sim (run
    and serve alike). Under --log-format json the refusal is also one journal object."""
    missing = [name for name in ("pose_source", "drive") if name not in cfg.raw]
    if missing and not sim:
        also = f" (nor is {missing[1]})" if len(missing) > 1 else ""
        line = (f"{missing[0]}: not in {config}{also}, so {what} would drive a simulated robot; "
                f"add --sim to do that on purpose, or try `robotd sim {config}` (faster than real time) or "
                f"`robotd demo {config}` (the hardware path, mocked), or add a {missing[0]} section for "
                "your hardware (docs/adapters.md)")
        if log is not None and log.json:
            log("error", line, "usage", field=missing[0], exit_code=2)
            raise typer.Exit(2)
        raise fail(line)


@app.command()
def run(
    config: ConfigArg,
    goal: Annotated[str | None, typer.Option(help="Override the goal pose: X,Y,THETA_DEG (world frame).")] = None,
    speed: Annotated[float, typer.Option(help="Run the clock N× faster (only with simulated adapters).")] = 1.0,
    as_json: JsonOpt = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
    foxglove: FoxgloveOpt = None,
    log_format: LogFormatOpt = "auto",
    sim: Annotated[bool, typer.Option("--sim", help="Run on purpose with the simulated pose source and drive "
                                                    "that a config without pose_source / drive gets.")] = False,
) -> None:
    """Run one mission with the configured pose source and drive, then exit.

    A config without a pose_source or drive section would run a simulated robot: that needs
    --sim (or try `robotd sim CONFIG`, faster, or `robotd demo CONFIG`, the hardware path).
    A run with any simulated adapter says so on its first line, its progress line and its
    summary ("simulated": true under --json).

    The wheels are stopped — and the stop confirmed — on arrival, timeout, stale pose,
    pose outside free space, any adapter or controller fault, SIGINT and SIGTERM.
    With telemetry.listen left at its default and 127.0.0.1:7447 taken (a `robotd serve` or
    zenohd on this machine), the run listens on the next free port of 7448–7457 and says which.
    Exit 0 arrived, 1 not arrived, 2 bad config or usage, 130/143 after SIGINT/SIGTERM.
    """
    from robotd.control.world import Pose
    from robotd.daemon import assemble as runtime

    check_format(log_format)
    cfg = with_foxglove(load_config(config), foxglove)
    if speed <= 0:
        raise fail(f"--speed: expected a number > 0, got {speed:g}")
    log = EventLog(log_format, cfg.robot_id)
    log.mission = 1
    check_sim_flag(cfg, config, sim)
    if goal is not None:
        try:
            cfg = config_mod.with_goal(cfg, Pose.from_deg(*parse_goal(goal)))
        except ConfigError as e:
            raise fail(str(e)) from None
    from robotd.offline.check import world_warnings

    try:  # the world as `robotd check` sees it (coarser): warn, do not refuse
        warnings = world_warnings(cfg)
    except (ArithmeticError, ValueError) as e:
        warnings = [f"the world check could not finish ({type(e).__name__}); run `robotd check`"]
    for w in warnings:
        if log.json:
            log("warning", f"world: {w}", "world")
        else:
            typer.echo(f"robotd: warning: world: {w}", err=True)
    from robotd.runtime.systemd import Notifier, Service

    service = Service(Notifier(log=log))  # systemd's Type=notify and watchdog, when $NOTIFY_SOCKET is set
    progress = ProgressLine(not quiet, log)

    def say_simulated(loop) -> None:  # noqa: ANN001 — the assembled loop: its adapters say what they are
        parts = runtime.simulated_parts(cfg, loop.source, loop.sink)
        if parts:
            progress.tag = SIMULATED_TAG
            what = f"simulated run: {', '.join(parts)} — no hardware is driven"
            if log.lines:
                log("info", what, "simulated")
            else:
                typer.echo(f"robotd: {what}", err=True)

    def say_listen(line: str) -> None:  # the default Zenoh port was taken: which one this run uses
        if log.lines:
            log("warning", line, "listen")
        else:
            typer.echo(f"robotd: warning: {line}", err=True)

    try:
        summary, code = runtime.run_mission(cfg, speed, progress, service if service.enabled else None,
                                            (lambda line: log("info", line, "foxglove")) if log.json else None,
                                            on_built=say_simulated, on_listen_fallback=say_listen)
    except ConfigError as e:
        raise fail(str(e)) from None
    finally:
        service.notifier.close()
    if warnings:
        summary["warnings"] = warnings
    if "error" in summary:  # a device that could not be opened: nothing was sent
        if log.json:
            log("error", summary["detail"], summary.get("reason", "fault"))
        else:
            typer.echo(f"robotd: error: {summary['detail']}", err=True)
    if as_json:
        typer.echo(json.dumps(summary))
    elif "error" not in summary:
        fp = summary["final_pose"]
        lp = summary["loop"]
        pose = f"({fp['x']:.4f}, {fp['y']:.4f}, {fp['theta_deg']:.2f}°)" if fp else "none received"
        typer.echo(
            f"{summary['reason']}{' — ' + summary['detail'] if 'detail' in summary else ''} after "
            f"{summary['duration_s']:.2f} s{' (simulated: no hardware was driven)' if summary['simulated'] else ''}\n"
            f"  final pose     {pose}\n"
            + (f"  errors         {summary['position_error_m'] * 100:.2f} cm, {summary['heading_error_deg']:.2f}° "
               "(on the pose the last command was computed from)\n" if fp else "")
            + f"  loop           {lp['rate_hz']:.1f} Hz, {lp['ticks']} ticks, lateness p50/p99/max "
            f"{lp['lateness_p50_ms']:.3f}/{lp['lateness_p99_ms']:.3f}/{lp['lateness_max_ms']:.3f} ms, "
            f"{lp['overruns']} overruns\n"
            f"  wheels         {'stopped (confirmed)' if summary['stopped'] else 'STOP NOT CONFIRMED'}"
            + (f"\n  log            {summary['log']}" if summary.get("log") else "")
        )
    raise typer.Exit(code)
