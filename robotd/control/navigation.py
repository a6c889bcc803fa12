"""Sphere-world navigation function (spec §2, paper eq. 2) with exact derivatives.

Everything here works on plain floats: for a 2-D problem, scalar arithmetic beats
numpy's per-call overhead by an order of magnitude, and the control loop calls
this once per tick. Arrays of points go through :func:`robotd.control.field.on_grid`.

A potential exposes ``value(x, y)`` (cheap, valid on and beyond the boundaries,
for plotting) and ``derivs(x, y)`` returning ``(φ, φx, φy, φxx, φxy, φyy)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

Derivs = tuple[float, float, float, float, float, float]


class Potential(Protocol):
    """A scalar potential on the plane, 0 at the goal and 1 on every boundary."""

    def value(self, x: float, y: float) -> float: ...

    def derivs(self, x: float, y: float) -> Derivs: ...


@dataclass(frozen=True, slots=True)
class Disk:
    x: float
    y: float
    r: float


class SphereWorldPotential:
    """φ = γ / (γ^κ + Π β_i)^{1/κ} on a disk room with disk obstacles.

    The disks are the configuration-space ones (already inflated by the robot
    radius); :class:`robotd.control.world.World` builds them.
    """

    __slots__ = ("room", "obstacles", "goal", "kappa", "_obs")

    def __init__(self, room: Disk, obstacles: list[Disk], goal: tuple[float, float], kappa: float):
        self.room = room
        self.obstacles = list(obstacles)
        self.goal = (float(goal[0]), float(goal[1]))
        self.kappa = float(kappa)
        self._obs = tuple((o.x, o.y, o.r * o.r) for o in self.obstacles)

    def beta(self, x: float, y: float) -> float:
        rm = self.room
        b = rm.r * rm.r - ((x - rm.x) ** 2 + (y - rm.y) ** 2)
        for ox, oy, r2 in self._obs:
            b *= (x - ox) ** 2 + (y - oy) ** 2 - r2
        return b

    def value(self, x: float, y: float) -> float:
        dx, dy = x - self.goal[0], y - self.goal[1]
        g = dx * dx + dy * dy
        d = g**self.kappa + self.beta(x, y)
        if d <= 0.0:
            return math.nan
        return g / d ** (1.0 / self.kappa)

    def derivs(self, x: float, y: float) -> Derivs:
        k = self.kappa
        dx, dy = x - self.goal[0], y - self.goal[1]
        gam = dx * dx + dy * dy
        gx, gy = 2.0 * dx, 2.0 * dy

        # β = Π β_i through its logarithmic derivative: with S = Σ∇β_i/β_i,
        # T = Σ∇β_i∇β_iᵀ/β_i² and U = Σ∇²β_i/β_i (each ∇²β_i is ±2I here),
        # ∇β = βS and ∇²β = β(SSᵀ − T + U·I). Valid wherever no β_i is 0,
        # i.e. everywhere off the boundaries, which is all the controller needs.
        rm = self.room
        ex, ey = x - rm.x, y - rm.y
        bi = rm.r * rm.r - (ex * ex + ey * ey)
        beta = bi
        ax, ay = -2.0 * ex / bi, -2.0 * ey / bi
        sx, sy = ax, ay
        txx, txy, tyy = ax * ax, ax * ay, ay * ay
        u = -2.0 / bi
        for ox, oy, r2 in self._obs:
            ex, ey = x - ox, y - oy
            bi = ex * ex + ey * ey - r2
            beta *= bi
            ax, ay = 2.0 * ex / bi, 2.0 * ey / bi
            sx += ax
            sy += ay
            txx += ax * ax
            txy += ax * ay
            tyy += ay * ay
            u += 2.0 / bi
        bx, by = beta * sx, beta * sy
        bxx = beta * (sx * sx - txx + u)
        bxy = beta * (sx * sy - txy)
        byy = beta * (sy * sy - tyy + u)

        gk1 = gam ** (k - 1.0)
        gk = gk1 * gam
        d = gk + beta
        if d <= 0.0:
            nan = math.nan
            return (nan, nan, nan, nan, nan, nan)
        # D = γ^κ + β
        dgx, dgy = k * gk1 * gx + bx, k * gk1 * gy + by
        c2 = k * (k - 1.0) * gam ** (k - 2.0) if gam > 0.0 else 0.0
        dxx = c2 * gx * gx + 2.0 * k * gk1 + bxx
        dxy = c2 * gx * gy + bxy
        dyy = c2 * gy * gy + 2.0 * k * gk1 + byy
        # w = D^{-1/κ}: ∇w = −w/(κD) ∇D,  ∇²w = w/(κD) [((1/κ)+1)/D ∇D∇Dᵀ − ∇²D]
        w = d ** (-1.0 / k)
        f = w / (k * d)
        wx, wy = -f * dgx, -f * dgy
        e = (1.0 / k + 1.0) / d
        wxx = f * (e * dgx * dgx - dxx)
        wxy = f * (e * dgx * dgy - dxy)
        wyy = f * (e * dgy * dgy - dyy)
        # φ = γ w
        phi = gam * w
        px = w * gx + gam * wx
        py = w * gy + gam * wy
        pxx = 2.0 * w + 2.0 * gx * wx + gam * wxx
        pxy = gx * wy + wx * gy + gam * wxy
        pyy = 2.0 * w + 2.0 * gy * wy + gam * wyy
        return (phi, px, py, pxx, pxy, pyy)
