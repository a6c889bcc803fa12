"""Outlier rejection between pose source and controller.

Mocap streams send well-formed frames with wrong numbers (floor reflections,
calibration, partial occlusion: the spikes at t ≈ 0 in the paper's Fig. 9). A pose
is accepted only if the robot could physically have got there from the last
accepted pose: ‖Δp‖ ≤ v_max·Δt + k·σ_p and |Δθ| ≤ ω_max·Δt + k·σ_θ.

- Start-up: nothing is trusted until ``confirm`` consecutive frames agree with each
  other under the same gate.
- Recovery: if the robot really is elsewhere (it was carried, or the trusted pose
  was itself a long-lived error), ``reacquire`` consecutive rejected frames that agree
  with each other replace the trusted pose, and a diagnostic says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robotd.control.angles import wrap
from robotd.runtime.adapters import PoseSample


@dataclass(frozen=True)
class GateParams:
    v_max: float = 2.0  # m/s the robot can really do (above the command limit)
    omega_max: float = 25.0  # rad/s
    noise_m: float = 0.005  # σ of position measurements
    noise_rad: float = math.radians(1.0)
    k_sigma: float = 4.0
    confirm: int = 5
    reacquire: int = 25


@dataclass
class OutlierGate:
    p: GateParams = field(default_factory=GateParams)
    trusted: PoseSample | None = None
    accepted: int = 0
    rejected: int = 0
    reacquired: int = 0
    _run: list[PoseSample] = field(default_factory=list)  # candidate consensus frames
    diagnostics: list[str] = field(default_factory=list)

    def consistent(self, a: PoseSample, b: PoseSample) -> bool:
        dt = max(b.t - a.t, 0.0)
        p = self.p
        dpos = math.hypot(b.x - a.x, b.y - a.y)
        dth = abs(wrap(b.theta - a.theta))
        return (dpos <= p.v_max * dt + p.k_sigma * p.noise_m * math.sqrt(2)
                and dth <= p.omega_max * dt + p.k_sigma * p.noise_rad * math.sqrt(2))

    def _extend_run(self, s: PoseSample) -> None:
        if self._run and not self.consistent(self._run[-1], s):
            self._run = []
        self._run.append(s)

    def update(self, s: PoseSample) -> PoseSample | None:
        """The pose to use, or None if this one is rejected (or not yet confirmed)."""
        if self.trusted is None:
            self._extend_run(s)
            if len(self._run) >= self.p.confirm:
                self.trusted, self._run = s, []
                self.accepted += 1
                return s
            self.rejected += 1
            return None
        if self.consistent(self.trusted, s):
            self.trusted = s
            self._run = []
            self.accepted += 1
            return s
        self.rejected += 1
        self._extend_run(s)
        if len(self._run) >= self.p.reacquire:
            self.diagnostics.append(
                f"re-acquired: {len(self._run)} consistent frames at ({s.x:.3f}, {s.y:.3f}) disagree with the "
                f"trusted pose ({self.trusted.x:.3f}, {self.trusted.y:.3f})")
            self.trusted, self._run = s, []
            self.reacquired += 1
            self.rejected -= 1
            self.accepted += 1
            return s
        return None
