"""Opt-in real-time scheduling for the thread that runs the control loop.

With ``loop.realtime_priority`` > 0 the loop's thread runs under ``SCHED_FIFO`` for the
mission: another process's work on the same core no longer delays a tick (the kernel runs a
ready FIFO thread before any normal one). It cannot help against the GIL (the recorder keeps
out of the way on its own, see :mod:`robotd.telemetry.quiet`) or against a hypervisor that
deschedules the whole virtual CPU.

Only the calling thread changes (Linux schedules threads, not processes): the recorder,
Foxglove relay and drive watchdog threads already exist when the mission starts and keep
normal priority. Threads started *during* the mission would inherit FIFO, so none of ours is.
Linux's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default)
keeps a FIFO thread that never sleeps from taking a core entirely.
"""

from __future__ import annotations

import os

_FIX = ("run robotd as root, or give its user a real-time limit (/etc/security/limits.conf: "
        "`<user> - rtprio 20`, then log in again), or set loop.realtime_priority: 0")


def supported() -> bool:
    return hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")


class LoopPriority:
    """``with LoopPriority(p):`` runs the block with the calling thread at SCHED_FIFO priority
    ``p`` and puts back what it had; ``p == 0`` changes nothing."""

    def __init__(self, priority: int):
        self.priority = priority
        self._saved: tuple[int, os.sched_param] | None = None
        self.applied = False

    def problem(self) -> str | None:
        """Why the priority cannot be had here (tried on the calling thread, then undone), or None."""
        if self.priority == 0:
            return None
        if not supported():
            return "SCHED_FIFO is not available on this system; set loop.realtime_priority: 0"
        try:
            with self:
                pass
        except OSError as e:
            return f"SCHED_FIFO priority {self.priority} was refused ({e.strerror}); {_FIX}"
        return None

    def __enter__(self) -> LoopPriority:
        if self.priority == 0:
            return self
        saved = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        self._saved, self.applied = saved, True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            policy, param = self._saved
            self._saved, self.applied = None, False
            os.sched_setscheduler(0, policy, param)
