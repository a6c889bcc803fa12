"""Tracking controller (spec §5, paper eq. 5) and its hybrid reverse variant (eq. 6).

The controller is pure: a pose and a time in, a command out. It never touches
hardware and never reads a clock; the caller passes ``t`` so the hybrid guard
can be tested on a simulated clock.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass

from robotd.control.angles import wrap
from robotd.control.envelope import Envelope
from robotd.control.field import FieldSample, ReferenceField, switch
from robotd.control.peers import PassRule, PeerDisc, clearance_with_peers, field_discs, with_peers


@dataclass(frozen=True, slots=True)
class ControllerParams:
    k1: float = 1.0
    k2: float = 10.0
    omega_max: float = 20.0  # rad/s; bounds the feed-forward at saddles and near the goal
    arrive_position_m: float = 0.02
    arrive_heading_rad: float = math.radians(3.0)
    # Arrival (see ArrivalRule): the mean errors over arrive_window_s inside margin × tolerance, or
    # inside the tolerance for arrive_settle_s — a mission ends with margin, not at the edge.
    arrive_margin: float = 1.0  # 1: the tolerance is the target (the paper reproductions); the lab configs use 0.5
    arrive_window_s: float = 0.1
    arrive_settle_s: float = 2.0  # < the stall window: creeping inside the tolerance ends arrived
    arrive_coast_s: float = 0.0  # the drive's spin-down: heading judged at rest, not at the stop
    # Final approach (FinalApproach): within this distance of the goal (0: never) the robot stops
    # following the field's heading reference — singular at the goal (paper §6), where position
    # noise of σ swings it by ~2σ/r rad — and drives along the goal's x-axis, heading locked on.
    final_radius_m: float = 0.0
    # its gain (1/s): low enough to stay well damped behind an actuator lag τ (critical at 1/(4τ))
    final_gain: float = 2.0
    hybrid: bool = False
    a_prime: float = 10.0  # switch parameter of the reverse region, a′ ≫ a
    epsilon: float = 0.05
    delta_s: float = 0.5


@dataclass(frozen=True, slots=True)
class Command:
    v: float
    omega: float
    sigma: int
    theta_d: float  # goal frame
    heading_error: float  # wrap(θ_G − θ_d)
    arrived: bool
    sample: FieldSample | None


class ReverseGuard:
    """Definition 1 as a state machine: σ starts at −1 inside the reverse region R,
    and flips +1 → −1 once the robot has stayed in R for δ seconds. Never flips back."""

    __slots__ = ("delta", "sigma", "entered_at", "flipped_at")

    def __init__(self, delta: float, start_in_region: bool):
        self.delta = float(delta)
        self.sigma = -1 if start_in_region else 1
        self.entered_at: float | None = None
        self.flipped_at: float | None = None

    def update(self, t: float, in_region: bool) -> int:
        if self.sigma < 0:
            return self.sigma
        if not in_region:
            self.entered_at = None
        elif self.entered_at is None:
            self.entered_at = t
        elif t - self.entered_at >= self.delta:
            self.sigma = -1
            self.flipped_at = t
        return self.sigma


class ArrivalRule:
    """When a mission has arrived, judged on the errors averaged over a short window (a single
    noisy mocap frame must not end it) against two boxes: the *target*, margin × the tolerance,
    ends the mission at once; the *tolerance* itself ends it only once the robot has stayed inside
    for ``settle_s`` (it is creeping and will not reach the target soon). The heading judged is the
    one the robot will come to rest at: the error plus the commanded turn rate × ``coast_s`` (the
    drive's spin-down after the stop). Either way the mission ends inside the tolerance with
    margin, not on the first sample that touches its edge.

    ``final`` says the robot is in its final approach: the mean distance came within
    ``final_radius_m`` and has not left twice that since.
    Times must increase; a repeated or earlier ``t`` starts a new window (a new run)."""

    __slots__ = ("p", "window", "inside_since", "final", "since")

    def __init__(self, params: ControllerParams):
        self.p = params
        self.window: collections.deque[tuple[float, float, float]] = collections.deque()
        self.inside_since: float | None = None
        self.final = False
        self.since: float | None = None  # first sample of this run: nothing is judged on less than a window

    def reset(self) -> None:
        self.window.clear()
        self.inside_since = None
        self.final = False
        self.since = None

    def update(self, t: float, r: float, th: float, omega: float) -> bool:
        p, w = self.p, self.window
        if w and t <= w[-1][0]:
            self.reset()
        if self.since is None:
            self.since = t
        w.append((t, r, th))
        while w[0][0] < t - p.arrive_window_s:
            w.popleft()
        if r > 2.0 * max(p.arrive_position_m, p.final_radius_m):  # far out: keeps the tick cheap
            self.inside_since = None
            self.final = False
            return False
        n = len(w)
        mr = sum(s[1] for s in w) / n
        mh = abs(sum(s[2] for s in w) / n + omega * p.arrive_coast_s)
        if mr <= p.final_radius_m:
            self.final = True
        elif mr > 2.0 * p.final_radius_m:
            self.final = False
        if mr > p.arrive_position_m or mh > p.arrive_heading_rad or t - self.since < p.arrive_window_s:
            self.inside_since = None
            return False
        if mr <= p.arrive_margin * p.arrive_position_m and mh <= p.arrive_margin * p.arrive_heading_rad:
            return True
        if self.inside_since is None:
            self.inside_since = t
        return t - self.inside_since >= p.arrive_settle_s


def final_approach(qx: float, qy: float, th: float, p: ControllerParams) -> tuple[float, float, float]:
    """(v, ω, heading reference) near the goal, in the goal frame: drive along the x-axis onto the
    goal (v = −g·qx, reversing after an overshoot, |v| ≤ k1 tanh r) with the heading held on the
    goal's. Only a lateral error beyond a dead zone (a quarter of the position target) tilts the
    heading back towards the axis, and less the less way there is left to correct it in (at qx = 0
    the goal heading wins: a robot cannot move sideways). The dipole field brings the robot in
    tangent to the axis, so the lateral error it arrives with is ~r²/2R, well inside the dead zone."""
    g, rf = p.final_gain, max(p.final_radius_m, 1e-9)
    vmax = p.k1 * math.tanh(math.hypot(qx, qy))
    v = max(-vmax, min(vmax, -g * qx))
    dz = 0.25 * p.arrive_margin * p.arrive_position_m
    ey = math.copysign(max(0.0, abs(qy) - dz), qy)
    ref = -math.copysign(1.0, v if v else 1.0) * math.atan(ey / rf) * min(1.0, abs(qx) / rf)
    w = max(-p.omega_max, min(p.omega_max, -g * wrap(th - ref)))
    return v, w, ref


class Controller:
    """Eq. 5 / eq. 6 around a reference field. One instance per mission."""

    def __init__(self, field: ReferenceField, params: ControllerParams, envelope: Envelope | None = None):
        self.field = field
        self.p = params
        # the braking envelope (envelope.py): None is the paper's law everywhere, the unlimited unicycle's
        self.envelope = envelope
        self.guard: ReverseGuard | None = None
        self.arrival = ArrivalRule(params)
        self._omega = 0.0  # last commanded turn rate (the arrival rule predicts the rest heading)
        # a room (robotd/control/peers.py): this robot's id for the priority rule, and the pass rule
        self.room_id = ""
        self.pass_rule: PassRule | None = None

    def in_room(self, robot_id: str, rule: PassRule | None) -> Controller:
        """Set the robot's id (the priority rule) and the pass rule used with ``compute(…, peers=…)``."""
        self.room_id, self.pass_rule = robot_id, rule
        return self

    def peer_field(self, x: float, y: float, peers: Sequence[PeerDisc]) -> ReferenceField:
        """This tick's field: the static world's with the peers' discs (pass rule applied, cut to
        hold neither the robot nor its goal) as further obstacles."""
        f = self.field
        discs = field_discs(x, y, f.gx, f.gy, self.room_id, peers, self.pass_rule)
        if not discs:
            return f
        return ReferenceField(with_peers(f.potential, discs), (f.gx, f.gy, f.gtheta), f.a, f.dilation,
                              f.dilation_radius)

    def in_reverse_region(self, qx: float, qy: float, phi: float | None = None,
                          field: ReferenceField | None = None) -> bool:
        """R = { q : x · s_d(q; a′) > ε } in the goal frame."""
        if qx <= 0.0:
            return False
        if phi is None:
            phi = (field or self.field).phi_g(qx, qy)
        return qx * switch(phi, self.p.a_prime) > self.p.epsilon

    def reset(self) -> None:
        self.guard = None
        self.arrival.reset()
        self._omega = 0.0

    def compute(self, x: float, y: float, theta: float, t: float,
                peers: Sequence[PeerDisc] | None = None) -> Command:
        """``peers``: the other robots' discs this tick (``discs_from_states``): obstacles of the
        field (``peer_field``) and, uncut, boundaries of the braking envelope's clearance."""
        p = self.p
        f = self.field if not peers else self.peer_field(x, y, peers)
        clear = None
        if peers and self.envelope is not None:
            clear = clearance_with_peers(self.envelope.clearance, peers)
        qx, qy = f.to_goal(x, y)
        th = wrap(theta - f.gtheta)
        r = math.hypot(qx, qy)
        if self.arrival.update(t, r, th, self._omega):
            self._omega = 0.0
            return Command(0.0, 0.0, self.guard.sigma if self.guard else 1, 0.0, th, True, None)
        if self.arrival.final:
            v, w, ref = final_approach(qx, qy, th, p)
            if self.envelope is not None:
                v = self.envelope.limit(x, y, theta, v, clear)
            self._omega = w
            return Command(v, w, self.guard.sigma if self.guard else 1, ref, wrap(th - ref), False, None)

        smp = f.sample(qx, qy)
        sigma = 1
        if p.hybrid:
            inside = self.in_reverse_region(qx, qy, smp.phi, f)
            if self.guard is None:
                self.guard = ReverseGuard(p.delta_s, inside)
            sigma = self.guard.update(t, inside)

        v = sigma * p.k1 * math.tanh(r)
        fx, fy = smp.F
        dxx, dxy, dyx, dyy = smp.DF
        theta_d = math.atan2(fy, fx)
        n2 = fx * fx + fy * fy
        ct, st = math.cos(th), math.sin(th)
        # θ̇_d along the motion q̇ = v(cos θ_G, sin θ_G); 0/0 at critical points of F.
        ff = (v / n2) * (fx * (dyx * ct + dyy * st) - fy * (dxx * ct + dxy * st)) if n2 > 1e-18 else 0.0
        err = wrap(th - theta_d)
        omega = -p.k2 * err + ff
        if abs(omega) > p.omega_max:
            # Scale v with ω so the commanded curvature survives the bound: clipping ω
            # alone lets the robot run on while it turns, and that is what grazes
            # obstacles when it starts pointed at one.
            k = p.omega_max / abs(omega)
            v *= k
            omega *= k
        if self.envelope is not None:
            v = self.envelope.limit(x, y, theta, v, clear)
        self._omega = omega
        return Command(v, omega, sigma, theta_d, err, False, smp)
