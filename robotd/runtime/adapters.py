"""The two hardware-facing interfaces and their plugin registry.

Like python-can's backends: an adapter is a small class behind a Protocol,
registered as an entry point, so a lab can ship its own without touching core:

    [project.entry-points."robotd.pose_sources"]
    my_mocap = "my_pkg.mocap:create"

A factory is called as ``create(options, ctx)`` with ``options`` the config
section (a :class:`robotd.config.schema.Node` — read fields from it, then call
``options.done()`` so typos are refused) and ``ctx`` an :class:`AdapterContext`.
Adapters never compute control; the controller never touches an adapter.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

from robotd.config.schema import ConfigError, Node
from robotd.control.world import Pose
from robotd.runtime.clock import Clock
from robotd.telemetry.samples import PoseSample  # re-exported: adapter authors import it from here

__all__ = ["POSE_SOURCES", "DRIVE_SINKS", "PoseSample", "PoseSource", "DriveSink", "AdapterContext",
           "DeviceError", "installed", "create", "is_simulated"]

POSE_SOURCES = "robotd.pose_sources"
DRIVE_SINKS = "robotd.drive_sinks"
# PoseSample is defined in robotd.telemetry.samples, below the runtime, so that runtime → telemetry
# is the only arrow between the two folders (the loop imports the publisher; the publisher needs
# only the sample).


class DeviceError(Exception):
    """An adapter could not open or talk to its device (raised from ``open()``).

    ``field`` is the config field to look at (``drive.port``, ``pose_source.bind``), ``fix`` what to
    do about it. ``usage`` is True when the user must change the config or the command line
    (exit 2) and False when the device exists but does not respond (exit 1). The loop opens every
    adapter before it sends anything, so such an error never follows a command.
    """

    def __init__(self, field: str, message: str, fix: str = "", usage: bool = True):
        super().__init__(f"{field}: {message}" + (f"; {fix}" if fix else ""))
        self.field, self.message, self.fix, self.usage = field, message, fix, usage


@runtime_checkable
class PoseSource(Protocol):
    simulated: bool

    async def open(self) -> None: ...

    def poses(self) -> AsyncIterator[PoseSample]: ...

    async def close(self) -> None: ...


@runtime_checkable
class DriveSink(Protocol):
    simulated: bool

    async def open(self) -> None: ...

    async def send(self, v: float, omega: float) -> None:
        """Command (v [m/s], ω [rad/s]). May return before the wheels have it."""

    async def stop(self) -> None:
        """Stop the wheels; returns only once the stop is confirmed (raises if it cannot be)."""

    async def close(self) -> None: ...


def is_simulated(adapter: object) -> bool:
    """The one rule for "simulated" (run, serve, demo, calibrate, the summary and its JSON all ask
    this): the adapter says so with ``simulated = True``. One that does not say — a third-party
    adapter written without the attribute — is taken for real hardware."""
    return bool(getattr(adapter, "simulated", False))


@dataclass
class AdapterContext:
    clock: Clock
    start: Pose | None
    seed: int
    loop_rate_hz: float
    shared: dict[str, Any] = field(default_factory=dict)  # e.g. the simulated robot both sim adapters drive


def installed(group: str) -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=group)}


def create(group: str, node: Node, ctx: AdapterContext) -> Any:
    """Build the adapter a config section names with ``type:``; unknown names list the installed ones."""
    kind = "pose source" if group == POSE_SOURCES else "drive sink"
    eps = installed(group)
    name = node.string("type", next(iter(sorted(eps)), "none"))
    if name not in eps:
        have = ", ".join(sorted(eps)) or "none"
        raise ConfigError(f"{node.path}.type", f"unknown {kind} {name!r}; installed: {have}")
    factory: Callable[[Node, AdapterContext], Any] = eps[name].load()
    adapter = factory(node, ctx)
    node.done()
    return adapter
