"""Clocks and the fixed-rate tick schedule.

The loop asks a clock for ``now()`` and awaits ``sleep_until(t)``; everything
downstream (pose ages, the hybrid guard, mission timeouts) uses that clock's
seconds. :class:`ScaledClock` runs the same loop N× faster for `--speed N` when
every adapter is simulated.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
import time
from typing import Protocol

from robotd.runtime.timerfd import Timerfd, timerfd_problem


class Clock(Protocol):
    speed: float

    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...


class _Waker:
    """Every sleeper of one clock on one event loop, woken by one timerfd armed (absolute,
    CLOCK_MONOTONIC) for the earliest deadline: the kernel ends the event loop's wait at that
    nanosecond instead of at epoll's next whole millisecond, so nothing has to spin. The loop's
    ticks and a simulated source's frames sleep on the same clock at once, hence the heap."""

    def __init__(self, aio: asyncio.AbstractEventLoop):
        self.aio = aio
        self.tfd = Timerfd()
        self.heap: list[tuple[int, int, asyncio.Future]] = []
        self.seq = itertools.count()
        self.armed: int | None = None  # the deadline the timerfd is set for (ns), None when disarmed
        try:
            aio.add_reader(self.tfd.fd, self._fire)
        except BaseException:
            self.tfd.close()
            raise

    def wait(self, deadline_ns: int) -> asyncio.Future:
        fut = self.aio.create_future()
        heapq.heappush(self.heap, (deadline_ns, next(self.seq), fut))
        if self.armed is None or deadline_ns < self.armed:
            self.tfd.arm(deadline_ns)
            self.armed = deadline_ns
        return fut

    def _fire(self) -> None:
        now = time.monotonic_ns()
        heap = self.heap
        while heap and (heap[0][0] <= now or heap[0][2].done()):
            fut = heapq.heappop(heap)[2]
            if not fut.done():  # a cancelled sleeper stays in the heap until its turn
                fut.set_result(None)
        if heap:
            # re-arming resets the expiry count (the descriptor stops being readable): no read()
            # needed, one system call per wake-up instead of two (tests/test_clock_timerfd.py)
            self.tfd.arm(heap[0][0])
            self.armed = heap[0][0]
        else:
            self.tfd.clear()
            self.armed = None  # nothing waits: the timer stays unarmed (it fired once, it is spent)

    def close(self) -> None:
        if not self.aio.is_closed():
            self.aio.remove_reader(self.tfd.fd)
        self.tfd.close()
        for _, _, fut in self.heap:
            if not fut.done():
                fut.cancel()
        self.heap.clear()


class ScaledClock:
    """Monotonic time × ``speed`` (1 = real time).

    Sleeps end on a timerfd armed for the absolute deadline (robotd/runtime/timerfd.py): the
    kernel wakes the event loop within microseconds of it, with no spinning, at any ``speed``.
    Where there is no timerfd (not Linux, or an event loop without ``add_reader``) sleeps fall
    back to asyncio's timer, which wakes up to 1 ms late (epoll's timeout is whole
    milliseconds, rounded up): at ``speed`` 1 the last ``spin_s`` is then covered by yielding
    spins (~12 % of a core at 200 Hz), an accelerated run never spins (its ticks are late
    instead). ``spin_s`` is 0 while the timerfd is in use, so the loop's quiet-window margin
    knows the clock does not spin.
    """

    def __init__(self, speed: float = 1.0, spin_s: float = 0.0012, precise: bool = True):
        self.speed = float(speed)
        self._fallback_spin_s = spin_s if self.speed == 1.0 else 0.0
        # why the precise wake-up is not used ("" while it is): shown by `robotd run --json`'s loop
        self.timer_problem = timerfd_problem() if precise else "disabled"
        self.spin_s = self._fallback_spin_s if self.timer_problem else 0.0
        self._waker: _Waker | None = None
        self._t0 = time.monotonic()

    @property
    def timer(self) -> str:
        """How sleeps end: ``timerfd`` or ``asyncio`` (the fallback)."""
        return "asyncio" if self.timer_problem else "timerfd"

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    def _waker_for(self, aio: asyncio.AbstractEventLoop) -> _Waker | None:
        w = self._waker
        if w is not None and w.aio is aio:
            return w
        if w is not None:  # a clock reused by a later asyncio.run: the old loop's waker goes
            w.close()
            self._waker = None
        try:
            self._waker = _Waker(aio)
        except (OSError, NotImplementedError, RuntimeError) as e:  # e.g. a Proactor loop: no add_reader
            self.timer_problem = f"{type(e).__name__}: {e}"
            self.spin_s = self._fallback_spin_s
            return None
        return self._waker

    async def sleep_until(self, t: float) -> None:
        if not self.timer_problem:
            waker = self._waker_for(asyncio.get_running_loop())
            if waker is not None:
                await self._sleep_precise(waker, t)
                return
        await self._sleep_fallback(t)

    async def _sleep_precise(self, waker: _Waker, t: float) -> None:
        if self.now() >= t:
            # always give the event loop a turn: a caller that is already past its deadline
            # (a source asked for 10 MHz) would otherwise never let signals or ticks run
            await asyncio.sleep(0)
            return
        while self.now() < t:  # a float hair short after the wake-up: the re-armed timer fires at once
            await waker.wait(math.ceil((self._t0 + t / self.speed) * 1e9))

    async def _sleep_fallback(self, t: float) -> None:
        real = (t - self.now()) / self.speed
        if real > self.spin_s:
            await asyncio.sleep(real - self.spin_s)
        else:
            await asyncio.sleep(0)  # a turn for the event loop, as above
        while self.now() < t:  # spins only with spin_s (real time); otherwise sleeps the rest
            await asyncio.sleep((t - self.now()) / self.speed if self.spin_s == 0.0 else 0)

    def close(self) -> None:
        """Give back the timerfd (also done when the clock is collected)."""
        if self._waker is not None:
            self._waker.close()
            self._waker = None


class TickSchedule:
    """Absolute deadlines ``start + k·period``: no drift, and an overrun skips the
    deadlines it missed (counted) instead of running them back to back."""

    __slots__ = ("start", "period", "k", "overruns")

    def __init__(self, start: float, period: float):
        self.start = start
        self.period = period
        self.k = 0
        self.overruns = 0

    @property
    def deadline(self) -> float:
        return self.start + self.k * self.period

    def advance(self, now: float) -> float:
        """Called when a tick's work is done at ``now``; returns the next deadline."""
        self.k += 1
        if now > self.deadline:
            missed = int((now - self.start) / self.period) + 1 - self.k
            self.overruns += 1
            self.k += max(missed, 0)
            if self.deadline <= now:  # float edge: never schedule in the past
                self.k += 1
        return self.deadline
