"""Eq. 5 / eq. 6 over a batch of robots: the vectorised twin of :mod:`robotd.control.controller`.

Each robot of the batch has its own hybrid guard (Definition 1): σ and the time it entered
the reverse region are arrays, updated exactly as ``ReverseGuard.update`` does one robot.
Robots can leave the batch between ticks (:meth:`BatchController.keep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robotd.control.batch_angles import wrap
from robotd.control.batch_field import BatchField, switch
from robotd.control.controller import ControllerParams


@dataclass(slots=True)
class BatchCommand:
    v: np.ndarray
    omega: np.ndarray
    sigma: np.ndarray  # int8, ±1
    heading_error: np.ndarray  # wrap(θ_G − θ_d); wrap(θ_G) for robots that arrived
    arrived: np.ndarray  # bool


class BatchGuard:
    """``ReverseGuard`` for every robot: σ = −1 from the start inside R, or after δ seconds in R."""

    def __init__(self, delta: float, start_in_region: np.ndarray):
        self.delta = float(delta)
        self.sigma = np.where(start_in_region, -1, 1).astype(np.int8)
        self.entered_at = np.full(start_in_region.shape, np.nan)  # NaN: not in R (None in the scalar guard)

    def update(self, t: float, in_region: np.ndarray) -> np.ndarray:
        fwd = self.sigma > 0
        ent = self.entered_at
        first = fwd & in_region & np.isnan(ent)
        flip = fwd & in_region & ~first & (t - ent >= self.delta)
        self.entered_at = np.where(fwd & ~in_region, np.nan, np.where(first, t, ent))
        self.sigma = np.where(flip, -1, self.sigma).astype(np.int8)
        return self.sigma

    def keep(self, idx: np.ndarray) -> None:
        self.sigma, self.entered_at = self.sigma[idx], self.entered_at[idx]


class BatchController:
    """``Controller.compute`` for a batch of poses at one time ``t``."""

    def __init__(self, field: BatchField, params: ControllerParams):
        self.field = field
        self.p = params
        self.guard: BatchGuard | None = None

    def in_reverse_region(self, qx: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """R = { q : x · s_d(q; a′) > ε } in the goal frame."""
        return (qx > 0.0) & (qx * switch(phi, self.p.a_prime) > self.p.epsilon)

    def keep(self, idx: np.ndarray) -> None:
        """Keep only the robots at ``idx`` (the others left the batch)."""
        if self.guard is not None:
            self.guard.keep(idx)

    def compute(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, t: float) -> BatchCommand:
        p = self.p
        f = self.field
        qx, qy = f.to_goal(x, y)
        th = wrap(theta - f.gtheta)
        r = np.hypot(qx, qy)
        arrived = (r <= p.arrive_position_m) & (np.abs(th) <= p.arrive_heading_rad)

        smp = f.sample(qx, qy)
        if p.hybrid:
            inside = self.in_reverse_region(qx, smp.phi)
            if self.guard is None:
                self.guard = BatchGuard(p.delta_s, inside)
            # (robots arriving now leave the batch, so their guard state no longer matters)
            sigma = self.guard.update(t, inside)
        else:
            sigma = np.ones(x.shape, np.int8)

        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            v = sigma * p.k1 * np.tanh(r)
            fx, fy = smp.fx, smp.fy
            theta_d = np.arctan2(fy, fx)
            n2 = fx * fx + fy * fy
            ct, st = np.cos(th), np.sin(th)
            # θ̇_d along the motion q̇ = v(cos θ_G, sin θ_G); 0/0 at critical points of F.
            turn = fx * (smp.dyx * ct + smp.dyy * st) - fy * (smp.dxx * ct + smp.dxy * st)
            ff = np.where(n2 > 1e-18, (v / n2) * turn, 0.0)
            err = wrap(th - theta_d)
            omega = -p.k2 * err + ff
            aw = np.abs(omega)
            # the same curvature-keeping scale as the scalar controller (×1.0 elsewhere changes no bit)
            k = np.where(aw > p.omega_max, p.omega_max / aw, 1.0)
            v = v * k
            omega = omega * k
        if arrived.any():
            v = np.where(arrived, 0.0, v)
            omega = np.where(arrived, 0.0, omega)
            err = np.where(arrived, th, err)
        return BatchCommand(v, omega, sigma, err, arrived)
