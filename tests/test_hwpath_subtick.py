"""Sub-tick commands: error diffusion in robotd.runtime.resolution, and the coroware_serial sink
delivering the average of a request finer than one tick over a real pseudo-terminal (HIL)."""

import asyncio
import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robotd.plant.wheels import Kinematics
from robotd.runtime.resolution import SubTick
from robotd_adapters.coroware import CorowareSerialSink
from robotd_adapters.coroware_mock import MockFirmware

MOGO = re.compile(r"^mogo 1:(-?\d+) 2:(-?\d+)$")


def geometry_ticks(v, w, d=0.1, ticks_per_rev=624, period=1 / 60, track=0.3, mult=1.875):
    """(left, right) fractional ticks per PID period straight from the wheel geometry."""
    per_m = ticks_per_rev / (math.pi * d) * period
    half = 0.5 * track * mult
    return (v - w * half) * per_m, (v + w * half) * per_m


@given(st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=300))
def test_running_sum_of_sent_ticks_stays_within_half_a_tick_of_the_request(xs):
    q = SubTick(1)
    sent = 0
    for i, x in enumerate(xs):
        sent += q.quantise((x,))[0]
        assert abs(sent - sum(xs[: i + 1])) <= 0.5 + 1e-9


def test_a_constant_fraction_comes_out_as_its_share_of_whole_ticks():
    q = SubTick(2)
    out = [q.quantise((0.25, -0.4)) for _ in range(100)]
    assert sum(o[0] for o in out) == 25 and sum(o[1] for o in out) == -40
    assert set(o[0] for o in out) == {0, 1}
    plain = SubTick(2, enabled=False)  # what the sink did before: every command rounds to 0
    assert {plain.quantise((0.25, -0.4)) for _ in range(100)} == {(0, 0)}


def test_the_residual_is_dropped_on_reset_and_on_an_all_zero_request():
    q = SubTick(2)
    q.quantise((0.4, 0.4))
    assert q.residual != [0.0, 0.0]
    q.reset()
    assert q.residual == [0.0, 0.0]
    q.quantise((0.4, 0.4))
    assert q.quantise((0.0, 0.0)) == (0, 0) and q.residual == [0.0, 0.0]


def test_a_saturated_channel_does_not_wind_up():
    q = SubTick(1, limit=127)
    for _ in range(50):
        assert q.quantise((130.0,)) == (127,)
    assert abs(q.residual[0]) <= 1.0
    assert q.quantise((100.0,)) == (101,)  # at most one tick owed afterwards


@given(st.floats(0.3, 0.6), st.floats(-3.0, 3.0))
def test_saturation_keeps_the_curvature_with_sub_tick_commands(v, w):
    kin = Kinematics()
    q = SubTick(2, kin.max_ticks)
    left, right = geometry_ticks(v, w)
    n = 60
    sums = [0, 0]
    for _ in range(n):
        c1, c2, k = kin.to_channels(v, w, q)
        assert max(abs(c1), abs(c2)) <= kin.max_ticks
        sums[0] += c1
        sums[1] += -c2  # channel 2 is inverted by default
    # the averages are the request scaled by the one saturation factor k: same curvature
    assert abs(sums[0] / n - k * left) <= 1 / n + 1e-9
    assert abs(sums[1] / n - k * right) <= 1 / n + 1e-9


def test_resolution_is_what_one_tick_is_worth_for_the_wheels():
    for d, mult in ((0.1, 1.875), (0.12, 1.0)):
        kin = Kinematics(wheel_diameter_m=d, track_multiplier=mult)
        r = kin.resolution()
        one_tick = math.pi * d / 624 * 60  # m/s of one tick per 1/60 s PID period
        assert math.isclose(r["m_per_s_per_tick"], one_tick)
        # a one-tick difference between the sides, over the effective track
        assert math.isclose(r["rad_per_s_per_tick"], one_tick / (0.3 * mult))
    assert round(Kinematics(wheel_diameter_m=0.12).resolution()["m_per_s_per_tick"], 4) == 0.0362


async def drive_constant(v, w, n, subtick=True, fault=None):
    """Hand the sink one constant (v, ω) until the board has heard ``n`` mogo commands."""
    kin = Kinematics()
    fw = MockFirmware(None, kin, 115200)
    await fw.start()
    sink = CorowareSerialSink(fw.path, 115200, kin, subtick=subtick)
    try:
        await sink.open()

        def mogos():
            return [tuple(int(g) for g in m.groups()) for c in fw.commands if (m := MOGO.match(c))]

        async def until(cond):
            while not cond():
                await sink.send(v, w)
                await asyncio.sleep(0.002)  # the loop's own pace between commands; the wait is the condition

        await asyncio.wait_for(until(lambda: len(mogos()) >= n), 20)
        if fault:
            fw.inject(fault)
            await asyncio.wait_for(until(lambda: sink.faults), 20)
            residual_after_fault = list(sink.subtick.residual)
        else:
            residual_after_fault = None
        await sink.stop()
        return mogos()[:n], list(sink.subtick.residual), residual_after_fault, sink.diagnostics()
    finally:
        await sink.close()
        fw.close()


@pytest.mark.parametrize("v, w", [(0.006, 0.0), (0.004, 0.02), (0.0, -0.015)])
def test_the_board_hears_the_request_on_average_even_below_one_tick(v, w):
    left, right = geometry_ticks(v, w)
    assert max(abs(left), abs(right)) < 0.5  # plain rounding would send 0 every time
    n = 200
    cmds, residual, _, diag = asyncio.run(drive_constant(v, w, n))
    mean1 = sum(c[0] for c in cmds) / n
    mean2 = sum(-c[1] for c in cmds) / n
    assert abs(mean1 - left) <= 1.0 / n + 1e-9 and abs(mean2 - right) <= 1.0 / n + 1e-9, (mean1, mean2, left, right)
    assert residual == [0.0, 0.0]  # dropped by the stop
    assert diag["resolution"]["subtick"] is True
    assert math.isclose(diag["resolution"]["m_per_s_per_tick"], math.pi * 0.1 / 624 * 60)


def test_without_sub_tick_the_same_request_never_moves_a_wheel():
    cmds, *_ = asyncio.run(drive_constant(0.006, 0.0, 50, subtick=False))
    assert set(cmds) == {(0, 0)}


def test_a_fault_drops_the_carried_residual():
    _, _, after_fault, _ = asyncio.run(drive_constant(0.006, 0.0, 20, fault="nak"))
    assert after_fault == [0.0, 0.0]
