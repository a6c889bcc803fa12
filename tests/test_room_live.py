"""Several robots in one room, the daemon's side (#29): the peer tracker over Zenoh, the separation
monitor, and a loop with a peer whose poses stop while it goes on moving.

Independent references: the peers' poses travel through a real Zenoh session as the daemon's own
StageTelemetry publishes them; speeds are checked against the straight-line motion that made them;
the stale-peer run is judged on the peer's *true* motion, which the robot never sees."""

from __future__ import annotations

import asyncio
import math
import threading
from dataclasses import replace
from pathlib import Path

import pytest
from helpers import PortTaken, VirtualClock, on_free_port
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd.config import load
from robotd.control.world import Pose
from robotd.daemon import assemble
from robotd.runtime.adapters import PoseSample
from robotd.runtime.mission import State
from robotd.runtime.monitors.base import Tick
from robotd.runtime.monitors.separation import Separation
from robotd.runtime.peers import PeerSpec, PeerTracker, RoomParams
from robotd.telemetry.bus import Bus, BusError, BusSettings, open_session
from robotd.telemetry.messages import pose_from_frame, pose_in_frame

ROOT = Path(__file__).resolve().parent.parent
R = 0.15  # lab-s3's footprint


def params(**kw) -> RoomParams:
    return RoomParams((PeerSpec("r2", R),), R, **kw)


# --- the decoder -----------------------------------------------------------------------------
def test_pose_from_frame_reads_what_the_daemon_publishes():
    x, y, th = pose_from_frame(pose_in_frame(0.25, -1.5, 2.5, 1234.5))[:3]
    assert (x, y) == (0.25, -1.5) and th == pytest.approx(2.5)


json_values = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                           lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=9), kids,
                                                                                       max_size=5), max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(json_values, st.sampled_from(["timestamp", "pose", "position", "orientation", "x", "w", "sec"]))
def test_pose_from_frame_never_reads_garbage_as_a_pose(junk, where):
    good = pose_in_frame(0.1, 0.2, 0.3, 10.0)
    # the junk replaces one field anywhere in a real message, or is the whole message
    def swap(d):
        if isinstance(d, dict):
            return {k: (junk if k == where else swap(v)) for k, v in d.items()}
        return d
    for msg in (junk, swap(good)):
        got = pose_from_frame(msg)
        assert got is None or all(math.isfinite(v) for v in got)


# --- the tracker over Zenoh --------------------------------------------------------------------
def listening_session() -> tuple[str, object]:
    def start(port: int):
        try:
            return open_session(BusSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        except BusError as e:
            raise PortTaken(str(e)) from None
    port, s = on_free_port(start)
    return f"tcp/127.0.0.1:{port}", s


def test_tracker_hears_a_peer_over_zenoh_estimates_its_speed_and_grows_its_disc_when_it_goes_silent():
    endpoint, pub_s = listening_session()
    sub_s = open_session(BusSettings(mode="client", listen=(), connect=(endpoint,)))
    t_now = [0.0]
    tr = PeerTracker(params(), now=lambda: t_now[0], wall=lambda: 1000.0 + t_now[0])
    heard, last = threading.Event(), threading.Event()
    offer = tr.offer

    def watched(pid, sample):  # on Zenoh's thread
        offer(pid, sample)
        (heard if sample is not None else last).set()
    tr.offer = watched
    bus = Bus(pub_s, "r2")
    try:
        tr.subscribe(sub_s)
        # until the subscription is live, a first pose is re-sent (each wait ends on the sample's arrival)
        for _ in range(100):
            bus.publish("pose/filtered", pose_in_frame(0.0, 0.5, 0.0, 1000.0))
            if heard.wait(0.1):
                break
        assert heard.is_set(), "no pose of r2 arrived through Zenoh"
        # the peer drives along x at 0.4 m/s; its daemon stamps poses with its wall clock (1000 + t)
        for k in range(1, 100):
            t_now[0] = t = 0.01 * k
            bus.publish("pose/filtered", pose_in_frame(0.4 * t, 0.5, 0.0, 1000.0 + t))
        bus.publish("pose/filtered", {"timestamp": "garbage"})  # hostile: counted, never a pose
        assert last.wait(10), "the last sample did not arrive"
        tr.update()
        s = tr.peers["r2"]
        assert s.known and s.x == pytest.approx(0.396, abs=1e-9) and s.dropped == 1
        assert s.speed == pytest.approx(0.4, rel=0.02)  # the straight line that made the poses
        fresh = tr.discs(0.99)[0].radius
        assert fresh == pytest.approx(2 * R + 0.05, abs=1e-9)
        # silent for 0.5 s: the disc grew by age × last speed, up to the cap
        assert tr.discs(1.49)[0].radius - fresh == pytest.approx(0.5 * 0.4, rel=0.02)
        assert tr.discs(99.0)[0].radius == pytest.approx(2 * R + 0.05 + 1.0)
    finally:
        bus.close()
        tr.close()
        sub_s.close()
        pub_s.close()


def test_a_parked_peer_stops_growing_and_moves_again_when_seen_moving():
    tr = PeerTracker(params(), now=lambda: 0.0, wall=lambda: 0.0)
    tr.offer("r2", (1.0, 0.0, 0.0, 0.0))
    tr.offer_state("r2", "arrived")
    tr.update()
    assert tr.discs(10.0)[0].radius == pytest.approx(2 * R + 0.05)
    tr.offer_state("r2", "banana")  # a garbled state never parks nor unparks
    tr.update()
    assert tr.peers["r2"].parked
    tr._now = lambda: 10.0
    tr.offer("r2", (1.1, 0.0, 0.0, 10.0))
    tr.update()
    assert not tr.peers["r2"].parked
    tr.offer_state("r2", "banana")
    tr.update()
    assert not tr.peers["r2"].parked


# --- the separation monitor ----------------------------------------------------------------------
def sep_tick(tr: PeerTracker, x: float, y: float, th: float = 0.0, now: float = 1.0) -> Tick:
    return Tick(now, now, PoseSample(now, x, y, th), (0.0, 0.0))


def peer_moving(tr: PeerTracker, x: float, y: float, vx: float, vy: float, t1: float = 1.0) -> None:
    """The peer's last 0.1 s of poses, ending at (x, y) at t1 (the tracker's clock is then t1)."""
    tr._now = tr.wall = lambda: t1  # senders' stamps on our own clock
    for k in range(11):
        t = t1 - 0.1 + 0.01 * k
        tr.offer("r2", (x - vx * (t1 - t), y - vy * (t1 - t), 0.0, t))
    tr.update()


def test_separation_faults_on_contact_holds_when_a_peer_closes_and_refuses_commands_towards_it():
    tr = PeerTracker(params(), now=lambda: 1.0, wall=lambda: 1.0)
    mon = Separation(tr, accel_max=1.0, period_s=0.01, lag_s=0.05)
    peer_moving(tr, 0.35, 0.0, -0.3, 0.0)  # 0.05 m apart, coming at us at 0.3 m/s
    v = mon.check(sep_tick(tr, 0.0, 0.0))
    assert v is not None and v.state is None and "peer r2" in v.detail and "closing" in v.detail
    peer_moving(tr, 0.35, 0.0, 0.3, 0.0, t1=2.0)  # the same place, going away: no hold
    assert mon.check(sep_tick(tr, 0.0, 0.0, now=2.0)) is None
    assert mon.command(sep_tick(tr, 0.0, 0.0, now=2.0), 0.2, 0.0) is not None  # towards it: refused
    assert mon.command(sep_tick(tr, 0.0, 0.0, math.pi, now=2.0), 0.2, 0.0) is None  # away: allowed
    # edging past it: closing at 0.2·cos 80° = 0.035 m/s, under the 0.05 m gap per second
    assert mon.command(sep_tick(tr, 0.0, 0.0, math.radians(80), now=2.0), 0.2, 0.0) is None
    assert mon.command(sep_tick(tr, 0.0, 0.0, math.radians(60), now=2.0), 0.2, 0.0) is not None  # 0.1 m/s
    assert mon.command(sep_tick(tr, 0.0, 0.0, now=2.0), 0.0, 1.0) is None  # turning on the spot
    tr._now = tr.wall = lambda: 2.01
    tr.offer("r2", (0.29, 0.0, 0.0, 2.01))
    tr.update()
    v = mon.check(sep_tick(tr, 0.0, 0.0, now=2.01))
    assert v is not None and v.state is State.FAULTED and "contact with peer r2" in v.detail


def test_separation_refuses_a_fast_command_whose_stopping_arc_reaches_the_peer():
    tr = PeerTracker(params(), now=lambda: 1.0, wall=lambda: 1.0)
    mon = Separation(tr, accel_max=1.0, period_s=0.01, lag_s=0.05)
    peer_moving(tr, 0.55, 0.0, 0.0, 0.0)  # still, 0.25 m of separation ahead
    assert mon.command(sep_tick(tr, 0.0, 0.0), 0.1, 0.0) is None  # stops in 1.1 cm
    v = mon.command(sep_tick(tr, 0.0, 0.0), 0.8, 0.0)  # 0.37 m to stop
    assert v is not None and "where peer r2 may be" in v.detail


# --- a loop with a peer that goes silent while it moves on ---------------------------------------------
PEER_FROM, PEER_V, SILENT_AT, MOVES_ON_S = (0.8, 1.0), -0.2, 1.0, 2.0


def peer_truth(t: float) -> tuple[float, float]:
    """Head-on along our path at 0.2 m/s; its poses stop at SILENT_AT, it moves on MOVES_ON_S more, then stops
    (a peer whose own daemon reacts late)."""
    return PEER_FROM[0] + PEER_V * min(t, SILENT_AT + MOVES_ON_S), PEER_FROM[1]


def stale_peer_run(room: bool) -> tuple[float, float, dict]:
    """Our robot crosses lab-s3 from (−1.2, 0.6) to (1.2, 0.6), by way of y ≈ 1 (the table); the peer comes
    the other way along y = 1 (peer_truth). Returns (smallest true separation, smallest margin to where the
    peer may be — its last pose, both footprints and its true speed × the time since — and the summary)."""
    base = load(ROOT / "configs" / "lab-s3.yaml")
    cfg = replace(base, start=Pose(-1.2, 0.6, 0.0), goal=Pose(1.2, 0.6, 0.0), pose_source={"type": "sim"},
                  drive={"type": "mock"}, telemetry=replace(base.telemetry, enabled=False),
                  loop=replace(base.loop, mission_timeout_s=12.0))
    clock = VirtualClock()
    loop = assemble.build(cfg, clock=clock)
    robot = loop.source.robot
    if room:
        assemble.attach_room(loop, replace(cfg, telemetry=replace(cfg.telemetry, enabled=True)),
                             RoomParams((PeerSpec("r2", R),), R))
        loop.peers.wall = clock.now  # the peer's stamps are on our clock
    worst, worst_reach = [math.inf], [math.inf]
    last_seen = peer_truth(SILENT_AT)

    async def world() -> None:
        while not loop.mission.done:
            if loop.t0 is not None:
                t = clock.now() - loop.t0
                px, py = peer_truth(t)
                if loop.peers is not None and t < SILENT_AT:
                    loop.peers.offer("r2", (px, py, math.pi, clock.now()))
                x, y, _ = robot.pose()
                worst[0] = min(worst[0], math.hypot(x - px, y - py) - 2 * R)
                if t >= SILENT_AT:
                    reach = abs(PEER_V) * min(t - SILENT_AT, MOVES_ON_S)
                    worst_reach[0] = min(worst_reach[0], math.hypot(x - last_seen[0], y - last_seen[1]) - 2 * R - reach)
            await clock.sleep_until(clock.now() + 0.01)

    async def main() -> None:
        w = asyncio.ensure_future(world())
        await loop.run()
        await w

    asyncio.run(main())
    return worst[0], worst_reach[0], loop.summary()


def test_a_peer_whose_poses_stop_is_held_off_where_it_may_be_not_where_it_was_last_seen():
    alone, _, s = stale_peer_run(room=False)
    assert alone < 0.0, f"the scenario must collide when the robot does not know the peer ({alone:.3f} m; {s})"
    worst, reach, s = stale_peer_run(room=True)
    assert reach > 0.0, f"the robot came within {-reach:.3f} m inside where the silent peer may have been"
    assert worst > 0.0
    # the field and the braking envelope keep it off the peer's growing disc (it never hears from the
    # peer again: it cannot arrive, its goal lies in the disc); a monitor that stepped in names the peer
    assert not s["arrived"] and s["reason"] in ("blocked", "timeout"), s
    held = [e for e in s.get("events", []) if "separation" in e or "room:" in e]
    assert all("peer r2" in e for e in held), held
    if s["reason"] == "blocked":
        assert "peer r2" in s["detail"]


# --- the room monitor: a peer never heard, a goal a peer stands on, blocked ------------------------------
def wait_tick(now: float, x: float = 0.0, y: float = 0.0) -> Tick:
    return Tick(now, now, PoseSample(now, x, y, 0.0), (0.0, 0.0))


def test_a_peer_never_heard_holds_the_mission_or_refuses_it_saying_which():
    from robotd.runtime.monitors.room import PeerWait

    tr = PeerTracker(params(), now=lambda: 0.0, wall=lambda: 0.0)
    v = PeerWait(tr, Pose(1.0, 0.0, 0.0)).check(wait_tick(5.0))
    assert v.state is None and "robotd/r2/pose/filtered" in v.detail and "unknown_peer: hold" in v.detail
    tr = PeerTracker(params(unknown_peer="refuse"), now=lambda: 0.0, wall=lambda: 0.0)
    w = PeerWait(tr, Pose(1.0, 0.0, 0.0))
    assert w.check(wait_tick(0.0)).state is None  # the subscriptions' first peer_timeout_s
    v = w.check(wait_tick(0.31))
    assert v.state is State.ABORTED and v.reason == "refused" and "r2" in v.detail
    tr.offer("r2", (3.0, 0.0, 0.0, 0.0))
    tr.update()
    assert w.check(wait_tick(0.32)) is None  # heard: the mission goes on


def test_near_a_goal_a_peer_stands_on_the_wheels_hold_and_a_stall_there_is_blocked_naming_it():
    from robotd.runtime.monitors.room import PeerStall, PeerWait
    from robotd.runtime.monitors.stall import Stall

    tr = PeerTracker(params(), now=lambda: 0.0, wall=lambda: 0.0)
    goal = Pose(1.0, 0.0, 0.0)
    tr.offer("r2", (1.05, 0.0, 0.0, 0.0))
    tr.offer_state("r2", "arrived")  # parked on our goal
    tr.update()
    w = PeerWait(tr, goal)
    assert w.check(wait_tick(0.0, -1.0)) is None  # far off: it goes on (the envelope stops it at the disc)
    v = w.check(wait_tick(0.0, 0.55))
    assert v.state is None and "inside peer r2's disc" in v.detail
    stall = PeerStall.wrap(Stall(goal, window_s=1.0), tr, w)
    verdicts = [stall.check(wait_tick(0.01 * k, 0.55)) for k in range(200)]
    ended = [v for v in verdicts if v is not None]
    assert ended and ended[0].reason == "blocked" and "peer r2 is on the goal" in ended[0].detail


class FakeSample:
    """What a Zenoh subscriber hands the callback: only ``payload.to_bytes()`` is read."""

    def __init__(self, data: bytes):
        self.payload = self
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200) | json_values.map(lambda v: __import__("json").dumps(v).encode()))
def test_hostile_bytes_on_a_peers_keys_are_counted_never_raised_never_a_pose(data):
    tr = PeerTracker(params(), now=lambda: 0.0, wall=lambda: 0.0)
    tr._callback("r2")(FakeSample(data))  # what Zenoh's thread calls: it must not raise
    tr._mission_callback("r2")(FakeSample(data))
    tr.update()
    s = tr.peers["r2"]
    assert not s.known or all(math.isfinite(v) for v in (s.x, s.y, s.theta))
    assert not s.parked or b'"state"' in data  # only a real final state parks a peer
