"""The separation monitor: the other robots of the room, judged apart from the field.

The field treats each peer as a moving disc (robotd/runtime/peers.py); this monitor does not trust
it, nor that the peer runs robotd at all. From the peers' last poses (the peer tracker's) and our
own pose and command it:

- ends the mission ``fault`` on **contact**: centre distance minus both footprints ≤ 0;
- **holds** the wheels while a peer is closer than ``room.separation_hold_m`` (centre distance
  minus both footprints, minus how far the peer may have moved since its pose — the tracker's
  growth) and the peer is closing on us (its estimated velocity towards us above ``CLOSING_MPS``):
  stopping is what we can do, and a peer that stops too cannot hit us;
- **refuses a command** (the wheels held this tick, like the last line) that closes on a peer
  inside that distance faster than the gap / ``CLOSE_IN_S`` (two robots passing side by side may
  still edge past each other, ever slower as the gap shrinks), or whose stopping arc
  (``L = |v|·(period + lag) + v²/(2·accel_max)``, as the last line's) would reach where the peer
  may be — unless the arc gets no nearer than we are. Moving away, or turning on the spot, is
  always allowed, so a held robot can back off.

A stale peer keeps its last pose with a growing margin, so a peer whose poses stop while it moves
on is held off where it may be, not where it was last seen.
"""

from __future__ import annotations

import math

from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end, hold
from robotd.runtime.monitors.last_line import arc_point
from robotd.runtime.peers import PeerState, PeerTracker

CLOSING_MPS = 0.02  # a closing speed below this is mocap noise (1 mm over a 0.1 s window is 0.01 m/s)
CLOSE_IN_S = 1.0  # inside the hold distance a command may close the gap no faster than gap / this
ARC_SAMPLES = 8  # points along the stopping arc checked against each peer


class Separation:
    def __init__(self, tracker: PeerTracker, accel_max: float, period_s: float, lag_s: float):
        self.tracker = tracker
        self.hold_m = tracker.p.separation_hold_m
        self.accel_max, self.horizon_s = accel_max, period_s + lag_s
        self.min_separation = math.inf  # smallest centre distance minus both footprints, from the poses
        self.holds = 0
        self.refused = 0
        self._noted: str | None = None  # the peer of the last hold / refusal noted (one event per run of them)

    def _grown(self, s: PeerState, tick: Tick, x: float, y: float) -> float:
        """Separation from where the peer may be now: its last pose less how far it may have moved."""
        return self.tracker.separation(s, x, y) - self.tracker.growth(s, tick.now)

    def _note(self, tick: Tick, pid: str, detail: str) -> None:
        if self._noted != pid:
            tick.note(detail)
        self._noted = pid

    def check(self, tick: Tick) -> Verdict | None:
        p = tick.pose
        if p is None:
            return None
        verdict = None
        for s in self.tracker.heard():
            sep = self.tracker.separation(s, p.x, p.y)
            self.min_separation = min(self.min_separation, sep)
            if sep <= 0.0:
                return end(State.FAULTED, "fault",
                           f"contact with peer {s.spec.id}: centres {math.hypot(s.x - p.x, s.y - p.y):.3f} m apart, "
                           f"footprints {self.tracker.p.own_radius_m:.3f} + {s.spec.radius_m:.3f} m")
            grown = self._grown(s, tick, p.x, p.y)
            if verdict is None and grown < self.hold_m:
                d = math.hypot(s.x - p.x, s.y - p.y)
                closing = (s.vx * (p.x - s.x) + s.vy * (p.y - s.y)) / d if d > 0 else 0.0
                if closing > CLOSING_MPS:
                    self.holds += 1
                    detail = (f"separation: peer {s.spec.id} {max(grown, 0.0):.3f} m away (less than "
                              f"room.separation_hold_m {self.hold_m:g}) and closing at {closing:.2f} m/s")
                    self._note(tick, s.spec.id, detail)
                    verdict = hold(detail)
        return verdict  # None: the command is judged next (``command`` forgets the noted peer when all is well)

    def stopping_length(self, v: float) -> float:
        return abs(v) * self.horizon_s + v * v / (2.0 * self.accel_max)

    def command(self, tick: Tick, v: float, w: float) -> Verdict | None:
        p = tick.pose
        if p is None or v == 0.0:
            return None
        length = self.stopping_length(v)
        sgn, kappa = math.copysign(1.0, v), w / v
        for s in self.tracker.heard():
            here = self._grown(s, tick, p.x, p.y)
            d = math.hypot(s.x - p.x, s.y - p.y)
            towards = v * ((s.x - p.x) * math.cos(p.theta) + (s.y - p.y) * math.sin(p.theta)) / d if d > 0 else 0.0
            why = None
            if here < self.hold_m and towards > max(CLOSING_MPS, here / CLOSE_IN_S):
                why = (f"closing at {towards:.2f} m/s on peer {s.spec.id} {max(here, 0.0):.3f} m away "
                       f"(room.separation_hold_m {self.hold_m:g})")
            elif here <= length:  # the stopping arc may reach the peer's disc: walk it
                grow = here - self.tracker.separation(s, p.x, p.y)  # −growth
                for k in range(1, ARC_SAMPLES + 1):
                    ax, ay = arc_point(p.x, p.y, p.theta, kappa, sgn * length * k / ARC_SAMPLES)
                    there = self.tracker.separation(s, ax, ay) + grow
                    if there <= 0.0 and there < here:
                        why = f"stopping from it would reach where peer {s.spec.id} may be"
                        break
            if why is not None:
                self.refused += 1
                detail = f"separation: command v {v:+.3f} m/s, ω {w:+.2f} rad/s refused — {why}"
                self._note(tick, s.spec.id, detail)
                return hold(detail)
        self._noted = None
        return None
