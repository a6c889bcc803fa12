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

from robotd.control.angles import wrap  # noqa: E402
from robotd.control.field import ReferenceField, on_grid  # noqa: E402
from robotd.control.world import Pose, World  # noqa: E402


def world_size(world: World) -> float:
    x0, x1, y0, y1 = world.bbox()
    return max(x1 - x0, y1 - y0) / 2


def draw_world(ax, world: World, field: ReferenceField | None, goal: Pose, grid: int = 120) -> None:
    x0, x1, y0, y1 = world.bbox()
    size = world_size(world)
    pad = 0.05 * size
    if field is not None:
        xs = np.linspace(x0 - pad, x1 + pad, grid)
        ys = np.linspace(y0 - pad, y1 + pad, grid)
        phi = on_grid(field.potential.value, xs, ys)
        phi = np.where(np.isfinite(phi) & (phi <= 1.0), phi, np.nan)
        ax.contour(xs, ys, phi, levels=np.linspace(0.02, 0.98, 18), cmap="viridis", linewidths=0.6)
    ax.add_patch(plt.Polygon(world.room.boundary(), closed=True, fill=False, color="k", lw=1.5))
    if world.robot_radius > 0:
        ax.add_patch(plt.Polygon(world.c_room.boundary(), closed=True, fill=False, color="k", lw=0.6, ls=":"))
    for o, co in zip(world.obstacles, world.c_obstacles):
        ax.add_patch(plt.Polygon(o.boundary(), closed=True, color="0.6"))
        if world.robot_radius > 0:
            ax.add_patch(plt.Polygon(co.boundary(), closed=True, fill=False, color="0.3", lw=0.6, ls=":"))
    draw_frame(ax, goal, 0.12 * size, label="goal")
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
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
        draw_frame(ax, Pose(x[0], y[0], theta[0]), 0.08 * world_size(world), label="start")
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


def field_samples(world: World, field: ReferenceField, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reference field in world coordinates on an n×n grid (NaN outside free space)."""
    x0, x1, y0, y1 = world.bbox()
    xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
    U = np.full((n, n), np.nan)
    V = np.full((n, n), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            x, y = float(x), float(y)
            if world.in_free_space(x, y):
                try:
                    F = field.sample(*field.to_goal(x, y)).F
                except (ZeroDivisionError, ValueError):
                    continue
                nrm = math.hypot(*F)
                if nrm > 0:
                    U[j, i], V[j, i] = field.vec_to_world(F[0] / nrm, F[1] / nrm)
    return xs, ys, U, V


def field_figure(world: World, field: ReferenceField, goal: Pose, n: int = 100, title: str = "") -> Figure:
    fig, ax = plt.subplots(figsize=(8, 7))
    draw_world(ax, world, field, goal, grid=n)
    xs, ys, U, V = field_samples(world, field, max(20, n // 2))
    ax.streamplot(xs, ys, np.nan_to_num(U), np.nan_to_num(V), density=1.4, color="tab:blue", linewidth=0.6,
                  arrowsize=0.8, broken_streamlines=True)
    ax.set_title(f"{title}: φ contours and reference field F" if title else "φ contours and reference field F")
    fig.tight_layout()
    return fig


def log_figure(log, cfg, robot: str | None = None) -> Figure:  # noqa: ANN001 — Log, Config
    """A recorded run: path with room, obstacles and goal; x, y, θ against time with the goal
    values (Figs. 8–9); v and ω; raw against filtered pose, rejected spikes marked."""
    def series(stream: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        msgs = log.stream(stream, robot)
        if not msgs:
            return (np.zeros(0),) * 4
        t = np.array([m[1] for m in msgs], dtype=float) / 1e9  # sender's time: right under --speed too
        x = np.array([m[2]["pose"]["position"]["x"] for m in msgs])
        y = np.array([m[2]["pose"]["position"]["y"] for m in msgs])
        q = [m[2]["pose"]["orientation"] for m in msgs]
        th = np.array([2 * math.atan2(o["z"], o["w"]) for o in q])
        return t, x, y, th

    raw, filt, rej = series("pose/raw"), series("pose/filtered"), series("pose/rejected")
    if not len(filt[0]):
        filt = raw  # no outlier gate in that run
    t0 = filt[0][0] if len(filt[0]) else 0.0
    goal = cfg.goal
    fig = plt.figure(figsize=(13, 8))
    gs = fig.add_gridspec(5, 2, width_ratios=(1.1, 1))
    ax = fig.add_subplot(gs[:, 0])
    draw_world(ax, cfg.world, None, goal)
    ax.plot(filt[1], filt[2], "b-", lw=1.2, label="path (filtered)")
    if len(rej[0]):
        ax.plot(rej[1], rej[2], "rx", ms=5, label="rejected poses")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{log.path.name}: path")
    e = np.unwrap([wrap(a - goal.theta) for a in filt[3]]) if len(filt[3]) else np.zeros(0)
    th_deg = np.degrees(goal.theta + e)
    rows = ((filt[1], raw[1], goal.x, "x [m]"), (filt[2], raw[2], goal.y, "y [m]"),
            (th_deg, None, goal.theta_deg, "θ [deg]"))
    for i, (vals, rawvals, g, lab) in enumerate(rows):
        a = fig.add_subplot(gs[i, 1])
        if rawvals is not None and len(raw[0]):
            a.plot(raw[0] - t0, rawvals, color="0.7", lw=0.8, label="raw")
        a.plot(filt[0] - t0, vals, "b-", lw=1.2, label="filtered")
        if len(rej[0]) and i < 2:
            a.plot(rej[0] - t0, rej[1] if i == 0 else rej[2], "rx", ms=4, label="rejected")
        a.axhline(g, color="r", ls="--", lw=0.8, label="goal")
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
        if i == 0:
            a.legend(fontsize=7, loc="upper right")
    cmds = log.stream("cmd", robot)
    tc = np.array([m[1] for m in cmds], dtype=float) / 1e9 - t0
    for i, (k, lab) in enumerate((("v", "v [m/s]"), ("omega", "ω [rad/s]"))):
        a = fig.add_subplot(gs[3 + i, 1])
        a.plot(tc, [m[2][k] for m in cmds], "k-", lw=1.0, label=k)
        a.plot(tc, [m[2][k + "_raw"] for m in cmds], color="tab:orange", lw=0.8, ls=":", label=k + " before limits")
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
        if i == 1:
            a.set_xlabel("t [s]")
    fig.tight_layout()
    return fig
