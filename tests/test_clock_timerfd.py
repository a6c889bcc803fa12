"""The clock's kernel-delivered wake-ups (robotd/runtime/clock.py, robotd/runtime/timerfd.py):
never early against the kernel's own CLOCK_MONOTONIC, no spinning, several sleepers at once,
cancellation, and the asyncio fallback where there is no timerfd."""

from __future__ import annotations

import asyncio
import sys
import time

import pytest

from robotd.runtime import timerfd
from robotd.runtime.clock import ScaledClock

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timerfd is Linux only")


def kernel_now() -> float:
    return time.clock_gettime(time.CLOCK_MONOTONIC)  # independent of time.monotonic's implementation


@linux_only
def test_timerfd_fires_at_the_absolute_deadline_not_before():
    import select

    t = timerfd.Timerfd()
    try:
        deadline = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 20_000_000
        t.arm(deadline)
        assert t.clear() == 0  # not yet: non-blocking read finds nothing
        r, _, _ = select.select([t.fd], [], [], 2.0)
        assert r == [t.fd]
        assert time.clock_gettime_ns(time.CLOCK_MONOTONIC) >= deadline
        assert t.clear() == 1
        t.arm(1)  # a deadline long past fires at once
        assert select.select([t.fd], [], [], 2.0)[0] == [t.fd]
    finally:
        t.close()
    assert t.fd == -1


@linux_only
def test_clock_uses_the_timerfd_and_does_not_spin():
    c = ScaledClock()
    assert c.timer == "timerfd" and c.spin_s == 0.0, c.timer_problem
    ran = 0

    async def count_loop_turns() -> None:
        nonlocal ran
        while True:
            ran += 1
            await asyncio.sleep(0.01)

    async def main() -> tuple[float, float]:
        bg = asyncio.ensure_future(count_loop_turns())
        await asyncio.sleep(0)
        cpu0, t0 = time.thread_time(), c.now()
        for k in range(1, 41):  # 40 ticks of 5 ms
            await c.sleep_until(t0 + k * 0.005)
            assert kernel_now() >= c._t0 + t0 + k * 0.005 - 1e-9  # never early
        bg.cancel()
        return time.thread_time() - cpu0, c.now() - t0

    cpu, wall = asyncio.run(main())
    # the old hybrid spun the last 1.2 ms of every 5 ms tick: ≥ 24 % of the 0.2 s on this thread;
    # woken by the kernel the thread is asleep nearly all the time (a loaded machine only adds wall time)
    assert wall >= 0.2
    assert cpu < 0.1 * wall, (cpu, wall)
    c.close()


@linux_only
def test_concurrent_sleepers_wake_in_deadline_order_and_cancel_cleanly():
    c = ScaledClock(10.0)  # --speed 10: mission seconds are 0.1 s real
    order: list[str] = []

    async def sleeper(name: str, t: float) -> None:
        await c.sleep_until(t)
        assert c.now() >= t
        order.append(name)

    async def main() -> None:
        t0 = c.now()
        late = asyncio.ensure_future(sleeper("late", t0 + 0.4))
        gone = asyncio.ensure_future(sleeper("cancelled", t0 + 0.1))
        early = asyncio.ensure_future(sleeper("early", t0 + 0.2))
        await asyncio.sleep(0)
        gone.cancel()
        await asyncio.gather(late, early)
        with pytest.raises(asyncio.CancelledError):
            await gone

    asyncio.run(main())
    assert order == ["early", "late"]
    # the same clock in a second event loop (serve runs missions one asyncio.run at a time in tests)
    asyncio.run(sleeper("again", c.now() + 0.05))
    assert order[-1] == "again"
    c.close()


def test_a_past_deadline_still_yields_to_the_event_loop():
    c = ScaledClock()
    seen = []

    async def main() -> None:
        other = asyncio.ensure_future(asyncio.sleep(0))
        other.add_done_callback(lambda _: seen.append("other ran"))
        await c.sleep_until(c.now() - 1.0)  # already late: returns, but only after a turn of the loop
        await asyncio.sleep(0)

    asyncio.run(main())
    assert seen == ["other ran"]


@pytest.mark.parametrize("speed", [1.0, 20.0])
def test_fallback_without_timerfd_never_returns_early(speed: float):
    c = ScaledClock(speed, precise=False)
    assert c.timer == "asyncio"
    # real time keeps the old hybrid (the spin covers asyncio's late wake); an accelerated run never spins
    assert c.spin_s == (0.0012 if speed == 1.0 else 0.0)

    async def main() -> None:
        for _ in range(5):
            t = c.now() + 0.01 * speed
            await c.sleep_until(t)
            assert c.now() >= t

    asyncio.run(main())


def test_an_event_loop_without_add_reader_falls_back(monkeypatch):
    c = ScaledClock()

    def no_readers(*a, **k):  # noqa: ANN002, ANN003 — as a Proactor loop answers
        raise NotImplementedError("add_reader")

    async def main() -> None:
        monkeypatch.setattr(asyncio.get_running_loop(), "add_reader", no_readers)
        t = c.now() + 0.02
        await c.sleep_until(t)
        assert c.now() >= t

    asyncio.run(main())
    assert c.timer == "asyncio" and "add_reader" in c.timer_problem and c.spin_s == 0.0012


@linux_only
def test_a_wake_up_with_a_later_sleeper_leaves_the_timer_armed_and_not_readable():
    """The waker re-arms instead of reading the expiry count (one system call per wake-up): the
    kernel must then report the descriptor not readable, or the event loop would call it in a loop."""
    import select

    c = ScaledClock(1.0)
    readable: list[bool] = []

    async def main() -> None:
        t0 = c.now()
        later = asyncio.ensure_future(c.sleep_until(t0 + 0.3))
        await c.sleep_until(t0 + 0.02)
        readable.append(bool(select.select([c._waker.tfd.fd], [], [], 0)[0]))
        await later
        t1 = time.process_time()
        await c.sleep_until(c.now() + 0.2)  # a sleep alone: the process stays off the CPU
        readable.append(time.process_time() - t1 < 0.05)

    asyncio.run(main())
    c.close()
    assert readable == [False, True]
