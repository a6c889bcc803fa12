"""Offline tools: `sim`, `check`, `field`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from robotd.cli.common import (
    EXIT_ARRIVED,
    EXIT_NOT_ARRIVED,
    ConfigArg,
    JsonOpt,
    app,
    fail,
    load_config,
    stamp,
)
from robotd.config.schema import ConfigError


@app.command()
def sim(
    config: ConfigArg,
    out_dir: Annotated[Path, typer.Option(help="Where the CSV trajectory and PNG figure go.")] = Path("logs"),
    plot: Annotated[bool, typer.Option(help="Write the PNG figure.")] = True,
    plant: Annotated[str | None, typer.Option(
        help="ideal | hardware: the plant preset under the config's plant section (default: the config's "
             "plant.model, else ideal). hardware predicts `robotd demo` and the CoroBot.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Simulate the configured mission as fast as possible, with the daemon's limits and safety monitors,
    on the config's plant (default: an ideal unicycle; see the plant section of configs/annotated.yaml).

    Writes <out-dir>/sim-<robot>-<UTC>.csv (t,x,y,theta,v,omega; world frame) and a
    PNG of the path over the φ contours with x, y, θ against time.
    Exit 0 arrived, 1 not arrived, 2 bad config or usage.
    """
    from robotd.offline.sim import simulate_config

    cfg = load_config(config)
    if cfg.start is None:
        raise fail(f"{config}: start: missing (required by `robotd sim`)")
    from robotd.config.plant import PRESETS, with_preset
    from robotd.runtime.assemble import log_metadata
    from robotd.telemetry.bus import key
    from robotd.telemetry.recorder import McapLog
    from robotd.telemetry.stages import StageTelemetry

    if plant is not None and plant not in PRESETS:
        raise fail(f"--plant: expected one of {', '.join(PRESETS)}, got {plant!r}")
    try:
        plant_p = with_preset(cfg.raw.get("plant"), plant) if plant else cfg.plant
    except ConfigError as e:
        raise fail(str(e)) from None
    ctl = cfg.make_controller()
    out_dir.mkdir(parents=True, exist_ok=True)
    base = out_dir / f"sim-{cfg.robot_id}-{stamp()}"
    # "sim+limits": the limits applied, as in a daemon run (a log of kind "sim" predates that)
    log = McapLog(base.with_suffix(".mcap"), log_metadata(cfg, "sim+limits"))

    def emit(stream: str, msg: dict, t_wall: float) -> None:
        # simulated time is the log's clock: the same config gives the same file
        ns = int(round(t_wall * 1e9))
        log.write(key(cfg.robot_id, stream), json.dumps(msg, separators=(",", ":")).encode(), ns, ns)

    tel = StageTelemetry(emit, cfg.world, cfg.goal, 0.0)
    try:
        res = simulate_config(cfg, plant_p, tel)
    finally:
        log.close()
    csv = base.with_suffix(".csv")
    res.trajectory.write_csv(str(csv))
    summary = res.summary()
    summary["plant"] = plant_p.model if plant_p == with_preset({"model": plant_p.model}, plant_p.model) else "custom"
    summary["trajectory_csv"] = str(csv)
    summary["log"] = str(log.path)
    if plot:
        from robotd.offline import plotting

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
    from robotd.offline.check import run_check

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
    from robotd.offline import plotting

    cfg = load_config(config)
    if grid < 10:
        raise fail(f"--grid: expected at least 10, got {grid}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plotting.field_figure(cfg.world, cfg.reference_field(), cfg.goal, grid, title=Path(config).name)
    plotting.save(fig, str(out))
    typer.echo(str(out))
