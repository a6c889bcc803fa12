"""Figures: the path over φ contours with room, obstacles and goal frame, and the
states against time (the paper's Figs. 4–5 and 8–9)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")  # files only; a robot has no screen
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from robotd.angles import wrap  # noqa: E402
from robotd.field import ReferenceField, on_grid  # noqa: E402
from robotd.world import Pose, World  # noqa: E402


def draw_world(ax, world: World, field: ReferenceField | None, goal: Pose, grid: int = 120) -> None:
    room = world.room
    pad = 0.05 * room.r
    if field is not None:
        xs = np.linspace(room.x - room.r - pad, room.x + room.r + pad, grid)
        ys = np.linspace(room.y - room.r - pad, room.y + room.r + pad, grid)
        phi = on_grid(field.potential.value, xs, ys)
        phi = np.where(np.isfinite(phi) & (phi <= 1.0), phi, np.nan)
        ax.contour(xs, ys, phi, levels=np.linspace(0.02, 0.98, 18), cmap="viridis", linewidths=0.6)
    ax.add_patch(plt.Circle((room.x, room.y), room.r, fill=False, color="k", lw=1.5))
    if world.robot_radius > 0:
        ax.add_patch(plt.Circle((room.x, room.y), world.c_room.r, fill=False, color="k", lw=0.6, ls=":"))
    for o, co in zip(world.obstacles, world.c_obstacles):
        ax.add_patch(plt.Circle((o.x, o.y), o.r, color="0.6"))
        if world.robot_radius > 0:
            ax.add_patch(plt.Circle((co.x, co.y), co.r, fill=False, color="0.3", lw=0.6, ls=":"))
    draw_frame(ax, goal, 0.12 * room.r, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_frame(ax, pose: Pose, size: float, label: str | None = None) -> None:
    """An L-shaped frame marker as in the paper's Fig. 8: red x-axis, green y-axis."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    ax.annotate("", (pose.x + size * c, pose.y + size * s), (pose.x, pose.y),
                arrowprops={"arrowstyle": "->", "color": "r", "lw": 1.5})
    ax.annotate("", (pose.x - 0.6 * size * s, pose.y + 0.6 * size * c), (pose.x, pose.y),
                arrowprops={"arrowstyle": "->", "color": "g", "lw": 1.5})
    if label:
        ax.text(pose.x, pose.y - 0.5 * size, label, fontsize=8, ha="center", va="top")


def trajectory_figure(
    world: World,
    field: ReferenceField | None,
    goal: Pose,
    t: Sequence[float],
    x: Sequence[float],
    y: Sequence[float],
    theta: Sequence[float],
    title: str = "",
) -> Figure:
    fig = plt.figure(figsize=(11, 5.5))
    gs = fig.add_gridspec(3, 2, width_ratios=(1.2, 1))
    ax = fig.add_subplot(gs[:, 0])
    draw_world(ax, world, field, goal)
    ax.plot(x, y, "b-", lw=1.2, label="path")
    if len(x):
        draw_frame(ax, Pose(x[0], y[0], theta[0]), 0.08 * world.room.r, label="start")
    ax.set_title(title or "path")
    ax.legend(loc="upper right", fontsize=8)
    goals = (goal.x, goal.y, goal.theta_deg)
    # heading unwrapped and anchored so the curve ends next to the goal value
    e = np.unwrap([wrap(th - goal.theta) for th in theta]) if len(theta) else np.zeros(0)
    if len(e):
        e -= 2 * math.pi * round(e[-1] / (2 * math.pi))
    theta_deg = np.degrees(goal.theta + e)
    series = ((x, "x [m]"), (y, "y [m]"), (theta_deg, "θ [deg]"))
    for i, ((vals, lab), g) in enumerate(zip(series, goals)):
        a = fig.add_subplot(gs[i, 1])
        a.plot(t, vals, "b-", lw=1.2, label=lab.split()[0])
        a.axhline(g, color="r", ls="--", lw=0.8, label="goal")
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
        if i == 2:
            a.set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def save(fig: Figure, path: str) -> None:
    fig.savefig(path, dpi=110)
    plt.close(fig)
