"""Commands finer than a drive's resolution: error diffusion (first-order sigma-delta).

A drive that only takes whole units (encoder ticks per PID period, PWM steps, …) turns a small
request into 0 by rounding, so a robot creeping towards its goal stops short and stands there.
:class:`SubTick` carries each channel's rounding residual into the next command instead: the
integers sent average to the request (the running sum of ``sent − requested`` stays within half a
unit), so 0.3 ticks comes out as 0, 0, 1, 0, 0, 1, … Any drive with a coarse resolution can use
it; the CoroWare sink and the hardware-like plant of ``robotd sim`` both do.
"""

from __future__ import annotations

import math


class SubTick:
    """Per-channel error diffusion. ``enabled=False`` is plain rounding (what a drive did before).

    The residual is reset by :meth:`reset` (a stop, a fault, a reconnect: what was owed before
    must not come out as a jolt afterwards) and whenever every channel is asked for exactly 0.
    ``limit`` bounds each output (the board's maximum); the residual never grows past one unit,
    so a saturated channel cannot wind up.
    """

    __slots__ = ("enabled", "limit", "residual")

    def __init__(self, channels: int = 2, limit: int | None = None, enabled: bool = True):
        self.enabled = enabled
        self.limit = limit
        self.residual = [0.0] * channels

    def reset(self) -> None:
        for i in range(len(self.residual)):
            self.residual[i] = 0.0

    def quantise(self, values: tuple[float, ...] | list[float]) -> tuple[int, ...]:
        if not self.enabled or all(v == 0.0 for v in values):
            self.reset()
            return tuple(self._clip(round(v)) for v in values)
        out = []
        for i, v in enumerate(values):
            want = v + self.residual[i]
            q = self._clip(math.floor(want + 0.5))
            # what was not delivered is owed to the next command, at most one unit of it
            self.residual[i] = min(1.0, max(-1.0, want - q))
            out.append(q)
        return tuple(out)

    def _clip(self, q: int) -> int:
        if self.limit is None:
            return int(q)
        return int(max(-self.limit, min(self.limit, q)))
