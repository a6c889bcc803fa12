"""Dipole reference field (spec §4, paper eqs. 3–4): F = −Γ(z)∇φ and its exact Jacobian.

The field lives in the goal frame G (goal at the origin, heading 0). The
potential is evaluated wherever it was built (world frame) and its gradient and
Hessian are rotated into G, so any potential — sphere world or star world — can
sit under the same dipole construction.

Conventions: sgn(0) = +1, so on the positive x-axis of G the field takes its
y ≥ 0 branch (Γ is discontinuous there by design, Lemma 3).

Early alignment (docs/math.md §6): the angle the dipole rotates by is taken of the
dilated point (x, m·y), ψ = atan2(m y, x), m = μ away from the goal and fading to 1
inside r_c. μ = 1 is the paper's field; μ > 1 bends the integral curves from circles
y ∝ x² towards y ∝ |x|^(1+μ), so the robot joins the goal's x-axis early and its heading
reference settles sooner. Only the rotation angle changes, never |F|: F still vanishes
exactly where ∇φ does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotd.control.navigation import Potential


@dataclass(frozen=True, slots=True)
class FieldSample:
    """The reference field at one goal-frame point. Matrices are row-major 2×2 tuples."""

    phi: float
    s_d: float
    z: float
    grad: tuple[float, float]  # ∇φ in G
    F: tuple[float, float]
    DF: tuple[float, float, float, float]  # (∂Fx/∂x, ∂Fx/∂y, ∂Fy/∂x, ∂Fy/∂y)

    @property
    def theta_d(self) -> float:
        return math.atan2(self.F[1], self.F[0])


def dipole_angle(qx: float, qy: float, mu: float, rc: float = 0.0) -> tuple[float, float, float]:
    """ψ = atan2(m(r)·y, x) at goal-frame q, with ∂ψ/∂x and ∂ψ/∂y (0 at q = 0, where ψ has none).

    m(r) = 1 + (μ − 1) r²/(r² + r_c²): the dilation μ away from the goal, fading to 1 (the paper's
    circles, half as sensitive to position noise) inside r_c; r_c = 0 dilates all the way in.
    This one function is the whole of the dilation: z = s_d ψ + π sgn(y)(1 − s_d).
    """
    r2 = qx * qx + qy * qy
    if rc > 0.0 and mu != 1.0:
        e = r2 + rc * rc
        m = 1.0 + (mu - 1.0) * r2 / e
        k = 2.0 * (mu - 1.0) * rc * rc / (e * e)  # ∇m = k·q
        mx, my = k * qx, k * qy
    else:
        m, mx, my = mu, 0.0, 0.0
    Y = m * qy
    d = qx * qx + Y * Y
    if d > 0.0:
        # ψ = atan2(Y, x) with ∇Y = y∇m + m e_y
        return math.atan2(Y, qx), (qx * qy * mx - Y) / d, qx * (qy * my + m) / d
    return math.atan2(Y, qx), 0.0, 0.0


def switch(phi: float, a: float) -> float:
    """s_d = exp(a − a/(1−φ)²): 1 at the goal, 0 on (and beyond) the boundaries."""
    if not phi < 1.0:
        return 0.0
    return math.exp(a - a / (1.0 - phi) ** 2)


class ReferenceField:
    """F and DF for a potential, a goal pose, the switch parameter ``a`` and the dilation μ with
    its fade-out radius r_c (μ = 1: the paper's field)."""

    __slots__ = ("potential", "gx", "gy", "gtheta", "a", "dilation", "dilation_radius", "_c", "_s")

    def __init__(self, potential: Potential, goal: tuple[float, float, float], a: float, dilation: float = 1.0,
                 dilation_radius: float = 0.0):
        if not dilation > 0.0:
            raise ValueError(f"dilation must be > 0, got {dilation!r}")
        if not dilation_radius >= 0.0:
            raise ValueError(f"dilation_radius must be ≥ 0, got {dilation_radius!r}")
        self.potential = potential
        self.gx, self.gy, self.gtheta = (float(v) for v in goal)
        self.a = float(a)
        self.dilation = float(dilation)
        self.dilation_radius = float(dilation_radius)
        self._c, self._s = math.cos(self.gtheta), math.sin(self.gtheta)

    # --- frames -----------------------------------------------------------------
    def to_goal(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.gx, y - self.gy
        return (self._c * dx + self._s * dy, -self._s * dx + self._c * dy)

    def to_world(self, qx: float, qy: float) -> tuple[float, float]:
        return (self.gx + self._c * qx - self._s * qy, self.gy + self._s * qx + self._c * qy)

    def vec_to_world(self, vx: float, vy: float) -> tuple[float, float]:
        return (self._c * vx - self._s * vy, self._s * vx + self._c * vy)

    # --- evaluation -------------------------------------------------------------
    def phi_g(self, qx: float, qy: float) -> float:
        return self.potential.value(*self.to_world(qx, qy))

    def s_d(self, qx: float, qy: float, a: float | None = None) -> float:
        return switch(self.phi_g(qx, qy), self.a if a is None else a)

    def sample(self, qx: float, qy: float) -> FieldSample:
        """Evaluate φ, s_d, z, F and DF at goal-frame point q = (qx, qy)."""
        c, s = self._c, self._s
        wx, wy = self.to_world(qx, qy)
        phi, px, py, pxx, pxy, pyy = self.potential.derivs(wx, wy)
        # rotate derivatives W → G: g_G = Rᵀ g_W, H_G = Rᵀ H_W R
        gx = c * px + s * py
        gy = -s * px + c * py
        hxx = c * c * pxx + 2.0 * c * s * pxy + s * s * pyy
        hyy = s * s * pxx - 2.0 * c * s * pxy + c * c * pyy
        hxy = (c * c - s * s) * pxy + c * s * (pyy - pxx)

        a = self.a
        if phi < 1.0:
            sd = math.exp(a - a / (1.0 - phi) ** 2)
            dsd = sd * (-2.0 * a / (1.0 - phi) ** 3)  # ds_d/dφ
        else:
            sd = dsd = 0.0
        sx, sy = dsd * gx, dsd * gy
        sgn = 1.0 if qy >= 0.0 else -1.0
        th, tx, ty = dipole_angle(qx, qy, self.dilation, self.dilation_radius)
        z = sd * th + math.pi * sgn * (1.0 - sd)
        k = th - math.pi * sgn
        zx = k * sx + sd * tx
        zy = k * sy + sd * ty
        # −Γ(z) is the rotation R(z), so F = R(z)∇φ and
        # DF = R(z)∇²φ + (R'(z)∇φ)∇zᵀ with R'(z)∇φ = (−F_y, F_x).
        cz, sz = math.cos(z), math.sin(z)
        fx = cz * gx - sz * gy
        fy = sz * gx + cz * gy
        dxx = cz * hxx - sz * hxy - fy * zx
        dxy = cz * hxy - sz * hyy - fy * zy
        dyx = sz * hxx + cz * hxy + fx * zx
        dyy = sz * hxy + cz * hyy + fx * zy
        return FieldSample(phi, sd, z, (gx, gy), (fx, fy), (dxx, dxy, dyx, dyy))


def on_grid(f, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Evaluate a scalar ``f(x, y)`` over a meshgrid (for plots and checks, not the loop)."""
    X, Y = np.meshgrid(xs, ys)
    out = np.empty(X.shape)
    for idx in np.ndindex(X.shape):
        out[idx] = f(float(X[idx]), float(Y[idx]))
    return out
