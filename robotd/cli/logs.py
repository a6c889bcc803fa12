"""Logs: `replay`, `plot`, `record`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    JsonOpt,
    app,
    fail,
    load_config,
    stamp,
)
from robotd.config.schema import ConfigError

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
    from robotd.offline.replay import config_from_log, recompute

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
    from robotd.offline import plotting
    from robotd.offline.replay import config_from_log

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
