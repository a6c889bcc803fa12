"""Mission control and live state over Zenoh: `mission start|abort|status`, `status`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    EXIT_NOT_ARRIVED,
    app,
    fail,
    parse_goal,
)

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
