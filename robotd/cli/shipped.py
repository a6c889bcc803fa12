"""`robotd configs`: the configs shipped with robotd, usable by name from any folder."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from robotd.cli.common import JsonOpt, app, fail
from robotd.config import shipped


@app.command()
def configs(
    name: Annotated[str | None, typer.Argument(help="Print this shipped config (to copy and edit).")] = None,
    as_json: JsonOpt = False,
) -> None:
    """List the shipped configs (scenarios of the paper, the lab, the annotated reference), or
    print one. Any command taking CONFIG accepts these names: `robotd sim paper-s1`."""
    if name is not None:
        stem = name[:-5] if name.endswith(".yaml") else name
        if stem not in shipped.names():
            raise fail(f"no shipped config {name!r}; shipped: {', '.join(shipped.names())}")
        typer.echo(shipped.path_of(stem).read_text(encoding="utf-8"), nl=False)
        return
    rows = [{"name": n, "path": str(shipped.path_of(n)), "about": shipped.describe(n)} for n in shipped.names()]
    if as_json:
        typer.echo(json.dumps(rows))
        return
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        typer.echo(f"{r['name']:<{width}}  {r['about']}")
