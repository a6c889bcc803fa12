"""What the control loop tells the bus, stage by stage (streams: telemetry/schemas.py).

``emit(stream, message, t_wall)`` is the only outlet: the daemon publishes on Zenoh,
`robotd sim` writes straight into its MCAP log. Wall time is ``wall0 + clock time``, so
a simulated run's log is a function of its config and seed alone.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable

from robotd.control.angles import wrap
from robotd.control.controller import Command
from robotd.control.world import Pose, World
from robotd.telemetry import messages
from robotd.telemetry.samples import PoseSample

Emit = Callable[[str, dict, float], None]


class StageTelemetry:
    """``announce`` is the mission's ``config`` message (robotd.MissionConfig): sent as the mission
    starts and with every periodic batch, so any recorder on the bus — embedded, standalone or a
    router's — can store the config and goal of each mission as MCAP metadata."""

    def __init__(self, emit: Emit, world: World, goal: Pose, wall0: float, announce: dict | None = None):
        self.emit, self.world, self.goal, self.wall0 = emit, world, goal, wall0
        self.announce = announce
        self.next_periodic = 0.0
        self.stats = None  # the loop's LoopStats, when the loop statistics may be read per window
        self._window_from = 0
        self._scene: dict | None = None

    def wall(self, t: float) -> float:
        return self.wall0 + t

    def pose(self, p: PoseSample, accepted: bool | None) -> None:
        w = self.wall(p.t)
        msg = messages.pose_in_frame(p.x, p.y, p.theta, w)
        self.emit("pose/raw", msg, w)
        if accepted is not None:
            self.emit("pose/filtered" if accepted else "pose/rejected", msg, w)

    def tick(self, k: int, t: float, now: float, lateness: float, compute: float, pose_age: float | None,
             state: str, commanded: bool) -> None:
        self.emit("tick", {"t": t, "k": k, "lateness_ms": lateness * 1e3, "compute_ms": compute * 1e3,
                           "pose_age_ms": None if pose_age is None else pose_age * 1e3, "state": state,
                           "commanded": commanded}, self.wall(now))

    def cmd(self, k: int, t: float, now: float, pose: PoseSample, c: Command, v: float, w: float,
            prev: tuple[float, float], limited: tuple[float, float] | None = None) -> None:
        s = c.sample
        msg = {"t": t, "k": k, "pose": {"t": pose.t, "x": pose.x, "y": pose.y, "theta": pose.theta},
               "heading_error_deg": math.degrees(wrap(pose.theta - self.goal.theta)), "sigma": c.sigma,
               "v_raw": c.v, "omega_raw": c.omega, "v": v, "omega": w, "prev": list(prev), "theta_d": c.theta_d}
        if s is not None:
            msg.update(phi=s.phi, s_d=s.s_d, F=list(s.F))
        if limited is not None and limited != (v, w):  # a monitor capped it: replay checks the limits' output
            msg.update(v_limited=limited[0], omega_limited=limited[1])
        self.emit("cmd", msg, self.wall(now))

    def mission(self, now: float, t: float, state: str, reason: str = "", detail: str = "", **outcome) -> None:
        """``outcome``: on the final state, the run's final pose and errors as its summary gives them
        (``final_pose``, ``position_error_m``, ``heading_error_deg``), so the log is their one source."""
        if state == "running" and self.announce is not None:
            self.emit("config", {**self.announce, "t": now}, self.wall(now))
        self.emit("mission", {"t": t, "state": state, "reason": reason, "detail": detail,
                              "goal": [self.goal.x, self.goal.y, math.degrees(self.goal.theta)],
                              **{k: v for k, v in outcome.items() if v is not None}}, self.wall(now))

    def room(self, now: float, robot_id: str, pose: PoseSample, radius: float, discs) -> None:  # noqa: ANN001
        """In a room: this robot's footprint and the peers' discs it sees (messages.room_update)."""
        w = self.wall(now)
        self.emit("room", messages.room_update(robot_id, pose.x, pose.y, radius, discs, w), w)

    def scene(self, t_wall: float) -> dict:
        """The scene is fixed for a mission: built once, re-stamped each time."""
        if self._scene is None:
            self._scene = messages.scene_update(self.world, self.goal, t_wall)
        ts = messages.stamp(t_wall)
        for e in self._scene["entities"]:
            e["timestamp"] = ts
        return self._scene

    def _window_stats(self, now: float) -> dict | None:
        """Lateness percentiles over the ticks since the last ``loop`` message (about a second).

        Sorting the whole mission's lateness every second would cost the tick milliseconds late
        in a long mission; a window costs microseconds and says how the loop is doing now."""
        lat = getattr(self.stats, "lateness", None)
        if lat is None or not hasattr(lat, "since"):
            return None
        window = sorted(lat.since(self._window_from))
        self._window_from = len(lat)
        n = len(window)

        def pct(q: float) -> float:
            return window[min(n - 1, int(q * (n - 1) + 0.5))] * 1e3 if n else 0.0

        ticks = self.stats.ticks
        return {"rate_hz": ticks / now if now > 0 else 0.0, "ticks": ticks, "lateness_p50_ms": pct(0.5),
                "lateness_p99_ms": pct(0.99), "lateness_max_ms": window[-1] * 1e3 if n else 0.0,
                "overruns": self.stats.overruns}

    def event(self, now: float, text: str) -> None:
        self.emit("diagnostics", {"t": now, "event": text}, self.wall(now))

    def periodic(self, now: float, loop_stats: Callable[[], dict] | None, counters: Callable[[], dict]) -> None:
        """Scene, loop statistics and counters, at most once per clock second (computed only then)."""
        if now < self.next_periodic:
            return
        self.next_periodic = now + 1.0
        w = self.wall(now)
        if self.announce is not None and now > 0:
            self.emit("config", {**self.announce, "t": now}, w)
        self.emit("scene", self.scene(w), w)
        ls = self._window_stats(now)
        if ls is None and loop_stats is not None:
            ls = loop_stats()
        if ls is not None:
            self.emit("loop", {"t": now, **{k: ls[k] for k in (
                "rate_hz", "ticks", "lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "overruns")}}, w)
        self.emit("diagnostics", {"t": now, "counters": json.loads(json.dumps(counters(), default=str))}, w)
