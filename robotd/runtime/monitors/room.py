"""The room's rules that are not about distance: a peer never heard, a goal a peer stands on, and
a stall next to a peer (``blocked``, naming it).

- A peer never heard is not assumed absent. ``room.unknown_peer: hold`` (the default) holds the
  wheels until its first pose arrives, saying whom it waits for; ``refuse`` ends the mission
  ``refused`` if a peer is still unheard ``room.peer_timeout_s`` after the mission's first tick
  (the subscriptions need that long to deliver a publishing peer's first pose).
- A goal inside a peer's disc (both footprints + margin + growth around its last pose) is held
  until the peer leaves it: once the robot is within ``GOAL_WAIT_M`` of that peer its wheels hold
  (further off it goes on, the field's disc shrunk to leave the goal outside: robots swapping
  places each head for a goal another one is leaving).
- A stall (monitors/stall.py) while a peer is within ``BLOCKED_NEAR_M`` of us, or sits on the
  goal, ends the mission ``blocked`` instead of ``stalled``, naming the peer.
"""

from __future__ import annotations

import math

from robotd.control.world import Pose
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick, Verdict, end, hold
from robotd.runtime.monitors.stall import Stall
from robotd.runtime.peers import PeerTracker

GOAL_WAIT_M = 0.3  # a robot this near (separation) a peer that covers its goal waits for it to leave
BLOCKED_NEAR_M = 0.5  # a stall with a peer this close (separation) is the peer's doing


class PeerWait:
    def __init__(self, tracker: PeerTracker, goal: Pose):
        self.tracker, self.goal = tracker, goal
        self._t0: float | None = None
        self._said = ""

    def _say(self, tick: Tick, detail: str) -> Verdict:
        if detail.split(";")[0] != self._said:
            tick.note(detail)
        self._said = detail.split(";")[0]
        return hold(detail)

    def goal_peer(self, now: float) -> str | None:
        """The peer whose disc covers the goal, if any."""
        g = self.goal
        for s in self.tracker.heard():
            if math.hypot(s.x - g.x, s.y - g.y) < self.tracker.disc(s, now).radius:
                return s.spec.id
        return None

    def check(self, tick: Tick) -> Verdict | None:
        if self._t0 is None:
            self._t0 = tick.now
        missing = self.tracker.unheard()
        if missing:
            keys = ", ".join(f"robotd/{m}/pose/filtered" for m in missing)
            if self.tracker.p.unknown_peer == "refuse":
                if tick.now - self._t0 < self.tracker.p.peer_timeout_s:
                    return hold(f"room: waiting for the first pose of peer {', '.join(missing)}")
                return end(State.ABORTED, "refused",
                           f"room: peer {', '.join(missing)} never heard on {keys} within room.peer_timeout_s "
                           f"{self.tracker.p.peer_timeout_s:g} s (room.unknown_peer: refuse); start its daemon, "
                           "check its id in room.peers, or set room.unknown_peer: hold")
            return self._say(tick, f"room: holding until peer {', '.join(missing)} is heard on {keys} "
                                   "(room.unknown_peer: hold)")
        pid = self.goal_peer(tick.now)
        p = tick.pose
        if pid is not None and p is not None:
            s = self.tracker.peers[pid]
            if self.tracker.separation(s, p.x, p.y) - self.tracker.growth(s, tick.now) < GOAL_WAIT_M:
                g = self.goal
                return self._say(tick, f"room: goal ({g.x:.3f}, {g.y:.3f}) is inside peer {pid}'s disc; "
                                       "holding until it leaves")
        self._said = ""
        return None


class PeerStall(Stall):
    """The stall watchdog, naming the peer when one is what the robot stalled against."""

    tracker: PeerTracker
    wait: PeerWait

    @classmethod
    def wrap(cls, stall: Stall, tracker: PeerTracker, wait: PeerWait) -> PeerStall:
        out = cls.__new__(cls)
        out.__dict__.update(stall.__dict__)
        out.tracker, out.wait = tracker, wait
        return out

    def check(self, tick: Tick) -> Verdict | None:
        v = super().check(tick)
        if v is None or v.reason != "stalled" or tick.pose is None:
            return v
        p = tick.pose
        on_goal = self.wait.goal_peer(tick.now)
        near = [(self.tracker.separation(s, p.x, p.y), s.spec.id) for s in self.tracker.heard()]
        near = [n for n in near if n[0] < BLOCKED_NEAR_M]
        if on_goal is None and not near:
            return v
        if on_goal is not None:
            who = f"peer {on_goal} is on the goal"
        else:
            sep, pid = min(near)
            who = f"peer {pid} is {sep:.3f} m away (separation: centre distance minus both footprints)"
        return end(v.state or State.ABORTED, "blocked", f"blocked: {who}; {v.detail}")


def with_room(monitors: list, tracker: PeerTracker, goal: Pose, accel_max: float, period_s: float,
              lag_s: float) -> list:
    """The monitors of a robot in a room: the stall watchdog names peers, and the room's checks go
    after the pose checks (a stale or frozen pose holds first) and before the last line."""
    from robotd.runtime.monitors.last_line import LastLine
    from robotd.runtime.monitors.separation import Separation

    wait = PeerWait(tracker, goal)
    out = [PeerStall.wrap(m, tracker, wait) if type(m) is Stall else m for m in monitors]
    at = next((i for i, m in enumerate(out) if isinstance(m, LastLine)), len(out))
    out[at:at] = [Separation(tracker, accel_max, period_s, lag_s), wait]
    return out
