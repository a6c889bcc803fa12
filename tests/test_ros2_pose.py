"""The ros2_pose source against hostile samples: each is dropped, counted by reason and named, and
never a traceback or a pose; plus yaw, the mocap-to-world transform and the header-stamp time."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
import ros2_router
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robotd.config.schema import ConfigError, Node
from robotd.runtime.adapters import AdapterContext
from robotd.runtime.clock import ScaledClock
from robotd.telemetry.bus import BusSettings, open_session
from robotd.telemetry.ros2 import types, wire
from robotd.telemetry.ros2.graph import Participant, Ros2Settings
from robotd_adapters.ros2_pose import INBOX, Ros2PoseSource, create_source

TOPIC = "/mocap/r1/pose"


router = ros2_router.router  # the fixture: rmw_zenohd's stand-in on a free port


def source(endpoint: str = "tcp/127.0.0.1:7447", **opts) -> Ros2PoseSource:
    ctx = AdapterContext(ScaledClock(), None, 0, 100.0, {"ros2_settings": Ros2Settings(connect=(endpoint,))})
    node = Node({"topic": TOPIC, **opts}, "pose_source")
    src = create_source(node, ctx)
    node.done()
    return src


PS = types.ros_type(types.POSE_STAMPED)
KEY = wire.topic_key(0, TOPIC, PS.dds, PS.hash)


def att(seq: int, gid: bytes = b"A" * 16) -> bytes:
    return wire.pack_attachment(seq, time.time_ns(), gid)


def pose_bytes(x=1.0, y=2.0, th=0.5, q=None, t=None) -> bytes:  # noqa: ANN001
    m = types.pose_stamped(x, y, th, time.time() if t is None else t, "world")
    if q is not None:
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = q
    return types.encode(m, types.POSE_STAMPED)


async def until(cond, timeout: float = 10.0) -> None:  # noqa: ANN001
    """Poll a condition against a deadline (samples arrive on Zenoh's threads)."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.005)


def test_hostile_samples_are_dropped_counted_and_named(router):
    async def scenario() -> None:
        src = source(router)
        await src.open()
        s = open_session(BusSettings(mode="client", listen=(), connect=(router,)))
        # a publisher of the wrong type in the graph: "no pose" must name it
        liar = Participant(s, 0).node("teleop")
        tw = types.ros_type(types.TWIST)
        liar_pub = liar.publisher(TOPIC, tw)
        try:
            await until(lambda: src.publishers_seen())
            assert "no geometry_msgs/msg/PoseStamped arrived" in src.diagnose_no_pose()
            assert "/teleop (geometry_msgs/msg/Twist)" in src.diagnose_no_pose()
            s.put(KEY, pose_bytes())  # no attachment
            s.put(KEY, b"\x00\x01\x00\x00\x07", attachment=att(1))  # malformed CDR
            liar_pub.publish(types.twist(1.0, 0.0))  # wrong type
            s.put(wire.topic_key(0, TOPIC, PS.dds, "RIHS01_" + "0" * 64), pose_bytes(), attachment=att(2))
            s.put(KEY, pose_bytes(q=(math.nan, 0.0, 0.0, 1.0)), attachment=att(3))  # NaN quaternion
            s.put(KEY, pose_bytes(x=math.inf), attachment=att(4))
            s.put(KEY, pose_bytes(q=(0.0, 0.0, 0.0, 0.0)), attachment=att(5))  # not a rotation
            await until(lambda: src.samples == 7)
            assert src.accepted == 0
            assert "none usable" in src.diagnose_no_pose()
            s.put(KEY, pose_bytes(1.0, 2.0, 0.5), attachment=att(6))  # the real publisher
            s.put(KEY, pose_bytes(9.0, 9.0, 0.0), attachment=att(1, b"B" * 16))  # a second one
            s.put(KEY, pose_bytes(1.0, 2.0, 0.5), attachment=att(6))  # a duplicate
            await until(lambda: src.samples == 10)
        finally:
            liar_pub.close()
            s.close()
            await src.close()
        d = src.diagnostics()["dropped"]
        assert d == {"no valid rmw_zenoh attachment": 1, "malformed CDR": 1,
                     "wrong type geometry_msgs/msg/Twist (expected geometry_msgs/msg/PoseStamped)": 1,
                     "type hash RIHS01_0000000000000… is not geometry_msgs/msg/PoseStamped's of Jazzy/Rolling": 1,
                     "quaternion not finite or not unit length": 2, "non-finite position": 1,
                     "second publisher on the topic": 1,
                     "sequence number not increasing (duplicate or reordered)": 1}, d
        assert src.accepted == 1 and src._q.qsize() == 1
        p = src._q.get_nowait()
        assert (p.x, p.y, p.theta) == pytest.approx((1.0, 2.0, 0.5))

    asyncio.run(scenario())


def test_odometry_and_the_mocap_transform(router):
    async def scenario() -> None:
        src = source(router, msg="Odometry", mocap_to_world={"x": 1.0, "yaw_deg": 90.0})
        await src.open()
        od = types.ros_type(types.ODOMETRY)
        s = open_session(BusSettings(mode="client", listen=(), connect=(router,)))
        try:
            m = types.odometry(2.0, 0.0, 0.25, time.time(), "odom")
            s.put(wire.topic_key(0, TOPIC, od.dds, od.hash), types.encode(m, od.name), attachment=att(1))
            await until(lambda: src.samples == 1)
        finally:
            s.close()
            await src.close()
        p = src._q.get_nowait()
        assert (p.x, p.y, p.theta) == pytest.approx((1.0, 2.0, 0.25 + math.pi / 2))

    asyncio.run(scenario())


def test_header_stamp_is_the_pose_time_when_the_clocks_agree():
    async def scenario() -> None:
        src = source()
        src._aio = asyncio.get_running_loop()
        now = src.clock.now()
        src._on_sample(KEY, pose_bytes(t=time.time() - 0.02), att(1), time.time())
        src._on_sample(KEY, pose_bytes(t=time.time() - 30.0), att(2), time.time())  # another clock
        a, b = src._q.get_nowait(), src._q.get_nowait()
        assert a.t == pytest.approx(now - 0.02, abs=5e-3)
        assert b.t >= now and src.stamped_by_header == 1

    asyncio.run(scenario())


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(payload=st.binary(max_size=200), attachment=st.one_of(st.none(), st.binary(max_size=40)),
       key=st.sampled_from([KEY, wire.topic_key(0, TOPIC, "x", "y"), "junk", "0/a/b"]))
def test_fuzzed_samples_never_raise_and_never_give_a_bad_pose(payload, attachment, key):
    src = source()
    src._on_sample(key, payload, attachment, time.time())
    assert src.samples == 1
    if src.accepted:
        p = src._q.get_nowait()
        assert all(math.isfinite(v) for v in (p.x, p.y, p.theta))
    else:
        assert sum(src.drops.values()) == 1


@pytest.mark.parametrize("opts, field", [
    ({"topic": "not a topic"}, "pose_source.topic"),
    ({"msg": "Twist"}, "pose_source.msg"),
    ({"time": "gps"}, "pose_source.time"),
    ({"mocap_to_world": {"yaw": 1}}, "pose_source.mocap_to_world.yaw"),
])
def test_bad_options_name_the_field(opts, field):
    with pytest.raises(ConfigError) as e:
        source(**opts)
    assert e.value.path == field


def test_a_flood_costs_the_event_loop_a_bounded_batch():
    async def scenario() -> None:
        src = source()
        src._aio = asyncio.get_running_loop()
        for i in range(1000):  # all of these arrive before the event loop gets a turn
            src._on_sample_thread(KEY, pose_bytes(x=1.0 + i * 1e-6), att(i + 1))
        assert src.samples == 0
        await asyncio.sleep(0)  # one turn: one drain
        await asyncio.sleep(0)
        assert src.samples == 1000 and src.accepted == INBOX
        assert src.drops == {f"flood (more than {INBOX} samples between two event-loop turns)": 1000 - INBOX}

    asyncio.run(scenario())
