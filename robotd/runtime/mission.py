"""Mission lifecycle: idle → running → arrived | aborted | faulted (terminal)."""

from __future__ import annotations

import enum


class State(enum.Enum):
    IDLE = "idle"
    RUNNING = "running"
    ARRIVED = "arrived"
    ABORTED = "aborted"
    FAULTED = "faulted"


TERMINAL = {State.ARRIVED, State.ABORTED, State.FAULTED}


class Mission:
    def __init__(self) -> None:
        self.state = State.IDLE
        self.reason = ""  # arrived | timeout | aborted | fault (the summary's "reason")
        self.detail = ""

    def start(self) -> None:
        if self.state is not State.IDLE:
            raise RuntimeError(f"cannot start a mission that is {self.state.value}")
        self.state = State.RUNNING

    def finish(self, state: State, reason: str, detail: str = "") -> bool:
        """Move to a terminal state; the first terminal transition wins (returns False after)."""
        if state not in TERMINAL:
            raise ValueError(state)
        if self.state is not State.RUNNING:
            return False
        self.state, self.reason, self.detail = state, reason, detail
        return True

    @property
    def done(self) -> bool:
        return self.state in TERMINAL
