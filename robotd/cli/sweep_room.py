"""`robotd sweep CONFIG --room N` (issue #29): random N-robot swaps, classes per set, the `robotd sim`
line replaying each set that did not all arrive."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from robotd.cli.common import EXIT_ARRIVED, EXIT_NOT_ARRIVED, fail, stamp
from robotd.config import Config

MAX_ROBOTS = 8


def sweep_room(cfg: Config, config: Path, robots: int, sets: int, plant: str, duration: float, dt: float,
               seed: int | None, limits: bool, out_dir: Path, quiet: bool, as_json: bool) -> None:
    from robotd.offline.sweep_plant import make_plant
    from robotd.offline.sweep_room import CLASSES, RoomSweepParams, run_room_sweep, summary

    if not 2 <= robots <= MAX_ROBOTS:
        raise fail(f"--room: expected 2 to {MAX_ROBOTS} robots, got {robots}; e.g. --room 3")
    if not 1 <= sets <= 100_000:
        raise fail(f"--sets: expected 1 to 100000 sets, got {sets}; e.g. --sets 2000")
    try:
        stepped = make_plant(plant, cfg)
    except KeyError as e:
        raise fail(f"--plant: {e.args[0]}; use --plant ideal") from None
    if stepped is None:  # an event-driven plant (hardware): its batch loop runs one robot per start
        raise fail(f"--plant: the room sweep runs on the ideal plant only, not {plant}; use --plant ideal, "
                   f"or `robotd sim ROOM_CONFIG --plant {plant}` for one set")
    base = out_dir / f"sweep-room{robots}-{cfg.robot_id}-{stamp()}"
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(f"--out-dir: cannot write to {out_dir}: {e.strerror}; choose a writable directory") from None
    params = RoomSweepParams(robots=robots, sets=sets, seed=cfg.sim.seed if seed is None else seed, dt=dt,
                             duration_s=duration, limits=cfg.limits if limits else None, plant=plant)

    def progress(t: float, active: int) -> None:
        if not quiet:
            print(f"\rsweep --room {robots}: {t:6.1f} / {duration:g} s simulated, {active} robots moving",
                  end="", file=sys.stderr, flush=True)

    try:
        res = run_room_sweep(cfg, params, progress)
    except KeyboardInterrupt:
        raise fail("interrupted; nothing written", 130) from None
    finally:
        if not quiet:
            print(file=sys.stderr)
    out = summary(cfg, res, base, str(config))
    (base / "summary.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    out["summary_json"] = str(base / "summary.json")
    if as_json:
        typer.echo(json.dumps(out))
    else:
        c = out["counts"]
        lines = [f"{sets} sets of {robots} robots, {plant} plant, {res.wall_s:.1f} s wall",
                 "  sets " + ", ".join(f"{k} {c[k]}" for k in CLASSES),
                 f"  every robot arrived ≤ 1 cm / ≤ 1°: {out['all_arrived_within_1cm_1deg']} "
                 f"({out['all_arrived_pct']:.1f} %)",
                 f"  robot–robot contacts {out['robot_robot_contacts']}, wall collisions {out['wall_collisions']}, "
                 f"min separation {out['min_separation_m'] * 100:.1f} cm"]
        for item in out["not_arrived"][:5]:
            lines.append(f"  set {item['set']}: {item['class']} — "
                         + ", ".join(f"{r['id']} {r['class']}" for r in item["robots"]) + f"\n    {item['replay']}")
        lines.append(f"  summary        {out['summary_json']}")
        typer.echo("\n".join(lines))
    raise typer.Exit(EXIT_ARRIVED if out["counts"]["arrived"] == sets else EXIT_NOT_ARRIVED)
