"""Plants for the sweep: what a batch of commands does to a batch of robots in one period.

``ideal`` is the exact unicycle of ``robotd sim`` (robotd/plant/unicycle.py), vectorised.
A new plant (the hardware-like one: actuator lag, skid slip, as robotd/plant/robot.py models
one robot) is a factory in :data:`PLANTS` that builds it from the config (where its parameters
live) and returns an object with the two methods of :class:`BatchPlant`; it may keep per-robot
state (the actual wheel speeds, say) and drops the robots that leave the batch in ``keep``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from robotd.config import Config
from robotd.plant.batch_unicycle import unicycle_step


class BatchPlant(Protocol):
    def step(self, x: np.ndarray, y: np.ndarray, th: np.ndarray, v: np.ndarray, w: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def keep(self, idx: np.ndarray) -> None: ...


class IdealUnicycle:
    """``unicycle_step`` for every robot: the exact integral with (v, ω) held over dt."""

    def step(self, x: np.ndarray, y: np.ndarray, th: np.ndarray, v: np.ndarray, w: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return unicycle_step(x, y, th, v, w, dt)

    def keep(self, idx: np.ndarray) -> None:
        pass


PLANTS: dict[str, Callable[[Config | None], BatchPlant]] = {"ideal": lambda cfg: IdealUnicycle()}
PLANNED = {"hardware": "the hardware-like plant (actuator lag, skid slip) is not available in the sweep yet"}


def make_plant(name: str, cfg: Config | None = None) -> BatchPlant:
    """The plant called ``name`` for ``cfg``; KeyError with the reason for one that is not there."""
    if name in PLANTS:
        return PLANTS[name](cfg)
    raise KeyError(PLANNED.get(name, f"unknown plant {name!r} (there is: {', '.join(PLANTS)})"))
