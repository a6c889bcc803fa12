"""What every command group shares: the app, error and exit conventions, argument types."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from robotd.config import loader as config_mod
from robotd.config.schema import ConfigError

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




def parse_goal(text: str) -> tuple[float, float, float]:
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise fail(f"--goal: expected X,Y,THETA_DEG (e.g. 0.5,0.5,-134.5), got {text!r}") from None
    return x, y, th


class ProgressLine:
    """One live status line on stderr: rewritten in place on a terminal, a line a second otherwise
    (and whenever the state changes: ``running``, ``holding: stale pose``, ``stalled``, …)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.last = -1e9
        self.last_state = ""

    def __call__(self, p) -> None:
        if not self.enabled:
            return
        if not self.tty and p.t - self.last < 1.0 and p.state == self.last_state:
            return
        self.last, self.last_state = p.t, p.state
        line = (f"t={p.t:6.2f}s  dist={p.distance_m:6.3f} m  heading err={p.heading_error_deg:7.2f}°  "
                f"σ={p.sigma:+d}  loop={p.rate_hz:6.1f} Hz  {p.state}")
        sys.stderr.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        if self.tty and p.state != "running" and not p.state.startswith("holding"):
            sys.stderr.write("\n")
        sys.stderr.flush()
