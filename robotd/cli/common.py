"""What every command group shares: the app, error and exit conventions, argument types."""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from robotd.config import loader as config_mod
from robotd.config.schema import ConfigError


class _App(typer.Typer):
    """Whatever escapes a command still ends as one `robotd: error:` line and exit 1, not a
    traceback: a bug, or a number the maths cannot hold. ROBOTD_TRACEBACK=1 shows the traceback."""

    def __call__(self, *args, **kwargs):  # noqa: ANN002, ANN003, ANN204
        try:
            return super().__call__(*args, **kwargs)
        except Exception as e:
            if os.environ.get("ROBOTD_TRACEBACK"):
                raise
            what = str(e).splitlines()[0][:200] if str(e) else ""
            sys.stderr.write(f"robotd: error: internal: {type(e).__name__}{': ' + what if what else ''}; a value "
                             "beyond what the maths can hold, or a bug — rerun with ROBOTD_TRACEBACK=1 and "
                             "report it\n")
            sys.exit(EXIT_NOT_ARRIVED)


app = _App(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="robotd — drive a differential-drive robot to a goal pose with the Valbuena–Tanner "
    "hybrid potential-field controller.",
)

EXIT_ARRIVED, EXIT_NOT_ARRIVED, EXIT_USAGE = 0, 1, 2


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"robotd {version('robotd')}")
        raise typer.Exit(0)


@app.callback()
def _root(
    _v: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                     help="Print the version and exit.")] = False,
) -> None:
    """Run `robotd COMMAND --help` for the options of each command. CONFIG arguments take a path
    or the name of a shipped config (`robotd configs` lists them)."""


def _command_params() -> dict:
    """The running command's parameters (typer keeps click's context stack in its own copy of click)."""
    for name in ("typer._click.globals", "click"):
        try:
            mod = importlib.import_module(name)
            ctx = mod.get_current_context(silent=True)
        except (ImportError, AttributeError):
            continue
        if ctx is not None:
            return ctx.params
    return {}


FIELD = re.compile(r"(--)?[A-Za-z_][\w.\[\]-]*$")
MAX_ERROR_LINES = 50  # a config with more problems is shown in part (the rest counted)


def fail(message: str, code: int = EXIT_USAGE) -> typer.Exit:
    """One `robotd: error:` line per problem on stderr; under a command's --json, also one JSON
    object on stdout (``{"error", "problems": [{"field", "message"}]}``) so scripts always get one."""
    lines = message.splitlines() or [""]
    shown = lines[:MAX_ERROR_LINES]
    if len(lines) > MAX_ERROR_LINES:
        shown.append(f"... and {len(lines) - MAX_ERROR_LINES} more problems")
    for line in shown:
        typer.echo(f"robotd: error: {line}", err=True)
    if _command_params().get("as_json"):
        problems = []
        for line in shown:
            path, sep, msg = line.partition(": ")
            ok = sep and FIELD.match(path)  # "field.path: message"; else the whole line is the message
            problems.append({"field": path if ok else "", "message": msg if ok else line})
        typer.echo(json.dumps({"error": "usage" if code == EXIT_USAGE else "failed", "exit_code": code,
                               "problems": problems}))
    return typer.Exit(code)


def resolve_config(path: Path) -> Path:
    """A config's path from a path or the name of a shipped one (`robotd configs`); not found is
    one line listing the shipped names."""
    from robotd.config import shipped

    resolved = shipped.resolve(path)
    if not resolved.exists():
        raise fail(f"config file not found: {path} (nor is it the name of a shipped config: "
                   f"{', '.join(shipped.names())})")
    return resolved


def load_config(path: Path, adapters: bool = True, **kw) -> config_mod.Config:
    """Load a config by path, or by the name of a shipped one (`robotd configs`). With ``adapters``
    (all but `demo`, which puts its own in their place) the ``pose_source`` and ``drive`` sections
    are read as `run` reads them, so every command refuses what `check` refuses."""
    resolved = resolve_config(path)
    try:
        cfg = config_mod.load(resolved, **kw)
    except ConfigError as e:
        problems = _problems_of(e)
        if adapters and not kw:  # one reader for every command (#25): the adapter sections' problems too
            problems += [p for p in _adapter_problems(resolved, None) if p not in problems]
        raise fail(_lines(problems)) from None
    adapter = _adapter_problems(resolved, cfg) if adapters else []
    if adapter:  # `sim` and `run` refuse what `check` refuses, before anything moves
        raise fail(_lines(adapter))
    return cfg


def _problems_of(e: ConfigError) -> list[tuple[str, str]]:
    from robotd.config.schema import problems_of

    return problems_of(e)


def _lines(problems: list[tuple[str, str]]) -> str:
    return "\n".join(f"{p}: {m}" if p else m for p, m in problems)


def _adapter_problems(path: Path, cfg) -> list[tuple[str, str]]:  # noqa: ANN001 — a Config or None
    """The ``pose_source`` / ``drive`` sections as their adapters read them (no device opened)."""
    from robotd.offline.check import adapter_problems

    try:
        data = cfg.raw if cfg is not None else config_mod.load_data(path)
    except ConfigError:
        return []
    return adapter_problems(data, cfg)


def load_data(path: Path):  # noqa: ANN201 — the YAML document, any type
    """The config file's YAML (by path or shipped name), read within robotd's bounds; errors as
    `robotd: error:` lines."""
    try:
        return config_mod.load_data(resolve_config(path))
    except ConfigError as e:
        raise fail(str(e)) from None


def stamp() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


ConfigArg = Annotated[Path, typer.Argument(help="YAML config file, or a shipped config's name (`robotd configs`).",
                                            show_default=False)]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object on stdout.")]

DpiOpt = Annotated[int, typer.Option("--dpi", min=30, max=1200,
                                     help="Figure resolution in dots per inch (PDF/SVG: of embedded images).")]


def figure_out(path: Path, option: str = "--out") -> Path:
    """A figure's file: PNG, PDF or SVG by its extension; anything else is refused naming ``option``."""
    from robotd.offline.plotting import out_problem

    problem = out_problem(str(path))
    if problem:
        raise fail(f"{option}: {problem}")
    return path


def endpoints_option(values: list[str] | tuple[str, ...] | None, option: str, listen: bool = False) -> tuple[str, ...]:
    """Zenoh endpoints from the command line, checked as the config's are (telemetry.connect /
    listen): a malformed one is a usage error naming ``option`` (exit 2), not Zenoh's parse error."""
    from robotd.config.loader import endpoint_port_problem

    for e in values or ():
        if "/" not in e:
            raise fail(f"{option}: {e[:80]!r} is not a Zenoh endpoint; write e.g. tcp/127.0.0.1:7447")
        problem = endpoint_port_problem(e, allow_zero=listen)
        if problem:
            raise fail(f"{option}: {problem}")
    return tuple(values or ())


SIMULATED_TAG = "  [simulated]"


def simulated_sections(cfg) -> list[str]:  # noqa: ANN001 — Config
    """``pose_source (sim)`` / ``drive (mock)`` for each adapter of the config that says it is
    simulated (robotd.runtime.adapters.is_simulated: the adapter decides, built-in or not); asked
    before anything opens. A factory that refuses its options is one `robotd: error:` line, exit 2."""
    from robotd.daemon.assemble import simulated_sections as ask

    try:
        return ask(cfg)
    except ConfigError as e:
        raise fail(str(e)) from None




def parse_pose(text: str, option: str = "--goal", example: str = "0.5,0.5,-134.5") -> tuple[float, float, float]:
    """X,Y,THETA_DEG from the command line; a mistake names ``option``."""
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise fail(f"{option}: expected X,Y,THETA_DEG, got {text!r}; e.g. {option} {example}") from None
    if not all(map(math.isfinite, (x, y, th))):
        raise fail(f"{option}: expected finite numbers, got {text!r}")
    from robotd.daemon.requests import goal_bounds_problem

    why = goal_bounds_problem(x, y, th)  # the bounds of a config's pose (#25)
    if why:
        raise fail(f"{option}: {why.removeprefix('goal ')}")
    return x, y, th


def parse_goal(text: str) -> tuple[float, float, float]:
    return parse_pose(text, "--goal")


class ProgressLine:
    """One live status line on stderr: rewritten in place on a terminal, a line a second otherwise
    (and whenever the state changes: ``running``, ``holding: stale pose``, ``stalled``, …)."""

    def __init__(self, enabled: bool, log=None):  # noqa: ANN001 — a robotd.cli.journal.EventLog
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = -1e9
        self.last_state = ""
        # journal form (robotd/cli/journal.py): not a terminal, or --log-format text|json
        self.log = log if log is not None and log.lines else None
        self.tag = ""  # SIMULATED_TAG on a run whose robot is simulated: every line says so

    def event(self, what: str) -> None:
        """A loop event (stale pose, stream resumed, second track…) on its own line, as it happens;
        shown even with --quiet: it is why the wheels stopped."""
        if self.log is not None:
            from robotd.cli.journal import event_level

            self.log(event_level(what), what)
            return
        sys.stderr.write(("\r\x1b[K" if self.tty else "") + f"robotd: {what}\n")
        sys.stderr.flush()

    def __call__(self, p) -> None:
        if not self.enabled:
            return
        if self.log is not None:
            self._journal(p)
            return
        if not self.tty and p.t - self.last < 1.0 and p.state == self.last_state:
            return
        self.last, self.last_state = p.t, p.state
        line = (f"t={p.t:6.2f}s  dist={p.distance_m:6.3f} m  heading err={p.heading_error_deg:7.2f}°  "
                f"σ={p.sigma:+d}  loop={p.rate_hz:6.1f} Hz  {p.state}{self.tag}")
        sys.stderr.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        if self.tty and p.state != "running" and not p.state.startswith("holding"):
            sys.stderr.write("\n")
        sys.stderr.flush()

    def _journal(self, p) -> None:  # noqa: ANN001 — a Progress
        """A progress line a second (and at each change of state) as one event line; the
        mission's end as an event of its own, with the outcome as its reason."""
        if p.t - self.last < 1.0 and p.state == self.last_state:
            return
        self.last, self.last_state = p.t, p.state
        fields = {"t": round(p.t, 3), "distance_m": round(p.distance_m, 4),
                  "heading_error_deg": round(p.heading_error_deg, 2), "sigma": p.sigma,
                  "loop_hz": round(p.rate_hz, 1)}
        running = p.state == "running" or p.state.startswith("holding")
        level = "info" if p.state in ("running", "arrived") else "warning"
        if not self.log.json:  # text: the terminal's line, whole, with its level
            self.log(level, f"t={p.t:.2f}s  dist={p.distance_m:.3f} m  heading err={p.heading_error_deg:.2f}°  "
                            f"σ={p.sigma:+d}  loop={p.rate_hz:.1f} Hz  {p.state}{self.tag}")
        else:
            if self.tag:  # the JSON form says it as a field: filterable in journalctl -o json
                fields["simulated"] = True
            if running:
                self.log(level, "progress", p.state.partition(": ")[2], **fields)
                return
            self.log(level, "mission ended", p.state, **fields)
