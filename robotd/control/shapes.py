"""Room and obstacle shapes: circles and superellipses (spec §3).

Both answer the same questions: the level function (1 on the boundary, < 1
inside), a signed distance, the boundary as points, and a grown/shrunk copy for
the configuration space. A circle is the superellipse a = b = r, n = 1, but keeps
exact closed forms (and the faster sphere-world potential).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from robotd.control.jet import Jet


@dataclass(frozen=True, slots=True)
class Circle:
    x: float
    y: float
    r: float

    def grown(self, d: float) -> Circle:
        return Circle(self.x, self.y, self.r + d)

    def signed_distance(self, x: float, y: float) -> float:
        """> 0 outside, < 0 inside."""
        return math.hypot(x - self.x, y - self.y) - self.r

    def level(self, x: float, y: float) -> float:
        return ((x - self.x) ** 2 + (y - self.y) ** 2) / (self.r * self.r)

    def circumradius(self) -> float:
        return self.r

    def boundary(self, k: int = 256) -> np.ndarray:
        t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
        return np.stack([self.x + self.r * np.cos(t), self.y + self.r * np.sin(t)], axis=1)

    def as_superellipse(self) -> Superellipse:
        return Superellipse(self.x, self.y, self.r, self.r, 1)


@dataclass(frozen=True)
class Superellipse:
    """((x−x_c)/a)^{2n} + ((y−y_c)/b)^{2n} = 1, n ≥ 1 integer (n = 2 is a rounded rectangle)."""

    x: float
    y: float
    a: float
    b: float
    n: int = 1

    def grown(self, d: float) -> Superellipse:
        """Semi-axes ± d. For a shrinking room this is the usual approximation of the inner
        offset (exact for circles and rectangles); clearance is measured on the true shape."""
        return Superellipse(self.x, self.y, self.a + d, self.b + d, self.n)

    def level(self, x: float, y: float) -> float:
        return ((x - self.x) / self.a) ** (2 * self.n) + ((y - self.y) / self.b) ** (2 * self.n)

    def level_jet(self, X: Jet, Y: Jet) -> Jet:
        u = (X - self.x) * (1.0 / self.a)
        w = (Y - self.y) * (1.0 / self.b)
        return (u * u).ipow(self.n) + (w * w).ipow(self.n)

    def boundary(self, k: int = 1024) -> np.ndarray:
        t = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
        c, s = np.cos(t), np.sin(t)
        e = 1.0 / self.n
        return np.stack([self.x + self.a * np.sign(c) * np.abs(c) ** e,
                         self.y + self.b * np.sign(s) * np.abs(s) ** e], axis=1)

    def circumradius(self) -> float:
        return float(np.max(np.hypot(*(self.boundary(2048) - (self.x, self.y)).T)))

    @cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = self.boundary(1024)
        q = np.roll(p, -1, axis=0)
        d = q - p
        return p, d, np.maximum((d * d).sum(axis=1), 1e-300)

    def signed_distance(self, x: float, y: float) -> float:
        """Distance to the boundary polyline (1024 vertices), negative inside."""
        p, d, dd = self._segments
        wx, wy = x - p[:, 0], y - p[:, 1]
        t = np.clip((wx * d[:, 0] + wy * d[:, 1]) / dd, 0.0, 1.0)
        dist = float(np.sqrt(np.min((wx - t * d[:, 0]) ** 2 + (wy - t * d[:, 1]) ** 2)))
        return -dist if self.level(x, y) < 1.0 else dist


Shape = Circle | Superellipse


def shapes_overlap(p: Shape, q: Shape) -> bool:
    """True if the two closed shapes intersect (exact for two circles, sampled otherwise)."""
    if isinstance(p, Circle) and isinstance(q, Circle):
        return math.hypot(p.x - q.x, p.y - q.y) <= p.r + q.r
    if math.hypot(p.x - q.x, p.y - q.y) > p.circumradius() + q.circumradius():
        return False
    return any(q.level(float(x), float(y)) <= 1.0 for x, y in p.boundary(512)) or any(
        p.level(float(x), float(y)) <= 1.0 for x, y in q.boundary(512)) or q.level(p.x, p.y) <= 1.0


def inside(inner: Shape, outer: Shape) -> tuple[bool, float]:
    """Whether ``inner`` lies strictly inside ``outer``; also the largest outer level on its boundary."""
    worst = max(outer.level(float(x), float(y)) for x, y in inner.boundary(512))
    return worst < 1.0, worst
