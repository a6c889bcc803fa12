"""`robotd serve`: a daemon that waits for missions over Zenoh.

Queryables under ``robotd/<robot_id>/mission/``:

- ``start`` — payload ``{"goal": [x, y, theta_deg]}``; refused (never moving the robot)
  when malformed, when the goal is not in free space, or while a mission runs;
- ``abort`` — stops the running mission (wheels stopped and confirmed);
- ``status`` — ``{"robot", "state", "goal", "missions", "last": <summary>}``.

Replies are JSON; refusals come back as Zenoh error replies carrying
``{"error": "..."}``. Every refusal is also published on ``diagnostics``.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import time
from dataclasses import replace
from pathlib import Path

from robotd.config import Config
from robotd.config import loader as config_mod
from robotd.config.schema import ConfigError
from robotd.control.world import Pose
from robotd.runtime import assemble as runtime
from robotd.telemetry.bus import PREFIX, Bus, open_session
from robotd.telemetry.recorder import Recorder


class Server:
    def __init__(self, cfg: Config, speed: float = 1.0):
        self.cfg, self.speed = cfg, speed
        self.shared: dict = {}  # the simulated robot (if any) persists across missions
        self.loop_task: asyncio.Task | None = None
        self.current = None
        self.missions = 0
        self.last: dict | None = None
        self.goal: Pose | None = None
        self.aio: asyncio.AbstractEventLoop | None = None
        self.bus: Bus | None = None
        self.refusals = 0

    # --- queries arrive on Zenoh threads: hand them to the event loop ------------
    def _on_query(self, query) -> None:  # noqa: ANN001
        op = str(query.key_expr).rsplit("/", 1)[-1]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        fut = asyncio.run_coroutine_threadsafe(self._handle(op, payload), self.aio)
        try:
            ok, body = fut.result(timeout=5)
        except Exception as e:  # noqa: BLE001 — reported to the asker, never raised on Zenoh's thread
            ok, body = False, {"error": f"internal error: {e}"}
        if ok:
            query.reply(query.key_expr, json.dumps(body))
        else:
            query.reply_err(json.dumps(body))

    async def _handle(self, op: str, payload: bytes) -> tuple[bool, dict]:
        if op == "status":
            return True, self.status()
        if op == "abort":
            if self.current is None:
                return self._refuse("abort", "no mission is running")
            self.current.request_stop("aborted", "abort requested over Zenoh")
            await asyncio.wait_for(asyncio.shield(self.loop_task), 10)
            return True, {"aborted": True, "last": self.last}
        if op == "start":
            return await self._start(payload)
        return self._refuse(op, f"unknown mission operation {op!r} (start, abort, status)")

    def _refuse(self, op: str, why: str) -> tuple[bool, dict]:
        self.refusals += 1
        if self.bus is not None:
            self.bus.publish("diagnostics", {"t": time.monotonic(), "event": f"mission {op} refused: {why}"})
        return False, {"error": why}

    async def _start(self, payload: bytes) -> tuple[bool, dict]:
        try:
            req = json.loads(payload or b"{}")
            x, y, th = (float(v) for v in req["goal"])
            if not all(math.isfinite(v) for v in (x, y, th)):
                raise ValueError
        except (ValueError, TypeError, KeyError, json.JSONDecodeError):
            return self._refuse("start", 'malformed request: expected {"goal": [x, y, theta_deg]}')
        if self.current is not None:
            return self._refuse("start", "a mission is running; abort it first")
        try:
            cfg = config_mod.with_goal(self.cfg, Pose.from_deg(x, y, th), "goal")
        except ConfigError as e:
            return self._refuse("start", str(e))
        if self.shared.get("sim_robot") is not None:  # start from where the simulated robot is now
            r = self.shared["sim_robot"]
            cfg = replace(cfg, start=Pose(*r.pose()))
        loop = runtime.build(cfg, self.speed, shared=self.shared)
        if self.bus is not None:
            runtime.attach_stage_telemetry(loop, cfg, self.bus.publish, self.missions + 1)
        self.current, self.goal = loop, cfg.goal
        self.missions += 1
        self.loop_task = asyncio.ensure_future(self._run(loop))
        return True, {"accepted": True, "mission": self.missions, "goal": [x, y, th]}

    async def _run(self, loop) -> None:  # noqa: ANN001
        try:
            await loop.run()
        finally:
            self.last = loop.summary()
            self.current = None

    def status(self) -> dict:
        state = self.current.mission.state.value if self.current is not None else "idle"
        goal = [self.goal.x, self.goal.y, math.degrees(self.goal.theta)] if self.goal else None
        return {"robot": self.cfg.robot_id, "state": state, "goal": goal, "missions": self.missions,
                "last": self.last, "refusals": self.refusals}

    # --- lifetime ------------------------------------------------------------------
    async def serve(self, ready=None) -> int:  # noqa: ANN001
        self.aio = asyncio.get_running_loop()
        s = self.cfg.telemetry
        session = open_session(s)
        self.bus = Bus(session, self.cfg.robot_id)
        rec = None
        if s.record:
            name = f"{self.cfg.robot_id}-serve-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"
            rec = Recorder(session, f"{PREFIX}/{self.cfg.robot_id}/**", Path(s.log_dir) / name, s.queue_size,
                           metadata=runtime.log_metadata(self.cfg)).start()
        qb = session.declare_queryable(f"{PREFIX}/{self.cfg.robot_id}/mission/*", self._on_query)
        stop = asyncio.Event()
        got: list[int] = []

        def on_signal(sig: signal.Signals) -> None:
            got.append(runtime.SIGNAL_EXIT[sig])
            stop.set()

        for sig in runtime.SIGNAL_EXIT:
            self.aio.add_signal_handler(sig, on_signal, sig)
        try:
            if ready is not None:
                ready(self)
            while not stop.is_set():
                self.bus.publish("status", self.status())  # 1 Hz heartbeat: the fleet sees idle robots too
                try:
                    await asyncio.wait_for(stop.wait(), 1.0)
                except TimeoutError:
                    pass
        finally:
            if self.current is not None:
                self.current.request_stop("aborted", "daemon stopping")
                await self.loop_task
            qb.undeclare()
            if rec is not None:
                rec.stop()
            self.bus.close()
            session.close()
            for sig in runtime.SIGNAL_EXIT:
                self.aio.remove_signal_handler(sig)
        return got[0] if got else 0
