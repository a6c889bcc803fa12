"""Mission control and live state over Zenoh: `mission start [--wait]|abort|status`, `status`."""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Annotated, Any

import typer

from robotd.cli.common import (
    EXIT_NOT_ARRIVED,
    ProgressLine,
    app,
    endpoints_option,
    fail,
    parse_goal,
)

mission_app = typer.Typer(help="Start, abort or query a mission on a `robotd serve` daemon over Zenoh.",
                          no_args_is_help=True)
app.add_typer(mission_app, name="mission")

RobotOpt = Annotated[str, typer.Option("--robot", help="Robot id (the daemon's robot.id).")]
ConnectOpt = Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable).")]
ZconfOpt = Annotated[Path | None, typer.Option(help="Zenoh JSON5 config (credentials, TLS).")]
EXIT_INTERRUPTED = 130


def _robot(robot: str, wildcard: bool = False) -> str:
    """A --robot value that names exactly one robot (or ``*`` where the command allows all)."""
    from robotd.config.loader import ROBOT_ID

    if (wildcard and robot == "*") or ROBOT_ID.fullmatch(robot):
        return robot
    raise fail(f"--robot: {robot[:40]!r} is not a robot id (letters, digits, _ or -"
               f"{'; or * for all' if wildcard else ''})")


def _session(connect: list[str] | None, zconf: Path | None):  # noqa: ANN202 — a zenoh.Session
    from robotd.telemetry.bus import BusError, BusSettings, open_session

    s = BusSettings(listen=(), connect=endpoints_option(connect, "--connect") or ("tcp/127.0.0.1:7447",),
                    zenoh_config=str(zconf) if zconf else None, mode="client")
    try:
        return open_session(s)
    except BusError as e:
        if e.field == "connect" and str(e).startswith("no Zenoh router is reachable"):
            # the user most likely started `robotd serve` (a peer listening here), not a router
            eps = ", ".join(s.connect)
            raise fail(f"nothing accepts connections at {eps}: no `robotd serve` is running there and no Zenoh "
                       f"router is reachable there; start `robotd serve CONFIG` (it listens on "
                       f"tcp/127.0.0.1:7447 by default), or point --connect at your router", EXIT_NOT_ARRIVED) \
                from None
        raise fail(str(e), EXIT_NOT_ARRIVED) from None


def _get(session, robot: str, op: str, payload: dict | None, zconf: Path | None,  # noqa: ANN001
         timeout: float = 5.0) -> tuple[bool, dict]:
    key = f"robotd/{robot}/mission/{op}"
    replies = list(session.get(key, payload=json.dumps(payload) if payload is not None else None, timeout=timeout))
    for r in replies:
        try:
            if r.ok is not None:
                return True, json.loads(r.ok.payload.to_bytes())
            return False, json.loads(r.err.payload.to_bytes())
        except ValueError:
            return False, {"error": "the reply is not JSON (is that a robotd daemon?)"}
    who = f"the credentials in {zconf}" if zconf else "a client without credentials"
    raise fail(f"no robot {robot!r} answered on {key} within {timeout:g} s: it is not running or not on this "
               f"Zenoh network, or the router's access list does not let {who} ask it", EXIT_NOT_ARRIVED)


def _ask(robot: str, op: str, payload: dict | None, connect: list[str] | None, zconf: Path | None,
         timeout: float = 5.0) -> tuple[bool, dict]:
    session = _session(connect, zconf)
    try:
        return _get(session, robot, op, payload, zconf, timeout)
    finally:
        session.close()


def _answer(ok: bool, body: dict) -> None:
    typer.echo(json.dumps(body))
    if not ok:
        typer.echo(f"robotd: refused: {body.get('error', body)}", err=True)
    raise typer.Exit(0 if ok else 1)


class Inbox:
    """Samples from Zenoh threads, decoded and checked against their stream's schema; the rest
    are skipped and counted per key (a forged or garbled message never reaches the caller)."""

    def __init__(self) -> None:
        self.q: queue.Queue[tuple[str, str, dict]] = queue.Queue()
        self.skipped: Counter[str] = Counter()
        self._lock = threading.Lock()

    def __call__(self, sample) -> None:  # noqa: ANN001 — a zenoh Sample, on a Zenoh thread
        key = str(sample.key_expr)
        parts = key.split("/", 2)
        msg: Any = None
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            pass
        if len(parts) < 3 or msg is None or not _valid(parts[2], msg):
            with self._lock:
                self.skipped[key] += 1
            return
        self.q.put((parts[1], parts[2], msg))

    def report(self) -> None:
        with self._lock:
            if self.skipped:
                keys = ", ".join(f"{k} ({n})" for k, n in sorted(self.skipped.items()))
                typer.echo(f"robotd: skipped {sum(self.skipped.values())} messages that do not match their "
                           f"stream's schema: {keys}", err=True)


_validators: dict[str, Any] = {}


def _valid(stream: str, msg: Any) -> bool:
    import fastjsonschema

    from robotd.telemetry.schemas import schema_for

    v = _validators.get(stream)
    if v is None:
        v = _validators[stream] = fastjsonschema.compile(schema_for(stream))
    try:
        v(msg)
    except fastjsonschema.JsonSchemaException:
        return False
    return True


@mission_app.command("start")
def mission_start(
    robot: RobotOpt,
    goal: Annotated[str, typer.Option(help="X,Y,THETA_DEG in the world frame.")],
    connect: ConnectOpt = None,
    zenoh_config: ZconfOpt = None,
    wait: Annotated[bool, typer.Option("--wait", help="Block until the mission ends, printing progress; "
                                                     "exit 0 arrived, 1 not, 130 on Ctrl-C (the mission goes on).")]
    = False,
    silence: Annotated[float, typer.Option(help="With --wait: give up (exit 1) after this many seconds "
                                                "without a word from the robot.")] = 10.0,
) -> None:
    """Start a mission. Exit 0 accepted (with --wait: arrived), 1 refused, unreachable (or not arrived), 2 usage."""
    robot = _robot(robot)
    x, y, th = parse_goal(goal)
    request = {"robot": robot, "goal": [x, y, th]}
    if not wait:
        _answer(*_ask(robot, "start", request, connect, zenoh_config))
    if not silence > 0:
        raise fail(f"--silence: expected a number of seconds > 0, got {silence:g}")
    session = _session(connect, zenoh_config)
    inbox = Inbox()
    subs = []
    try:
        # listening before asking: the first state change cannot slip past
        subs = [session.declare_subscriber(f"robotd/{robot}/{k}", inbox) for k in ("mission", "status", "cmd")]
        ok, body = _get(session, robot, "start", request, zenoh_config)
        if not ok:
            _answer(ok, body)
        try:  # from here on a Ctrl-C, wherever it lands, leaves an accepted mission running and says so
            typer.echo(f"robotd: mission {body.get('mission')} accepted by {robot}; waiting (Ctrl-C stops "
                       "waiting, not the mission)", err=True)
            code = _follow(session, inbox, robot, body, (x, y, math.radians(th)), silence, zenoh_config)
        except KeyboardInterrupt:
            typer.echo(f"robotd: stopped waiting; mission {body.get('mission')} is still running on {robot} "
                       f"(`robotd mission abort --robot {robot}` stops it)", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None
        raise typer.Exit(code)
    finally:
        inbox.report()
        for sub in subs:
            sub.undeclare()
        session.close()


def _follow(session, inbox: Inbox, robot: str, accepted: dict, goal: tuple[float, float, float],  # noqa: ANN001
            silence: float, zconf: Path | None) -> int:
    """Wait for the accepted mission's end, print its outcome (JSON on stdout): the exit code."""
    n = accepted.get("mission")
    outcome = _wait(inbox, int(n or 0), goal, silence)
    if outcome is None:
        raise fail(f"nothing heard from {robot} for {silence:g} s: the daemon stopped, or this session lost "
                   "it; the mission's outcome is unknown (`robotd mission status` asks again)", EXIT_NOT_ARRIVED)
    try:  # the daemon's own summary of the mission; the stream's verdict stands if we may not ask
        ok, st = _get(session, robot, "status", None, zconf, timeout=2.0)
        if ok and st.get("missions") == n and isinstance(st.get("last"), dict):
            outcome = {**st["last"], "arrived": bool(st["last"].get("arrived"))}
    except typer.Exit:
        pass
    typer.echo(json.dumps({"robot": robot, "mission": n, **outcome}))
    typer.echo(f"robotd: mission {n} on {robot}: {'arrived' if outcome['arrived'] else 'did not arrive'} "
               f"({outcome.get('reason', '?')}{' — ' + outcome['detail'] if outcome.get('detail') else ''})", err=True)
    return 0 if outcome["arrived"] else EXIT_NOT_ARRIVED


def _wait(inbox: Inbox, mission: int, goal: tuple[float, float, float], silence: float) -> dict | None:
    """Follow the robot's streams until mission ``mission`` ends: its outcome, or None after
    ``silence`` seconds without a message. Progress goes to stderr like `robotd run`'s."""
    from robotd.control.angles import wrap
    from robotd.runtime.loop import Progress

    show = ProgressLine(True)
    running = False  # a terminal state before our mission's "running" is an older mission's
    first: tuple[int, float] | None = None  # (tick, mission time) of the first command: the loop's rate
    while True:
        try:
            _, stream, msg = inbox.q.get(timeout=silence)
        except queue.Empty:
            return None
        if stream == "cmd":
            p, k, t = msg["pose"], int(msg["k"]), float(msg["t"])
            first = first or (k, t)
            rate = (k - first[0]) / (t - first[1]) if t > first[1] else 0.0
            show(Progress(t, math.hypot(p["x"] - goal[0], p["y"] - goal[1]),
                          math.degrees(wrap(p["theta"] - goal[2])), int(msg.get("sigma", 1)), rate, "running"))
        elif stream == "mission":
            if msg["state"] == "running":
                running = True
            elif running and msg["state"] in ("arrived", "aborted", "faulted"):
                return {"arrived": msg["state"] == "arrived", "reason": msg.get("reason") or msg["state"],
                        **({"detail": msg["detail"]} if msg.get("detail") else {})}
        elif stream == "status" and msg.get("state") == "idle" and (msg.get("missions") or 0) >= mission:
            last = msg.get("last")  # the daemon is idle again after our mission: its summary is the outcome
            if isinstance(last, dict):
                return {**last, "arrived": bool(last.get("arrived"))}


@mission_app.command("abort")
def mission_abort(robot: RobotOpt, connect: ConnectOpt = None, zenoh_config: ZconfOpt = None) -> None:
    """Abort the running mission (the daemon stops the wheels first)."""
    robot = _robot(robot)
    _answer(*_ask(robot, "abort", {"robot": robot}, connect, zenoh_config, timeout=15.0))


@mission_app.command("status")
def mission_status(robot: RobotOpt, connect: ConnectOpt = None, zenoh_config: ZconfOpt = None) -> None:
    """The daemon's mission state, goal and last summary, as JSON."""
    _answer(*_ask(_robot(robot), "status", None, connect, zenoh_config))


@app.command()
def status(
    robot: Annotated[str, typer.Option(help="Robot id, or * for all.")] = "*",
    follow: Annotated[bool, typer.Option(help="Keep printing live state until Ctrl-C.")] = False,
    connect: ConnectOpt = None,
    zenoh_config: ZconfOpt = None,
    wait: Annotated[float, typer.Option(help="Seconds to listen before answering (without --follow).")] = 2.0,
) -> None:
    """Live state from the bus: one line per robot heard (status heartbeat and loop ticks).

    Messages that do not match their stream's schema are skipped and counted (reported on stderr)."""
    robot = _robot(robot, wildcard=True)
    if not wait > 0:
        raise fail(f"--wait: expected a number of seconds > 0, got {wait:g}")
    session = _session(connect, zenoh_config)
    inbox = Inbox()
    seen: dict[str, dict] = {}
    subs = [session.declare_subscriber(f"robotd/{robot}/{k}", inbox) for k in ("status", "tick", "pose/filtered")]

    def drain(until: float) -> None:
        while (left := until - time.monotonic()) > 0:
            try:
                rid, stream, msg = inbox.q.get(timeout=left)
            except queue.Empty:
                return
            seen.setdefault(rid, {})[stream] = msg

    def show() -> None:
        for rid, d in sorted(seen.items()):
            st = d.get("status", {}).get("state") or d.get("tick", {}).get("state", "?")
            p = d.get("pose/filtered", {}).get("pose", {}).get("position")
            where = f" at ({p['x']:.3f}, {p['y']:.3f})" if p else ""
            typer.echo(f"{rid}: {st}{where}")

    try:
        if follow:
            while True:
                drain(time.monotonic() + 1.0)  # refresh period of the display
                show()
        else:
            drain(time.monotonic() + wait)  # listening window: heartbeats come at 1 Hz
            show()
    except KeyboardInterrupt:
        pass
    finally:
        inbox.report()
        for sub in subs:
            sub.undeclare()
        session.close()
    if not seen and not follow:
        raise fail("no robot heard on the bus", EXIT_NOT_ARRIVED)
