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

from robotd.control.jet import Jet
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
    """The discs the *field* uses this tick: the pass rule applied, then each cut so that it holds
    neither the robot nor its goal (the field is undefined inside a disc). A swap puts each goal
    where a peer stands: the cut disc lets the field aim at the goal while the peer leaves it, and
    the braking envelope, which sees the true discs (:func:`clearance_with_peers`), keeps the
    robots apart meanwhile."""
    out = []
    for d in discs:
        if rule is not None:
            d = pass_disc(x, y, gx, gy, d, not has_priority(self_id, d.id), rule)
        lim = min(math.hypot(x - d.x, y - d.y), math.hypot(gx - d.x, gy - d.y)) - gap_m
        if lim <= 0.0:
            continue  # the robot (or its goal) is at the peer's centre: no disc can exclude it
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


class PeerPotential:
    """A star-world potential (``StarWorldPotential``) with peer discs: φ̃ of the module docstring,
    exact derivatives through jets. (A sphere world needs none of this: :func:`with_peers` adds
    the discs to its obstacle list, the same formula.)"""

    __slots__ = ("base", "discs", "goal", "kappa", "_peers")

    def __init__(self, base, discs: Sequence[PeerDisc]):  # noqa: ANN001 — a StarWorldPotential
        self.base = base
        self.discs = tuple(discs)
        self.goal = base.goal
        self.kappa = base.kappa
        self._peers = tuple((d.x, d.y, d.radius) for d in self.discs)

    def _jet(self, X: Jet, Y: Jet) -> Jet:
        b = self.base
        hx, hy = b.h(X, Y)
        return peer_phi_jet(X, Y, hx, hy, self.goal, self.kappa, b.model.room, b.model.obstacles, self._peers)

    def derivs(self, x: float, y: float) -> Derivs:
        try:
            X, Y = Jet.variables(x, y)
            j = self._jet(X, Y)
        except (ZeroDivisionError, ValueError):
            nan = math.nan
            return (nan, nan, nan, nan, nan, nan)
        return (j.v, j.x, j.y, j.xx, j.xy, j.yy)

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
