"""A host-side watchdog for drives whose board has none of its own.

The loop feeds it on every command it hands to the drive. If it has not been fed for
``timeout_s`` while the wheels may be moving, a thread of its own calls ``trip()`` (the drive's
emergency stop) — so a blocked or starved event loop still stops the wheels. It cannot help
when the whole process is frozen (SIGSTOP, a debugger, swap): then no thread runs.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class Watchdog:
    def __init__(self, timeout_s: float, trip: Callable[[], None], name: str = "robotd-watchdog"):
        self.timeout_s = timeout_s
        self._trip = trip
        self._cond = threading.Condition()
        self._fed = time.monotonic()
        self._armed = False
        self._closed = False
        self.trips: list[tuple[float, float]] = []  # (monotonic time of the trip, seconds unfed)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    def feed(self, moving: bool) -> None:
        """A command was handed over; ``moving`` is False for a stop (nothing to guard then)."""
        with self._cond:
            self._fed = time.monotonic()
            if moving and not self._armed:
                self._armed = True
                self._cond.notify()
            self._armed = moving

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        if self._thread.is_alive():
            self._thread.join(1.0)

    def _run(self) -> None:
        with self._cond:
            while not self._closed:
                if not self._armed:
                    self._cond.wait()
                    continue
                remaining = self._fed + self.timeout_s - time.monotonic()
                if remaining > 0:
                    self._cond.wait(remaining)
                    continue
                self._armed = False  # once per silence; the next command re-arms it
                now = time.monotonic()
                self.trips.append((now, now - self._fed))
                self._cond.release()
                try:
                    self._trip()
                except Exception:  # noqa: BLE001, S110 — the thread must survive a dead line; the loop reports it
                    pass
                finally:
                    self._cond.acquire()
