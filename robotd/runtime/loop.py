"""The fixed-rate control loop and its safety layer.

Per tick: take the latest pose → safety monitors (``robotd.runtime.monitors``) → controller →
limits → sink.
The compute part is synchronous and does no I/O; the sink is awaited after it.
Whatever ends the loop — arrival, timeout, a fault in any stage, a signal — the
sink's ``stop()`` is awaited before :meth:`ControlLoop.run` returns.
"""

from __future__ import annotations

import asyncio
import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from robotd.control.angles import wrap
from robotd.control.controller import Controller
from robotd.control.limits import Limits
from robotd.control.world import Pose, World
from robotd.runtime.adapters import DeviceError, DriveSink, PoseSample, PoseSource, is_simulated
from robotd.runtime.clock import Clock, TickSchedule
from robotd.runtime.mission import Mission, State
from robotd.runtime.monitors import FreeSpace, Monitor, Stall, Tick, command_cap, command_verdict, default_monitors
from robotd.runtime.monitors.last_line import LastLine
from robotd.runtime.outliers import OutlierGate
from robotd.runtime.peers import PeerTracker
from robotd.runtime.priority import LoopPriority
from robotd.runtime.stats import LoopStats
from robotd.telemetry.quiet import QuietWindow
from robotd.telemetry.stages import StageTelemetry

# The recorder pauses this long before a tick's deadline beyond the clock's spin: the asyncio
# timer that ends the sleep wakes up to ~1 ms late, and the spin covers that (runtime/clock.py).
QUIET_LEAD_S = 0.0005

ROOM_EVERY = 10  # ticks between two `room` scenes (10 Hz at 100 Hz: enough to watch, light on the bus)
FLOOD_POSES = 100  # poses between two ticks beyond which the pose consumer yields to the event loop


@dataclass(frozen=True)
class LoopParams:
    rate_hz: float = 100.0
    pose_timeout_s: float = 0.1
    startup_timeout_s: float = 2.0  # no first pose by then is a fault
    mission_timeout_s: float = 60.0
    stop_timeout_s: float = 2.0  # a sink that cannot confirm a stop by then is reported
    resume_after_stale: bool = True  # False: a stale pose aborts the mission instead of holding
    stall_window_s: float = 3.0  # no progress for this long ends the mission "stalled" (0: never)
    stall_progress_m: float = 0.002  # progress = the best distance improving by this much …
    stall_progress_deg: float = 0.5  # … or the best heading error by this much
    realtime_priority: int = 0  # > 0: the loop's thread runs SCHED_FIFO at this priority (runtime/priority.py)


@dataclass
class Progress:
    t: float
    distance_m: float
    heading_error_deg: float
    sigma: int
    rate_hz: float
    state: str  # what the loop is doing: running, "holding: <why>", or how the mission ended


class ControlLoop:
    def __init__(
        self,
        world: World,
        goal: Pose,
        controller: Controller,
        limits: Limits,
        source: PoseSource,
        sink: DriveSink,
        clock: Clock,
        params: LoopParams,
        on_progress: Callable[[Progress], None] | None = None,
        gate: OutlierGate | None = None,
        telemetry: StageTelemetry | None = None,
        monitors: list[Monitor] | None = None,
    ):
        self.world, self.goal, self.controller, self.limits = world, goal, controller, limits
        self.source, self.sink, self.clock, self.p = source, sink, clock, params
        self.on_progress = on_progress
        self.gate = gate
        self.tel = telemetry
        self.counters_extra: Callable[[], dict] | None = None  # e.g. the recorder's drops
        self.quiet: QuietWindow | None = None  # an in-process recorder's: it pauses near each tick
        self.scheduling = "normal"  # what the loop's thread ran under: "normal" or "fifo:<priority>"
        # (pose, controller command, command sent, prev, command after the limits) of this tick
        self._last: tuple | None = None
        self._published_state = ""
        self.raw_count = 0
        self.raw_latest: PoseSample | None = None
        self.mission = Mission()
        self.stats = LoopStats()
        self.latest: PoseSample | None = None
        self.last_used: PoseSample | None = None
        self.stopped = False  # the sink confirmed a stop after the last command
        self.stop_confirmed_at_end = False
        self.events: list[tuple[float, str]] = []
        self.t0: float | None = None  # clock time the mission started: events are reported in mission time
        self.ended_t: float | None = None  # mission time of the tick that ended it: the run's duration_s
        self._stop_request: tuple[str, str] | None = None
        self._wake = asyncio.Event()
        self.device_error: DeviceError | None = None  # an adapter that could not open (nothing was sent)
        self._source_error: BaseException | None = None
        self._prev = (0.0, 0.0)  # the last command the drive took, and when it was handed over
        self._prev_at = 0.0
        self._sigma = 1
        self._poses_since_tick = 0  # the flood guard in _consume
        self._drive_faults = 0  # the drive's fault count at the last tick
        # the per-tick safety checks, in order; the first verdict wins
        self.monitors: list[Monitor] = (default_monitors(params, world, None, gate, source, goal, limits)
                                        if monitors is None else list(monitors))
        if gate is not None and gate.on_verdict is None:  # a source may keep its state in step with the gate
            gate.on_verdict = getattr(source, "gate_verdict", None)
        self._holding = ""  # the hold verdict of the last tick ("" when it commanded the wheels)
        # for the service watchdog (runtime/systemd.py): called once the adapters are open, and
        # the pose consumer's task while the mission runs (a dead one stops the pings)
        self.on_open: Callable[[], None] | None = None
        self.consumer_task: asyncio.Task | None = None
        self.peers: PeerTracker | None = None  # the room's other robots (runtime/peers.py); None: alone
        self._discs: list = []  # the peers' discs of the last commanding tick (the `room` stream shows them)
        self.robot_id = ""  # named in the `room` stream's entities (set with the peers)

    @property
    def min_clearance(self) -> float:
        """Smallest clearance seen over the mission (from the free-space monitor)."""
        return min((m.min_clearance for m in self.monitors if isinstance(m, FreeSpace)), default=math.inf)

    # --- control from outside ----------------------------------------------------
    def request_stop(self, reason: str = "aborted", detail: str = "") -> None:
        """Ask the loop to stop the wheels and end the mission at the next tick (signal-safe)."""
        self._stop_request = (reason, detail)

    # --- pose intake (I/O task, never inside a tick) ------------------------------
    async def _consume(self) -> None:
        try:
            async for p in self.source.poses():
                self._poses_since_tick += 1
                if self._poses_since_tick > FLOOD_POSES:
                    # a source that never awaits anything would starve the ticks and the signal
                    # handlers: give the event loop a turn (a normal source sees ~2 poses a tick)
                    self._poses_since_tick = 0
                    await asyncio.sleep(0)
                self.raw_count += 1
                self.raw_latest = p  # kept for telemetry alongside the filtered one
                raw = p
                if self.gate is not None:
                    p = self.gate.update(p)
                if self.tel is not None:
                    self.tel.pose(raw, None if self.gate is None else p is not None)
                if p is None:
                    continue
                self.latest = p
        except asyncio.CancelledError:
            raise
        except BaseException as e:  # noqa: BLE001 — any adapter failure is a fault, reported below
            self._source_error = e

    async def _open_adapters(self) -> bool:
        """Open the pose source, then the drive: a source that cannot open never follows the
        drive's handshake. A :class:`DeviceError` ends the mission as a fault before any command."""
        opened: list = []
        a = None
        try:
            for a in (self.source, self.sink):
                await a.open()
                opened.append(a)
        except Exception as e:  # noqa: BLE001 — an adapter's library failing at open is a device fault too
            if not isinstance(e, DeviceError):
                which = "drive" if opened else "pose_source"
                e = DeviceError(which, f"could not open: {type(e).__name__}: {e}",
                                "check the section's device options and that the device is reachable", usage=False)
            self.device_error = e
            self.mission.start()
            self.mission.finish(State.FAULTED, "fault", str(e))
            # the one that failed too: a half-open adapter may hold a socket or a shared session
            for b in [a, *reversed(opened)]:
                try:
                    await asyncio.wait_for(b.close(), 2.0)
                except Exception:  # noqa: BLE001, S110 — closing after a failed open is best effort
                    pass
            return False
        # the stall watchdog names commands lost below the drive's resolution, when a drive loses them
        res = getattr(self.sink, "command_floor", None)
        for mon in self.monitors:
            if isinstance(mon, Stall) and res is not None:
                mon.resolution = res
        # the last line holds each command through the longest link stall the drive budgets (#24)
        stall = getattr(self.sink, "stall_budget_s", 0.0)
        for mon in self.monitors:
            if isinstance(mon, LastLine):
                mon.budget_stall(stall)
        return True

    async def _stop_wheels(self) -> None:
        if not self.stopped:
            t_stop = self.clock.now()
            await asyncio.wait_for(self.sink.stop(), self.p.stop_timeout_s)
            self.stopped = True
            self._prev, self._prev_at = (0.0, 0.0), t_stop

    def _raise_priority(self, now: float) -> LoopPriority:
        """SCHED_FIFO for this thread if the config asks (build() checked it can be had); if the
        system refuses it now after all, the mission runs at normal priority and says so."""
        priority = LoopPriority(self.p.realtime_priority)
        try:
            priority.__enter__()
        except OSError as e:
            self._event(now, f"loop.realtime_priority: SCHED_FIFO refused ({e.strerror}); running at normal priority")
        self.scheduling = f"fifo:{priority.priority}" if priority.applied else "normal"
        return priority

    def _event(self, now: float, what: str) -> None:
        self.events.append((now, what))
        if self.tel is not None:
            self.tel.event(now, what)
        show = getattr(self.on_progress, "event", None)  # the CLI's progress line prints events as they happen
        if show is not None:
            show(what)

    # --- the tick -------------------------------------------------------------------
    def _decide(self, now: float, t_mission: float) -> tuple[float, float] | None:
        """Pure compute: None means "wheels stopped this tick" (the mission may have ended)."""
        m = self.mission
        if self._stop_request is not None:
            m.finish(State.ABORTED, *self._stop_request)
            return None
        if self._source_error is not None:
            e = self._source_error
            m.finish(State.FAULTED, "fault", f"pose source: {type(e).__name__}: {e}")
            return None
        pose = self.latest
        # a drive may say its link is down (``ready``) or count its faults: then the commands of
        # late may never have reached the wheels, which monitors comparing motion must know
        faults = len(getattr(self.sink, "faults", ()))
        drive_ok = bool(getattr(self.sink, "ready", True)) and faults == self._drive_faults
        self._drive_faults = faults
        peers = self.peers
        if peers is not None:  # the samples that came since the last tick, before any monitor looks
            peers.update(now)
        tick = Tick(now, t_mission, pose, self._prev, self._prev_at, drive_ok=drive_ok)
        if pose is not None:
            self.stats.pose_age.add(now - pose.t)
        verdict = None
        for mon in self.monitors:
            verdict = mon.check(tick)
            if verdict is not None:
                break
        for what in tick.events:
            self._event(now, what)
        self._holding = ""
        if verdict is not None:
            if verdict.state is not None:
                m.finish(verdict.state, verdict.reason, verdict.detail)
            else:
                self._holding = verdict.detail
            return None
        self.last_used = pose
        if peers is None:
            cmd = self.controller.compute(pose.x, pose.y, pose.theta, t_mission)
        else:  # every heard peer as a moving disc in the field (robotd/control/peers.py)
            self._discs = peers.discs(now)
            cmd = self.controller.compute(pose.x, pose.y, pose.theta, t_mission, peers=self._discs)
        self._sigma = cmd.sigma
        if cmd.arrived:
            m.finish(State.ARRIVED, "arrived")
            return None
        limited = self.limits.apply(cmd.v, cmd.omega, *self._prev, 1.0 / self.p.rate_hz)
        noted = len(tick.events)
        out = command_cap(self.monitors, tick, *limited)  # speed is earned (monitors/earned.py)
        refusal = command_verdict(self.monitors, tick, *out)  # the last line: independent of the controller
        if refusal is not None:
            self._holding = refusal.detail
        for what in tick.events[noted:]:
            self._event(now, what)
        if refusal is not None:
            return None
        self._last = (pose, cmd, out, self._prev, limited)
        return out

    async def run(self) -> None:
        clock, st = self.clock, self.stats
        period = 1.0 / self.p.rate_hz
        if not await self._open_adapters():
            return
        # Everything built so far lives for the whole mission: move it out of the cyclic
        # collector's generations so its collections stay short during the run.
        gc.collect()
        gc.freeze()
        consumer = self.consumer_task = asyncio.ensure_future(self._consume())
        if self.on_open is not None:
            self.on_open()
        t0 = self.t0 = clock.now()
        sched = TickSchedule(t0, period)
        quiet_lead = getattr(clock, "spin_s", 0.0) + QUIET_LEAD_S  # a clock that never spins: the margin
        next_progress = t0 + 0.25 * clock.speed
        priority = LoopPriority(0)  # the finally below gives back whatever this becomes
        try:
            priority = self._raise_priority(t0)
            self.mission.start()
            while not self.mission.done:
                deadline = sched.deadline
                if self.quiet is not None:
                    real_left = (deadline - clock.now()) / clock.speed
                    self.quiet.close_at(time.monotonic() + real_left - quiet_lead)
                await clock.sleep_until(deadline)
                now = clock.now()
                self._poses_since_tick = 0
                st.lateness.add(now - deadline)
                c0 = time.perf_counter()
                try:
                    cmd = self._decide(now, now - t0)
                except Exception as e:  # noqa: BLE001 — a bug or bad number in any stage stops the wheels
                    self.mission.finish(State.FAULTED, "fault", f"controller: {type(e).__name__}: {e}")
                    cmd = None
                if self.mission.done and self.ended_t is None:
                    self.ended_t = now - t0
                compute = time.perf_counter() - c0
                st.compute.add(compute)
                st.ticks += 1
                if cmd is None:
                    try:
                        await self._stop_wheels()
                    except Exception as e:  # noqa: BLE001 — reported; the final stop below tries again
                        self.mission.finish(State.FAULTED, "fault", f"drive: stop failed: {type(e).__name__}: {e}")
                        break
                else:
                    self.stopped = False  # before the await: a failed send may still have reached the wheels
                    t_send = clock.now()
                    try:
                        await self.sink.send(*cmd)
                    except Exception as e:  # noqa: BLE001
                        self.mission.finish(State.FAULTED, "fault", f"drive: {type(e).__name__}: {e}")
                    else:
                        self._prev, self._prev_at = cmd, t_send
                if self.tel is not None:
                    self._publish(now, now - t0, compute, cmd is not None)
                if self.on_progress is not None and now >= next_progress:
                    next_progress = now + 0.25 * clock.speed
                    self.on_progress(self.progress(now - t0))
                sched.advance(clock.now())
        finally:
            st.elapsed = clock.now() - t0
            st.overruns = sched.overruns
            consumer.cancel()
            try:
                await consumer
            except asyncio.CancelledError:
                pass
            try:
                # `stopped` is True only when a stop was confirmed after the last command,
                # so this sends one exactly when the wheels may still be moving
                await self._stop_wheels()
                self.stop_confirmed_at_end = True
            except Exception as e:  # noqa: BLE001 — nothing more we can do than say so loudly
                self._event(clock.now(), f"FINAL STOP NOT CONFIRMED: {type(e).__name__}: {e}")
                self.mission.finish(State.FAULTED, "fault", f"drive: stop not confirmed: {e}")
            finally:
                # give the mission's objects back to the collector: frozen ones are never freed,
                # and a daemon serving missions for days would keep every mission's garbage
                gc.unfreeze()
                priority.__exit__(None, None, None)  # the final stop ran at it; closing need not
                if self.quiet is not None:
                    self.quiet.release()
                await self.source.close()
                await self.sink.close()
                # the clock's timerfd and reader: a daemon serving missions for days makes a clock
                # per mission (a later sleep on this clock makes a new one)
                close_clock = getattr(clock, "close", None)
                if close_clock is not None:
                    close_clock()
        if self.on_progress is not None:
            self.on_progress(self.progress(self.duration()))

    def _publish(self, now: float, t: float, compute: float, commanded: bool) -> None:
        """After the tick's I/O: what this tick saw and did, onto the bus."""
        tel, st = self.tel, self.stats
        k = st.ticks - 1
        age = st.pose_age.last if self.latest is not None else None
        state = self.mission.state.value
        tel.tick(k, t, now, st.lateness.last, compute, age, state, commanded)
        if commanded and self._last is not None:
            pose, c, (v, w), prev, limited = self._last
            tel.cmd(k, t, now, pose, c, v, w, prev, limited)
        self._last = None
        if state != self._published_state:
            self._published_state = state
            outcome = self.outcome() if self.mission.done else {}  # the numbers the summary gives
            tel.mission(now, t, state, self.mission.reason, self.mission.detail, **outcome)
        if self.peers is not None and k % ROOM_EVERY == 0 and self.latest is not None:
            tel.room(now, self.robot_id, self.latest, self.world.robot_radius, self._discs)
        tel.periodic(now, st.summary, self.counters)

    def counters(self) -> dict:
        out: dict = {"poses_received": self.raw_count}
        if self.gate is not None:
            out.update(rejected=self.gate.rejected, reacquired=self.gate.reacquired)
        for name, obj in (("source", self.source), ("drive", self.sink)):
            d = getattr(obj, "diagnostics", None)
            if callable(d):
                out[name] = d()
        if self.counters_extra is not None:
            out.update(self.counters_extra())
        return out

    def progress(self, t: float) -> Progress:
        p = self.last_used
        d = h = math.nan
        if p is not None:
            d = math.hypot(p.x - self.goal.x, p.y - self.goal.y)
            h = math.degrees(wrap(p.theta - self.goal.theta))
        rate = self.stats.ticks / t if t > 0 else 0.0
        m = self.mission
        if m.state is State.RUNNING:
            state = f"holding: {self._holding}" if self._holding else "running"
        else:  # an ended mission shows its reason when that says more (stalled, timeout) than the state
            state = m.reason if m.reason in ("stalled", "timeout") else m.state.value
        return Progress(t, d, h, self._sigma, rate, state)

    def duration(self) -> float:
        """The mission's length: to the tick that ended it (what the log's final state says)."""
        return self.ended_t if self.ended_t is not None else self.stats.elapsed

    def outcome(self) -> dict:
        """Final pose and errors, judged on the pose the last commanding tick used (the one arrival
        was decided on), else the newest: the summary, the log's final mission message and the plot
        all give these."""
        p = self.last_used or self.latest
        if p is None:
            return {"final_pose": None, "position_error_m": None, "heading_error_deg": None}
        return {"final_pose": {"x": p.x, "y": p.y, "theta_deg": math.degrees(p.theta)},
                "position_error_m": math.hypot(p.x - self.goal.x, p.y - self.goal.y),
                "heading_error_deg": abs(math.degrees(wrap(p.theta - self.goal.theta)))}

    def summary(self) -> dict:
        out: dict = {"arrived": self.mission.state is State.ARRIVED, "reason": self.mission.reason or "aborted"}
        if self.mission.detail:
            out["detail"] = self.mission.detail
        if self.device_error is not None:
            e = self.device_error
            out["error"] = {"field": e.field, "message": e.message, "fix": e.fix}
        out.update(self.outcome())
        out["min_clearance_m"] = self.min_clearance if math.isfinite(self.min_clearance) else None
        out["duration_s"] = self.duration()
        out["loop"] = self.stats.summary() | {"scheduling": self.scheduling}
        pose = {"received": self.raw_count}
        if self.gate is not None:
            g = self.gate
            pose.update(rejected=g.rejected, reacquired=g.reacquired)
        diag = getattr(self.source, "diagnostics", None)
        if callable(diag):
            pose["source"] = diag()
        out["pose"] = pose
        ddiag = getattr(self.sink, "diagnostics", None)
        if callable(ddiag):
            out["drive"] = ddiag()
        if self.events:
            t0 = self.t0 if self.t0 is not None else 0.0  # mission time; before the start counts as 0
            out["events"] = [f"t={max(0.0, t - t0):.3f}s {e}" for t, e in self.events]
        if self.peers is not None:
            out["room"] = self.room_summary()
        out["stopped"] = self.stop_confirmed_at_end
        # a simulated adapter anywhere means no real robot was driven to this result
        out["simulated"] = is_simulated(self.source) or is_simulated(self.sink)
        return out

    def room_summary(self) -> dict:
        """The room as this robot saw it: per peer what was heard, and the smallest separation."""
        from robotd.runtime.monitors.separation import Separation

        sep = min((m.min_separation for m in self.monitors if isinstance(m, Separation)), default=math.inf)
        now = self.clock.now()
        return {"peers": self.peers.diagnostics(now), "min_separation_m": sep if math.isfinite(sep) else None}
