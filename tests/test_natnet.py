"""The natnet pose source: its packets against decoders we did not write (the ``natnet`` and
``new-natnet-client`` packages) and against bytes packed by hand from the documented layout; the
heading from the full rotation against numpy matrices; hostile packets; a unicast server that
goes away and comes back under a running mission."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

import numpy as np
import pytest
from helpers import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from robotd import config
from robotd.runtime.clock import ScaledClock
from robotd_adapters import natnet_codec as nn
from robotd_adapters.natnet import NatNetSource, ground, yaw_of
from robotd_adapters.natnet_emit import NatNetEmitter, pose_to_natnet

BODIES = [nn.RigidBody(7, (0.1, 0.2, -0.3), (0.0, 0.38268343, 0.0, 0.92387953), 0.001, True),
          nn.RigidBody(9, (1.5, 0.0, 2.5), (0.1, 0.2, 0.3, 0.9273618), 0.002, False)]


def test_a_4_1_frame_decodes_the_same_in_new_natnet_client():
    from new_natnet_client.Unpackers import DataUnpackerV4_1

    data = nn.build_frame(1234, BODIES, 12.5, (4, 1), models_changed=True, marker_sets=[("robot1", 3)])
    theirs = DataUnpackerV4_1.unpack_mocap_data(bytes(data[4:]))
    assert theirs.prefix_data.frame_number == 1234
    rbs = theirs.rigid_body_data.rigid_bodies
    assert [r.id for r in rbs] == [7, 9] and [r.tracking for r in rbs] == [True, False]
    assert np.allclose([rbs[0].pos.x, rbs[0].pos.y, rbs[0].pos.z], BODIES[0].pos)
    assert np.allclose([rbs[1].rot.x, rbs[1].rot.y, rbs[1].rot.z, rbs[1].rot.w], BODIES[1].quat)
    assert theirs.suffix_data.timestamp == 12.5 and theirs.suffix_data.tracked_models_changed
    ours = nn.parse_frame(nn.split_message(data)[1], (4, 1))
    assert ours.number == 1234 and ours.timestamp == 12.5 and ours.models_changed
    assert [b.id for b in ours.bodies] == [7, 9] and [b.tracking_valid for b in ours.bodies] == [True, False]


@pytest.mark.parametrize("version", [(3, 0), (3, 1)])
def test_a_3_x_frame_decodes_the_same_in_the_natnet_package(version):
    from natnet.data_frame import DataFrame
    from natnet.packet_buffer import PacketBuffer
    from natnet.version import Version

    data = nn.build_frame(77, BODIES, 3.25, version, marker_sets=[("a", 2), ("b", 0)])
    buf = PacketBuffer(data)
    assert (buf.read_uint16(), buf.read_uint16()) == (nn.NAT_FRAMEOFDATA, len(data) - 4)
    theirs = DataFrame.read_from_buffer(buf, Version(*version))
    assert buf.pointer == len(data)  # they consumed exactly the frame
    assert theirs.prefix.frame_number == 77 and theirs.suffix.timestamp == 3.25
    assert [m.model_name for m in theirs.marker_sets] == ["a", "b"]
    assert [r.id_num for r in theirs.rigid_bodies] == [7, 9]
    assert [r.tracking_valid for r in theirs.rigid_bodies] == [True, False]
    assert np.allclose(theirs.rigid_bodies[1].rot, BODIES[1].quat)


def test_model_definitions_and_server_info_decode_the_same_in_the_natnet_package():
    from natnet.data_descriptions import DataDescriptions
    from natnet.packet_buffer import PacketBuffer
    from natnet.server_info import ServerInfo
    from natnet.version import Version

    for version in ((3, 1), (4, 1)):
        data = nn.build_model_definitions({1: "robot1", 4: "table"}, version)
        buf = PacketBuffer(data)
        buf.read_uint32()
        theirs = DataDescriptions.read_from_buffer(buf, Version(*version))
        assert {r.id_num: r.name for r in theirs.rigid_bodies} == {1: "robot1", 4: "table"}
        assert nn.parse_model_names(nn.split_message(data)[1], version) == {1: "robot1", 4: "table"}
    data = nn.build_server_info("Motive", (4, 1), 1511)
    buf = PacketBuffer(data)
    buf.read_uint32()
    info = ServerInfo.read_from_buffer(buf, None)
    assert info.application_name == "Motive" and info.nat_net_protocol_version == Version(4, 1)
    assert nn.parse_server_info(nn.split_message(data)[1]).version == (4, 1)


def test_a_3_1_frame_packed_by_hand_from_the_documented_layout():
    """Every section the documented 3.x frame has, packed with struct here, not with our builder."""
    rb = struct.pack("<i3f4ffh", 3, 1.0, 0.5, -2.0, 0.0, 0.0, 0.0, 1.0, 0.0005, 1)
    body = struct.pack("<i", 42)
    body += struct.pack("<i", 1) + b"set\0" + struct.pack("<i", 1) + struct.pack("<3f", 1, 2, 3)  # marker sets
    body += struct.pack("<i", 2) + struct.pack("<6f", 0, 0, 0, 1, 1, 1)  # unlabeled markers
    body += struct.pack("<i", 1) + rb  # rigid bodies
    body += struct.pack("<i", 1) + struct.pack("<ii", 5, 1) + rb  # one skeleton of one body
    body += struct.pack("<i", 1) + struct.pack("<i3ffhf", 1, 0, 0, 0, 0.01, 0, 0.0)  # labeled markers
    body += struct.pack("<i", 1) + struct.pack("<iii", 1, 1, 2) + struct.pack("<2f", 9, 9)  # force plates
    body += struct.pack("<i", 0)  # devices
    body += struct.pack("<IIdQQQh", 0, 0, 7.75, 1, 2, 3, 0)
    f = nn.parse_frame(nn.split_message(struct.pack("<HH", 7, len(body)) + body)[1], (3, 1))
    assert f.number == 42 and f.timestamp == 7.75 and len(f.bodies) == 1
    assert f.bodies[0].pos == (1.0, 0.5, -2.0) and f.bodies[0].tracking_valid


def rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def quat_of(m: np.ndarray) -> tuple[float, float, float, float]:
    """Shepperd's method (independent of the code under test)."""
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return x, y, z, w


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_heading_is_the_yaw_of_the_body_x_axis_with_roll_and_pitch(yaw, roll, pitch):
    # Z-up: R = Rz(yaw)·Ry(pitch)·Rx(roll); the body x axis projected on the ground points at yaw
    m = rot("z", yaw) @ rot("y", pitch) @ rot("x", roll)
    assert abs(math.remainder(yaw_of(quat_of(m), "z") - yaw, math.tau)) < 1e-6
    # the same body in Motive's Y-up axes: mocap = T·world with T mapping world (x, y, z) → (x, z, −y)
    t = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    assert abs(math.remainder(yaw_of(quat_of(t @ m @ t.T), "y") - yaw, math.tau)) < 1e-6
    p = t @ np.array([0.3, -0.7, 0.1])
    assert np.allclose(ground(tuple(p), "y"), (0.3, -0.7))


def test_the_emulator_pose_round_trips_in_both_up_axes():
    for up in ("y", "z"):
        pos, q = pose_to_natnet(0.5, -0.2, 2.0, up)
        assert np.allclose(ground(pos, up), (0.5, -0.2)) and abs(yaw_of(q, up) - 2.0) < 1e-9


def flipped(i: int, v: int) -> bytes:
    b = bytearray(nn.build_frame(1, BODIES, 1.0))
    b[i] = v
    return bytes(b)


HOSTILE = st.one_of(st.binary(max_size=300),
                    st.builds(lambda n, b: nn.message(nn.NAT_FRAMEOFDATA, struct.pack("<i", n) + b),
                              st.integers(-2**31, 2**31 - 1), st.binary(max_size=200)),
                    st.builds(lambda cut: nn.build_frame(1, BODIES, 1.0)[:cut], st.integers(0, 200)),
                    st.builds(flipped, st.integers(4, 150), st.integers(0, 255)))


@settings(max_examples=500, deadline=None)
@given(HOSTILE, st.sampled_from(nn.SUPPORTED))
def test_every_hostile_packet_is_parsed_or_counted(data, version):
    src = NatNetSource(ScaledClock(), ("127.0.0.1", 1510), ("127.0.0.1", 0), "robot1", version=version)
    src.names = {7: "robot1"}
    src.datagram_received(data, ("127.0.0.1", 1510))
    assert src.accepted + sum(src.drops.values()) <= 1
    assert src._q.qsize() == src.accepted


def natnet_cfg(port: int, **loop):
    cfg = config.load(ROOT / "configs" / "sim.yaml")
    cfg = replace(cfg, pose_source={"type": "natnet", "server": f"127.0.0.1:{port}", "rigid_body": "robot1"})
    return replace(cfg, loop=replace(cfg.loop, **loop)) if loop else cfg


def test_unicast_server_away_goes_stale_holds_the_wheels_and_resumes_when_it_is_back():
    from server_away import first_stop_after, run_with_server_away

    # the server is gone for a second, then a new one answers on the same port
    lp, gone, back = run_with_server_away(
        lambda truth, addr, clock: NatNetEmitter(truth, "robot1", addr, clock=clock, rate_hz=100),
        lambda em: em.command_port, natnet_cfg)
    s = lp.summary()
    first_stop = first_stop_after(lp, gone, back)
    assert first_stop - gone <= lp.p.pose_timeout_s + 0.05, "stale within pose_timeout_s (one tick of slack)"
    assert any("stale" in e for e in s["events"]) and any("resumed" in e for e in s["events"])
    assert s["arrived"], s
    assert s["pose"]["source"]["connects"] >= 2  # it asked the new server again, robotd never restarted
    print(f"\nstale after {(first_stop - gone) * 1000:.0f} ms (pose_timeout_s {lp.p.pose_timeout_s}); "
          f"{s['pose']['source']['connects']} connects")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.sampled_from(nn.SUPPORTED))
def test_hostile_model_definitions_and_server_info_raise_only_parse_errors(data, version):
    for parse in (lambda d: nn.parse_model_names(d, version), nn.parse_server_info):
        try:
            parse(data)
        except nn.ParseError:
            pass


class Sent:
    def __init__(self):
        self.to: list[tuple[int, tuple]] = []

    def is_closing(self):
        return False

    def sendto(self, data, addr):
        self.to.append((nn.split_message(data)[0], addr))


def test_model_definitions_are_asked_for_again_when_the_server_says_they_changed():
    clock = type("C", (), {"t": 0.0, "now": lambda self: self.t})()
    src = NatNetSource(clock, ("127.0.0.1", 1510), ("127.0.0.1", 0), "robot1")
    src.transport = Sent()
    server = ("127.0.0.1", 1510)
    src.datagram_received(nn.build_model_definitions({1: "robot1"}), server)
    body = [nn.RigidBody(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, True)]
    for k in range(5):  # models unchanged: no request
        clock.t = k * 0.01
        src.datagram_received(nn.build_frame(k + 1, body, clock.t), ("127.0.0.1", 1511))
    assert not src.transport.to and src.accepted == 5
    clock.t = 2.0  # Motive renamed the body: the frame says so; the new names are asked for once
    src.datagram_received(nn.build_frame(6, body, 2.0, models_changed=True), ("127.0.0.1", 1511))
    src.datagram_received(nn.build_frame(7, body, 2.01, models_changed=True), ("127.0.0.1", 1511))
    assert src.transport.to == [(nn.NAT_REQUEST_MODELDEF, server)]
    src.datagram_received(nn.build_model_definitions({1: "robot1-old", 2: "robot1"}), server)
    src.datagram_received(nn.build_frame(8, body, 2.02), ("127.0.0.1", 1511))
    assert src.drops["rigid body not in frame"] == 1  # robot1 is now id 2, not in this frame
    forged = nn.build_model_definitions({1: "robot1"})
    src.datagram_received(forged, ("127.0.0.1", 1511))  # not from the command port: ignored, counted
    assert src.names == {1: "robot1-old", 2: "robot1"}
    assert src.drops["reply not from the server's command port"] == 1
