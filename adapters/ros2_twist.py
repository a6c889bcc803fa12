"""``ros2_twist`` drive sink: the loop's (v, ω) as ``geometry_msgs/msg/TwistStamped`` (default;
Jazzy's diff_drive_controller and the TurtleBot 3 bring-up expect stamped commands) or
``geometry_msgs/msg/Twist`` (``stamped: false``), published exactly as an rmw_zenoh publisher does
(robotd/telemetry/ros2/): no ROS installation on robotd's side.

Safety: ``open()`` waits (bounded by ``wait_s``) for the base's subscription to the topic in the
ROS graph and sends nothing if none appears; ``stop()`` publishes zero and then keeps publishing
zero at the loop rate until the next command or the end of the mission, so a base's
``cmd_vel_timeout`` is never what stops the robot; a subscription that disappears mid-mission
makes the next command (or stop) raise: a drive fault, whose last word on the wire was zero.

Delivery is not acknowledged, so a stalled route (a router backlog, a dropped link) is not seen
here: the base keeps the last twist it got until the next arrives or its own ``cmd_vel_timeout``
stops it (diff_drive_controller's default: 0.5 s). ``stall_budget_s`` (default that 0.5 s; set it
to the base's timeout) is how long the last line plans for each command to be held (#24).
"""

from __future__ import annotations

import asyncio
import time

from robotd.config.schema import Node
from robotd.runtime.adapters import AdapterContext, DeviceError
from robotd.telemetry.bus import BusError
from robotd.telemetry.ros2 import types, wire
from robotd.telemetry.ros2.graph import Ros2Settings, SharedParticipant, shared_participant


class BaseGone(RuntimeError):
    """The base's subscription left the ROS graph."""


class Ros2TwistSink:
    simulated = False

    def __init__(self, shared: SharedParticipant, topic: str, stamped: bool, frame_id: str, wait_s: float,
                 rate_hz: float, field: str = "drive", stall_budget_s: float = 0.5):
        self.shared, self.settings = shared, shared.settings
        self.stall_budget_s = stall_budget_s  # read by the last line when the drive opens
        self.topic = wire.fully_qualified(topic, self.settings.namespace)
        self.rtype = types.ros_type(types.TWIST_STAMPED if stamped else types.TWIST)
        self.stamped, self.frame_id = stamped, frame_id
        self.wait_s, self.period = wait_s, 1.0 / rate_hz
        self.field = field
        self.pub = None
        self.graph = None
        self.published = 0
        self.zeros = 0
        self._zero_task: asyncio.Task | None = None
        self._remove_listener = None
        self._base_changed: asyncio.Event | None = None
        self._held = False  # acquired the shared participant
        self.base: list[str] = []  # the base's subscriptions (node names) last seen

    # --- the base in the graph ---------------------------------------------------------------
    def _bases(self) -> list[wire.Entity]:
        return [e for e in self.graph.entities(wire.SUBSCRIPTION, self.topic) if e.dds_type == self.rtype.dds]

    def _other_types(self) -> list[str]:
        return sorted({types_name(e.dds_type) for e in self.graph.entities(wire.SUBSCRIPTION, self.topic)
                       if e.dds_type != self.rtype.dds})

    def _where(self) -> str:
        return (f"{self.topic} ({self.rtype.name}) in ROS domain {self.settings.domain_id} via "
                f"{', '.join(self.settings.connect)}")

    async def open(self) -> None:
        try:
            part, node = self.shared.acquire()
        except BusError as e:
            raise DeviceError("ros2.connect", f"cannot reach the ROS 2 router: {e}",
                              "start it on the robot (`ros2 run rmw_zenoh_cpp rmw_zenohd`) or set ros2.connect "
                              "to where it listens") from None
        self._held = True
        self.graph = part.graph
        aio = asyncio.get_running_loop()
        self._base_changed = asyncio.Event()
        changed = self._base_changed
        self._remove_listener = self.graph.on_change(lambda: aio.call_soon_threadsafe(changed.set))
        try:
            await self._wait_for_base()
        except BaseException:
            await self.close()  # the loop closes only adapters that opened: let go of the session here
            raise
        self.base = [b.node_fqn for b in self._bases()]
        types.warm_up(self.rtype.name)  # not on the first tick
        self.pub = node.publisher(self.topic, self.rtype)

    async def _wait_for_base(self) -> None:
        changed = self._base_changed
        deadline = time.monotonic() + self.wait_s
        while not self._bases():
            left = deadline - time.monotonic()
            if left <= 0:
                others = self._other_types()
                if others:
                    raise DeviceError(f"{self.field}.stamped",
                                      f"the base subscribes to {self.topic} as {', '.join(others)}, not "
                                      f"{self.rtype.name}",
                                      f"set {self.field}.stamped: {'false' if self.stamped else 'true'}")
                raise DeviceError(f"{self.field}.topic", f"no subscription to {self._where()} appeared within "
                                  f"{self.wait_s:g} s; nothing was sent",
                                  "is the robot's base running with RMW_IMPLEMENTATION=rmw_zenoh_cpp, and is "
                                  f"rmw_zenohd reachable at {', '.join(self.settings.connect)}? (`ros2 topic info "
                                  f"{self.topic}` on the robot lists its subscribers)", usage=False)
            changed.clear()
            try:
                await asyncio.wait_for(changed.wait(), left)
            except TimeoutError:
                pass

    def _msg(self, v: float, omega: float):  # noqa: ANN202 — a rosbags message
        if self.stamped:
            return types.twist_stamped(v, omega, time.time(), self.frame_id)
        return types.twist(v, omega)

    def _put(self, v: float, omega: float) -> None:
        self.pub.publish(self._msg(v, omega))
        self.published += 1

    def _check_base(self) -> None:
        if not self._bases():
            raise BaseGone(f"the base's subscription to {self._where()} left the ROS graph (was: "
                           f"{', '.join(self.base) or '?'})")

    def _cancel_zeros(self) -> None:
        if self._zero_task is not None:
            self._zero_task.cancel()
            self._zero_task = None

    async def send(self, v: float, omega: float) -> None:
        self._cancel_zeros()
        try:
            self._check_base()
        except BaseGone:
            self._zero()  # the wheels' last word is zero, should the base come back
            raise
        self._put(v, omega)

    def _zero(self) -> None:
        self._put(0.0, 0.0)
        self.zeros += 1

    async def _keep_zero(self) -> None:
        next_t = time.monotonic()
        while True:
            next_t += self.period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))  # the loop rate's pace, not a sync
            self._zero()

    async def stop(self) -> None:
        """Zero now, then zero at the loop rate until the next command or close. Confirmed as far
        as ROS 2 lets us: the base's subscription is still in the graph."""
        if self.pub is None:
            return
        self._zero()
        if self._zero_task is None:
            self._zero_task = asyncio.ensure_future(self._keep_zero())
        self._check_base()

    async def close(self) -> None:
        self._cancel_zeros()
        if self._remove_listener is not None:
            self._remove_listener()
            self._remove_listener = None
        if self.pub is not None:
            self.pub.close()
            self.pub = None
        if self._held:
            self._held = False
            self.shared.release()

    def diagnostics(self) -> dict:
        return {"topic": self.topic, "type": self.rtype.name, "published": self.published, "zeros": self.zeros,
                "base": self.base}


def types_name(dds: str | None) -> str:
    return wire.ros_type_name(dds or "") or str(dds)


def read_topic(opts: Node, key: str, default: str) -> str:
    topic = opts.string(key, default)
    if not wire.valid_topic(topic):
        opts.problem(f"{opts.path}.{key}", f"{topic[:60]!r} is not a ROS 2 topic name (e.g. /cmd_vel or cmd_vel)")
    return topic


def create_sink(opts: Node, ctx: AdapterContext) -> Ros2TwistSink:
    topic = read_topic(opts, "topic", "cmd_vel")
    stamped = opts.boolean("stamped", True)
    frame_id = opts.string("frame_id", "base_link")
    if len(frame_id) > 200:
        opts.problem(f"{opts.path}.frame_id", "at most 200 characters")
    wait_s = opts.number("wait_s", 5.0, gt=0, le=120)
    settings: Ros2Settings | None = ctx.shared.get("ros2_settings")
    # the base's cmd_vel_timeout: the longest an undelivered stop leaves the last twist running
    stall = opts.number("stall_budget_s", 0.5, ge=0, le=5)
    return Ros2TwistSink(shared_participant(ctx.shared, settings), topic, stamped, frame_id, wait_s,
                         ctx.loop_rate_hz, field=opts.path, stall_budget_s=stall)
