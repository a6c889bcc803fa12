"""The reference field over a batch of points: the vectorised twin of
:mod:`robotd.control.navigation` (sphere-world φ), :mod:`robotd.control.starworld` (φ∘h) and
:mod:`robotd.control.field` (F and its exact Jacobian).

The scalar modules stay the reference and the daemon's path: per tick a plain-float evaluation
is an order of magnitude cheaper than numpy's per-call overhead. Here every value is an array
over the batch and each formula follows its scalar twin operation for operation
(tests/test_sweep_batch.py checks them against each other). The star-world map h itself is not
copied: ``StarWorldPotential.h`` is written against the jet interface and runs on
:class:`~robotd.control.batch_jet.BatchJet` unchanged.

Outside the free space the scalar code returns NaN (sphere world) or raises; here such points
give NaN, and the caller (the sweep) has already retired them as collisions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotd.control.batch_jet import BatchJet
from robotd.control.field import ReferenceField
from robotd.control.jet import compose
from robotd.control.navigation import SphereWorldPotential
from robotd.control.starworld import StarWorldPotential

Derivs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def sphere_derivs(P: SphereWorldPotential, x: np.ndarray, y: np.ndarray) -> Derivs:
    """(φ, φx, φy, φxx, φxy, φyy) of the sphere-world potential at every point (NaN where
    γ^κ + β ≤ 0), as ``SphereWorldPotential.derivs``."""
    k = P.kappa
    dx, dy = x - P.goal[0], y - P.goal[1]
    gam = dx * dx + dy * dy
    gx, gy = 2.0 * dx, 2.0 * dy
    rm = P.room
    ex, ey = x - rm.x, y - rm.y
    bi = rm.r * rm.r - (ex * ex + ey * ey)
    beta = bi
    ax, ay = -2.0 * ex / bi, -2.0 * ey / bi
    sx, sy = ax, ay
    txx, txy, tyy = ax * ax, ax * ay, ay * ay
    u = -2.0 / bi
    for ox, oy, r2 in P._obs:
        ex, ey = x - ox, y - oy
        bi = ex * ex + ey * ey - r2
        beta = beta * bi
        ax, ay = 2.0 * ex / bi, 2.0 * ey / bi
        sx = sx + ax
        sy = sy + ay
        txx = txx + ax * ax
        txy = txy + ax * ay
        tyy = tyy + ay * ay
        u = u + 2.0 / bi
    bx, by = beta * sx, beta * sy
    bxx = beta * (sx * sx - txx + u)
    bxy = beta * (sx * sy - txy)
    byy = beta * (sy * sy - tyy + u)

    gk1 = gam if k == 2.0 else gam ** (k - 1.0)  # the paper's κ = 2 skips a pow pass
    gk = gk1 * gam
    d = gk + beta
    dgx, dgy = k * gk1 * gx + bx, k * gk1 * gy + by
    c2 = np.where(gam > 0.0, k * (k - 1.0) * gam ** (k - 2.0), 0.0) if k != 2.0 else 2.0 * (gam > 0.0)
    dxx = c2 * gx * gx + 2.0 * k * gk1 + bxx
    dxy = c2 * gx * gy + bxy
    dyy = c2 * gy * gy + 2.0 * k * gk1 + byy
    d = np.where(d > 0.0, d, np.nan)  # the scalar code returns NaN for all six there
    w = d ** (-1.0 / k)
    f = w / (k * d)
    wx, wy = -f * dgx, -f * dgy
    e = (1.0 / k + 1.0) / d
    wxx = f * (e * dgx * dgx - dxx)
    wxy = f * (e * dgx * dgy - dxy)
    wyy = f * (e * dgy * dgy - dyy)
    phi = gam * w
    px = w * gx + gam * wx
    py = w * gy + gam * wy
    pxx = 2.0 * w + 2.0 * gx * wx + gam * wxx
    pxy = gx * wy + wx * gy + gam * wxy
    pyy = 2.0 * w + 2.0 * gy * wy + gam * wyy
    return (phi, px, py, pxx, pxy, pyy)


def star_derivs(P: StarWorldPotential, x: np.ndarray, y: np.ndarray) -> Derivs:
    """(φ̃, …) of the star-world potential: the scalar map h on batch jets, composed with the
    batch sphere-world derivatives of the model world (``StarWorldPotential.jet``)."""
    X, Y = BatchJet.variables(x, y)
    hx, hy = P.h(X, Y)
    j = compose(sphere_derivs(P.model, hx.v, hy.v), hx, hy)
    return (j.v, j.x, j.y, j.xx, j.xy, j.yy)


def potential_derivs(P, x: np.ndarray, y: np.ndarray) -> Derivs:
    """Batch derivatives of any potential robotd builds (``World.potential``), or of one that
    brings its own (``batch_derivs``: the room sweep's, with per-row goals and peers)."""
    own = getattr(P, "batch_derivs", None)
    if own is not None:
        return own(x, y)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if isinstance(P, SphereWorldPotential):
            return sphere_derivs(P, x, y)
        if isinstance(P, StarWorldPotential):
            return star_derivs(P, x, y)
    raise TypeError(f"no batch twin for the potential {type(P).__name__}")


def switch(phi: np.ndarray, a: float) -> np.ndarray:
    """s_d = exp(a − a/(1−φ)²), 0 where φ ≥ 1 or NaN (``robotd.control.field.switch``)."""
    inside = phi < 1.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(inside, np.exp(a - a / (1.0 - np.where(inside, phi, 0.0)) ** 2), 0.0)


def dipole_angle(qx: np.ndarray, qy: np.ndarray, mu: float, rc: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The twin of :func:`robotd.control.field.dipole_angle`: ψ = atan2(m(r)·y, x) with its
    gradient (0 at q = 0), m(r) = 1 + (μ − 1) r²/(r² + r_c²); μ = 1 is the paper's angle."""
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
    pos = d > 0.0
    ds = np.where(pos, d, 1.0)
    tx = np.where(pos, (qx * qy * mx - Y) / ds, 0.0)
    ty = np.where(pos, qx * (qy * my + m) / ds, 0.0)
    return np.arctan2(Y, qx), tx, ty


@dataclass(slots=True)
class BatchSample:
    """The reference field at a batch of goal-frame points (``FieldSample`` as arrays)."""

    phi: np.ndarray
    s_d: np.ndarray
    gx: np.ndarray  # ∇φ in G
    gy: np.ndarray
    fx: np.ndarray  # F
    fy: np.ndarray
    dxx: np.ndarray  # DF row-major: ∂Fx/∂x, ∂Fx/∂y, ∂Fy/∂x, ∂Fy/∂y
    dxy: np.ndarray
    dyx: np.ndarray
    dyy: np.ndarray


class BatchField:
    """F and DF of a :class:`~robotd.control.field.ReferenceField` at many points at once.

    The evaluation is split as the scalar ``sample`` is — φ's derivatives rotated into G, the
    switch, the dipole angle z and its gradient, then F = R(z)∇φ with its Jacobian — so an
    option added to the scalar field (say, a change to z) has one obvious place here too.
    """

    def __init__(self, field: ReferenceField):
        self.field = field
        self.potential = field.potential
        self.gx, self.gy, self.gtheta, self.a = field.gx, field.gy, field.gtheta, field.a
        self.dilation, self.dilation_radius = field.dilation, field.dilation_radius
        self._c, self._s = math.cos(self.gtheta), math.sin(self.gtheta)
        # goal heading 0: the rotations are the identity, and skipping them changes no bit
        # (the scalar code multiplies by 1 and adds products with 0)
        self._identity = self._c == 1.0 and self._s == 0.0

    def to_goal(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = x - self.gx, y - self.gy
        if self._identity:
            return dx, dy
        return (self._c * dx + self._s * dy, -self._s * dx + self._c * dy)

    def to_world(self, qx: np.ndarray, qy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._identity:
            return self.gx + qx, self.gy + qy
        return (self.gx + self._c * qx - self._s * qy, self.gy + self._s * qx + self._c * qy)

    def sample(self, qx: np.ndarray, qy: np.ndarray) -> BatchSample:
        c, s = self._c, self._s
        wx, wy = self.to_world(qx, qy)
        phi, px, py, pxx, pxy, pyy = potential_derivs(self.potential, wx, wy)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if self._identity:
                gx, gy, hxx, hyy, hxy = px, py, pxx, pyy, pxy
            else:
                gx = c * px + s * py
                gy = -s * px + c * py
                hxx = c * c * pxx + 2.0 * c * s * pxy + s * s * pyy
                hyy = s * s * pxx - 2.0 * c * s * pxy + c * c * pyy
                hxy = (c * c - s * s) * pxy + c * s * (pyy - pxx)

            a = self.a
            inside = phi < 1.0
            one_m = 1.0 - np.where(inside, phi, 0.0)
            sd = np.where(inside, np.exp(a - a / one_m**2), 0.0)
            dsd = sd * (-2.0 * a / one_m**3)  # ds_d/dφ (0 where s_d is)
            sx, sy = dsd * gx, dsd * gy
            sgn = np.where(qy >= 0.0, 1.0, -1.0)
            th, tx, ty = dipole_angle(qx, qy, self.dilation, self.dilation_radius)
            z = sd * th + math.pi * sgn * (1.0 - sd)
            k = th - math.pi * sgn
            zx = k * sx + sd * tx
            zy = k * sy + sd * ty
            cz, sz = np.cos(z), np.sin(z)
            fx = cz * gx - sz * gy
            fy = sz * gx + cz * gy
            dxx = cz * hxx - sz * hxy - fy * zx
            dxy = cz * hxy - sz * hyy - fy * zy
            dyx = sz * hxx + cz * hxy + fx * zx
            dyy = sz * hxy + cz * hyy + fx * zy
        return BatchSample(phi, sd, gx, gy, fx, fy, dxx, dxy, dyx, dyy)
