"""Assemble a daemon from a config and run one mission: adapters, clock, loop, signals."""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable

from robotd import adapters
from robotd.adapters import AdapterContext
from robotd.clock import ScaledClock
from robotd.config import Config
from robotd.loop import ControlLoop, Progress
from robotd.outliers import OutlierGate
from robotd.schema import ConfigError

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def build(cfg: Config, speed: float = 1.0, on_progress: Callable[[Progress], None] | None = None,
          clock: ScaledClock | None = None, shared: dict | None = None) -> ControlLoop:
    """The loop with its adapters. ``shared`` pre-seeds what adapters share (the demo puts the
    simulated robot behind the mock firmware there, so the sim source sees the same robot)."""
    clock = clock or ScaledClock(speed)
    ctx = AdapterContext(clock=clock, start=cfg.start, seed=cfg.sim.seed, loop_rate_hz=cfg.loop.rate_hz,
                         shared=shared if shared is not None else {})
    source = adapters.create(adapters.POSE_SOURCES, cfg.adapter_node("pose_source"), ctx)
    sink = adapters.create(adapters.DRIVE_SINKS, cfg.adapter_node("drive"), ctx)
    if speed != 1.0 and not (source.simulated and sink.simulated):
        real = [n for n, a in (("pose_source", source), ("drive", sink)) if not a.simulated]
        raise ConfigError(
            "--speed", f"only allowed when every adapter is simulated; {', '.join(real)} is real hardware"
        )
    gate = OutlierGate(cfg.outliers) if cfg.outliers is not None else None
    return ControlLoop(cfg.world, cfg.goal, cfg.make_controller(), cfg.limits, source, sink, clock, cfg.loop,
                       on_progress, gate)


async def run_loop(loop: ControlLoop) -> int | None:
    """Run until the mission ends; returns the signal exit code if a signal ended it."""
    got: list[int] = []
    aio = asyncio.get_running_loop()

    def on_signal(sig: signal.Signals) -> None:
        got.append(SIGNAL_EXIT[sig])
        loop.request_stop("aborted", f"{sig.name} received")

    for sig in SIGNAL_EXIT:
        aio.add_signal_handler(sig, on_signal, sig)
    try:
        await loop.run()
    finally:
        for sig in SIGNAL_EXIT:
            aio.remove_signal_handler(sig)
    return got[0] if got else None


def run_mission(cfg: Config, speed: float = 1.0,
                on_progress: Callable[[Progress], None] | None = None) -> tuple[dict, int]:
    """Run one mission; returns (summary, exit code: 0 arrived, 1 not, 130/143 on a signal)."""
    loop = build(cfg, speed, on_progress)
    sig_code = asyncio.run(run_loop(loop))
    summary = loop.summary()
    if sig_code is not None:
        return summary, sig_code
    return summary, 0 if summary["arrived"] else 1
