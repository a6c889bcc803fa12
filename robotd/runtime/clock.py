"""Clocks and the fixed-rate tick schedule.

The loop asks a clock for ``now()`` and awaits ``sleep_until(t)``; everything
downstream (pose ages, the hybrid guard, mission timeouts) uses that clock's
seconds. :class:`ScaledClock` runs the same loop N× faster for `--speed N` when
every adapter is simulated.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol


class Clock(Protocol):
    speed: float

    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...


class ScaledClock:
    """Monotonic time × ``speed`` (1 = real time).

    Sleeps are hybrid: asyncio's timer for all but the last ``spin_s`` of real
    time, then yielding spins. The event loop's timer wakes up to 1 ms late by
    construction (epoll's timeout is whole milliseconds, rounded up) plus whatever
    callbacks are ready at that wake, so the spin covers a little more than that
    millisecond: 0.8 ms left one tick in 20 late by 0.3–1 ms in the soak's
    hardware path (per-mission p99 up to 1.15 ms); 1.2 ms keeps it near 0.4 ms
    for ~12 % more of a core at 200 Hz.
    """

    def __init__(self, speed: float = 1.0, spin_s: float = 0.0012):
        self.speed = float(speed)
        self.spin_s = spin_s
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    async def sleep_until(self, t: float) -> None:
        real = (t - self.now()) / self.speed
        if real > self.spin_s:
            await asyncio.sleep(real - self.spin_s)
        else:
            # always give the event loop a turn: a caller that is already past its deadline
            # (a source asked for 10 MHz) would otherwise never let signals or ticks run
            await asyncio.sleep(0)
        while self.now() < t:
            await asyncio.sleep(0)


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
