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
    ctl = cfg.make_controller()
    res = simulate(cfg.world, cfg.goal, cfg.start, ctl, cfg.sim.dt, cfg.sim.duration_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = out_dir / f"sim-{cfg.robot_id}-{stamp()}"
    csv = base.with_suffix(".csv")
    res.trajectory.write_csv(str(csv))
    summary = res.summary()
    summary["trajectory_csv"] = str(csv)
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
            f"  trajectory     {csv}" + (f"\n  figure         {summary['figure_png']}" if plot else "")
        )
    raise typer.Exit(EXIT_ARRIVED if res.arrived else EXIT_NOT_ARRIVED)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
