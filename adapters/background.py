"""What a network pose source runs beside the mission: its connect / keep-alive / reconnect task
and the queue of newest poses it fills. Shared by the NatNet and QTM sources, whose ``open()``
starts the task, ``poses()`` hands on what it queued and ``close()`` ends it whatever it was doing
(a half-done handshake, a backoff sleep), so closing never hangs or raises."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from robotd.runtime.adapters import PoseSample


async def queued_poses(q: asyncio.Queue[PoseSample]) -> AsyncIterator[PoseSample]:
    """Every pose the background task queued, as it comes (the PoseSource ``poses()``)."""
    while True:
        yield await q.get()


async def end_task(task: asyncio.Task | None) -> None:
    """Cancel the connect/reconnect task and wait until it has ended; its own error is not the
    closer's (it was reported as a drop or ``last_error`` where it happened)."""
    if task is None:
        return
    task.cancel()
    try:
        await task
    except (asyncio.CancelledError, Exception):  # noqa: BLE001 — closing, whatever it was doing
        pass
