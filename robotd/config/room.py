"""The ``room:`` section: the other robots sharing this robot's room (issue #29, docs/config.md).

Absent, the robot is alone (every config written before rooms existed means the same). Present,
it names each peer with its footprint radius (inline ``peers:`` or a shared ``file:`` every
daemon of the room reads), the margins the field and the separation monitor keep, what to do
about a peer never heard, and the priority rule for two robots that must pass.

The peers' goals and starts are optional here — a daemon only needs ids and radii — and are what
``robotd sim`` / ``robotd sweep --room`` run; where given, ``robotd check`` refuses two goals (or
two starts) closer than both footprints and the margin, naming both robots.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from robotd.config.schema import ConfigError, Node, problems_of
from robotd.control.peers import PassRule, StaleGrowth
from robotd.control.world import Pose, World

MAX_PEERS = 16
UNKNOWN_PEER = ("hold", "refuse")
PRIORITY = ("id",)


@dataclass(frozen=True)
class RoomRobot:
    """One robot of the room: id, footprint radius, and (for sim / sweep) its goal and start."""

    id: str
    radius_m: float
    goal: Pose | None = None
    start: Pose | None = None
    path: str = ""  # where it was written (room.peers[1], room.file robots[2]): named in problems


@dataclass(frozen=True)
class RoomConfig:
    peers: tuple[RoomRobot, ...]
    margin_m: float = 0.05  # added to both footprints: a peer's disc radius = own + peer + margin
    peer_timeout_s: float = 0.3  # no pose for this long: the peer is stale
    stale_growth: StaleGrowth = field(default_factory=StaleGrowth)
    unknown_peer: str = "hold"  # a peer never heard: hold the mission until heard, or refuse it
    separation_hold_m: float = 0.1  # the separation monitor: centre distance − both footprints
    priority: str = "id"  # the smaller id has priority (robotd/control/peers.py: has_priority)
    pass_rule: PassRule = field(default_factory=PassRule)
    file: str | None = None  # the room file the peers came from

    def peer(self, peer_id: str) -> RoomRobot | None:
        return next((p for p in self.peers if p.id == peer_id), None)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.peers)


def _pose(n: Node) -> Pose:
    from robotd.config.loader import _pose as read_pose

    return read_pose(n)


def _robot(n: Node, what: str) -> RoomRobot:
    from robotd.config.loader import ROBOT_ID

    rid = n.string("id")
    if not ROBOT_ID.fullmatch(rid):
        n.problem(f"{n.path}.id", f"{rid[:40]!r} is not a valid robot id: use 1-64 letters, digits, _ or -, "
                                  "starting with a letter or digit")
    radius = n.number("radius_m", ge=0, le=5)
    goal = _pose(n.section("goal")) if n.has("goal") else None
    start = _pose(n.section("start")) if n.has("start") else None
    n.raw("goal", None)
    n.raw("start", None)
    n.done()
    return RoomRobot(rid, radius, goal, start, what)


def parse_room(rn: Node, config_path: str, robot_id: str, radius: float,
               read: Callable[[Path], Any]) -> RoomConfig:
    """The ``room`` section; ``read`` loads the room file (the config loader's safe YAML reader)."""
    file = rn.string("file") if rn.has("file") else None
    rn.raw("file", None)
    if file is not None and rn.has("peers"):
        rn.problem(f"{rn.path}.file", "give room.peers or room.file, not both (the file lists every robot)")
    robots: list[RoomRobot] = []
    if file is not None:
        p = Path(file)
        if not p.is_absolute():
            p = Path(config_path).resolve().parent / p
        try:
            data = read(p)
        except ConfigError as e:
            rn.problem(f"{rn.path}.file", f"{file}: {problems_of(e)[0][1]}")
            data = None
        except OSError as e:
            rn.problem(f"{rn.path}.file", f"cannot read the room file {file}: {e.strerror or e}")
            data = None
        if data is not None:
            fn = Node(data, "", rn.errors)
            for i, r in enumerate(fn.items("robots", MAX_PEERS + 1)):
                robots.append(_robot(r, f"{file}: robots[{i}]"))
            fn.done()
    else:
        for i, r in enumerate(rn.items("peers", MAX_PEERS)):
            robots.append(_robot(r, f"{rn.path}.peers[{i}]"))
    g = rn.section("stale_growth")
    growth = StaleGrowth(g.number("speed_floor_mps", 0.2, ge=0, le=10), g.number("cap_m", 1.0, ge=0, le=10))
    g.done()
    pr = rn.section("pass")
    rule = PassRule(pr.number("keep_right_m", 0.25, ge=0, le=2), pr.number("yield_m", 0.1, ge=0, le=2))
    pr.done()
    cfg = RoomConfig(
        peers=(),
        margin_m=rn.number("margin_m", 0.05, ge=0, le=1),
        peer_timeout_s=rn.number("peer_timeout_s", 0.3, gt=0, le=10),
        stale_growth=growth,
        unknown_peer=rn.string("unknown_peer", "hold", choices=UNKNOWN_PEER),
        separation_hold_m=rn.number("separation_hold_m", 0.1, ge=0, le=2),
        priority=rn.string("priority", "id", choices=PRIORITY),
        pass_rule=rule,
        file=file,
    )
    rn.done()
    peers: list[RoomRobot] = []
    seen: dict[str, str] = {}
    for r in robots:
        if r.id == robot_id:
            if not math.isclose(r.radius_m, radius, abs_tol=1e-9):
                rn.problem(f"{r.path}.radius_m", f"this robot ({robot_id}) has robot.radius {radius:g} m here; "
                                                 f"make them agree")
            continue  # this robot's own entry in a shared room file
        if r.id in seen:
            rn.problem(f"{r.path}.id", f"{r.id!r} is listed twice (also at {seen[r.id]})")
            continue
        seen[r.id] = r.path
        peers.append(r)
    if file is None and any(r.id == robot_id for r in robots):
        rn.problem(f"{rn.path}.peers", f"lists this robot ({robot_id}) itself: peers are the other robots")
    if len(peers) > MAX_PEERS:
        rn.problem(f"{rn.path}.peers", f"at most {MAX_PEERS} peers")
    return replace(cfg, peers=tuple(peers[:MAX_PEERS]))


def room_problems(room: RoomConfig, world: World, robot_id: str, goal: Pose, start: Pose | None
                  ) -> list[tuple[str, str]]:
    """Every robot's goal (and start) against the others' (closer than both footprints + the margin
    is refused, naming both robots) and against the world (the peer's own footprint as margin)."""
    out: list[tuple[str, str]] = []
    me = RoomRobot(robot_id, world.robot_radius, goal, start, "")
    everyone = [me, *room.peers]
    for r in room.peers:
        pts = {f"{r.path}.{k}": p for k, p in (("goal", r.goal), ("start", r.start)) if p is not None}
        if pts:
            out.extend(World(world.room, world.obstacles, r.radius_m, world.obstacle_paths).problems(pts))
    for what in ("goal", "start"):
        for i, a in enumerate(everyone):
            for b in everyone[:i]:
                pa, pb = getattr(a, what), getattr(b, what)
                if pa is None or pb is None:
                    continue
                need = a.radius_m + b.radius_m + room.margin_m
                d = math.hypot(pa.x - pb.x, pa.y - pb.y)
                if d < need:
                    path = f"{a.path}.{what}" if a.path else what
                    out.append((path, f"{a.id}'s {what} ({pa.x:g}, {pa.y:g}) is {d:.3f} m from {b.id}'s "
                                      f"({pb.x:g}, {pb.y:g}): closer than both footprints + room.margin_m "
                                      f"({need:.3f} m); move one of them"))
    return out
