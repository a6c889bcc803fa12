"""`robotd service install|show CONFIG`: run `robotd serve CONFIG` as a systemd service.

The unit is ``Type=notify`` (robotd says READY=1 once its bus is up and its queryables answer,
robotd/runtime/systemd.py), with a watchdog (``WatchdogSec=``: robotd pings at half of it while
its control path is healthy), ``Restart=on-failure`` and, when the config asks for real-time
scheduling, the rlimit that lets the loop's thread take it (``LimitRTPRIO=``).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import ConfigArg, app, fail, load_config

service_app = typer.Typer(help="Run `robotd serve` as a systemd service: `robotd service install CONFIG`.",
                          no_args_is_help=True)
app.add_typer(service_app, name="service")

SYSTEM_DIR = Path("/etc/systemd/system")
USER_DIR = Path("~/.config/systemd/user")
UNIT_NAME = re.compile(r"[A-Za-z0-9:_.\\-]+")

UserOpt = Annotated[bool, typer.Option("--user", help="A user unit (~/.config/systemd/user, `systemctl --user`) "
                                                      "instead of a system one (/etc/systemd/system).")]
WatchdogOpt = Annotated[float, typer.Option("--watchdog-sec", min=1.0, max=3600.0,
                                            help="WatchdogSec=: no healthy ping for this long restarts robotd.")]
RunAsOpt = Annotated[str | None, typer.Option("--run-as", metavar="USER",
                                              help="User= of a system unit (default: root).")]
WorkdirOpt = Annotated[Path | None, typer.Option("--workdir", help="WorkingDirectory= (relative log_dir is "
                                                                    "under it); default: the current directory.")]
UnitDirOpt = Annotated[Path | None, typer.Option("--unit-dir", help="Write the unit here instead.")]


def _quote(arg: str) -> str:
    """One ExecStart= argument as systemd splits them (systemd.service(5), "Command lines"):
    quoted when it holds a space or a quote; ``%`` and ``$`` escaped so nothing is substituted."""
    if any(c in arg for c in "\n\r\0"):
        raise fail(f"{arg!r} cannot be written in a unit's ExecStart= (a newline or NUL in it): rename it")
    arg = arg.replace("%", "%%").replace("$", "$$")
    if re.fullmatch(r"[\w@%+=:,./$-]+", arg):
        return arg
    return '"' + arg.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _path_setting(p: Path, what: str) -> str:
    text = str(p)
    if any(c in text for c in "\n\r\0") or not p.is_absolute():
        raise fail(f"{what}: {text!r} cannot be written in a unit file (an absolute path without newlines)")
    return text.replace("%", "%%")


def unit_name(robot_id: str) -> str:
    name = f"robotd-{robot_id}.service"
    if not UNIT_NAME.fullmatch(name):  # robot_id is validated by the config, but a unit name is stricter
        raise fail(f"robot_id: {robot_id!r} cannot name a systemd unit (letters, digits, : _ . - only)")
    return name


def render_unit(config: Path, robot_id: str, realtime_priority: int, user: bool, watchdog_s: float,
                run_as: str | None, workdir: Path, executable: str = sys.executable) -> str:
    from importlib.metadata import version

    exec_start = " ".join(_quote(a) for a in (executable, "-m", "robotd.cli", "serve", str(config),
                                               "--log-format", "text"))
    lines = [
        f"# Written by `robotd service install` (robotd {version('robotd')}); `robotd service show` prints it.",
        "[Unit]",
        f"Description=robotd: missions over Zenoh for robot {robot_id}",
        "Wants=network-online.target",
        "After=network-online.target",
        "",
        "[Service]",
        # READY=1 once the bus is up and the mission queryables answer; pings while healthy
        "Type=notify",
        "NotifyAccess=main",
        f"ExecStart={exec_start}",
        "ExecReload=/bin/kill -HUP $MAINPID",  # robotd re-reads its config between missions
        f"WorkingDirectory={_path_setting(workdir, '--workdir')}",
        f"WatchdogSec={watchdog_s:g}s",
        "Restart=on-failure",
        "RestartSec=2s",
        # SIGTERM stops the running mission (wheels stopped and confirmed) before exiting 143
        "TimeoutStopSec=30s",
        "SuccessExitStatus=143",
        "Environment=PYTHONUNBUFFERED=1",
        f"SyslogIdentifier=robotd-{robot_id}",
    ]
    if run_as and not user:
        if not re.fullmatch(r"[a-z_][a-z0-9_-]*\$?", run_as):
            raise fail(f"--run-as: {run_as!r} is not a user name")
        lines.append(f"User={run_as}")
    if realtime_priority > 0:
        # loop.realtime_priority: only the control loop's thread asks for SCHED_FIFO (runtime/priority.py);
        # the rlimit lets it without running robotd as root
        lines.append(f"LimitRTPRIO={realtime_priority}")
    lines += ["", "[Install]", f"WantedBy={'default.target' if user else 'multi-user.target'}", ""]
    return "\n".join(lines)


def _unit_for(config: Path, user: bool, watchdog_sec: float, run_as: str | None,
              workdir: Path | None) -> tuple[str, str]:
    from robotd.config import shipped

    cfg = load_config(config)  # an invalid config is refused here, not at the robot's next boot
    missing = [name for name in ("pose_source", "drive") if name not in cfg.raw]
    if missing:  # the unit runs `serve` without --sim, which refuses such a config: a unit that never starts
        raise fail(f"{missing[0]}: not in {config}, so the service's missions would drive a simulated robot "
                   f"(`robotd serve` refuses that without --sim); add pose_source and drive sections for the "
                   "robot's hardware (docs/adapters.md)")
    path = shipped.resolve(config).resolve()
    return unit_name(cfg.robot_id), render_unit(path, cfg.robot_id, cfg.loop.realtime_priority, user,
                                                watchdog_sec, run_as, (workdir or Path.cwd()).resolve())


@service_app.command("show")
def show(config: ConfigArg, user: UserOpt = False, watchdog_sec: WatchdogOpt = 5.0, run_as: RunAsOpt = None,
         workdir: WorkdirOpt = None) -> None:
    """Print the unit `robotd service install` would write, without writing it."""
    _, text = _unit_for(config, user, watchdog_sec, run_as, workdir)
    typer.echo(text, nl=False)


@service_app.command("install")
def install(config: ConfigArg, user: UserOpt = False,
            force: Annotated[bool, typer.Option("--force", help="Overwrite a different unit of this name.")] = False,
            watchdog_sec: WatchdogOpt = 5.0, run_as: RunAsOpt = None, workdir: WorkdirOpt = None,
            unit_dir: UnitDirOpt = None) -> None:
    """Write the systemd unit that runs `robotd serve CONFIG`, and say how to enable it."""
    name, text = _unit_for(config, user, watchdog_sec, run_as, workdir)
    d = (unit_dir or (USER_DIR if user else SYSTEM_DIR)).expanduser()
    target = d / name
    if target.exists():
        try:
            old = target.read_text()
        except OSError as e:
            raise fail(f"{target}: cannot read the unit there ({e.strerror}); remove it or use --unit-dir", 1) from None
        if old == text:
            typer.echo(f"{target}: unchanged", err=True)
            _how_to_enable(name, user)
            return
        if not force:
            raise fail(f"{target} exists and differs from this unit (compare: robotd service show {config}); "
                       "--force overwrites it")
    try:
        d.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, target)  # never a half-written unit
    except OSError as e:
        hint = " (a system unit needs root: sudo, or --user)" if e.errno in (1, 13) else ""
        raise fail(f"{target}: cannot write the unit: {e.strerror}{hint}", 1) from None
    typer.echo(f"wrote {target}", err=True)
    _how_to_enable(name, user)


def _how_to_enable(name: str, user: bool) -> None:
    ctl = "systemctl --user" if user else "sudo systemctl"
    jctl = "journalctl --user" if user else "journalctl"
    typer.echo(f"enable and start it:  {ctl} daemon-reload && {ctl} enable --now {name}\n"
               f"follow its journal:   {jctl} -u {name} -f\n"
               f"reload its config:    {ctl} reload {name}   (between missions)", err=True)
