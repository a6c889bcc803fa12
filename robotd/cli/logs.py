"""Logs: `replay`, `plot`, `record`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    DpiOpt,
    JsonOpt,
    app,
    endpoints_option,
    fail,
    figure_out,
    load_config,
    stamp,
)
from robotd.cli.daemon import FoxgloveOpt, with_foxglove
from robotd.config.schema import ConfigError

LogArg = Annotated[Path, typer.Argument(help="A robotd MCAP log.", show_default=False)]
MissionOpt = Annotated[int | None, typer.Option(help="Only mission N (1-based, as listed); default: every mission.")]
RobotOpt = Annotated[str | None, typer.Option(help="Robot id, for a log holding several.")]


def open_log(path: Path):  # noqa: ANN201
    from robotd.telemetry.logread import read_log
    from robotd.telemetry.recover import is_complete

    if not path.is_file():
        raise fail(f"{path}: log not found")
    try:
        log = read_log(path)
    except OSError as e:
        raise fail(f"{path}: cannot read: {e.strerror}") from None
    if not log.messages:
        why = f" ({sum(log.skipped.values())} invalid messages skipped)" if log.skipped else ""
        raise fail(f"{path}: no robotd messages in this log{why}; is it an MCAP log of robotd?")
    if not is_complete(path):
        typer.echo(f"robotd: warning: {path}: no summary (the recorder was killed?); read up to the last complete "
                   f"chunk. `robotd log recover {path}` makes it whole for other tools", err=True)
    if log.skipped:
        typer.echo(f"robotd: warning: skipped {sum(log.skipped.values())} messages that do not match their "
                   f"stream's schema: {log.skipped_text()}", err=True)
    return log


def _spans(log, robot: str | None, mission: int | None):  # noqa: ANN001, ANN202
    from robotd.offline.replay import LogError, select

    try:
        return select(log, robot, mission)
    except LogError as e:
        raise fail(str(e)) from None


@app.command()
def replay(
    log_file: LogArg,
    config: Annotated[Path | None, typer.Option(help="Recompute with this config instead of the one in the log.")]
    = None,
    robot: RobotOpt = None,
    mission: MissionOpt = None,
    republish: Annotated[bool, typer.Option(help="Also republish the log on Zenoh for live viewers.")] = False,
    speed: Annotated[float, typer.Option(help="Republishing speed (with --republish).")] = 1.0,
    foxglove: FoxgloveOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Feed a recorded run's poses through the controller again and compare the commands
    with the recorded ones (max and RMS difference), each mission with its own goal and
    config. Exit 0 identical, 1 different, 2 usage (no such log, robot or mission; no config)."""
    from robotd.offline.replay import LogError, recompute

    if speed <= 0:
        raise fail(f"--speed: expected a number > 0, got {speed:g}")
    if foxglove is not None and not republish:
        raise fail("--foxglove: only with --republish (it serves the republished log)")
    log = open_log(log_file)
    _spans(log, robot, mission)
    try:
        cfg = load_config(config) if config else None
        r = recompute(log, cfg, robot, mission)
    except LogError as e:
        raise fail(str(e)) from None
    except ConfigError as e:
        raise fail(str(e)) from None
    if republish:
        from robotd.offline.replay import config_for
        from robotd.telemetry.republish import republish as rp

        base = cfg or config_for(log)
        from robotd.telemetry.bus import BusError

        try:
            r["republished"] = rp(log, with_foxglove(base, foxglove).telemetry, speed)
        except ConfigError as e:
            raise fail(str(e)) from None
        except BusError as e:
            raise fail(f"telemetry.listen: {e}; set telemetry.listen in the --config file "
                       "(e.g. [tcp/127.0.0.1:7448])") from None
    if as_json:
        typer.echo(json.dumps(r))
    else:
        for m in r["missions"]:
            md = m["max_abs_diff"]
            verdict = "identical" if m["identical"] else (f"{m['differing_commands']} differ" if m["commands"]
                                                          else "no commands")
            typer.echo(f"{m['robot']} mission {m['mission']} (goal {m['goal'][0]:g}, {m['goal'][1]:g}, "
                       f"{m['goal'][2]:g}°; {m['outcome']}): {m['commands']} commands: {verdict}; "
                       f"max |Δv| {md['v']:.3g} m/s, max |Δω| {md['omega']:.3g} rad/s")
        skipped = sum(r["skipped_invalid"].values())
        typer.echo(f"{r['commands']} commands recomputed with the config from {r['config']}: "
                   f"{'identical' if r['identical'] else str(r['differing_commands']) + ' differ'}"
                   f"{f'; {skipped} invalid messages skipped' if skipped else ''} (in {r['duration_s']:.2f} s)")
    raise typer.Exit(0 if r["identical"] else 1)


@app.command()
def plot(
    log_file: LogArg,
    out: Annotated[Path | None, typer.Option(help="Figure to write: PNG, PDF or SVG by the extension "
                                                  "(default: <log>.png next to the log).")] = None,
    robot: RobotOpt = None,
    mission: MissionOpt = None,
    config: Annotated[Path | None, typer.Option(help="World and goal from this config (a log recorded without "
                                                     "one, e.g. by a late standalone recorder).")] = None,
    dpi: DpiOpt = 200,
) -> None:
    """Plot a recorded run, mission by mission: path with room, obstacles and goal frames; x, y, θ
    against time with the goal values, raw poses, and rejected poses as markers that never set the
    axis limits (those off scale as triangles on the edge); v and ω before and after the limits;
    σ with the hybrid controller; a legend for every glyph. The title gives each mission's outcome
    with the errors the run itself reported (judged on the pose its last command was computed
    from). A log of several robots gives one figure per robot (<log>-<robot>.png). Exit 0, 2 usage."""
    from robotd.offline import plotting
    from robotd.offline.replay import config_for

    if out is not None:
        figure_out(out)

    log = open_log(log_file)
    spans = _spans(log, robot, mission)
    override = load_config(config) if config else None
    robots = list(dict.fromkeys(sp.robot for sp in spans))
    for rid in robots:
        mine = [sp for sp in spans if sp.robot == rid]
        try:
            cfgs = [config_for(log, sp, override) for sp in mine]
        except ConfigError as e:
            raise fail(str(e)) from None
        png = out or log_file.with_suffix(".png")
        if len(robots) > 1:
            png = png.with_name(f"{png.stem}-{rid}{png.suffix}")
        plotting.save(plotting.log_figure(log, robot=rid, spans=mine, configs=cfgs), str(png), dpi)
        typer.echo(str(png))


log_app = typer.Typer(help="Log maintenance: `robotd log recover FILE` (a log cut short by a crash), `robotd log "
                      "layout --robot ID` (a Foxglove layout).", no_args_is_help=True)
app.add_typer(log_app, name="log")


@log_app.command("recover")
def log_recover(
    log_file: LogArg,
    out: Annotated[Path | None, typer.Option(help="Where the whole log goes (default <log>-recovered.mcap).")]
    = None,
    in_place: Annotated[bool, typer.Option("--in-place", help="Replace the log (kept as <log>.torn).")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Make a log cut short by a crash (SIGKILL, power loss) whole again: every complete chunk is
    kept, the summary and index are written, so any MCAP reader opens it. Exit 0 (also when the
    log was already complete: nothing written), 2 not found / not an MCAP file."""
    from robotd.telemetry.recover import Recovery, is_complete, recover

    if not log_file.is_file():
        raise fail(f"{log_file}: log not found")
    if is_complete(log_file):
        r = Recovery(log_file, None, complete=True)
    else:
        dest = log_file.with_name(log_file.stem + "-recovered.mcap") if out is None and not in_place else out
        if in_place:
            dest = log_file.with_name(log_file.name + ".recovering")
        try:
            r = recover(log_file, dest)
        except (ValueError, OSError) as e:
            raise fail(f"{log_file}: cannot recover: {e}") from None
        if in_place:
            log_file.replace(log_file.with_name(log_file.name + ".torn"))
            dest.replace(log_file)
            r.out = log_file
    if as_json:
        typer.echo(json.dumps(r.as_dict()))
    elif r.complete:
        typer.echo(f"{log_file}: already complete (summary and index present); nothing to do", err=True)
    else:
        d = r.as_dict()
        typer.echo(f"{r.messages} messages on {r.channels} channels over {d['duration_s']:.2f} s recovered; "
                   f"{r.torn_bytes} bytes of a torn last chunk dropped → {r.out}", err=True)
        typer.echo(str(r.out))


@log_app.command("layout")
def log_layout(
    robot: Annotated[str, typer.Option(help="Robot id whose topics the panels show.")] = "robot1",
    out: Annotated[Path | None, typer.Option(help="Write the layout here (default: stdout).")] = None,
) -> None:
    """A Foxglove layout for a robot, live or from a log: 3D panel (room, obstacles, goal, filtered and
    rejected poses), heading error, v and ω before and after the limits. Import it in Foxglove with
    Layouts → Import from file."""
    from robotd.config.paths import output_file_problem
    from robotd.telemetry.foxglove import layout

    if out is not None and (why := output_file_problem(str(out))):  # before writing: one line, exit 2
        raise fail(f"--out: {why}")
    text = layout(robot)
    if out is None:
        typer.echo(text)
    else:
        out.write_text(text + "\n", encoding="utf-8")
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
    s = BusSettings(mode=mode, listen=endpoints_option(listen, "--listen", listen=True),
                    connect=endpoints_option(connect, "--connect"),
                    zenoh_config=str(zenoh_config) if zenoh_config else None)
    out = out or Path("logs") / f"record-{stamp()}.mcap"
    from robotd.config.paths import output_dir_problem, output_file_problem

    # before the session: one line, exit 2, nothing recorded (the recorder creates a missing folder)
    why = output_dir_problem(str(out.parent)) or (output_file_problem(str(out)) if out.parent.exists() else None)
    if why:
        raise fail(f"--out: {why}")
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
    bad = f", {sum(rec.invalid.values())} invalid skipped ({rec.log_invalid_text()})" if rec.invalid else ""
    typer.echo(f"{rec.log.messages} messages, {rec.dropped} dropped{bad} → {out}", err=True)
    typer.echo(str(out))
