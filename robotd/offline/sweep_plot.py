"""The sweep's figure: the free space coloured by outcome and arrival time, with the room,
obstacles, goal frame and φ's critical points, and histograms of the per-start figures."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from robotd.control.world import Pose, World
from robotd.offline.plotting import draw_world, plt
from robotd.offline.sweep import ARRIVED, COLLIDED, FAULTED, OUTCOMES, STALLED, TIMEOUT, SweepResult

# a failure at any heading marks the position; the worst class wins
SEVERITY = {ARRIVED: 0, TIMEOUT: 1, STALLED: 2, FAULTED: 3, COLLIDED: 4}
FAIL_STYLE = {COLLIDED: ("x", "red"), FAULTED: ("v", "orange"), STALLED: ("^", "magenta"), TIMEOUT: ("s", "black")}
CP_STYLE = {"minimum": ("*", "red", "spurious minimum of φ"), "saddle": ("P", "darkorange", "saddle of φ"),
            "maximum": ("D", "blue", "maximum of φ"), "degenerate": ("D", "gray", "degenerate critical point")}


def per_position(r: SweepResult) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, worst outcome, slowest arrival time) of every start position over its headings."""
    pos = r.starts.position
    npos = int(pos.max()) + 1 if pos.size else 0
    sev = np.vectorize(SEVERITY.get)(r.outcome) if pos.size else np.zeros(0, int)
    worst = np.zeros(npos, int)
    np.maximum.at(worst, pos, sev)
    slowest = np.zeros(npos)
    np.maximum.at(slowest, pos, r.t_end)
    x, y = np.zeros(npos), np.zeros(npos)
    x[pos], y[pos] = r.starts.x, r.starts.y
    back = {v: k for k, v in SEVERITY.items()}
    return x, y, np.array([back[s] for s in worst.tolist()], int), slowest


def sweep_figure(world: World, goal: Pose, r: SweepResult, title: str = "") -> Figure:
    fig = plt.figure(figsize=(14, 7.5))
    gs = fig.add_gridspec(3, 2, width_ratios=(1.5, 1), hspace=0.6, wspace=0.38, bottom=0.2, top=0.93)
    ax = fig.add_subplot(gs[:, 0])
    draw_world(ax, world, None, goal)
    x, y, worst, slowest = per_position(r)
    size = float(np.clip(12000.0 / max(x.size, 1), 2.0, 40.0))
    ok = worst == ARRIVED
    counts = r.counts()
    per = len(r.starts) // max(x.size, 1)
    sc = ax.scatter(x[ok], y[ok], c=slowest[ok], s=size, cmap="viridis", marker="o", linewidths=0,
                    label=f"arrived ({counts['arrived']} starts)", zorder=2)
    cb = fig.colorbar(sc, ax=ax, fraction=0.046, pad=0.03)
    cb.set_label("arrival time [s]" + (f" (slowest of {per} headings)" if per > 1 else ""))
    for kind, (marker, colour) in FAIL_STYLE.items():
        m = worst == kind
        ax.scatter(x[m], y[m], s=max(size, 12.0), marker=marker, color=colour, linewidths=0.8, zorder=3,
                   label=f"{OUTCOMES[kind]} ({counts[OUTCOMES[kind]]} starts)")
    for kind, (marker, colour, label) in CP_STYLE.items():
        pts = [c for c in r.critical_points if c.kind == kind]
        if pts:
            ax.scatter([c.x for c in pts], [c.y for c in pts], s=150, marker=marker, color=colour,
                       edgecolors="black", linewidths=0.8, zorder=4, label=label)
    ax.plot([], [], color="r", lw=1.5, label="goal frame (x axis red, y green)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.55, -0.09), ncol=3, fontsize=8, frameon=False)
    ax.set_title(title or f"{len(r.starts)} starts, {r.params.duration_s:g} s each")

    arrived = r.outcome == ARRIVED
    hists = (
        (r.t_end[arrived], "arrival time [s]", "arrived starts"),
        (r.heading_error_deg[arrived], "heading error at arrival [°]", "arrived starts"),
        (r.min_clearance_m, "min clearance over the run [m]", "all starts"),
    )
    for k, (vals, xlabel, what) in enumerate(hists):
        h = fig.add_subplot(gs[k, 1])
        if vals.size:
            h.hist(vals, bins=40, color="C0")
        h.set_xlabel(xlabel)
        h.set_ylabel(f"{what}")
        h.grid(alpha=0.3)
    return fig
