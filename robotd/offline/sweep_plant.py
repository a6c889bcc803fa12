"""Plants for the sweep: what a batch of commands does to a batch of robots in one period.

``ideal`` is the exact unicycle of ``robotd sim`` (robotd/plant/unicycle.py), vectorised.
``hardware`` is not a step but a loop of its own (robotd/offline/sweep_hardware.py: the drive's
events and the mocap frames fall between the ticks). A new step plant is a factory in
:data:`PLANTS` that builds it from the config (where its parameters live) and returns an object
with the two methods of :class:`BatchPlant`; it may keep per-robot state (the actual wheel
speeds, say) and drops the robots that leave the batch in ``keep``.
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
# plants with an event-driven loop of their own instead of a step (`robotd sim --plant hardware`'s:
# the drive's line, mocap frames through the outlier gate, the monitors — robotd/offline/sweep_hardware.py)
EVENT_PLANTS = ("hardware",)


def make_plant(name: str, cfg: Config | None = None) -> BatchPlant | None:
    """The plant called ``name`` for ``cfg`` (None: one of EVENT_PLANTS, run by its own loop);
    KeyError with the reason for one that is not there."""
    if name in PLANTS:
        return PLANTS[name](cfg)
    if name in EVENT_PLANTS:
        return None
    raise KeyError(f"unknown plant {name!r} (there is: {', '.join((*PLANTS, *EVENT_PLANTS))})")
