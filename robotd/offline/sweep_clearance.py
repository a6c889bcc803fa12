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

import math

import numpy as np

from robotd.control.shapes import Circle, Superellipse
from robotd.control.world import World

CHUNK = 512  # points per block of the exact distance: a few 512 × 1024 temporaries, ~4 MB each


def segment_distance2(p: np.ndarray, d: np.ndarray, dd: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Squared distances of points (x, y) to segments (p, d, dd) — broadcasting, the scalar code's formula."""
    wx, wy = x - p[..., 0], y - p[..., 1]
    t = np.clip((wx * d[..., 0] + wy * d[..., 1]) / dd, 0.0, 1.0)
    return (wx - t * d[..., 0]) ** 2 + (wy - t * d[..., 1]) ** 2


class NearSegments:
    """Per grid cell, the segments of a polyline that can be the nearest to a point in that cell.

    For a point p in a cell of centre c and half-diagonal r, with its lower-left grid node at
    distance d(n) from the polyline: the nearest segment is at most d(n) + 2r from p, so a segment
    further than d(n) + 3r from c cannot be it. The minimum over these candidates is the minimum
    over all segments (the same numbers), at a few dozen segments instead of 1024. Cells are kept
    where d(n) ≤ ``reach``; points elsewhere are not ``known``.
    """

    def __init__(self, shape: Superellipse, x0: float, y0: float, h: float, nodes: np.ndarray, reach: float):
        self.p, self.d, self.dd = shape._segments
        self.x0, self.y0, self.h = x0, y0, h
        r = h * math.sqrt(0.5)
        nx, ny = nodes.shape
        cx, cy = np.meshgrid(x0 + h * (np.arange(nx) + 0.5), y0 + h * (np.arange(ny) + 0.5), indexing="ij")
        cx, cy = cx.ravel(), cy.ravel()
        dc = nodes.ravel() + r  # an upper bound of the distance at the centre
        cells = np.flatnonzero(dc <= reach)
        self.row = np.full(nx * ny, -1, np.intp)
        self.row[cells] = np.arange(cells.size)
        self.nx, self.ny = nx, ny
        parts = []
        for k in range(0, cells.size, CHUNK // 4):
            c = cells[k:k + CHUNK // 4]
            d2 = segment_distance2(self.p[None], self.d[None], self.dd[None], cx[c, None], cy[c, None])
            ok = d2 <= ((dc[c] + 2.0 * r) ** 2 * (1.0 + 1e-9) + 1e-18)[:, None]
            n = ok.sum(axis=1)
            order = np.argsort(~ok, axis=1, kind="stable")[:, :max(int(n.max()), 1)]  # candidates first
            parts.append(np.where(np.arange(order.shape[1]) < n[:, None], order, order[:, :1]))
        width = max((a.shape[1] for a in parts), default=1)
        # a repeated candidate changes no minimum: pad every row to one width with its first
        self.cand = (np.concatenate([np.pad(a, ((0, 0), (0, width - a.shape[1])), mode="edge") for a in parts])
                     if parts else np.zeros((0, 1), np.intp))

    def distance(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance, known): the exact polyline distance where the point's cell has candidates."""
        i = np.floor((x - self.x0) / self.h).astype(np.intp)
        j = np.floor((y - self.y0) / self.h).astype(np.intp)
        inside = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        row = np.where(inside, self.row[np.where(inside, i * self.ny + j, 0)], -1)
        known = row >= 0
        out = np.full(x.shape, np.nan)
        k = np.flatnonzero(known)
        for a in range(0, k.size, CHUNK):
            kk = k[a:a + CHUNK]
            seg = self.cand[row[kk]]
            d2 = segment_distance2(self.p[seg], self.d[seg], self.dd[seg], x[kk, None], y[kk, None])
            out[kk] = np.sqrt(np.min(d2, axis=1))
        return out, known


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
            gx, gy = gx.ravel(), gy.ravel()
            nodes = [polyline_distance(s, gx, gy) for s, _ in self.supers]
            self.table = self._signed(gx, gy, nodes).reshape(self.nx, self.ny)
            # the exact distance of points near a boundary, from a few candidate segments per cell
            self.near = [NearSegments(s, self.x0, self.y0, h, d.reshape(self.nx, self.ny), self.R + 4 * h)
                         for (s, _), d in zip(self.supers, nodes)]

    def _signed(self, x: np.ndarray, y: np.ndarray, dists: list[np.ndarray]) -> np.ndarray:
        """The free-side signed minimum of each superellipse's unsigned distance ``dists``."""
        out = np.full(x.shape, np.inf)
        for (s, room), d in zip(self.supers, dists):
            inside = s.level(x, y) < 1.0
            out = np.minimum(out, np.where(inside == room, d, -d))
        return out

    def _supers_exact(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Free-side signed distance to the nearest superellipse boundary (< 0 inside a wall or obstacle)."""
        out = np.full(x.shape, np.inf)
        for k, (s, room) in enumerate(self.supers):
            d, known = self.near[k].distance(x, y)
            far = np.flatnonzero(~known)
            if far.size:
                d[far] = polyline_distance(s, x[far], y[far])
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
