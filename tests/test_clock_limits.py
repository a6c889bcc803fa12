"""Tick schedule on a fake clock, and the limits layer's guarantees."""

import asyncio
import math
import time

from hypothesis import assume, given
from hypothesis import strategies as st

from robotd.control.limits import Limits
from robotd.runtime.clock import ScaledClock, TickSchedule


def test_deadlines_do_not_drift_under_jitter():
    s = TickSchedule(10.0, 0.01)
    deadlines = [s.deadline]
    for k in range(1, 10001):
        # work finishes at a jittery time inside each period
        now = deadlines[-1] + 0.003 + 0.004 * ((k * 7919) % 13) / 13
        deadlines.append(s.advance(now))
    assert s.overruns == 0
    assert deadlines[-1] == 10.0 + 10000 * 0.01
    assert all(abs(d - (10.0 + k * 0.01)) < 1e-9 for k, d in enumerate(deadlines))


def test_overrun_is_counted_and_next_tick_is_not_doubled():
    s = TickSchedule(0.0, 0.01)
    assert s.advance(0.005) == 0.01
    # tick at 0.01 takes 25 ms: deadlines 0.02 and 0.03 are missed, not run back to back
    nxt = s.advance(0.035)
    assert s.overruns == 1
    assert math.isclose(nxt, 0.04)
    assert math.isclose(s.advance(0.041), 0.05) and s.overruns == 1


def test_overrun_landing_exactly_on_a_deadline_moves_past_it():
    s = TickSchedule(0.0, 0.5)
    # the tick at 0 finished exactly at the deadline 1.0: 0.5 and 1.0 are gone, the next is 1.5
    assert s.advance(1.0) == 1.5 and s.overruns == 1


finite = st.floats(-50, 50, allow_nan=False)
lims = st.builds(Limits, st.floats(0.05, 3), st.floats(0.1, 20), st.floats(0.1, 50), st.floats(0.1, 200))


@given(lims, finite, finite, st.floats(-3, 3), st.floats(-20, 20), st.sampled_from([0.002, 0.01, 0.05]))
def test_commands_never_exceed_limits(lim, v, w, vp, wp, dt):
    # the previous command was itself within the speed limits
    vp = max(-lim.v_max, min(lim.v_max, vp))
    wp = max(-lim.omega_max, min(lim.omega_max, wp))
    v2, w2 = lim.apply(v, w, vp, wp, dt)
    eps = 1e-9
    assert abs(v2) <= lim.v_max + eps and abs(w2) <= lim.omega_max + eps
    assert abs(v2 - vp) <= lim.accel_max * dt + eps
    assert abs(w2 - wp) <= lim.alpha_max * dt + eps


@given(lims, finite, finite)
def test_speed_saturation_keeps_curvature(lim, v, w):
    assume(abs(v) > 1e-6)
    big = Limits(lim.v_max, lim.omega_max, 1e9, 1e9)
    v2, w2 = big.apply(v, w, 0.0, 0.0, 0.01)
    assert v2 * v >= 0 and w2 * w >= 0  # same direction, scaled
    assert math.isclose(w2 * v, w * v2, rel_tol=1e-9, abs_tol=1e-12)
    assert abs(v2) <= lim.v_max + 1e-12 and abs(w2) <= lim.omega_max + 1e-12
    # and as large as allowed: one of the bounds is active, or nothing was scaled
    assert (math.isclose(abs(v2), lim.v_max) or math.isclose(abs(w2), lim.omega_max)
            or (v2, w2) == (v, w))


@given(lims, st.floats(-1, 1), st.floats(-1, 1))
def test_accel_limit_keeps_curvature_when_feasible(lim, v, w):
    assume(abs(v) > 1e-3)
    # from rest, scaling toward the target is always feasible: curvature is kept
    v2, w2 = lim.apply(v, w, 0.0, 0.0, 0.01)
    assert math.isclose(w2 * v, w * v2, rel_tol=1e-9, abs_tol=1e-12)


def test_an_overrun_ending_on_a_deadline_schedules_the_very_next_one():
    # finishing at n·period exactly (as floats): the next deadline is (n+1)·period, never n·period
    # (in the past) nor (n+2)·period (a tick skipped); float rounding puts some n on either side
    for period in (0.01, 1 / 60, 0.005):
        for n in range(2, 1500):
            s = TickSchedule(0.0, period)
            now = n * period
            nxt = s.advance(now)
            assert now < nxt and s.k == n + 1 and nxt == s.start + (n + 1) * period, (period, n, nxt)


def test_scaled_clock_runs_speed_times_the_monotonic_clock():
    # bracketed by monotonic readings, so exact whatever the load: mission time advances `speed` s per s
    c = ScaledClock(5.0)
    m1, n1, m2 = time.monotonic(), c.now(), time.monotonic()
    asyncio.run(c.sleep_until(n1 + 0.05))
    m3, n2, m4 = time.monotonic(), c.now(), time.monotonic()
    assert n2 >= n1 + 0.05  # a sleep never returns early
    assert (m3 - m2) * 5.0 - 1e-9 <= n2 - n1 <= (m4 - m1) * 5.0 + 1e-9
