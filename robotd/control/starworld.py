"""Star worlds (spec §3): superellipse room and obstacles mapped onto a sphere world
by the Rimon–Koditschek translated scaling map h; φ̃ = φ ∘ h with exact derivatives
(second-order jets, robotd/control/jet.py).

λ (the σ_i switch) must suit the world's scale: β_i of a small, high-exponent
obstacle spans many decades across the room, and too small a λ lets σ_i stay near 1
far from obstacle i, folding h. :func:`choose_lambda` picks one that keeps h
orientation-preserving and inside the model world on a grid of free points.
"""

from __future__ import annotations

import math

from robotd.control.jet import Jet, compose
from robotd.control.navigation import Derivs, Disk, SphereWorldPotential
from robotd.control.shapes import Circle, Superellipse


class StarWorldPotential:
    """φ̃(q) = φ(h(q)) for a superellipse room with superellipse (or circle) obstacles."""

    def __init__(self, room: Superellipse | Circle, obstacles: list[Superellipse | Circle], goal: tuple[float, float],
                 kappa: float, lam: float = 10.0, rho0: float | None = None, rhos: list[float] | None = None):
        self.room = room.as_superellipse() if isinstance(room, Circle) else room
        self.obstacles = [o.as_superellipse() if isinstance(o, Circle) else o for o in obstacles]
        self.goal = (float(goal[0]), float(goal[1]))
        self.lam = float(lam)
        self.kappa = float(kappa)
        self.rho0 = rho0 if rho0 is not None else self.room.circumradius()
        # a circle keeps its own disk; a superellipse obstacle gets its inscribed one
        self.rhos = rhos if rhos is not None else [min(o.a, o.b) for o in self.obstacles]
        self.model = SphereWorldPotential(
            Disk(room.x, room.y, self.rho0),
            [Disk(o.x, o.y, r) for o, r in zip(self.obstacles, self.rhos)],  # noqa: B905
            self.goal,
            kappa,
        )

    def h(self, X: Jet, Y: Jet) -> tuple[Jet, Jet]:
        gx, gy = self.goal
        betas = [1.0 - self.room.level_jet(X, Y)] + [o.level_jet(X, Y) - 1.0 for o in self.obstacles]
        centres = [(self.room.x, self.room.y)] + [(o.x, o.y) for o in self.obstacles]
        rhos = [self.rho0] + self.rhos
        dxg, dyg = X - gx, Y - gy
        gam = dxg * dxg + dyg * dyg
        hx: Jet | float = 0.0
        hy: Jet | float = 0.0
        sig_sum: Jet | float = 0.0
        for i, (bi, (cx, cy), rho) in enumerate(zip(betas, centres, rhos)):
            bbar: Jet | float = 1.0
            for j, bj in enumerate(betas):
                if j != i:
                    bbar = bj * bbar
            gb = gam * bbar
            sig = gb / (gb + self.lam * bi)
            ex, ey = X - cx, Y - cy
            # √(1 ± β_i) is the superellipse level ((…)^{2n} + (…)^{2n}) for room and obstacles alike
            nu = (1.0 - bi if i == 0 else 1.0 + bi).sqrt() * rho / (ex * ex + ey * ey).sqrt()
            hx = hx + sig * (nu * ex + cx)
            hy = hy + sig * (nu * ey + cy)
            sig_sum = sig_sum + sig
        sd = 1.0 - sig_sum
        return sd * X + hx, sd * Y + hy

    def jet(self, x: float, y: float) -> Jet:
        X, Y = Jet.variables(x, y)
        hx, hy = self.h(X, Y)
        return compose(self.model.derivs(hx.v, hy.v), hx, hy)

    def derivs(self, x: float, y: float) -> Derivs:
        j = self.jet(x, y)
        return (j.v, j.x, j.y, j.xx, j.xy, j.yy)

    def value(self, x: float, y: float) -> float:
        X, Y = Jet(x), Jet(y)
        try:
            hx, hy = self.h(X, Y)
        except (ZeroDivisionError, ValueError):
            return math.nan
        return self.model.value(hx.v, hy.v)

    def det_dh(self, x: float, y: float) -> float:
        X, Y = Jet.variables(x, y)
        hx, hy = self.h(X, Y)
        return hx.x * hy.y - hx.y * hy.x


LAMBDA_CANDIDATES = tuple(10.0 ** (k / 2) for k in range(2, 31))  # 10, 31.6, 100, …, 1e15


def map_is_good(P: StarWorldPotential, points: list[tuple[float, float]]) -> tuple[bool, float]:
    """(h orientation-preserving and inside the model free space at every point, min det Dh)."""
    worst = math.inf
    for x, y in points:
        try:
            X, Y = Jet.variables(x, y)
            hx, hy = P.h(X, Y)
        except (ZeroDivisionError, ValueError):  # a shape's centre: h is not differentiable there
            continue
        det = hx.x * hy.y - hx.y * hy.x
        worst = min(worst, det)
        if not det > 0.0 or not P.model.beta(hx.v, hy.v) > 0.0:
            return False, worst
    return True, worst


def near_boundary_points(room, obstacles, delta: float, k: int = 64) -> list[tuple[float, float, float, float]]:
    """Points ``delta`` inside the free space from each boundary, with the unit direction
    towards that boundary: (x, y, ux, uy)."""
    out = []
    for shape, sign in [(room, 1.0)] + [(o, -1.0) for o in obstacles]:
        for bx, by in shape.boundary(k):
            bx, by = float(bx), float(by)
            e = 1e-6
            gx = (shape.level(bx + e, by) - shape.level(bx - e, by)) / (2 * e)
            gy = (shape.level(bx, by + e) - shape.level(bx, by - e)) / (2 * e)
            n = math.hypot(gx, gy)
            if n == 0:
                continue
            ux, uy = sign * gx / n, sign * gy / n  # towards the boundary from the free side
            out.append((bx - delta * ux, by - delta * uy, ux, uy))
    return out


def rises_to_boundaries(P, points: list[tuple[float, float, float, float]], in_free) -> tuple[bool, tuple | None]:
    """φ must increase towards every boundary near it; where it falls, the robot is drawn into
    the wall until the last millimetres (h stretched too thin there)."""
    for x, y, ux, uy in points:
        if not in_free(x, y):
            continue
        try:
            _, gx, gy, *_ = P.derivs(x, y)
        except (ZeroDivisionError, ValueError):
            continue
        if not gx * ux + gy * uy > 0.0:
            return False, (x, y)
    return True, None


def choose_lambda(make, points: list[tuple[float, float]], near=None, in_free=None) -> float | None:
    """The smallest λ in 10, 100, …, 1e15 for which ``make(λ)`` maps ``points`` well (and, given
    ``near`` boundary samples, φ rises towards every boundary)."""
    for lam in LAMBDA_CANDIDATES:
        P = make(lam)
        if map_is_good(P, points)[0] and (near is None or rises_to_boundaries(P, near, in_free)[0]):
            return lam
    return None
