"""Star worlds (spec §3): superellipse room and obstacles mapped onto a sphere world
by the Rimon–Koditschek translated scaling map h; φ̃ = φ ∘ h with exact derivatives
(second-order jets, robotd/jet.py).

Work in progress toward issue #3: the potential is complete and derivative-tested;
config entries, `robotd check`, `robotd field` and the S3 config are not wired yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from robotd.jet import Jet, compose
from robotd.navigation import Derivs, Disk, SphereWorldPotential


@dataclass(frozen=True, slots=True)
class Superellipse:
    """((x−x_c)/a)^{2n} + ((y−y_c)/b)^{2n} = 1; a circle is a = b = r, n = 1."""

    x: float
    y: float
    a: float
    b: float
    n: int = 1

    def level(self, X: Jet, Y: Jet) -> Jet:
        """((x−x_c)/a)^{2n} + ((y−y_c)/b)^{2n}: 1 on the boundary, 0 at the centre."""
        u = (X - self.x) * (1.0 / self.a)
        w = (Y - self.y) * (1.0 / self.b)
        return (u * u).ipow(self.n) + (w * w).ipow(self.n)

    def circumradius(self) -> float:
        """Largest distance from the centre to the boundary."""
        best = 0.0
        for k in range(721):
            t = math.pi * k / 1440  # first quadrant suffices by symmetry
            c, s = math.cos(t), math.sin(t)
            # radius along direction t: r^{2n} ((c/a)^{2n} + (s/b)^{2n}) = 1
            r = ((c / self.a) ** (2 * self.n) + (s / self.b) ** (2 * self.n)) ** (-1.0 / (2 * self.n))
            best = max(best, r)
        return best


class StarWorldPotential:
    """φ̃(q) = φ(h(q)) for a superellipse room with superellipse (or circle) obstacles."""

    def __init__(self, room: Superellipse, obstacles: list[Superellipse], goal: tuple[float, float], kappa: float,
                 lam: float = 10.0, rho0: float | None = None, rhos: list[float] | None = None):
        self.room = room
        self.obstacles = list(obstacles)
        self.goal = (float(goal[0]), float(goal[1]))
        self.lam = float(lam)
        self.rho0 = rho0 if rho0 is not None else room.circumradius()
        # a circle keeps its own disk; a superellipse obstacle gets its inscribed one
        self.rhos = rhos if rhos is not None else [min(o.a, o.b) for o in obstacles]
        self.model = SphereWorldPotential(
            Disk(room.x, room.y, self.rho0),
            [Disk(o.x, o.y, r) for o, r in zip(self.obstacles, self.rhos)],
            self.goal,
            kappa,
        )

    def h(self, X: Jet, Y: Jet) -> tuple[Jet, Jet]:
        gx, gy = self.goal
        betas = [1.0 - self.room.level(X, Y)] + [o.level(X, Y) - 1.0 for o in self.obstacles]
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
