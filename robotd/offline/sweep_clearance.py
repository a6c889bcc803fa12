"""Clearance of a batch of robot centres, as ``World.clearance`` measures it for one.

Circles have a closed form. A superellipse's distance is the scalar code's: the distance to its
1024-vertex boundary polyline. That costs 1024 segments per point, too much for every robot at
every step, so a table of it on a grid (spacing ``h``) is interpolated bilinearly, and the exact
polyline distance is computed only for the robots the table puts within ``h`` of a boundary:
collisions and near misses are decided exactly, larger clearances are within the interpolation
error: a fraction of a millimetre, except across a shape's medial axis (the diagonals of a
rectangular room), where the distance has a kink — there within h/10 or so, at clearances of
the order of the room's half-width.
"""

from __future__ import annotations

import numpy as np

from robotd.control.shapes import Circle, Superellipse
from robotd.control.world import World

CHUNK = 512  # points per block of the exact distance: a few 512 × 1024 temporaries, ~4 MB each


def polyline_distance(shape: Superellipse, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Unsigned distance to the shape's boundary polyline, ``Superellipse.signed_distance``'s magnitude."""
    p, d, dd = shape._segments  # the very polyline the scalar clearance uses
    out = np.empty(x.shape)
    for k in range(0, x.size, CHUNK):
        wx = x[k:k + CHUNK, None] - p[None, :, 0]
        wy = y[k:k + CHUNK, None] - p[None, :, 1]
        t = np.clip((wx * d[:, 0] + wy * d[:, 1]) / dd, 0.0, 1.0)
        out[k:k + CHUNK] = np.sqrt(np.min((wx - t * d[:, 0]) ** 2 + (wy - t * d[:, 1]) ** 2, axis=1))
    return out


class BatchClearance:
    def __init__(self, world: World, h: float = 0.025):
        self.R = world.robot_radius
        shapes = [(world.room, True)] + [(o, False) for o in world.obstacles]
        self.circles = [(s.x, s.y, s.r, room) for s, room in shapes if isinstance(s, Circle)]
        self.supers = [(s, room) for s, room in shapes if isinstance(s, Superellipse)]
        self.h = h
        if self.supers:
            x0, x1, y0, y1 = world.bbox()
            pad = 2 * h
            self.x0, self.y0 = x0 - pad, y0 - pad
            self.nx = int(np.ceil((x1 - x0 + 2 * pad) / h)) + 1
            self.ny = int(np.ceil((y1 - y0 + 2 * pad) / h)) + 1
            gx, gy = np.meshgrid(self.x0 + h * np.arange(self.nx), self.y0 + h * np.arange(self.ny), indexing="ij")
            self.table = self._supers_exact(gx.ravel(), gy.ravel()).reshape(self.nx, self.ny)

    def _supers_exact(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Free-side signed distance to the nearest superellipse boundary (< 0 inside a wall or obstacle)."""
        out = np.full(x.shape, np.inf)
        for s, room in self.supers:
            d = polyline_distance(s, x, y)
            inside = s.level(x, y) < 1.0
            out = np.minimum(out, np.where(inside == room, d, -d))
        return out

    def _interp(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        fx = np.clip((x - self.x0) / self.h, 0.0, self.nx - 1.000001)
        fy = np.clip((y - self.y0) / self.h, 0.0, self.ny - 1.000001)
        i, j = fx.astype(np.intp), fy.astype(np.intp)
        u, w = fx - i, fy - j
        T = self.table
        return ((1 - u) * (1 - w) * T[i, j] + u * (1 - w) * T[i + 1, j]
                + (1 - u) * w * T[i, j + 1] + u * w * T[i + 1, j + 1])

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = np.full(x.shape, np.inf)
        for cx, cy, r, room in self.circles:
            e = np.hypot(x - cx, y - cy)
            d = np.minimum(d, r - e if room else e - r)
        if self.supers:
            s = self._interp(x, y)
            near = np.flatnonzero(s < self.R + self.h)  # clearance below h: decide it exactly
            if near.size:
                s[near] = self._supers_exact(x[near], y[near])
            d = np.minimum(d, s)
        return d - self.R
