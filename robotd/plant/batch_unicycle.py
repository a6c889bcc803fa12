"""The exact unicycle step (robotd/plant/unicycle.py) over arrays, branch for branch."""

from __future__ import annotations

import numpy as np

from robotd.control.batch_angles import wrap


def unicycle_step(x: np.ndarray, y: np.ndarray, th: np.ndarray, v: np.ndarray, w: np.ndarray,
                  dt: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``unicycle_step`` for every robot (``dt`` one value or one per robot)."""
    straight = np.abs(w) < 1e-9  # second-order expansion avoids the 0/0 of the arc formula
    th2 = th + w * dt
    with np.errstate(divide="ignore", invalid="ignore"):
        r = v / w
        xa = x + r * (np.sin(th2) - np.sin(th))
        ya = y - r * (np.cos(th2) - np.cos(th))
    if straight.any():
        hm = th + 0.5 * w * dt
        xa = np.where(straight, x + v * dt * np.cos(hm), xa)
        ya = np.where(straight, y + v * dt * np.sin(hm), ya)
    return xa, ya, wrap(th2)
