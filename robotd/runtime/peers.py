"""The peer tracker: where the other robots of the room are, from what their daemons publish.

Every daemon publishes the poses its outlier gate accepted on ``robotd/<id>/pose/filtered``
(docs/telemetry.md). A daemon in a room (the config's ``room:`` section) subscribes to each peer's
key and keeps, per peer, its newest pose, when it was measured and how fast it was moving. Each
tick the loop asks for :meth:`PeerTracker.discs`: one :class:`~robotd.control.peers.PeerDisc` per
heard peer, centred on its last pose, of radius

    own footprint + peer footprint + margin + growth(age, speed)

where ``growth`` (:meth:`RoomParams.growth`) covers how far the peer may have gone since the pose
was measured: ``min(cap, age × max(last speed, floor speed))`` (``room.stale_growth``) — the disc
grows while the peer is silent, so a peer whose poses stop is never assumed to have stopped with
them. A peer whose daemon announced the end of its mission (``robotd/<id>/mission``: the loop
publishes the final state after its wheels' stop) is *parked*: no growth until it is seen moving.

Thread-safety: Zenoh calls the subscriber on its own threads. The callback only decodes the
sample and appends it to its peer's bounded slot under a lock; the tick takes the slots at its
start (:meth:`update`), so the tracker's state is only ever touched by the loop, and nothing wakes
the event loop per sample (the ticks' lateness does not depend on how many peers publish).

Time: a sample carries its sender's wall-clock stamp. It is read on our clock as
``stamp − (wall now − clock now)``, never later than when it arrived: a sender whose clock runs
behind ours makes its poses look older (a bigger disc), one that runs ahead cannot make them look
newer than their arrival.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import msgspec

from robotd.control.peers import PassRule, PeerDisc, StaleGrowth, discs_from_states
from robotd.control.peers import PeerState as PeerAt
from robotd.telemetry.bus import key
from robotd.telemetry.messages import pose_from_frame

SPEED_WINDOW_S = 0.1  # the speed estimate: displacement over at least this long (mocap noise is ~1 mm)
SPEED_KEEP_S = 0.5  # poses older than this leave the speed window
SLOT_KEEP = 32  # samples of one peer kept between two ticks
RUNNING_STATES = ("idle", "running")  # mission states in which a peer may move (runtime/mission.py)
ENDED_STATES = ("arrived", "aborted", "faulted")  # a mission that ended: its wheels' stop was awaited
PARKED_MOVED_M = 0.02  # a parked peer's pose moving this far: it moves after all


@dataclass(frozen=True)
class PeerSpec:
    id: str
    radius_m: float


@dataclass(frozen=True)
class RoomParams:
    """What the daemon needs of the config's ``room:`` section (robotd/config/room.py; docs/room-daemon.md)."""

    peers: tuple[PeerSpec, ...]
    own_radius_m: float
    margin_m: float = 0.05
    peer_timeout_s: float = 0.3
    stale_growth: StaleGrowth = field(default_factory=StaleGrowth)
    unknown_peer: str = "hold"  # hold | refuse
    separation_hold_m: float = 0.1
    pass_rule: PassRule | None = field(default_factory=PassRule)

    def growth(self, age_s: float, speed_mps: float) -> float:
        """How far a peer may have moved since a pose ``age_s`` old, last seen at ``speed_mps``."""
        return self.stale_growth.margin(age_s, speed_mps)


@dataclass
class PeerState:
    spec: PeerSpec
    x: float = math.nan
    y: float = math.nan
    theta: float = math.nan
    t: float = -math.inf  # our clock's time of the pose's measurement
    speed: float = 0.0  # m/s over the last SPEED_WINDOW_S
    vx: float = 0.0
    vy: float = 0.0
    heard: int = 0  # samples taken
    parked: bool = False  # its daemon said its mission ended, wheels stopped: it stays where it is
    dropped: int = 0  # samples that were not a pose (counted, never read)
    _track: deque = field(default_factory=deque)  # (t, x, y) of the last SPEED_KEEP_S

    @property
    def known(self) -> bool:
        return self.heard > 0

    def take(self, t: float, x: float, y: float, theta: float) -> None:
        if t <= self.t:  # an old or repeated sample (reordered on the way): the newest stays
            return
        self.x, self.y, self.theta, self.t = x, y, theta, t
        self.heard += 1
        tr = self._track
        tr.append((t, x, y))
        while len(tr) > 2 and tr[1][0] <= t - SPEED_WINDOW_S:
            tr.popleft()
        while tr and tr[0][0] < t - SPEED_KEEP_S:
            tr.popleft()
        t0, x0, y0 = tr[0]
        if t - t0 >= 0.5 * SPEED_WINDOW_S:
            self.vx, self.vy = (x - x0) / (t - t0), (y - y0) / (t - t0)
            self.speed = math.hypot(self.vx, self.vy)


class PeerTracker:
    """The room's other robots as the loop sees them each tick (see the module docstring)."""

    def __init__(self, params: RoomParams, now: Callable[[], float], wall: Callable[[], float] = time.time):
        self.p = params
        self._now, self.wall = now, wall  # wall: the clock of the senders' stamps (time.time)
        self.peers: dict[str, PeerState] = {s.id: PeerState(s) for s in params.peers}
        # the samples of each peer since the last tick, from Zenoh threads (the newest SLOT_KEEP: enough for
        # the speed estimate however slowly the loop ticks, bounded however fast a peer publishes)
        self._slots: dict[str, deque] = {}
        self._bad: dict[str, int] = {}
        self._states: dict[str, str] = {}
        self._lock = threading.Lock()
        self._subs: list = []

    # --- from Zenoh's threads ----------------------------------------------------
    def subscribe(self, session) -> None:  # noqa: ANN001 — a zenoh.Session
        """Subscribe to every peer's accepted poses on ``session`` (undone by :meth:`close`)."""
        for pid in self.peers:
            self._subs.append(session.declare_subscriber(key(pid, "pose/filtered"), self._callback(pid)))
            self._subs.append(session.declare_subscriber(key(pid, "mission"), self._mission_callback(pid)))

    def _callback(self, pid: str) -> Callable:
        decode = msgspec.json.decode

        def on_sample(sample) -> None:  # noqa: ANN001 — a zenoh.Sample, on a Zenoh thread
            try:
                got = pose_from_frame(decode(sample.payload.to_bytes()))
            except (msgspec.DecodeError, ValueError):
                got = None
            self.offer(pid, got)
        return on_sample

    def _mission_callback(self, pid: str) -> Callable:
        decode = msgspec.json.decode

        def on_mission(sample) -> None:  # noqa: ANN001 — on a Zenoh thread
            try:
                state = decode(sample.payload.to_bytes()).get("state")
            except (msgspec.DecodeError, ValueError, AttributeError):
                return
            if isinstance(state, str):
                self.offer_state(pid, state)
        return on_mission

    def offer_state(self, pid: str, state: str) -> None:
        """A peer's mission state (any thread): a mission that ended stopped its wheels first (the loop
        publishes the final state after the stop), so the peer is parked at its last pose; a running
        one moves again."""
        with self._lock:
            self._states[pid] = state

    def offer(self, pid: str, got: tuple[float, float, float, float] | None) -> None:
        """A decoded sample (x, y, θ, sender's wall time) or None (not a pose): any thread."""
        arrived = self._now()
        if got is None:
            with self._lock:
                self._bad[pid] = self._bad.get(pid, 0) + 1
            return
        x, y, th, t_wall = got
        t = min(arrived, t_wall - (self.wall() - arrived))
        with self._lock:
            q = self._slots.get(pid)
            if q is None:
                q = self._slots[pid] = deque(maxlen=SLOT_KEEP)
            q.append((t, x, y, th))

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001, S110 — a session already closed took its subscribers
                pass
        self._subs.clear()

    # --- on the loop -----------------------------------------------------------
    def update(self, now: float | None = None) -> None:
        """Take the samples that arrived since the last tick (the loop calls it first thing each tick)."""
        with self._lock:
            slots, self._slots = self._slots, {}
            bad, self._bad = self._bad, {}
            states, self._states = self._states, {}
        for pid, state in states.items():
            if state in ENDED_STATES:
                self.peers[pid].parked = True
            elif state in RUNNING_STATES:
                self.peers[pid].parked = False
            # anything else (a garbled or forged state) changes nothing: never parks a peer
        for pid, q in slots.items():
            s = self.peers[pid]
            for t, x, y, th in sorted(q):  # reordered on the way: oldest first (take keeps the newest)
                if s.parked and math.hypot(x - s.x, y - s.y) > PARKED_MOVED_M:
                    s.parked = False  # a parked peer seen moving is not parked (pushed, or a new mission)
                s.take(t, x, y, th)
        for pid, n in bad.items():
            self.peers[pid].dropped += n

    def unheard(self) -> list[str]:
        return [pid for pid, s in self.peers.items() if not s.known]

    def age(self, pid: str, now: float) -> float:
        return now - self.peers[pid].t

    def growth(self, s: PeerState, now: float) -> float:
        """How far the peer may have moved since its last pose (0 while it is parked)."""
        return 0.0 if s.parked else self.p.growth(now - s.t, s.speed)

    def disc(self, s: PeerState, now: float, margin: bool = True) -> PeerDisc:
        grow = self.growth(s, now)
        r = self.p.own_radius_m + s.spec.radius_m + (self.p.margin_m if margin else 0.0) + grow
        return PeerDisc(s.x, s.y, r)

    def discs(self, now: float) -> list[PeerDisc]:
        """One disc per heard peer: both footprints + margin + the growth of its pose's age (a parked
        peer none), by the function ``robotd sim`` on a room uses too (robotd/control/peers.py). The
        controller cuts them for the field so that none holds the robot or its goal."""
        p = self.p
        return discs_from_states([PeerAt(s.spec.id, s.x, s.y, now if s.parked else s.t, s.speed, s.spec.radius_m)
                                  for s in self.peers.values() if s.known], now, p.own_radius_m, p.margin_m,
                                 p.stale_growth)

    def heard(self) -> Iterable[PeerState]:
        return (s for s in self.peers.values() if s.known)

    def separation(self, s: PeerState, x: float, y: float) -> float:
        """Centre distance minus both footprints (no margin, no growth): < 0 is contact."""
        return math.hypot(s.x - x, s.y - y) - self.p.own_radius_m - s.spec.radius_m

    def diagnostics(self, now: float) -> dict:
        return {pid: {"heard": s.heard, "dropped": s.dropped,
                      "age_s": None if not s.known else round(now - s.t, 4),
                      "speed_mps": round(s.speed, 4)} for pid, s in self.peers.items()}


def room_params(room, own_radius: float) -> RoomParams | None:  # noqa: ANN001 — a config.room.RoomConfig
    """The daemon's view of the config's ``room:`` section (None: the robot is alone)."""
    if room is None or not room.peers:
        return None
    return RoomParams(tuple(PeerSpec(p.id, p.radius_m) for p in room.peers), own_radius, room.margin_m,
                      room.peer_timeout_s, room.stale_growth, room.unknown_peer, room.separation_hold_m,
                      room.pass_rule)
