"""The monitor interface: what a monitor sees of a tick, and what it may decide."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from robotd.runtime.adapters import PoseSample
from robotd.runtime.mission import State


@dataclass
class Tick:
    """One tick as the monitors see it, before the controller runs."""

    now: float  # clock time of the tick
    t: float  # mission time
    pose: PoseSample | None  # newest pose the outlier gate accepted (None: none yet)
    prev_command: tuple[float, float]  # (v, ω) last sent to the drive; (0, 0) after a stop
    prev_since: float = 0.0  # clock time it was handed to the drive
    drive_ok: bool = True  # False: the drive's link failed since the last tick (commands may not have arrived)
    events: list[str] = field(default_factory=list)  # notes for the event log and telemetry

    @property
    def pose_age(self) -> float | None:
        return None if self.pose is None else self.now - self.pose.t

    def note(self, what: str) -> None:
        self.events.append(what)


@dataclass(frozen=True)
class Verdict:
    """``state`` None: hold the wheels this tick, the mission goes on; else end it in that state."""

    state: State | None
    reason: str  # the summary's "reason" when the mission ends
    detail: str


def hold(detail: str) -> Verdict:
    return Verdict(None, "hold", detail)


def end(state: State, reason: str, detail: str) -> Verdict:
    return Verdict(state, reason, detail)


class Monitor(Protocol):
    def check(self, tick: Tick) -> Verdict | None: ...
