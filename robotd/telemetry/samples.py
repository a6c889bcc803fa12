"""The pose measurement every source yields, the loop judges and the telemetry publishes.

It sits here, below the runtime, so that the runtime (which owns the loop and imports the
publisher) and the telemetry (which publishes the sample) import one way: runtime → telemetry.
Adapter authors import it as ``robotd.runtime.adapters.PoseSample`` (re-exported there).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PoseSample"]


@dataclass(frozen=True, slots=True)
class PoseSample:
    """A pose measurement. ``t`` is when it was measured, on the daemon's clock.

    ``frame_t`` is the mocap's own time of the frame (s, any epoch: NatNet's and QTM's frame
    timestamps, Vicon's frame number / rate), or None for a source that only knows when a pose
    arrived. The outlier gate judges "could the robot have moved there" against the time between
    frames when both poses have one, so a burst of frames delayed in the network or by a stalled
    event loop is judged by when it was measured, not by when it arrived.
    """

    t: float
    x: float
    y: float
    theta: float
    frame_t: float | None = None
