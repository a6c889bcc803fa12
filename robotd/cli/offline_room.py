"""`robotd sim` on a room config (issue #29): every robot of the room in one process, one MCAP
(each robot's stages under its own key, robotd/<id>/…) and one PNG with every path."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from robotd.cli.common import EXIT_ARRIVED, EXIT_NOT_ARRIVED, fail, stamp
from robotd.config import Config
from robotd.config.plant import PlantParams
from robotd.config.schema import ConfigError


def has_room_mission(cfg: Config) -> bool:
    """A room config whose peers say where they start and go: `robotd sim` runs them all."""
    return cfg.room is not None and any(p.start is not None or p.goal is not None for p in cfg.room.peers)


def sim_room(cfg: Config, config: Path, out_dir: Path, plot: bool, dpi: int, plant_p: PlantParams,
             plant_name: str, as_json: bool) -> None:
    from robotd.daemon.assemble import log_metadata
    from robotd.offline.sim_room import member_configs, simulate_room
    from robotd.telemetry.bus import key
    from robotd.telemetry.recorder import McapLog
    from robotd.telemetry.stages import StageTelemetry

    try:
        cfgs = member_configs(cfg)
    except ConfigError as e:
        raise fail(str(e)) from None
    out_dir.mkdir(parents=True, exist_ok=True)
    base = out_dir / f"sim-room-{cfg.robot_id}-{stamp()}"
    log = McapLog(base.with_suffix(".mcap"), log_metadata(cfg, "sim+limits"))

    def emitter(robot_id: str):  # noqa: ANN202
        def emit(stream: str, msg: dict, t_wall: float) -> None:
            ns = int(round(t_wall * 1e9))  # simulated time is the log's clock
            log.write(key(robot_id, stream), json.dumps(msg, separators=(",", ":")).encode(), ns, ns)
        return emit

    tels = [StageTelemetry(emitter(c.robot_id), c.world, c.goal, 0.0) for c in cfgs]
    try:
        res = simulate_room(cfgs, plant_p, tels)
    finally:
        log.close()
    summary = res.summary() | {"plant": plant_name, "log": str(log.path)}
    if plot:
        from robotd.offline import plotting
        from robotd.offline.plotting_room import room_figure

        png = base.with_suffix(".png")
        plotting.save(room_figure(cfgs, res, f"{Path(config).name}: "
                                             f"{sum(r.arrived for r in res.robots)}/{len(res.robots)} arrived, "
                                             f"min separation {res.min_separation_m * 100:.1f} cm"), str(png), dpi)
        summary["figure_png"] = str(png)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        lines = [f"room of {len(res.robots)}: {'all arrived' if res.all_arrived else 'not all arrived'} after "
                 f"{res.duration_s:.2f} s simulated, min separation {res.min_separation_m * 100:.1f} cm"]
        for r in res.robots:
            lines.append(f"  {r.id:10s} {r.reason}{' — ' + r.detail if r.detail else ''}: errors "
                         f"{r.position_error_m * 100:.2f} cm, {r.heading_error_deg:.2f}°, min clearance "
                         f"{r.min_clearance_m:.4f} m")
        lines.append(f"  log            {log.path}")
        if plot:
            lines.append(f"  figure         {summary['figure_png']}")
        typer.echo("\n".join(lines))
    raise typer.Exit(EXIT_ARRIVED if res.all_arrived else EXIT_NOT_ARRIVED)
