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
    DpiOpt,
    JsonOpt,
    app,
    fail,
    figure_out,
    load_config,
    load_data,
    parse_pose,
    resolve_config,
    stamp,
)
from robotd.config.schema import ConfigError


@app.command()
def sim(
    config: ConfigArg,
    out_dir: Annotated[Path, typer.Option(help="Where the CSV trajectory and PNG figure go.")] = Path("logs"),
    plot: Annotated[bool, typer.Option(help="Write the PNG figure.")] = True,
    dpi: DpiOpt = 200,
    plant: Annotated[str | None, typer.Option(
        help="ideal | hardware: the plant preset under the config's plant section (default: the config's "
             "plant.model, else ideal). hardware predicts `robotd demo` and the CoroBot.")] = None,
    as_json: JsonOpt = False,
    start: Annotated[str | None, typer.Option(
        help="Start pose X,Y,THETA_DEG instead of the config's (e.g. one of `robotd sweep`'s worst starts).",
        show_default=False)] = None,
    seed: Annotated[int | None, typer.Option(
        help="Seed of the plant's randomness (mocap noise, spikes) instead of sim.seed (a `robotd sweep "
             "--plant hardware` start's; plant.seed, when set, wins).", min=0, show_default=False)] = None,
) -> None:
    """Simulate the configured mission as fast as possible, with the daemon's limits and safety monitors,
    on the config's plant (default: an ideal unicycle; see the plant section of configs/annotated.yaml).

    Writes <out-dir>/sim-<robot>-<UTC>.csv (t,x,y,theta,v,omega; world frame) and a
    PNG of the path over the φ contours with x, y, θ against time.
    Exit 0 arrived, 1 not arrived, 2 bad config or usage.
    """
    from robotd.offline.sim import simulate_config

    cfg = load_config(config)
    if start is not None:
        cfg = with_start(cfg, start)
    if cfg.start is None:
        raise fail(f"{config}: start: missing (required by `robotd sim`; or give --start X,Y,THETA_DEG)")
    from robotd.config.plant import PRESETS, with_preset
    from robotd.daemon.assemble import log_metadata
    from robotd.telemetry.bus import key
    from robotd.telemetry.recorder import McapLog
    from robotd.telemetry.stages import StageTelemetry

    if plant is not None and plant not in PRESETS:
        raise fail(f"--plant: expected one of {', '.join(PRESETS)}, got {plant!r}")
    try:
        plant_p = with_preset(cfg.raw.get("plant"), plant) if plant else cfg.plant
    except ConfigError as e:
        raise fail(str(e)) from None
    from robotd.cli.offline_room import has_room_mission, sim_room

    if has_room_mission(cfg):  # every robot of the room together (issue #29)
        sim_room(cfg, config, out_dir, plot, dpi, plant_p, plant or plant_p.model, as_json)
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
        res = simulate_config(cfg, plant_p, tel, seed=seed)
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
                                         title=f"{Path(config).name}: {res.reason} after {res.duration_s:.2f} s, "
                                               f"errors {res.position_error_m * 100:.2f} cm, "
                                               f"{res.heading_error_deg:.2f}°")  # as the summary prints them
        png = base.with_suffix(".png")
        plotting.save(fig, str(png), dpi)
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
def check(config: ConfigArg, as_json: JsonOpt = False,
          with_sim: Annotated[bool, typer.Option(
              "--sim", help="Also simulate the config's own mission and a sweep of random starts "
                            "(--sim-starts) with its limits: any collision is a problem.")] = False,
          sim_starts: Annotated[int, typer.Option(help="Starts of the --sim sweep.", min=1, max=100_000)] = 300,
          ) -> None:
    """Check a config and its world before running it.

    Validates the config, then checks that the room-to-disk map is orientation-preserving
    (min det Dh > 0) and that φ's only minimum is the goal (other critical points saddles).
    Suggests a κ or λ that passes when one is too small. Simulates the configured mission (when
    the config has a start) and reports a collision; with --sim also a sweep of random starts.
    Exit 0 valid, 1 world problems found (or a collision), 2 bad config.
    """
    from robotd.config import loader
    from robotd.config.schema import ConfigError, problems_of
    from robotd.offline.check import adapter_problems, run_check

    data = load_data(config)
    problems: list[tuple[str, str]] = []
    cfg = None
    try:
        cfg = loader.parse(data, str(resolve_config(config)))
    except ConfigError as e:
        problems += problems_of(e)
    problems += adapter_problems(data, cfg)
    if problems or cfg is None:  # every config problem at once, one line each
        raise fail("\n".join(f"{p}: {m}" if p else m for p, m in problems))
    r = run_check(cfg)
    from robotd.offline.check import mission_check, sim_check

    if with_sim:  # the mission and a sweep
        r["sim"] = sim_check(cfg, sim_starts)
    else:  # the config's own mission, always (fast: one simulated run)
        mission, probs = mission_check(cfg)
        r["sim"] = {"valid": not probs, "problems": probs, "mission": mission, "sweep": None}
    r["problems"] += r["sim"]["problems"]
    r["valid"] = r["valid"] and r["sim"]["valid"]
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
        sc = r["start_clearance"]
        lines.append(f"  start clearance  any start in free space (≥ {sc['min_start_clearance_m']:g} m) is kept in it "
                     f"by the braking envelope; the paper's law is unchanged beyond {sc['envelope_reach_m']:.3f} m "
                     "of every boundary")
        if "sim" in r:
            m, sw = r["sim"]["mission"], r["sim"]["sweep"]
            if m is not None:
                lines.append(f"  sim mission    {m['reason']}, min clearance {m['min_clearance_m']:.4f} m")
            if sw is not None:
                c = sw["counts"]
                lines.append(f"  sim sweep      {sw['starts']} starts: {c['arrived']} arrived, "
                             f"{c['collided']} collided, {c['stalled']} stalled, {c['timeout']} timed out; "
                             f"min clearance {sw['min_clearance_m']:.4f} m")
        lines += [f"  problem: {p}" for p in r["problems"]]
        lines.append(f"  checked in {r['duration_s']:.2f} s")
        typer.echo("\n".join(lines))
    raise typer.Exit(0 if r["valid"] else 1)


@app.command()
def field(
    config: ConfigArg,
    out: Annotated[Path, typer.Option(help="Figure to write: PNG, PDF or SVG by the extension.")]
    = Path("logs/field.png"),
    grid: Annotated[int, typer.Option(help="Grid cells per side for contours and streamlines.")] = 100,
    dpi: DpiOpt = 200,
) -> None:
    """Draw φ's contours (with a colour bar) and the reference field's streamlines over them, the
    room, obstacles, the limit for the robot centre and the goal frame, each glyph in the legend:
    what the robot will follow, before running it. Exit 0, 2 bad config or usage."""
    from robotd.offline import plotting

    figure_out(out)
    cfg = load_config(config)
    if grid < 10:
        raise fail(f"--grid: expected at least 10, got {grid}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plotting.field_figure(cfg.world, cfg.reference_field(), cfg.goal, grid, title=Path(config).name)
    plotting.save(fig, str(out), dpi)
    typer.echo(str(out))


# --- `sim --start` and `sweep` (basin of attraction) --------------------------------------

def parse_start(text: str) -> tuple[float, float, float]:
    return parse_pose(text, "--start", "0.5,0.7,-90")


def with_start(cfg, text: str):  # noqa: ANN001, ANN201 — Config in, Config out
    """The config with its start replaced by ``--start``, checked as a configured start is."""
    from dataclasses import replace

    from robotd.control.world import Pose

    x, y, th = parse_start(text)
    pose = Pose.from_deg(x, y, th)
    probs = cfg.world.problems({"start": pose})
    if probs:
        where, what = probs[0]
        what = what if where == "start" else f"{where} {what}"
        raise fail(f"--start: {what}; give a start in free space")
    return replace(cfg, start=pose)


def write_sweep(cfg, config: Path, res, base: Path, plot: bool) -> dict:  # noqa: ANN001 — Config, SweepResult
    """The CSV, the figure and the summary JSON next to each other; the summary, with their paths."""
    from robotd.offline.sweep import summary, write_csv

    out = summary(res, str(config))
    csv = base.with_suffix(".csv")
    write_csv(res, str(csv))
    out["csv"] = str(csv)
    out["summary_json"] = str(base.with_suffix(".json"))
    if plot:
        from robotd.offline import plotting
        from robotd.offline.sweep_plot import sweep_figure

        png = base.with_suffix(".png")
        title = f"{Path(config).name}: {len(res.starts)} starts × {res.params.duration_s:g} s"
        plotting.save(sweep_figure(cfg.world, cfg.goal, res, title=title), str(png))
        out["figure_png"] = str(png)
    base.with_suffix(".json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


def sweep_text(out: dict, wall_s: float, plot: bool) -> str:
    c, at, he = out["counts"], out["arrival_time_s"], out["heading_error_deg"]
    lines = [f"{out['starts']} starts × {out['settings']['duration_s']:g} s in {wall_s:.2f} s: "
             + ", ".join(f"{k} {v}" for k, v in c.items())]
    if at:
        lines.append(f"  arrival time   p50 {at['p50']:.2f} s, p90 {at['p90']:.2f} s, max {at['max']:.2f} s")
        lines.append(f"  heading error  p50 {he['p50']:.2f}°, p90 {he['p90']:.2f}°, max {he['max']:.2f}°")
    lines.append(f"  min clearance  {out['min_clearance_m']['min']:.4f} m (smallest over all starts)")
    for cp in out["critical_points"]:
        lines.append(f"  {cp['kind']:9s} of φ at ({cp['x']:.3f}, {cp['y']:.3f}): {cp['stalled']} starts stalled")
    t = out.get("timeouts") or {}
    if any(t.values()):
        lines.append("  timeouts       " + ", ".join(f"{k} {v}" for k, v in t.items() if v))
    bad = out.get("non_arrivals", [])
    if bad:
        lines.append(f"  did not arrive ({len(bad)}{', first 20' if len(bad) > 20 else ''}; all in the summary JSON):")
        lines += [f"    {w['outcome']:8s} {(w.get('why') or ''):16s} {w['rerun']}" for w in bad[:20]]
    lines.append(f"  per start      {out['csv']}\n  summary        {out['summary_json']}")
    if plot:
        lines.append(f"  figure         {out['figure_png']}")
    return "\n".join(lines)


def parse_grid(text: str) -> tuple[int, int]:
    try:
        nx, ny = (int(v) for v in text.split(","))
    except ValueError:
        nx = ny = 0
    if nx < 2 or ny < 2:
        raise fail(f"--grid: expected NX,NY, both at least 2, got {text!r}; e.g. --grid 60,45")
    return nx, ny


class SweepProgress:
    """A progress bar on stderr (rich, on a terminal); a plain line every few seconds otherwise."""

    def __init__(self, enabled: bool, total_s: float):
        import sys
        import time

        self.enabled, self.total = enabled, total_s
        self.tty = sys.stderr.isatty()
        self.clock = time.monotonic
        self.next = 0.0
        self.bar = None
        if enabled and self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(TextColumn("sweep"), BarColumn(), TextColumn("{task.fields[line]}"),
                                TimeElapsedColumn(), console=Console(stderr=True), transient=False)
            self.task = self.bar.add_task("sweep", total=total_s, line="")
            self.bar.start()

    def __call__(self, p) -> None:  # noqa: ANN001 — robotd.offline.sweep.Progress
        if not self.enabled:
            return
        c = p.counts
        line = (f"t={p.t:6.2f}/{p.duration_s:g} s simulated  moving {p.active}  arrived {c['arrived']}  "
                f"collided {c['collided']}  stalled {c['stalled']}  timeout {c['timeout']}")
        if self.bar is not None:
            self.bar.update(self.task, completed=p.t, line=line)
            return
        now = self.clock()
        if now >= self.next or p.active == 0:
            self.next = now + 2.0
            typer.echo("robotd sweep: " + line, err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


@app.command()
def sweep(
    config: ConfigArg,
    starts: Annotated[int | None, typer.Option(
        help="Random start positions over the free C-space (seeded; default 1000).", show_default=False)] = None,
    grid: Annotated[str | None, typer.Option(
        help="NX,NY: start positions on a grid over the room (its cells in free space) instead.",
        show_default=False)] = None,
    headings: Annotated[int, typer.Option(help="Headings per start position.")] = 1,
    near_wall: Annotated[float, typer.Option(
        help="Share of the --starts positions put within 2 cm of a wall or obstacle (clearance 0–2 cm) on "
             "purpose, the rest uniform.")] = 0.1,
    random_headings: Annotated[bool | None, typer.Option(
        "--random-headings/--even-headings",
        help="Headings uniform at random, or evenly spaced from 0°. Default: random for --starts, even for --grid.",
        show_default=False)] = None,
    plant: Annotated[str, typer.Option(
        help="Plant: ideal (the exact unicycle of `robotd sim`) or hardware (`robotd sim --plant hardware`'s: "
             "drive ticks, serial line, lag, slip, mocap noise and spikes through the outlier gate, the monitors; "
             "start j seeded sim.seed + j).")] = "ideal",
    duration: Annotated[float | None, typer.Option(
        help="Simulated seconds per start (default: the config's sim.duration_s).", show_default=False)] = None,
    dt: Annotated[float | None, typer.Option(
        help="Control period, s (default: the config's sim.dt).", show_default=False)] = None,
    seed: Annotated[int | None, typer.Option(
        help="Seed of the start sample (default: the config's sim.seed).", show_default=False)] = None,
    limits: Annotated[bool, typer.Option(help="Apply the config's limits as the daemon's loop does.")] = True,
    out_dir: Annotated[Path, typer.Option(help="Where the CSV, JSON summary and PNG go.")] = Path("logs"),
    plot: Annotated[bool, typer.Option(help="Write the PNG figure.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress on stderr.")] = False,
    as_json: JsonOpt = False,
    room: Annotated[int | None, typer.Option(
        help="N robots sharing the room (2-8): random N-robot swaps instead of single starts (docs/sweep.md).",
        show_default=False)] = None,
    sets: Annotated[int, typer.Option(help="With --room: how many random start/goal sets.")] = 500,
) -> None:
    """Simulate many starts of the configured world at once and classify each one: the
    basin of attraction of the goal.

    Every start runs `robotd sim`'s closed loop (controller, limits, plant, collision check);
    each ends arrived, collided, stalled (by one of φ's critical points that `robotd check`
    lists) or timeout. Writes <out-dir>/sweep-<robot>-<UTC>.csv (one row per start),
    .json (the summary) and .png (outcome map and histograms). The worst starts come with the
    `robotd sim --start` line that reruns them.
    Exit 0 every start arrived, 1 some did not, 2 bad config or usage.
    """
    cfg = load_config(config)
    if starts is not None and grid is not None:
        raise fail("--starts, --grid: both given; give one of them")
    if starts is not None and starts < 1:
        raise fail(f"--starts: expected at least 1, got {starts}; e.g. --starts 1000")
    if headings < 1:
        raise fail(f"--headings: expected at least 1, got {headings}; e.g. --headings 8")
    if not 0.0 <= near_wall <= 1.0:
        raise fail(f"--near-wall: expected a share in [0, 1], got {near_wall:g}; e.g. --near-wall 0.1")
    cells = parse_grid(grid) if grid is not None else None
    duration = cfg.sim.duration_s if duration is None else duration
    dt = cfg.sim.dt if dt is None else dt
    if not duration > 0:
        raise fail(f"--duration: expected a number of seconds > 0, got {duration:g}; e.g. --duration 20")
    if not 0 < dt <= 0.1:
        raise fail(f"--dt: expected a period in (0, 0.1] s, got {dt:g}; e.g. --dt 0.01")
    if round(duration / dt) < 1:
        raise fail(f"--duration: {duration:g} s is shorter than one period of {dt:g} s; give a longer one")
    if room is not None:  # several robots in one room (issue #29)
        from robotd.cli.sweep_room import sweep_room

        sweep_room(cfg, config, room, sets, plant, duration, dt, seed, limits, out_dir, quiet, as_json)
    from robotd.offline.sweep import SweepParams, run_sweep
    from robotd.offline.sweep_plant import make_plant
    from robotd.offline.sweep_starts import make_starts

    try:
        make_plant(plant)
    except KeyError as e:
        raise fail(f"--plant: {e.args[0]}; use --plant ideal") from None
    if plant == "hardware":
        from robotd.offline.sweep_hardware import hardware_plant, unsupported

        try:
            why = unsupported(hardware_plant(cfg))
        except ConfigError as e:
            raise fail(str(e)) from None
        if why:
            raise fail(f"--plant hardware: {why}")
    n_all = 1000 if starts is None else starts
    n_wall = 0 if cells is not None else int(round(near_wall * n_all))
    ss = make_starts(cfg.world, n=n_all - n_wall, grid=cells, headings=headings, random_headings=random_headings,
                     seed=cfg.sim.seed if seed is None else seed, near_wall=n_wall)
    if len(ss) == 0:
        raise fail(f"--grid: no cell centre of the {cells[0]}×{cells[1]} grid lies in free space; use a finer grid")
    base = out_dir / f"sweep-{cfg.robot_id}-{stamp()}"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = base.with_suffix(".json")
        probe.write_text("{}\n", encoding="utf-8")  # fail on an unwritable directory before the work
    except OSError as e:
        raise fail(f"--out-dir: cannot write to {out_dir}: {e.strerror}; choose a writable directory") from None
    params = SweepParams(dt=dt, duration_s=duration, limits=cfg.limits if limits else None, plant=plant)
    bar = SweepProgress(not quiet, duration)
    try:
        try:
            res = run_sweep(cfg, ss, params, progress=bar)
        finally:
            bar.close()
        out = write_sweep(cfg, config, res, base, plot)
    except KeyboardInterrupt:
        for f in out_dir.glob(base.name + ".*"):
            f.unlink(missing_ok=True)
        raise fail("interrupted; nothing written", 130) from None
    except OSError as e:
        raise fail(f"--out-dir: cannot write to {out_dir}: {e.strerror}; choose a writable directory") from None
    if as_json:
        typer.echo(json.dumps(out))
    else:
        typer.echo(sweep_text(out, res.wall_s, plot))
    raise typer.Exit(EXIT_ARRIVED if out["counts"]["arrived"] == out["starts"] else EXIT_NOT_ARRIVED)
