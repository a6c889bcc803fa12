"""Per-tick loop statistics: lateness, compute time, pose age; the summary's percentiles."""

from __future__ import annotations

from dataclasses import dataclass, field


def percentile(sorted_vals: list[float], q: float) -> float:
    if not sorted_vals:
        return 0.0
    return sorted_vals[min(len(sorted_vals) - 1, int(q * (len(sorted_vals) - 1) + 0.5))]


@dataclass
class LoopStats:
    lateness: list[float] = field(default_factory=list)
    compute: list[float] = field(default_factory=list)
    pose_age: list[float] = field(default_factory=list)
    ticks: int = 0
    overruns: int = 0
    elapsed: float = 0.0

    def summary(self) -> dict:
        lat = sorted(self.lateness)
        comp = sorted(self.compute)
        age = sorted(self.pose_age)
        ms = 1000.0
        return {
            "rate_hz": self.ticks / self.elapsed if self.elapsed > 0 else 0.0,
            "ticks": self.ticks,
            "lateness_p50_ms": percentile(lat, 0.5) * ms,
            "lateness_p99_ms": percentile(lat, 0.99) * ms,
            "lateness_max_ms": (lat[-1] if lat else 0.0) * ms,
            "overruns": self.overruns,
            "compute_p50_ms": percentile(comp, 0.5) * ms,
            "compute_p99_ms": percentile(comp, 0.99) * ms,
            "pose_age_p50_ms": percentile(age, 0.5) * ms,
            "pose_age_p99_ms": percentile(age, 0.99) * ms,
        }
