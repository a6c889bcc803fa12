"""Other robots in the room as moving disc obstacles (docs/math.md §9, issue #29).

A peer is a disc in the plane of the robot's *centre* (configuration space): its radius already
holds both footprints and a margin, and for a peer whose poses have stopped arriving a stale margin
that grows with the pose's age. The discs change every tick; the static world (and its star-to-sphere
map h, which is costly to choose) does not. So the peers enter the navigation function as extra
sphere-obstacle factors in the *real* plane, multiplied into the model world's obstacle function:

    φ̃(q) = γ(h(q)) / (γ(h(q))^κ + β_model(h(q)) · Π_p β_p(q))^{1/κ},   β_p(q) = |q − c_p|² − r_p²

In a sphere world h is the identity and this *is* the Koditschek–Rimon navigation function of the
world with the peers added as obstacles (a navigation function for κ above a bound that grows with
the number of obstacles). In a star world it is 1 on every static boundary and on every peer's
circle, 0 only at the goal, smooth and < 1 in the free space; that it has no other minimum is not
proven (h is not fitted to the discs) — the room sweep counts robots that stop elsewhere.

Everything here is pure (no clock: the caller passes ``now``) and imports nothing of robotd outside
``robotd.control``; the daemon's peer tracker and ``robotd sim`` / ``sweep`` on a room call the same
functions (:func:`discs_from_states`, :func:`field_discs`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from robotd.control.jet import Jet, compose
from robotd.control.navigation import Derivs, Disk, SphereWorldPotential

__all__ = [
    "PassRule", "PeerDisc", "PeerPotential", "PeerState", "StaleGrowth", "clearance_with_peers",
    "disc_containing", "discs_from_states", "field_discs", "has_priority", "pass_disc", "peer_clearance",
    "with_peers",
]


@dataclass(frozen=True, slots=True)
class PeerDisc:
    """A peer as the field sees it: centre and radius in the robot-centre plane (both footprints
    + margin (+ stale growth) already added); ``id`` names the peer in reasons."""

    x: float
    y: float
    radius: float
    id: str = ""


@dataclass(frozen=True, slots=True)
class PeerState:
    """The last accepted pose of a peer: where, when (the caller's clock), how fast it was moving
    (m/s, from its last poses) and its own footprint radius."""

    id: str
    x: float
    y: float
    t: float
    speed: float
    radius: float


@dataclass(frozen=True, slots=True)
class StaleGrowth:
    """The stale margin: ``min(cap_m, age × max(last speed, speed_floor_mps))``, age = now − the
    peer's last pose. Applied from age 0 (a fresh 100 Hz pose adds ~1 mm); the floor covers a
    peer that was standing still when its poses stopped and has since started to move."""

    speed_floor_mps: float = 0.2
    cap_m: float = 1.0

    def margin(self, age: float, speed: float) -> float:
        return min(self.cap_m, max(0.0, age) * max(speed, self.speed_floor_mps))


def discs_from_states(states: Sequence[PeerState], now: float, own_radius: float, margin_m: float,
                      growth: StaleGrowth) -> list[PeerDisc]:
    """The discs of the peers at time ``now``: each at its last pose, radius = own footprint + the
    peer's + ``margin_m`` + the stale margin of its age. The one function the daemon's tracker and
    the room simulator both call."""
    return [PeerDisc(s.x, s.y, own_radius + s.radius + margin_m + growth.margin(now - s.t, s.speed), s.id)
            for s in states]


def disc_containing(discs: Sequence[PeerDisc], x: float, y: float) -> PeerDisc | None:
    """The first disc that holds (x, y) (on or inside its circle), or None."""
    for d in discs:
        if (x - d.x) ** 2 + (y - d.y) ** 2 <= d.radius * d.radius:
            return d
    return None


def peer_clearance(discs: Sequence[PeerDisc], x: float, y: float) -> float:
    """Distance from the robot centre to the nearest disc's circle (< 0 inside one); +inf for none."""
    c = math.inf
    for d in discs:
        c = min(c, math.hypot(x - d.x, y - d.y) - d.radius)
    return c


def clearance_with_peers(clearance: Callable[[float, float], float],
                         discs: Sequence[PeerDisc]) -> Callable[[float, float], float]:
    """The world's clearance (``World.clearance``) with the peers' discs as further boundaries:
    still an exact distance bound, so the braking envelope's sphere tracing stays sound."""
    if not discs:
        return clearance

    def clear(x: float, y: float) -> float:
        return min(clearance(x, y), peer_clearance(discs, x, y))

    return clear


NEAR_GOAL_M = 0.3  # a peer standing on the goal is left out of the field until the robot is this near its circle


# --- the priority / pass rule ------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class PassRule:
    """How a robot sees a peer ahead of it, so two robots that must pass do not meet head-on at a
    saddle (docs/math.md §9.3):

    * **keep right** (both robots): a peer lying towards the robot's goal is seen shifted by
      ``s = keep_right_m × ahead`` to the robot's left (ahead = cosine between the direction to
      the peer and to the goal, clipped at 0) and grown by ``s`` — a disc that still holds the
      true one — so the field passes it on the right; the peer, doing the same, passes on its right.
    * **yield** (the robot without priority, ``room.priority: id``: the smaller id has priority)
      grows the other's disc by ``yield_m`` more, so it gives way where there is no room for both.

    Neither shift nor growth ever covers the robot itself or its goal: they are cut to keep
    ``gap_m`` between the robot (or goal) and the circle."""

    keep_right_m: float = 0.25
    yield_m: float = 0.1
    gap_m: float = 0.02


def has_priority(self_id: str, peer_id: str) -> bool:
    """``room.priority: id`` — the robot whose id sorts first has priority (never both, never neither)."""
    return self_id < peer_id


def _fits(cx: float, cy: float, r: float, pts: Sequence[tuple[float, float]], gap: float) -> bool:
    return all(math.hypot(px - cx, py - cy) >= r + gap for px, py in pts)


def pass_disc(x: float, y: float, gx: float, gy: float, disc: PeerDisc, yields: bool, rule: PassRule) -> PeerDisc:
    """The disc the field of a robot at (x, y) bound for (gx, gy) uses for ``disc`` (see PassRule).
    Always holds ``disc``; the grown part is dropped (halved until it fits) where it would reach
    the robot or its goal."""
    dx, dy = disc.x - x, disc.y - y
    d = math.hypot(dx, dy)
    ex, ey = gx - x, gy - y
    e = math.hypot(ex, ey)
    if d <= 1e-9 or e <= 1e-9:  # on the peer's centre or at the goal: no direction to pass in
        return disc
    ahead = max(0.0, (dx * ex + dy * ey) / (d * e))
    s = rule.keep_right_m * ahead
    grow = rule.yield_m if yields else 0.0
    nx, ny = -dy / d, dx / d  # the robot's left, seen along the line to the peer
    pts = ((x, y), (gx, gy))
    for _ in range(6):
        cx, cy, r = disc.x + s * nx, disc.y + s * ny, disc.radius + s + grow
        if _fits(cx, cy, r, pts, rule.gap_m):
            return PeerDisc(cx, cy, r, disc.id)
        s, grow = 0.5 * s, 0.5 * grow
    return disc


def field_discs(x: float, y: float, gx: float, gy: float, self_id: str, discs: Sequence[PeerDisc],
                rule: PassRule | None, gap_m: float = 0.02) -> list[PeerDisc]:
    """The discs the *field* uses this tick: the pass rule applied, then each cut so that it does
    not hold the robot (the field is undefined inside a disc). A peer standing on the robot's goal
    (a swap starts so) is left out of the field: the field aims at the goal while the peer leaves
    it, and the braking envelope, which sees the true discs (:func:`clearance_with_peers`), stops
    the robot at the peer's circle meanwhile — until the robot comes within NEAR_GOAL_M of that
    circle: then the disc is moved off the goal (just) and kept, so that two robots each standing
    before the other's goal pass round each other by the pass rule instead of waiting face to face.
    (A disc cut to exclude the goal would put a tiny obstacle by the goal, where β must not vanish:
    φ → 1 around the goal.)"""
    out = []
    for d in discs:
        dg = math.hypot(gx - d.x, gy - d.y)
        if dg < d.radius + gap_m:  # the goal is under the peer
            if math.hypot(x - d.x, y - d.y) >= d.radius + NEAR_GOAL_M:
                continue  # far yet: aim at the goal; the envelope stops the robot at the disc
            # close: the peer stays an obstacle, moved off the goal, so that the two pass round each other
            ux, uy = ((d.x - gx) / dg, (d.y - gy) / dg) if dg > 1e-9 else (1.0, 0.0)
            d = PeerDisc(gx + ux * (d.radius + gap_m), gy + uy * (d.radius + gap_m), d.radius, d.id)
        if rule is not None:
            d = pass_disc(x, y, gx, gy, d, not has_priority(self_id, d.id), rule)
        lim = math.hypot(x - d.x, y - d.y) - gap_m
        if lim <= 0.0:
            continue  # the robot is at the peer's centre: no disc can exclude it
        out.append(d if d.radius <= lim else PeerDisc(d.x, d.y, lim, d.id))
    return out


# --- the potential with peers -------------------------------------------------------------------

def jet_pow(u, p: float):  # noqa: ANN001, ANN201 — a Jet or a BatchJet
    """u**p on a jet; at u = 0 (γ at the goal) the derivatives are taken as their limits for p ≥ 1
    (0 for the first, 2 for p = 2's second, as the sphere-world code does)."""
    import numpy as np

    v = u.v
    if p == 2.0:
        return u * u
    if p == 1.0:
        return u
    if not isinstance(v, np.ndarray) and not v > 0.0 and p < 0.0:
        raise ValueError("a negative power of a non-positive number: outside the free space")

    with np.errstate(divide="ignore", invalid="ignore"):
        f = v**p
        d1 = p * v ** (p - 1.0)
        d2 = np.where(v > 0.0, p * (p - 1.0) * v ** (p - 2.0), 0.0) if isinstance(v, np.ndarray) else (
            p * (p - 1.0) * v ** (p - 2.0) if v > 0.0 else 0.0)
    return u.chain(f, d1, d2)


def peer_phi_jet(X, Y, hx, hy, goal, kappa: float, room: Disk, obstacles: Sequence[Disk],  # noqa: ANN001, ANN201
                 peers: Sequence[tuple]):
    """φ̃ as a jet (scalar ``Jet`` or ``BatchJet``): ``hx, hy`` the model-world point h(q) as jets
    of q = (X, Y); ``peers`` (cx, cy, r) in the real plane (floats or per-row arrays)."""
    ex, ey = hx - goal[0], hy - goal[1]
    gam = ex * ex + ey * ey
    ax, ay = hx - room.x, hy - room.y
    beta = (ax * ax + ay * ay) * -1.0 + room.r * room.r
    for o in obstacles:
        ax, ay = hx - o.x, hy - o.y
        beta = beta * (ax * ax + ay * ay - o.r * o.r)
    for cx, cy, r in peers:
        ax, ay = X - cx, Y - cy
        beta = beta * (ax * ax + ay * ay - r * r)
    d = jet_pow(gam, kappa) + beta
    return gam * jet_pow(d, -1.0 / kappa)


def _product(a: Derivs, b: Derivs) -> Derivs:
    """(value, ∂x, ∂y, ∂xx, ∂xy, ∂yy) of a·b."""
    av, ax, ay, axx, axy, ayy = a
    bv, bx, by, bxx, bxy, byy = b
    return (av * bv, ax * bv + av * bx, ay * bv + av * by, axx * bv + 2.0 * ax * bx + av * bxx,
            axy * bv + ax * by + ay * bx + av * bxy, ayy * bv + 2.0 * ay * by + av * byy)


def _chain(a: Derivs, f: float, d1: float, d2: float) -> Derivs:
    """g(a) from g = f, g' = d1, g'' = d2 at a's value."""
    _, x, y, xx, xy, yy = a
    return (f, d1 * x, d1 * y, d2 * x * x + d1 * xx, d2 * x * y + d1 * xy, d2 * y * y + d1 * yy)


def disc_product(x: float, y: float, discs: Sequence[tuple[float, float, float]],
                 first: tuple[float, float, float] | None = None) -> Derivs:
    """Π β_i with its derivatives at (x, y): β_i = |q − c_i|² − r_i² (and, with ``first``, the room
    factor r² − |q − c|² in front), by the logarithmic derivative as in SphereWorldPotential.derivs."""
    beta, sx, sy, txx, txy, tyy, u = 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if first is not None:
        cx, cy, r = first
        ex, ey = x - cx, y - cy
        bi = r * r - (ex * ex + ey * ey)
        beta = bi
        ax, ay = -2.0 * ex / bi, -2.0 * ey / bi
        sx, sy, txx, txy, tyy, u = ax, ay, ax * ax, ax * ay, ay * ay, -2.0 / bi
    for cx, cy, r in discs:
        ex, ey = x - cx, y - cy
        bi = ex * ex + ey * ey - r * r
        beta *= bi
        ax, ay = 2.0 * ex / bi, 2.0 * ey / bi
        sx += ax
        sy += ay
        txx += ax * ax
        txy += ax * ay
        tyy += ay * ay
        u += 2.0 / bi
    return (beta, beta * sx, beta * sy, beta * (sx * sx - txx + u), beta * (sx * sy - txy), beta * (sy * sy - tyy + u))


class PeerPotential:
    """A star-world potential (``StarWorldPotential``) with peer discs: φ̃ of the module docstring,
    exact derivatives through jets. (A sphere world needs none of this: :func:`with_peers` adds
    the discs to its obstacle list, the same formula.)"""

    __slots__ = ("base", "discs", "goal", "kappa", "_peers", "_model_obs")

    def __init__(self, base, discs: Sequence[PeerDisc]):  # noqa: ANN001 — a StarWorldPotential
        self.base = base
        self.discs = tuple(discs)
        self.goal = base.goal
        self.kappa = base.kappa
        self._peers = tuple((d.x, d.y, d.radius) for d in self.discs)
        self._model_obs = tuple((o.x, o.y, o.r) for o in base.model.obstacles)

    def _jet(self, X: Jet, Y: Jet) -> Jet:
        b = self.base
        hx, hy = b.h(X, Y)
        return peer_phi_jet(X, Y, hx, hy, self.goal, self.kappa, b.model.room, b.model.obstacles, self._peers)

    def derivs(self, x: float, y: float) -> Derivs:
        """φ̃'s derivatives in plain floats (the tick's path): γ∘h and β_model∘h composed with h's
        jets, the peers' product by its logarithmic derivative, then D = γ^κ + β·B, φ̃ = γ·D^(−1/κ).
        Equal to ``_jet`` (peer_phi_jet) to rounding (tests/test_room_peers.py)."""
        nan = math.nan
        b = self.base
        k = self.kappa
        try:
            X, Y = Jet.variables(x, y)
            hx, hy = b.h(X, Y)
            u, v = hx.v, hy.v
            gx0, gy0 = self.goal
            du, dv = u - gx0, v - gy0
            gam = compose((du * du + dv * dv, 2.0 * du, 2.0 * dv, 2.0, 0.0, 2.0), hx, hy)
            rm = b.model.room
            bm = compose(disc_product(u, v, self._model_obs, first=(rm.x, rm.y, rm.r)), hx, hy)
            tot = _product((bm.v, bm.x, bm.y, bm.xx, bm.xy, bm.yy), disc_product(x, y, self._peers))
            g = gam.v
            G = (g, gam.x, gam.y, gam.xx, gam.xy, gam.yy)
            gk = _chain(G, g**k, k * g ** (k - 1.0), k * (k - 1.0) * g ** (k - 2.0) if g > 0.0 else 0.0)
            D = tuple(p + q for p, q in zip(gk, tot))
            d = D[0]
            if not d > 0.0:
                return (nan, nan, nan, nan, nan, nan)
            w = _chain(D, d ** (-1.0 / k), (-1.0 / k) * d ** (-1.0 / k - 1.0),
                       (-1.0 / k) * (-1.0 / k - 1.0) * d ** (-1.0 / k - 2.0))
            return _product(G, w)
        except (ZeroDivisionError, ValueError):
            return (nan, nan, nan, nan, nan, nan)

    def value(self, x: float, y: float) -> float:
        try:
            v = self._jet(Jet(x), Jet(y)).v
        except (ZeroDivisionError, ValueError):
            return math.nan
        return v if isinstance(v, float) else math.nan  # a complex power: outside the free space


def with_peers(potential, discs: Sequence[PeerDisc]):  # noqa: ANN001, ANN201 — a Potential
    """The potential of ``potential``'s world with ``discs`` as further obstacles (a new object;
    the static one is untouched). No discs: the static potential itself."""
    if not discs:
        return potential
    if isinstance(potential, SphereWorldPotential):
        return SphereWorldPotential(potential.room, potential.obstacles + [Disk(d.x, d.y, d.radius) for d in discs],
                                    potential.goal, potential.kappa)
    return PeerPotential(getattr(potential, "base", potential), discs)
