"""The qtm pose source (through Qualisys's qtm-rt SDK) against our QTM RT server emulator: the
emulator's frames decoded by the SDK's own packet code, names from the parameters XML, NaN bodies,
connection loss with reconnection, a stream the SDK cannot frame."""

from __future__ import annotations

import asyncio
import math

import numpy as np
from qtm_rt.packet import QRTPacket

from robotd.runtime.clock import ScaledClock
from robotd_adapters import qtm_emit as qe
from robotd_adapters.qtm import QtmSource, body_names, yaw_of_matrix
from robotd_adapters.vicon_udp import MocapTransform


def test_emulator_frames_decode_in_qtm_rt_and_the_yaw_is_that_of_the_body_x_axis():
    th, roll = 2.2, 0.2
    c, s = math.cos(th), math.sin(th)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array(
        [[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    flat = tuple(r.flatten(order="F"))  # QTM's order: column by column
    data = qe.data_packet(123_456_789, 42, [((1.0, 2.0, 3.0), qe.rotation_z(0.0)), ((500.0, -250.0, 10.0), flat)])
    p = QRTPacket(data[8:])
    assert (p.timestamp, p.framenumber) == (123_456_789, 42)
    info, bodies = p.get_6d()
    assert info.body_count == 2
    pos, rot = bodies[1]
    assert np.allclose((pos.x, pos.y, pos.z), (500.0, -250.0, 10.0)) and np.allclose(rot.matrix, flat, atol=1e-6)
    assert abs(yaw_of_matrix(rot.matrix) - th) < 1e-6


def test_body_names_follow_the_xml_order():
    assert body_names(qe.parameters_xml(["table", "robot1", "x"])) == ["table", "robot1", "x"]


def run_source(em_kwargs=None, script=None, n=10):
    async def main():
        clock = ScaledClock()
        em = qe.QtmEmitter(lambda: (0.5, 0.7, -math.pi / 2), "robot1", ("127.0.0.1", 0), clock=clock,
                           rate_hz=200.0, **(em_kwargs or {}))
        await em.start()
        src = QtmSource(clock, "127.0.0.1", em.port, "robot1", MocapTransform())
        await src.open()
        task = asyncio.ensure_future(em.run(clock, 200.0))
        got = []
        try:
            async for p in src.poses():
                got.append(p)
                if script is not None:
                    script(len(got), em)
                if len(got) >= n:
                    break
        finally:
            task.cancel()
            await src.close()
            em.close()
        return src, got
    return asyncio.run(asyncio.wait_for(main(), 20))


def test_poses_by_name_with_qtm_timestamps_as_the_frame_clock():
    src, got = run_source()
    p = got[-1]
    assert (round(p.x, 6), round(p.y, 6), round(p.theta, 6)) == (0.5, 0.7, round(-math.pi / 2, 6))
    gaps = np.diff([g.frame_t for g in got])
    assert np.allclose(gaps, 1 / 200.0)  # µs timestamps → s, one frame apart


def test_connection_loss_reconnects_and_nan_bodies_are_not_visible():
    def script2(k, em):
        if k == 3:
            em.drop_clients()

    src, got = run_source(script=script2, n=8)
    assert src.connects >= 2 and len(got) == 8

    def hide(k, em):
        if k == 2:
            em.visible = False
            asyncio.get_running_loop().call_later(0.1, setattr, em, "visible", True)

    src, got = run_source(script=hide, n=6)
    assert src.drops["not visible (NaN pose)"] > 0


def test_a_size_field_out_of_range_closes_the_connection_and_it_comes_back():
    def corrupt(k, em):
        if k == 2:
            for w in list(em.streaming):
                w.write(qe.HEADER.pack(3, qe.DATA))  # size 3 < header: no framing after this
    src, got = run_source(script=corrupt, n=6)
    assert src.drops["packet size field out of range: reconnecting"] == 1 and src.connects >= 2


def test_qtm_gone_holds_the_wheels_and_the_mission_resumes_when_it_is_back():
    from dataclasses import replace

    from helpers import ROOT
    from server_away import first_stop_after, run_with_server_away

    from robotd import config

    def qtm_cfg(port: int):  # noqa: ANN202 — a Config
        cfg = config.load(ROOT / "configs" / "sim.yaml")
        return replace(cfg, pose_source={"type": "qtm", "host": f"127.0.0.1:{port}", "body": "robot1"})

    lp, gone, back = run_with_server_away(
        lambda truth, addr, clock: qe.QtmEmitter(truth, "robot1", addr, clock=clock, rate_hz=100),
        lambda em: em.port, qtm_cfg)
    s = lp.summary()
    assert first_stop_after(lp, gone, back) - gone <= lp.p.pose_timeout_s + 0.05
    assert any("resumed" in e for e in s["events"]) and s["arrived"], s
    assert s["pose"]["source"]["connects"] >= 2


def test_hostile_qtm_streams_never_raise_and_never_hang():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from robotd_adapters.qtm import _GuardedProtocol

    good = qe.data_packet(1000, 1, [((1.0, 2.0, 0.0), qe.rotation_z(0.3))])
    framed = st.builds(lambda kind, body: qe.packet(kind, body), st.integers(0, 12), st.binary(max_size=120))
    part = st.one_of(framed, st.just(good), st.binary(max_size=40),
                     st.builds(lambda cut: good[:cut], st.integers(0, len(good))))

    @settings(max_examples=300, deadline=None)
    @given(st.lists(part, max_size=8), st.integers(1, 64))
    def check(parts, chunk):
        loop = asyncio.new_event_loop()
        try:
            src = QtmSource(ScaledClock(), "127.0.0.1", 1, "robot1", MocapTransform())
            src.index = 0
            proto = _GuardedProtocol(src, loop=loop)
            proto.set_on_packet(src._packet)

            class T:
                closed = False

                def close(self):
                    self.closed = True

                def write(self, data):
                    pass

            proto.transport = T()
            stream = b"".join(parts)
            for i in range(0, len(stream), chunk):
                if proto.transport.closed:
                    break
                proto.data_received(stream[i:i + chunk])
            assert src._q.qsize() == src.accepted
        finally:
            loop.close()

    check()
