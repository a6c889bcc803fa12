"""The room's figure: every robot's path, footprints at start and end, and goal frames (`robotd sim`
on a room config, issue #29)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from robotd.config import Config  # noqa: E402
from robotd.offline.plotting import draw_frame, world_size  # noqa: E402
from robotd.offline.sim_room import RoomResult  # noqa: E402

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def room_figure(cfgs: list[Config], res: RoomResult, title: str = "") -> Figure:
    fig, ax = plt.subplots(figsize=(8, 6.5))
    world = cfgs[0].world
    x0, x1, y0, y1 = world.bbox()
    pad = 0.05 * world_size(world)
    ax.add_patch(plt.Polygon(world.room.boundary(), closed=True, fill=False, color="k", lw=1.5))
    for o in world.obstacles:
        ax.add_patch(plt.Polygon(o.boundary(), closed=True, color="0.6"))
    size = 0.08 * world_size(world)
    for k, (c, r) in enumerate(zip(cfgs, res.robots)):
        col = COLOURS[k % len(COLOURS)]
        tr = r.trajectory
        ax.plot(tr.x, tr.y, "-", color=col, lw=1.3, label=f"{r.id}: {r.reason}")
        R = c.world.robot_radius
        if tr.x:
            ax.add_patch(plt.Circle((tr.x[0], tr.y[0]), R, fill=False, color=col, ls=":", lw=1))
            ax.add_patch(plt.Circle((r.final.x, r.final.y), R, fill=False, color=col, lw=1.2))
        draw_frame(ax, c.goal, size, label=f"{r.id} goal")
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or f"room: min separation {res.min_separation_m * 100:.1f} cm")
    fig.tight_layout()
    return fig
