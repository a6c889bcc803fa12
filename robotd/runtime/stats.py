"""Per-tick loop statistics in bounded memory: lateness, compute time and pose age as streaming
HDR histograms (a mission of any length costs the same few hundred kB), and their summary."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from hdrh.histogram import HdrHistogram

_NS = 1e9
_MAX_NS = 100 * 10**9  # 100 s: anything longer is recorded as 100 s


class Distribution:
    """A duration's distribution (seconds in, seconds out) to 3 significant digits over 1 ns–100 s,
    plus the last value added (what the tick's telemetry reports)."""

    __slots__ = ("_h", "last", "_recent")

    RECENT = 4096  # raw values kept for "how is the loop doing now" (about 20 s at 200 Hz)

    def __init__(self) -> None:
        self._h = HdrHistogram(1, _MAX_NS, 3)
        self.last: float | None = None
        self._recent: deque[float] = deque(maxlen=self.RECENT)

    def add(self, seconds: float) -> None:
        self.last = seconds
        self._recent.append(seconds)
        # negative values (a clock that never sleeps past its deadline) count as 1 ns
        self._h.record_value(min(_MAX_NS, max(1, int(seconds * _NS))))

    def __len__(self) -> int:
        return self._h.get_total_count()

    def since(self, mark: int) -> list[float]:
        """The raw values added after the ``mark``-th (``len()`` at the time), as far as kept:
        a window costs microseconds, where the whole mission's percentiles cost milliseconds."""
        n = len(self) - mark
        if n <= 0:
            return []
        r = self._recent
        return list(r)[-min(n, len(r)):]

    def quantile(self, q: float) -> float:
        return self._h.get_value_at_percentile(100.0 * q) / _NS if len(self) else 0.0

    @property
    def max(self) -> float:
        return self._h.get_max_value() / _NS if len(self) else 0.0


@dataclass
class LoopStats:
    lateness: Distribution = field(default_factory=Distribution)
    compute: Distribution = field(default_factory=Distribution)
    pose_age: Distribution = field(default_factory=Distribution)
    ticks: int = 0
    overruns: int = 0
    elapsed: float = 0.0

    def summary(self) -> dict:
        ms = 1000.0
        lat, comp, age = self.lateness, self.compute, self.pose_age
        return {
            "rate_hz": self.ticks / self.elapsed if self.elapsed > 0 else 0.0,
            "ticks": self.ticks,
            "lateness_p50_ms": lat.quantile(0.5) * ms,
            "lateness_p99_ms": lat.quantile(0.99) * ms,
            "lateness_max_ms": lat.max * ms,
            "overruns": self.overruns,
            "compute_p50_ms": comp.quantile(0.5) * ms,
            "compute_p99_ms": comp.quantile(0.99) * ms,
            "pose_age_p50_ms": age.quantile(0.5) * ms,
            "pose_age_p99_ms": age.quantile(0.99) * ms,
        }
