"""`robotd demo CONFIG --robots N`: several robots in one room, each behind its own daemon loop.

N simulated, hardware-like robots (robotd/daemon/rig.py), each behind its own mock CoroWare board
on a pseudo-terminal; one Vicon emitter streaming every body in each frame to every daemon's
vicon_udp port (as one mocap system serves a lab) — these stand-ins for hardware on a thread and
event loop of their own (:class:`Bench`); one loopback Zenoh router; N control loops,
each with the real vicon_udp source and coroware_serial drive, its own Zenoh session to the router
(its stages published and recorded as a daemon's are) and a peer tracker subscribed to the others'
``pose/filtered`` over that router. The robots swap places: robot k drives to where robot k+1
started, taking its heading.

Why N loops in one process rather than N `robotd run` processes: the demo must know every robot's
*true* pose (the simulated robots live here, behind the mock boards) to report true errors and the
true smallest separation; the wire paths a daemon uses (UDP mocap, serial pty, Zenoh through a
router) are the same either way; and on a small machine one process with one event loop costs
less than N interpreters. Each loop keeps its own clock, monitors, session and recorder, so what
one robot knows of another comes only over Zenoh.
"""

from __future__ import annotations

import asyncio
import gc
import math
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from robotd.config import Config
from robotd.config.plant import PlantParams
from robotd.config.schema import ConfigError
from robotd.control.world import Pose
from robotd.daemon import assemble as runtime
from robotd.daemon.rig import Rig, attach_demo_telemetry, make_rig, serial_options, start_board
from robotd.daemon.ros2_demo import loopback_router
from robotd.runtime.clock import ScaledClock
from robotd.runtime.loop import ControlLoop, Progress
from robotd.runtime.peers import PeerSpec, RoomParams, room_params
from robotd_adapters.coroware_mock import MockFirmware
from robotd_adapters.vicon_emit import ViconEmitter

SWAP_SCALE = 0.6  # the robots start on the ellipse of this share of the room's semi-axes
TRUTH_EVERY_S = 0.01  # the true separation is sampled this often


class RoomClock(ScaledClock):
    """One time base for every loop, robot and the emitter of the room (``t0``: another RoomClock's,
    for the bench's thread, whose event loop needs a clock of its own). A loop closes its clock when
    its mission ends, which here would cancel the other loops' sleeps, so only the demo closes it
    (:meth:`close_all`), when every loop has ended."""

    def __init__(self, t0: float | None = None):
        super().__init__()
        if t0 is not None:
            self._t0 = t0

    @property
    def t0(self) -> float:
        return self._t0

    def close(self) -> None:
        pass

    def close_all(self) -> None:
        super().close()


@dataclass
class RoomRobot:
    cfg: Config
    rig: Rig
    fw: MockFirmware | None = None
    loop: ControlLoop | None = None


@dataclass
class RoomRun:
    robots: list[RoomRobot]
    min_separation_m: float  # smallest true centre distance minus both footprints over the run
    closest: tuple[str, str] | None  # the pair it was between
    signal_code: int | None


def swap_poses(cfg: Config, n: int) -> list[tuple[Pose, Pose]]:
    """(start, goal) per robot: n places evenly round an ellipse centred on the room (SWAP_SCALE of its
    semi-axes), headed anticlockwise along it; robot k's goal is robot k+1's start and heading."""
    room = cfg.world.room
    cx, cy = getattr(room, "center", (0.0, 0.0))
    a, b = (getattr(room, "a", 1.0), getattr(room, "b", 1.0))
    places = []
    for k in range(n):
        u = math.pi / 2 + 2 * math.pi * k / n
        x, y = cx + SWAP_SCALE * a * math.cos(u), cy + SWAP_SCALE * b * math.sin(u)
        places.append(Pose(x, y, math.atan2(b * math.cos(u), -a * math.sin(u))))
    for k, p in enumerate(places):
        if not cfg.world.in_free_space(p.x, p.y) or cfg.world.clearance(p.x, p.y) < 0.05:
            raise ConfigError("--robots", f"{n} robots do not fit this room: place {k + 1} "
                                          f"({p.x:.2f}, {p.y:.2f}) is not in free space")
    for i in range(n):
        for j in range(i + 1, n):
            gap = math.hypot(places[i].x - places[j].x, places[i].y - places[j].y) - 2 * cfg.world.robot_radius
            if gap < 0.1:
                raise ConfigError("--robots", f"{n} robots do not fit this room: places {i + 1} and {j + 1} "
                                              f"are {gap:.2f} m apart (footprints included)")
    return [(places[k], places[(k + 1) % n]) for k in range(n)]


def room_robots(cfg: Config, n: int) -> list[tuple[str, Pose, Pose]]:
    """(id, start, goal) of every robot: the config's room (this robot and its ``room.peers`` with their
    starts and goals, e.g. configs/lab-s3-room.yaml) when it has n robots, else ``<id>-k`` on
    :func:`swap_poses`."""
    room = getattr(cfg, "room", None)
    if room is not None and len(room.peers) + 1 == n and cfg.start is not None \
            and all(p.start is not None and p.goal is not None for p in room.peers):
        return [(cfg.robot_id, cfg.start, cfg.goal), *((p.id, p.start, p.goal) for p in room.peers)]
    if room is not None and room.peers:
        raise ConfigError("--robots", f"{cfg.path} has a room of {len(room.peers) + 1} robots"
                                      + ("" if all(p.start and p.goal for p in room.peers)
                                         else " (not every peer has a start and a goal)")
                                      + f"; run it with --robots {len(room.peers) + 1}, or a config without room:")
    return [(f"{cfg.robot_id}-{k + 1}", s, g) for k, (s, g) in enumerate(swap_poses(cfg, n))]


def robot_configs(cfg: Config, n: int, router: str) -> list[Config]:
    """Each robot's config: its id, start and goal, telemetry to the router (its room: :func:`room_of`)."""
    tel = replace(cfg.telemetry, mode="client", listen=(), connect=(router,), foxglove=None, allow_network=False)
    out = []
    for rid, start, goal in room_robots(cfg, n):
        raw = {**cfg.raw, "robot": {**cfg.raw.get("robot", {}), "id": rid},
               "start": {"x": start.x, "y": start.y, "theta_deg": math.degrees(start.theta)},
               "goal": {"x": goal.x, "y": goal.y, "theta_deg": math.degrees(goal.theta)}}
        raw.pop("room", None)
        out.append(replace(cfg, robot_id=rid, start=start, goal=goal, telemetry=tel, raw=raw, room=None))
    return out


def room_of(cfg: Config, cfgs: list[Config], k: int) -> RoomParams:
    """Robot k's room: every other robot, with the config's room settings (defaults without one)."""
    me = cfgs[k]
    peers = tuple(PeerSpec(c.robot_id, c.world.robot_radius) for i, c in enumerate(cfgs) if i != k)
    base = room_params(getattr(cfg, "room", None), me.world.robot_radius)
    if base is None:
        return RoomParams(peers, me.world.robot_radius)
    return replace(base, peers=peers)


class Bench:
    """The room's hardware stand-ins — the simulated robots, their mock boards, the Vicon emitter and
    the true-separation sampler — on a thread and event loop of their own, as hardware runs beside
    the daemons, not inside them: N loops' ticks never delay a board's reply or a mocap frame (the
    boards answer within their own timing; the drive's reply timeout judges them as it would a real
    one). Everything that touches a simulated robot runs on this thread until :meth:`stop`."""

    def __init__(self, t0: float):
        self.aio = asyncio.new_event_loop()
        self.clock = RoomClock(t0)
        self.thread = threading.Thread(target=self._run, name="robotd-room-bench", daemon=True)
        self.tasks: list[asyncio.Task] = []
        self.boards: list[MockFirmware] = []
        self.thread.start()

    def _run(self) -> None:
        asyncio.set_event_loop(self.aio)
        self.aio.run_forever()

    def call(self, coro, timeout: float = 30.0):  # noqa: ANN001, ANN201 — a coroutine and its result
        return asyncio.run_coroutine_threadsafe(coro, self.aio).result(timeout)

    async def board(self, rig: Rig, opts: dict, baud: int) -> tuple[MockFirmware, dict]:
        fw, drv = await start_board(rig, opts, baud)
        self.boards.append(fw)
        return fw, drv

    async def start(self, bodies: list, ports: list[int], rate_hz: float, truth: TrueSeparation) -> None:
        (name, pose), rest = bodies[0], bodies[1:]
        em = ViconEmitter(pose, name, ("127.0.0.1", ports[0]))
        for other, p in rest:
            em.add_body(other, p)
        for port in ports[1:]:
            em.add_destination(("127.0.0.1", port))

        async def emit() -> None:
            try:
                await em.run(self.clock, rate_hz)
            finally:
                em.close()
        self.tasks += [asyncio.ensure_future(emit()), asyncio.ensure_future(truth.run(self.clock))]

    async def _close(self) -> None:
        for t in self.tasks:
            t.cancel()
        await asyncio.gather(*self.tasks, return_exceptions=True)
        for fw in self.boards:
            fw.close()
        self.clock.close_all()

    def stop(self) -> None:
        if self.thread.is_alive():
            try:
                self.call(self._close())
            finally:
                self.aio.call_soon_threadsafe(self.aio.stop)
                self.thread.join(10)
        if not self.aio.is_running():
            self.aio.close()


async def run_room_demo(cfg: Config, n: int, plant: PlantParams, baud: int,
                        on_progress: Callable[[str, Progress], None] | None = None, log_dir: Path | None = None,
                        ) -> RoomRun:
    """Run the room; every robot's loop has ended when it returns (see the module docstring)."""
    clock = RoomClock()
    bench = Bench(clock.t0)
    router = None
    robots: list[RoomRobot] = []
    aio = asyncio.get_running_loop()
    got: list[int] = []
    fox = None
    truth = None
    try:
        router, endpoint = loopback_router()
        cfgs = robot_configs(cfg, n, endpoint)
        for k, c in enumerate(cfgs):
            rig = make_rig(bench.clock, c.start, plant, c.sim.seed + k)
            rr = RoomRobot(c, rig)
            robots.append(rr)
            rr.fw, drv = await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(
                bench.board(rig, serial_options(c), baud), bench.aio))
            c = rr.cfg = replace(c, drive=drv, pose_source={"type": "vicon_udp", "bind": "127.0.0.1:0",
                                                            "object": c.robot_id, "frame_rate_hz": rig.rate_hz})
            show = (lambda p, rid=c.robot_id: on_progress(rid, p)) if on_progress is not None else None
            loop = runtime.build(c, clock=clock, on_progress=show, shared={})
            loop.robot, loop.plant, loop.mocap = rig.robot, plant, rig.mocap
            rr.loop = loop
            runtime.attach_room(loop, c, room_of(cfg, cfgs, k))
            attach_demo_telemetry(loop, c, log_dir)
            if loop.telemetry_parts is None:  # no log dir: the bus is still what the peers talk over
                runtime.attach_telemetry(loop, replace(c, telemetry=replace(c.telemetry, record=False)))
        fox = room_foxglove(cfg, robots)
        truth = TrueSeparation([(r.cfg.robot_id, r.rig.robot, r.cfg.world.robot_radius) for r in robots])
        bodies = [(r.cfg.robot_id, r.rig.mocap.pose) for r in robots]

        async def start_mocap() -> None:  # once every daemon's source has bound its port
            for r in robots:
                await r.loop.source.opened.wait()
            ports = [r.loop.source.bound[1] for r in robots]
            await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(
                bench.start(bodies, ports, robots[0].rig.rate_hz, truth), bench.aio))
        mocap_task = asyncio.ensure_future(start_mocap())

        def on_signal(sig: signal.Signals) -> None:
            got.append(runtime.SIGNAL_EXIT[sig])
            for r in robots:
                r.loop.request_stop("aborted", f"{sig.name} received")
        for sig in runtime.SIGNAL_EXIT:
            aio.add_signal_handler(sig, on_signal, sig)
        # N loops share one collector: each loop's start (a full collection, then freeze) and end (unfreeze)
        # would stall the others' ticks and the bench's boards for up to ~0.3 s — longer than a drive's
        # reply timeout. One collection and freeze for the whole room here, no automatic collections
        # while the loops run (a daemon, one loop per process, keeps its own freeze: runtime/loop.py)
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            await asyncio.gather(*(r.loop.run() for r in robots))
        finally:
            gc.enable()
            mocap_task.cancel()
            for sig in runtime.SIGNAL_EXIT:
                aio.remove_signal_handler(sig)
    finally:
        if fox is not None:
            fox.stop()
        bench.stop()  # the robots stand still from here: their true poses are read after
        if truth is not None:
            truth.sample()
        for r in robots:
            if r.loop is not None:
                r.loop.log_path = runtime.detach_telemetry(r.loop)
        if router is not None:
            router.close()
        clock.close_all()
    return RoomRun(robots, truth.min_separation if truth else math.inf, truth.closest if truth else None,
                   got[0] if got else None)


def room_foxglove(cfg: Config, robots: list[RoomRobot]):  # noqa: ANN201 — a FoxgloveBridge or None
    """With ``--foxglove``: one live view of the whole room — every robot's streams (its scene with its
    goal, its poses, its ``room`` footprint and the discs it sees), relayed from the router."""
    if not cfg.telemetry.foxglove:
        return None
    from robotd.telemetry.foxglove import FoxgloveBridge, robot_topics

    session = robots[0].loop.telemetry_parts[0]
    fox = FoxgloveBridge(session, cfg.telemetry.foxglove, [t for r in robots for t in robot_topics(r.cfg.robot_id)])
    import sys

    print(f"foxglove: {fox.url} (open it in Foxglove: Open connection → Foxglove WebSocket)", file=sys.stderr)
    return fox


class TrueSeparation:
    """The smallest true centre distance minus both footprints over the run (the demo's ground truth)."""

    def __init__(self, robots: list[tuple[str, object, float]]):
        self.robots = robots
        self.min_separation = math.inf
        self.closest: tuple[str, str] | None = None

    def sample(self) -> None:
        poses = [(rid, robot.pose(), r) for rid, robot, r in self.robots]
        for i in range(len(poses)):
            for j in range(i + 1, len(poses)):
                (a, pa, ra), (b, pb, rb) = poses[i], poses[j]
                sep = math.hypot(pa[0] - pb[0], pa[1] - pb[1]) - ra - rb
                if sep < self.min_separation:
                    self.min_separation, self.closest = sep, (a, b)

    async def run(self, clock: ScaledClock) -> None:
        t = clock.now()
        while True:
            self.sample()
            t += TRUTH_EVERY_S
            await clock.sleep_until(t)
