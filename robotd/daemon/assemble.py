"""Assemble a daemon from a config and run one mission: adapters, clock, loop, signals."""

from __future__ import annotations

import asyncio
import json
import signal
import time
from collections.abc import Callable
from pathlib import Path

import yaml

from robotd.config import Config
from robotd.config.schema import ConfigError
from robotd.runtime import adapters
from robotd.runtime.adapters import AdapterContext
from robotd.runtime.clock import ScaledClock
from robotd.runtime.loop import ControlLoop, Progress
from robotd.runtime.monitors import default_monitors
from robotd.runtime.outliers import OutlierGate
from robotd.runtime.priority import LoopPriority
from robotd.runtime.systemd import Service
from robotd.telemetry.bus import DEFAULT_ENDPOINT, PREFIX, Bus, BusError, open_session
from robotd.telemetry.recorder import Recorder
from robotd.telemetry.stages import StageTelemetry

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def drive_kinematics(cfg: Config):  # noqa: ANN201 — robotd.plant.wheels.Kinematics | None
    """The configured drive's wheel kinematics, for the motion monitor's diagnosis (a CoroWare base;
    None for a drive whose geometry robotd does not know)."""
    if cfg.drive.get("type") != "coroware_serial":
        return None
    from robotd.config.plant import drive_kinematics_options
    from robotd.plant.wheels import Kinematics

    return Kinematics(**drive_kinematics_options(cfg.drive))


def build(cfg: Config, speed: float = 1.0, on_progress: Callable[[Progress], None] | None = None,
          clock: ScaledClock | None = None, shared: dict | None = None) -> ControlLoop:
    """The loop with its adapters. ``shared`` pre-seeds what adapters share (the demo puts the
    simulated robot behind the mock firmware there, so the sim source sees the same robot)."""
    problem = LoopPriority(cfg.loop.realtime_priority).problem()
    if problem:  # before any adapter opens: nothing to undo
        raise ConfigError("loop.realtime_priority", problem)
    clock = clock or ScaledClock(speed)
    ctx = AdapterContext(clock=clock, start=cfg.start, seed=cfg.sim.seed, loop_rate_hz=cfg.loop.rate_hz,
                         shared=shared if shared is not None else {})
    if cfg.ros2 is not None:  # the `ros2` section, for the ROS 2 adapters' one shared session
        ctx.shared.setdefault("ros2_settings", cfg.ros2)
    source = adapters.create(adapters.POSE_SOURCES, cfg.adapter_node("pose_source"), ctx)
    sink = adapters.create(adapters.DRIVE_SINKS, cfg.adapter_node("drive"), ctx)
    if speed != 1.0 and not (adapters.is_simulated(source) and adapters.is_simulated(sink)):
        real = [n for n, a in (("pose_source", source), ("drive", sink)) if not adapters.is_simulated(a)]
        raise ConfigError(
            "--speed", f"only allowed when every adapter is simulated; {', '.join(real)} is real hardware"
        )
    gate = OutlierGate(cfg.outliers) if cfg.outliers is not None else None
    monitors = default_monitors(cfg.loop, cfg.world, cfg.motion, gate, source, cfg.goal, cfg.limits,
                                drive_kinematics(cfg), frozen=cfg.frozen)
    loop = ControlLoop(cfg.world, cfg.goal, cfg.make_controller(), cfg.limits, source, sink, clock, cfg.loop,
                       on_progress, gate, monitors=monitors)
    attach_room(loop, cfg)
    loop.telemetry_parts = None
    loop.adapter_shared = ctx.shared  # telemetry.ros2 joins the ROS 2 adapters' session
    return loop


def attach_room(loop: ControlLoop, cfg: Config, params=None) -> None:  # noqa: ANN001 — a RoomParams
    """A robot in a room (the config's ``room:``, or ``params``): the peer tracker, and the monitors
    that judge the peers (robotd/runtime/monitors/room.py, separation.py). Alone: nothing changes.
    Before :func:`attach_telemetry`, which subscribes the tracker on the daemon's session."""
    from robotd.runtime.monitors.motion import MotionParams
    from robotd.runtime.monitors.room import with_room
    from robotd.runtime.peers import PeerTracker, room_params

    if params is None:
        params = room_params(getattr(cfg, "room", None), cfg.world.robot_radius)
    if params is None or loop.peers is not None:
        return
    if not cfg.telemetry.enabled:
        raise ConfigError("telemetry.enabled", "room.peers needs the bus (the peers' poses come over Zenoh): "
                                               "set telemetry.enabled: true or remove room:")
    loop.peers = PeerTracker(params, loop.clock.now)
    loop.robot_id = cfg.robot_id
    loop.controller.in_room(cfg.robot_id, params.pass_rule)  # the priority and pass rules (control/peers.py)
    lag = (cfg.motion or MotionParams()).lag_s
    loop.monitors = with_room(loop.monitors, loop.peers, cfg.goal, cfg.limits.accel_max, 1.0 / cfg.loop.rate_hz, lag)
def simulated_parts(cfg: Config, source: object, sink: object) -> list[str]:
    """``pose_source (sim)`` / ``drive (mock)``: those of the two adapters that say they are simulated."""
    return [f"{n} ({cfg.adapter_node(n).data.get('type')})" for n, a in (("pose_source", source), ("drive", sink))
            if adapters.is_simulated(a)]


def simulated_sections(cfg: Config) -> list[str]:
    """:func:`simulated_parts` of the config's adapters, created as a run creates them but never
    opened (a factory reads its options and touches no device), so a command can say "simulated"
    before it opens anything or asks the user to act — for third-party adapters too."""
    ctx = AdapterContext(clock=ScaledClock(1.0), start=cfg.start, seed=cfg.sim.seed, loop_rate_hz=cfg.loop.rate_hz)
    if cfg.ros2 is not None:
        ctx.shared.setdefault("ros2_settings", cfg.ros2)
    source = adapters.create(adapters.POSE_SOURCES, cfg.adapter_node("pose_source"), ctx)
    sink = adapters.create(adapters.DRIVE_SINKS, cfg.adapter_node("drive"), ctx)
    return simulated_parts(cfg, source, sink)


def attach_telemetry(loop: ControlLoop, cfg: Config, say: Callable[[str], None] | None = None) -> None:
    """Open the Zenoh session, publish every stage, record our own key space (by default) and
    serve it live to Foxglove (with ``telemetry.foxglove``)."""
    s = cfg.telemetry
    if not s.enabled:
        return
    try:
        session = open_session(s)
    except BusError as e:
        raise ConfigError("telemetry.listen", f"{e}. Is another robotd or zenohd using it? Set telemetry.listen "
                                              "(e.g. [tcp/127.0.0.1:7448]) or telemetry.enabled: false") from None
    bus = Bus(session, cfg.robot_id)
    rec = fox = None
    try:
        if s.record:
            name = f"{cfg.robot_id}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"
            rec = Recorder(session, f"{PREFIX}/{cfg.robot_id}/**", Path(s.log_dir) / name, s.queue_size,
                           metadata=log_metadata(cfg)).start(bus)
            loop.counters_extra = rec.counters
            loop.quiet = rec.quiet
        bus.in_session = []  # nothing else subscribes on this session but a Foxglove bridge (Bus)
        fox = start_foxglove(session, s, cfg.robot_id, say)
        if fox is not None:
            bus.in_session.append(fox.watching)
        ros = ros2_stages(loop, cfg) if s.ros2 else None
    except BaseException:
        if fox is not None:
            fox.stop()
        if rec is not None:
            rec.stop()
        session.close()
        raise
    attach_stage_telemetry(loop, cfg, with_ros2(loop, ros, bus.publish), 1)
    loop.telemetry_parts = (session, bus, rec, fox)
    if loop.peers is not None:  # the peers' poses come over this session (robotd/runtime/peers.py)
        loop.peers.subscribe(session)


# `robotd run` with telemetry.listen left at its default, when 7447 is taken (a `robotd serve` or
# zenohd on this machine): the next free port of these, said in one line. One mission needs a port a
# viewer can find, not the well-known one, which `serve` keeps (the mission CLI looks for it there).
RUN_FALLBACK_PORTS = range(7448, 7458)


def listen_left_default(cfg: Config) -> bool:
    """Whether the config leaves telemetry.listen to robotd (so the port is robotd's to choose)."""
    tel = cfg.raw.get("telemetry") if isinstance(cfg.raw, dict) else None
    return cfg.telemetry.listen == (DEFAULT_ENDPOINT,) and not (isinstance(tel, dict) and "listen" in tel)


def attach_run_telemetry(loop: ControlLoop, cfg: Config, say: Callable[[str], None] | None = None,
                         notice: Callable[[str], None] | None = None) -> None:
    """:func:`attach_telemetry`, falling back to the next free port of :data:`RUN_FALLBACK_PORTS` (and
    ``notice``-ing which) when the default endpoint is taken and the config did not choose one."""
    from dataclasses import replace

    try:
        attach_telemetry(loop, cfg, say)
        return
    except ConfigError as e:
        if e.path != "telemetry.listen" or not listen_left_default(cfg):
            raise
        first = e
    for port in RUN_FALLBACK_PORTS:
        ep = f"tcp/127.0.0.1:{port}"
        try:
            attach_telemetry(loop, replace(cfg, telemetry=replace(cfg.telemetry, listen=(ep,))), say)
        except ConfigError as e:
            if e.path != "telemetry.listen":
                raise
            continue
        if notice is not None:
            notice(f"telemetry.listen: {DEFAULT_ENDPOINT} is taken (another robotd or zenohd?), so this run "
                   f"listens on {ep}; set telemetry.listen to choose")
        return
    raise first


def ros2_stages(loop: ControlLoop, cfg: Config):  # noqa: ANN201 — a Ros2Stages
    """``telemetry.ros2``: robotd as a ROS 2 node publishing its stages (robotd/telemetry/ros2/stages.py),
    on the session the ROS 2 adapters share."""
    from robotd.telemetry.ros2.graph import Ros2Settings, shared_participant
    from robotd.telemetry.ros2.stages import Ros2Stages

    shared = getattr(loop, "adapter_shared", None)
    settings = cfg.ros2 or Ros2Settings(node="robotd_" + cfg.robot_id.replace("-", "_"))
    sp = shared_participant(shared if shared is not None else {}, settings)
    try:
        return Ros2Stages(sp, cfg.world, cfg.goal)
    except BusError as e:
        raise ConfigError("ros2.connect", f"telemetry.ros2 needs the ROS 2 router: {e} (or set telemetry.ros2: "
                                          "false)") from None


def with_ros2(loop: ControlLoop, ros, emit):  # noqa: ANN001, ANN201 — a Ros2Stages or None, an Emit
    """``emit`` that also hands every stage to ``ros`` (telemetry.ros2); the loop keeps ``ros`` to close it."""
    loop.ros2_stages = ros
    if ros is None:
        return emit

    def both(stream: str, msg: dict, t_wall: float | None = None) -> None:
        emit(stream, msg, t_wall)
        ros.on_stage(stream, msg, t_wall)
    return both


def close_ros2_stages(loop: ControlLoop) -> None:
    ros = getattr(loop, "ros2_stages", None)
    if ros is not None:
        loop.ros2_stages = None
        ros.close()


def start_foxglove(session, s, robot_id: str, say: Callable[[str], None] | None = None):  # noqa: ANN001, ANN201
    """The live Foxglove server on ``s.foxglove`` (None when off); prints where to connect (on
    stderr, or through ``say``: the journal writer under ``--log-format``)."""
    if not s.foxglove:
        return None
    import sys

    from robotd.telemetry.foxglove import FoxgloveBridge, robot_topics

    fox = FoxgloveBridge(session, s.foxglove, robot_topics(robot_id))
    line = f"foxglove: {fox.url} (open it in Foxglove: Open connection → Foxglove WebSocket)"
    if say is not None:
        say(line)
    else:
        print(line, file=sys.stderr)
    return fox


def attach_stage_telemetry(loop: ControlLoop, cfg: Config, emit, mission: int, kind: str = "run") -> None:  # noqa: ANN001
    """The loop's stage telemetry onto ``emit``, announcing this mission's config and goal."""
    loop.tel = StageTelemetry(emit, cfg.world, cfg.goal, time.time() - loop.clock.now(),
                              announce=mission_announcement(cfg, mission, kind))
    loop.tel.stats = loop.stats  # the `loop` stream's percentiles per second, not re-sorted from the start


def mission_announcement(cfg: Config, mission: int, kind: str = "run") -> dict:
    """The ``config`` message (robotd.MissionConfig) without its time."""
    return {"robot": cfg.robot_id, "mission": mission, "kind": kind,
            "goal": [cfg.goal.x, cfg.goal.y, cfg.goal.theta], "rate_hz": cfg.loop.rate_hz,
            "config": yaml.safe_dump(cfg.raw, sort_keys=False), "path": str(cfg.path)}


def log_metadata(cfg: Config, kind: str = "run") -> dict[str, dict[str, str]]:
    """What a log needs to be replayed without its config file: the config, the goal actually
    used (after --goal), and whether limits applied (a daemon run) or not (`robotd sim`)."""
    return {"robotd.config": {"yaml": yaml.safe_dump(cfg.raw, sort_keys=False), "path": str(cfg.path)},
            "robotd.run": {"robot_id": cfg.robot_id, "kind": kind,
                           "goal": json.dumps([cfg.goal.x, cfg.goal.y, cfg.goal.theta]),
                           "rate_hz": repr(cfg.loop.rate_hz)}}


def detach_telemetry(loop: ControlLoop) -> str | None:
    parts = getattr(loop, "telemetry_parts", None)
    if not parts:
        return None
    session, bus, rec, fox = parts
    loop.telemetry_parts = None
    if loop.peers is not None:
        loop.peers.close()
    close_ros2_stages(loop)
    if fox is not None:
        fox.stop()
    if rec is not None:
        rec.stop(expect=bus.published)  # everything this daemon published reaches its own log
    bus.close()
    session.close()
    return str(rec.path) if rec is not None else None


async def run_loop(loop: ControlLoop, service: Service | None = None) -> int | None:
    """Run until the mission ends; returns the signal exit code if a signal ended it. With a
    ``service`` (systemd), READY=1 once the adapters are open, the watchdog heartbeat while the
    mission runs and STOPPING=1 when a signal or the mission's end starts the shutdown."""
    got: list[int] = []
    aio = asyncio.get_running_loop()

    def on_signal(sig: signal.Signals) -> None:
        got.append(SIGNAL_EXIT[sig])
        loop.request_stop("aborted", f"{sig.name} received")
        if service is not None:
            service.notifier.stopping(f"stopping: {sig.name} received")

    for sig in SIGNAL_EXIT:
        aio.add_signal_handler(sig, on_signal, sig)
    if service is not None:
        from robotd.runtime.systemd import mission_status

        service.health.watch(loop)
        loop.on_open = lambda: service.notifier.ready(mission_status(loop))
        service.start(lambda: mission_status(loop))
    try:
        await loop.run()
    finally:
        for sig in SIGNAL_EXIT:
            aio.remove_signal_handler(sig)
        if service is not None:
            await service.stop()
            if not got:
                service.notifier.stopping(mission_status(loop))
    return got[0] if got else None


def run_mission(cfg: Config, speed: float = 1.0,
                on_progress: Callable[[Progress], None] | None = None,
                service: Service | None = None, say: Callable[[str], None] | None = None,
                on_built: Callable[[ControlLoop], None] | None = None,
                on_listen_fallback: Callable[[str], None] | None = None) -> tuple[dict, int]:
    """Run one mission; returns (summary, exit code: 0 arrived, 1 not, 130/143 on a signal).
    ``on_built`` sees the loop once the config was accepted, before any adapter opens (the CLI says
    there whether the adapters are simulated). ``on_listen_fallback``, when given, lets a default
    telemetry.listen that is taken move to the next free port (:func:`attach_run_telemetry`) and
    hears which."""
    loop = build(cfg, speed, on_progress)
    moved: list[str] = []
    if on_listen_fallback is not None:
        attach_run_telemetry(loop, cfg, say, moved.append)
    else:
        attach_telemetry(loop, cfg, say)
    if on_built is not None:
        on_built(loop)
    for line in moved:  # after on_built, so a simulated run still says so first
        on_listen_fallback(line)
    try:
        sig_code = asyncio.run(run_loop(loop, service))
    finally:
        log = detach_telemetry(loop)
    if log and loop.t0 is None:  # no mission started (a device did not open): an empty log helps nobody
        Path(log).unlink(missing_ok=True)
        log = None
    summary = loop.summary()
    if log:
        summary["log"] = log
    if sig_code is not None:
        return summary, sig_code
    return summary, exit_code(loop, summary)


def exit_code(loop: ControlLoop, summary: dict) -> int:
    """0 arrived, 2 a device error the user must fix in config/usage, 1 anything else."""
    if summary["arrived"]:
        return 0
    e = loop.device_error
    return 2 if e is not None and e.usage else 1
