"""When the control loop's next tick is near, so that a writer thread of the same process keeps
off the interpreter lock.

The MCAP writer is Python. A recorder thread holding the GIL when the loop's timer fires makes
the tick wait for it — up to the interpreter's switch interval, or longer, since the spin that
covers the timer's own lateness hands the lock back and forth. Measured on the soak's hardware
path (8 missions, 10,900 ticks at 200 Hz, idle): 40 ticks over 0.5 ms late, 75 % of them while
the recorder was writing (it writes in 5 % of the ticks' windows); with the writer paused near
each tick, 11 — recording off altogether gives 7. A shorter switch interval (0.5 ms) did not
help (41): it is contention, not one long hold.

The loop calls :meth:`QuietWindow.close_at` before each sleep with the moment its next tick
starts to matter; the writer asks :meth:`open_for` before each message and, when the window is
closed, :meth:`wait` s for the tick to end. With no loop in the process (``robotd record``) the
window is always open.
"""

from __future__ import annotations

import math
import threading
import time


class QuietWindow:
    def __init__(self) -> None:
        self._closes = math.inf  # time.monotonic() at which the writer must pause
        self._tick_over = threading.Event()

    def close_at(self, t_mono: float) -> None:
        """Loop side, once per tick: the writer may run until ``t_mono``."""
        self._closes = t_mono
        self._tick_over.set()

    def release(self) -> None:
        """Loop side, when the mission ends: no more ticks to protect."""
        self.close_at(math.inf)

    def open_for(self) -> float:
        """Writer side: seconds left before the next tick needs the interpreter (≤ 0: closed)."""
        return self._closes - time.monotonic()

    def wait(self, timeout: float, need: float = 0.0) -> None:
        """Writer side: unless the window is open for more than ``need`` seconds, block until the
        current tick is over (its loop called ``close_at``), at most ``timeout``: a loop that
        stalls or dies never stops the log."""
        self._tick_over.clear()
        if self.open_for() <= need:  # close_at may have run between the caller's check and clear()
            self._tick_over.wait(timeout)
