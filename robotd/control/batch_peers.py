"""The peers over a batch of robots: the vectorised twin of :mod:`robotd.control.peers` for
`robotd sweep --room` (tests/test_room_sweep.py checks it against the scalar code).

Each row is one robot with its own goal and its own K peers: peer arrays are (rows, K). A disc the
scalar :func:`~robotd.control.peers.field_discs` drops (the robot or its goal at the peer's centre)
is a False in ``mask`` here, and its factor is 1.
"""

from __future__ import annotations

import copy

import numpy as np

from robotd.control.batch_jet import BatchJet
from robotd.control.navigation import SphereWorldPotential
from robotd.control.peers import NEAR_GOAL_M, PassRule

Arr = np.ndarray


def batch_field_discs(x: Arr, y: Arr, gx: Arr, gy: Arr, cx: Arr, cy: Arr, r: Arr, yields: Arr,
                      rule: PassRule | None, gap_m: float = 0.02) -> tuple[Arr, Arr, Arr, Arr]:
    """``field_discs`` for every row: (cx, cy, r, mask) of the discs the field uses."""
    X, Y, GX, GY = x[:, None], y[:, None], gx[:, None], gy[:, None]
    ocx, ocy, orr = cx, cy, r
    dg = np.hypot(GX - cx, GY - cy)
    covered = dg < r + gap_m  # the goal under the peer (see field_discs)
    on_goal = covered & (np.hypot(X - cx, Y - cy) >= r + NEAR_GOAL_M)  # left out of the field
    moved = covered & ~on_goal  # moved off the goal
    if moved.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            big = dg > 1e-9
            ux = np.where(big, (cx - GX) / dg, 1.0)
            uy = np.where(big, (cy - GY) / dg, 0.0)
        cx = np.where(moved, GX + ux * (r + gap_m), cx)
        cy = np.where(moved, GY + uy * (r + gap_m), cy)
        ocx, ocy = cx, cy
    with np.errstate(divide="ignore", invalid="ignore"):
        if rule is not None:
            dx, dy = cx - X, cy - Y
            d = np.hypot(dx, dy)
            ex, ey = GX - X, GY - Y
            e = np.hypot(ex, ey)
            valid = (d > 1e-9) & (e > 1e-9)
            ahead = np.where(valid, np.maximum(0.0, (dx * ex + dy * ey) / (d * e)), 0.0)
            s = rule.keep_right_m * ahead
            grow = np.where(yields, rule.yield_m, 0.0)
            nx, ny = np.where(valid, -dy / d, 0.0), np.where(valid, dx / d, 0.0)
            open_ = valid.copy()
            for _ in range(6):
                ccx, ccy, rr = cx + s * nx, cy + s * ny, r + s + grow
                need = rr + rule.gap_m
                fits = (np.hypot(X - ccx, Y - ccy) >= need) & (np.hypot(GX - ccx, GY - ccy) >= need)
                take = open_ & fits
                ocx, ocy, orr = np.where(take, ccx, ocx), np.where(take, ccy, ocy), np.where(take, rr, orr)
                open_ &= ~fits
                s, grow = 0.5 * s, 0.5 * grow
        lim = np.hypot(X - ocx, Y - ocy) - gap_m
    mask = (lim > 0.0) & ~on_goal
    return ocx, ocy, np.where(orr <= lim, orr, lim), mask


def _where(m: Arr, j: BatchJet, one: float) -> BatchJet:
    """j where m, else the constant ``one``."""
    return BatchJet(np.where(m, j.v, one), np.where(m, j.x, 0.0), np.where(m, j.y, 0.0), np.where(m, j.xx, 0.0),
                    np.where(m, j.xy, 0.0), np.where(m, j.yy, 0.0))


def _pow(u: BatchJet, p: float) -> BatchJet:
    if p == 2.0:
        return u * u
    v = u.v
    with np.errstate(divide="ignore", invalid="ignore"):
        return u.chain(v**p, p * v ** (p - 1.0), np.where(v > 0.0, p * (p - 1.0) * v ** (p - 2.0), 0.0))


def batch_peer_derivs(P, x: Arr, y: Arr, gx: Arr, gy: Arr, cx: Arr, cy: Arr, r: Arr, mask: Arr):  # noqa: ANN001, ANN201
    """(φ̃, φ̃x, φ̃y, φ̃xx, φ̃xy, φ̃yy) of ``peers.peer_phi_jet`` per row: the static potential ``P``
    (sphere or star world, its goal replaced by the rows' goals) with each row's peer discs."""
    X, Y = BatchJet.variables(x, y)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if isinstance(P, SphereWorldPotential):
            hx, hy, room, obstacles = X, Y, P.room, P.obstacles
        else:
            Q = copy.copy(P)
            Q.goal = (gx, gy)  # h's switches σ_i use the goal: each row its own
            hx, hy = Q.h(X, Y)
            room, obstacles = P.model.room, P.model.obstacles
        ex, ey = hx - gx, hy - gy
        gam = ex * ex + ey * ey
        ax, ay = hx - room.x, hy - room.y
        beta = (ax * ax + ay * ay) * -1.0 + room.r * room.r
        for o in obstacles:
            ax, ay = hx - o.x, hy - o.y
            beta = beta * (ax * ax + ay * ay - o.r * o.r)
        for k in range(cx.shape[1]):
            ax, ay = X - cx[:, k], Y - cy[:, k]
            beta = beta * _where(mask[:, k], ax * ax + ay * ay - r[:, k] * r[:, k], 1.0)
        kappa = P.kappa
        d = _pow(gam, kappa) + beta
        d = BatchJet(np.where(d.v > 0.0, d.v, np.nan), d.x, d.y, d.xx, d.xy, d.yy)
        j = gam * _pow(d, -1.0 / kappa)
    return (j.v, j.x, j.y, j.xx, j.xy, j.yy)
