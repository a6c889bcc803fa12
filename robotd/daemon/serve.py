"""`robotd serve`: a daemon that waits for missions over Zenoh.

Three queryables, each on its exact key ``robotd/<robot_id>/mission/<op>``:

- ``start`` — payload ``{"robot": "<robot_id>", "goal": [x, y, theta_deg]}``; refused (never moving
  the robot) when malformed, addressed to another robot, when the goal is not in free space, or
  while a mission runs;
- ``abort`` — stops the running mission (wheels stopped and confirmed);
- ``status`` — ``{"robot", "state", "goal", "missions", "last": <summary>, "refusals", "refused"}``.

A query whose selector is not exactly one of these keys (``robotd/*/mission/start``,
``robotd/r1/mission/*``…) reaches a queryable because its key intersects it; it is refused, so one
query can never command a fleet. Requests are bounded and parsed strictly (robotd/daemon/requests.py).

Replies are JSON; refusals come back as Zenoh error replies carrying ``{"error": "..."}``. Every
refusal is counted by reason and published on ``diagnostics``.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

from robotd.config import Config
from robotd.config import loader as config_mod
from robotd.config.schema import ConfigError
from robotd.control.world import Pose
from robotd.daemon import assemble as runtime
from robotd.daemon import requests
from robotd.daemon.requests import RequestError
from robotd.runtime.priority import LoopPriority
from robotd.runtime.systemd import Service
from robotd.telemetry.bus import PREFIX, Bus, open_session
from robotd.telemetry.recorder import Recorder


def _stderr_log(level: str, event: str, reason: str = "", **fields: object) -> None:
    import sys

    print(f"robotd: {level}: {event}" + (f" ({reason})" if reason and reason not in event else ""), file=sys.stderr)


class Server:
    def __init__(self, cfg: Config, speed: float = 1.0, log: Callable[..., None] | None = None,
                 service: Service | None = None, reload: Callable[[], Config] | None = None):
        self.cfg, self.speed = cfg, speed
        # events for the journal: log(level, event, reason, **fields) (robotd/cli/journal.py's EventLog)
        self.log = log or _stderr_log
        self.service = service  # systemd notify + watchdog (runtime/systemd.py), when run under it
        # SIGHUP: reads the config again (the CLI's loader, with its overrides); default: the same file
        self.reload_config = reload or (lambda: config_mod.load(self.cfg.path))
        self.reloads = 0
        self.shared: dict = {}  # the simulated robot (if any) persists across missions
        self.loop_task: asyncio.Task | None = None
        self.current = None
        self.starting = False  # a start is opening the ROS 2 session (off the event loop)
        self.quiet = None  # the recorder's QuietWindow, while one runs
        self.missions = 0
        self.last: dict | None = None
        self.goal: Pose | None = None
        self.aio: asyncio.AbstractEventLoop | None = None
        self.bus: Bus | None = None
        self.refused: dict[str, int] = {}  # refusals by reason: wildcard, wrong_robot, malformed, busy, ...
        # the console's sentence for a mission event, say(level, line) (the CLI sets it); the JSON
        # journal form gets the event with its fields instead
        self.say: Callable[[str, str], None] | None = None

    @property
    def refusals(self) -> int:
        return sum(self.refused.values())

    def mission_key(self, op: str) -> str:
        return f"{PREFIX}/{self.cfg.robot_id}/mission/{op}"

    # --- queries arrive on Zenoh threads: hand them to the event loop ------------
    def _on_query(self, op: str, query) -> None:  # noqa: ANN001
        asked = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            fut = asyncio.run_coroutine_threadsafe(self._handle(op, asked, payload), self.aio)
            ok, body = fut.result(timeout=20 if op == "abort" else 5)
        except Exception as e:  # noqa: BLE001 — reported to the asker, never raised on Zenoh's thread
            ok, body = False, {"error": f"internal error: {type(e).__name__}", "reason": "internal"}
            self.aio.call_soon_threadsafe(self._count, "internal")
        try:
            if ok:
                query.reply(self.mission_key(op), json.dumps(body))
            else:
                query.reply_err(json.dumps(body))
        except Exception:  # noqa: BLE001, S110 — the asker left (query timed out): nothing to tell
            pass

    async def _handle(self, op: str, asked: str, payload: bytes) -> tuple[bool, dict]:
        """Every query is answered from here, at once: a bug or an arithmetic error while handling
        one is refused as ``internal`` and counted like any refusal (#25), never left to time out."""
        try:
            return await self._handle_request(op, asked, payload)
        except asyncio.CancelledError:
            raise
        except Exception as e:  # noqa: BLE001 — reported to the asker and counted, never raised
            return self._refuse(op, "internal", f"internal error: {type(e).__name__}")

    async def _handle_request(self, op: str, asked: str, payload: bytes) -> tuple[bool, dict]:
        if asked != self.mission_key(op):  # a wildcard selector that happens to include our key
            return self._refuse(op, "wildcard", f"refused {asked[:200]!r}: mission queries must name exactly "
                                                f"{self.mission_key(op)} (no wildcards)")
        try:
            if op == "status":
                requests.parse_status(payload)
                return True, self.status()
            if op == "abort":
                requests.parse_abort(payload, self.cfg.robot_id)
                if self.current is None:
                    return self._refuse("abort", "no_mission", "no mission is running")
                self.current.request_stop("aborted", "abort requested over Zenoh")
                await asyncio.wait_for(asyncio.shield(self.loop_task), 10)
                return True, {"aborted": True, "last": self.last}
            return await self._start(requests.parse_start(payload, self.cfg.robot_id))
        except RequestError as e:
            return self._refuse(op, e.reason, str(e))

    def _count(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def _refuse(self, op: str, reason: str, why: str) -> tuple[bool, dict]:
        self._count(reason)
        self._event("warning", f"mission {op} refused", reason, f"mission {op} refused ({reason}): {why}", why=why)
        if self.bus is not None:
            self.bus.publish("diagnostics", {"t": time.monotonic(), "event": f"mission {op} refused ({reason}): {why}",
                                             "counters": {"mission_refused": dict(self.refused)}})
        return False, {"error": why, "reason": reason}

    async def _start(self, goal: tuple[float, float, float]) -> tuple[bool, dict]:
        x, y, th = goal
        if self.current is not None or self.starting:
            return self._refuse("start", "busy", "a mission is running; abort it first")
        try:
            cfg = config_mod.with_goal(self.cfg, Pose.from_deg(x, y, th), "goal")
        except ConfigError as e:
            return self._refuse("start", "invalid_goal", str(e))
        if self.shared.get("sim_robot") is not None:  # start from where the simulated robot is now
            r = self.shared["sim_robot"]
            cfg = replace(cfg, start=Pose(*r.pose()))
        try:
            loop = runtime.build(cfg, self.speed, shared=self.shared)
        except ConfigError as e:  # checked at start; the system may have changed its mind since
            return self._refuse("start", "config", str(e))
        loop.quiet = self.quiet
        if self.bus is not None:
            try:  # telemetry.ros2: this mission's stages on the ROS 2 graph too
                ros = await self._ros2_stages(loop, cfg) if cfg.telemetry.ros2 else None
            except ConfigError as e:
                return self._refuse("start", "config", str(e))
            runtime.attach_stage_telemetry(loop, cfg, runtime.with_ros2(loop, ros, self.bus.publish),
                                           self.missions + 1)
            if loop.peers is not None:  # a room: this mission's peer tracker on the daemon's session
                loop.peers.subscribe(self.bus.session)
        self.current, self.goal = loop, cfg.goal
        self.missions += 1
        if self.service is not None:
            self.service.health.watch(loop)
        self.loop_task = asyncio.ensure_future(self._run(loop))
        self._event("info", "mission started", "", f"mission {self.missions} started: goal ({x:g}, {y:g}, {th:g}°)",
                    goal=[x, y, th])
        return True, {"accepted": True, "mission": self.missions, "goal": [x, y, th]}

    async def _ros2_stages(self, loop, cfg: Config):  # noqa: ANN001, ANN202 — a ControlLoop, a Ros2Stages
        """Opened on a thread: the first mission opens the ROS 2 session, and connecting to the router
        can take seconds (10 s to give up on one that does not answer) while queries, the heartbeat
        and the systemd watchdog must go on. ``starting`` keeps a second start out meanwhile."""
        self.starting = True
        try:
            return await asyncio.to_thread(runtime.ros2_stages, loop, cfg)
        finally:
            self.starting = False

    async def _run(self, loop) -> None:  # noqa: ANN001
        try:
            await loop.run()
        finally:
            runtime.close_ros2_stages(loop)
            if loop.peers is not None:
                loop.peers.close()
            self.last = loop.summary()
            self.current = None
            s = self.last
            errs = (f", errors {s['position_error_m'] * 100:.2f} cm, {s['heading_error_deg']:.2f}°"
                    if s.get("position_error_m") is not None else "")
            if self.bus is not None:  # waiting clients learn the outcome now, not at the next heartbeat
                self.bus.publish("status", self.status())
            # a stop the drive never confirmed is an error in the journal, whatever the outcome
            level = "error" if not s.get("stopped") else "info" if s.get("arrived") else "warning"
            self._event(level, "mission ended", s.get("reason", ""),
                        f"mission {self.missions} ended: {s['reason']}{' — ' + s['detail'] if 'detail' in s else ''} "
                        f"after {s['duration_s']:.2f} s{errs}; wheels "
                        f"{'stopped' if s['stopped'] else 'NOT CONFIRMED STOPPED'}",
                        detail=s.get("detail", ""), duration_s=s.get("duration_s"), stopped=s.get("stopped"))

    def _event(self, level: str, event: str, reason: str, sentence: str, **fields: object) -> None:
        """A mission event, once: the console's sentence (terminal or journal text), or the event
        with its fields (the JSON journal form, or no console at all)."""
        if hasattr(self.log, "mission"):  # the journal's lines name the mission they belong to
            self.log.mission = self.missions
        if self.say is None or getattr(self.log, "json", False):
            self.log(level, event, reason, **fields)
        else:
            self.say(level, sentence)

    # --- SIGHUP: the config again, between missions -----------------------------------
    def reload(self) -> tuple[bool, str]:
        """Read the config again; the new one takes effect from the next mission. Refused (the
        old one stays, the reason logged) while a mission runs, or when the new config is invalid
        or changes what only a restart can (robot_id names the queryables; telemetry is the open
        session and recorder)."""
        ok, why = self._reload()
        self.log("info" if ok else "warning", "config reloaded" if ok else "config reload refused", why,
                 path=str(self.cfg.path))
        if self.bus is not None:
            self.bus.publish("diagnostics", {"t": time.monotonic(), "event": f"config reload: {why}",
                                             "counters": {"config_reloads": self.reloads}})
        return ok, why

    def _reload(self) -> tuple[bool, str]:
        if self.current is not None or self.starting:
            return False, f"mission {self.missions} is running; send SIGHUP again once it has ended"
        try:
            new = self.reload_config()
        except ConfigError as e:
            return False, f"the new config is invalid, the old one stays: {' '.join(str(e).split())[:300]}"
        except OSError as e:
            return False, f"cannot read {self.cfg.path}: {e.strerror or e}; the old config stays"
        if new.robot_id != self.cfg.robot_id:
            return False, (f"robot_id changed ({self.cfg.robot_id} → {new.robot_id}): it names the mission "
                           "queryables; restart the service to change it")
        if new.telemetry != self.cfg.telemetry:
            return False, "telemetry changed: the bus and recorder are open; restart the service to change them"
        if new.ros2 != self.cfg.ros2:
            return False, "ros2 changed: the ROS 2 session is shared across missions; restart the service to change it"
        problem = LoopPriority(new.loop.realtime_priority).problem()
        if problem:
            return False, f"loop.realtime_priority: {problem}"
        self.cfg = new
        self.reloads += 1
        return True, f"reload {self.reloads}: next missions use {new.path}"

    def service_status(self) -> str:
        """systemd's STATUS= line: idle (with the last outcome) or the running mission."""
        if self.current is not None:
            from robotd.runtime.systemd import mission_status

            return mission_status(self.current, f"mission {self.missions}")
        last = ""
        if self.last is not None:
            last = f"; last: {self.last.get('reason', '?')} after {self.last.get('duration_s', 0.0):.1f} s"
        return f"idle, {self.missions} missions{last}"

    def status(self) -> dict:
        state = "idle"
        if self.current is not None:  # accepted but still opening its adapters counts as running, never idle
            state = self.current.mission.state.value
            state = "running" if state == "idle" else state
        goal = [self.goal.x, self.goal.y, math.degrees(self.goal.theta)] if self.goal else None
        return {"robot": self.cfg.robot_id, "state": state, "goal": goal, "missions": self.missions,
                "last": self.last, "refusals": self.refusals, "refused": dict(self.refused)}

    # --- lifetime ------------------------------------------------------------------
    async def serve(self, ready=None) -> int:  # noqa: ANN001
        self.aio = asyncio.get_running_loop()
        problem = LoopPriority(self.cfg.loop.realtime_priority).problem()
        if problem:  # at start, not at the first mission (same thread: asyncio runs both)
            raise ConfigError("loop.realtime_priority", problem)
        s = self.cfg.telemetry
        session = open_session(s)
        self.bus = Bus(session, self.cfg.robot_id)
        self.bus.in_session = []  # a Foxglove bridge on this session adds itself (cli/daemon.py)
        rec = None
        if s.record:
            name = f"{self.cfg.robot_id}-serve-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"
            rec = Recorder(session, f"{PREFIX}/{self.cfg.robot_id}/**", Path(s.log_dir) / name, s.queue_size,
                           metadata=runtime.log_metadata(self.cfg)).start(self.bus)
            self.quiet = rec.quiet  # every mission's loop keeps the recorder off its ticks
        qbs = [session.declare_queryable(self.mission_key(op), partial(self._on_query, op))
               for op in ("start", "abort", "status")]
        stop = asyncio.Event()
        got: list[int] = []

        def on_signal(sig: signal.Signals) -> None:
            got.append(runtime.SIGNAL_EXIT[sig])
            stop.set()

        for sig in runtime.SIGNAL_EXIT:
            self.aio.add_signal_handler(sig, on_signal, sig)
        self.aio.add_signal_handler(signal.SIGHUP, self.reload)
        svc = self.service
        try:
            if ready is not None:
                ready(self)
            if svc is not None:  # the bus is up and the queryables answer: ready for missions
                svc.notifier.ready(self.service_status())
                svc.start(self.service_status)
            while not stop.is_set():
                self.bus.publish("status", self.status())  # 1 Hz heartbeat: the fleet sees idle robots too
                try:
                    await asyncio.wait_for(stop.wait(), 1.0)
                except TimeoutError:
                    pass
        finally:
            if svc is not None:
                svc.notifier.stopping(f"stopping{' on signal' if got else ''}: {self.service_status()}")
                await svc.stop()
            if self.current is not None:
                self.current.request_stop("aborted", "daemon stopping")
                await self.loop_task
            for qb in qbs:
                qb.undeclare()
            if rec is not None:
                rec.stop()
            self.bus.close()
            session.close()
            for sig in runtime.SIGNAL_EXIT:
                self.aio.remove_signal_handler(sig)
            self.aio.remove_signal_handler(signal.SIGHUP)
        return got[0] if got else 0
