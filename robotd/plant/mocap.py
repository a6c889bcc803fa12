"""A motion-capture system as the robot sees it: the true pose plus Gaussian noise and the
spurious estimates of the paper's Fig. 9 (a burst at start-up, then rare jumps of position and/or
heading). The HIL demo streams these measurements through its Vicon emitter; `robotd sim`'s
hardware-like plant feeds them to the same outlier gate as the daemon."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class SpikeModel:
    prob: float = 0.005  # per frame: a spike event starts
    burst: tuple[int, int] = (1, 3)  # frames per event (uniform)
    pos_m: tuple[float, float] = (0.2, 2.0)  # size of a position jump
    deg: tuple[float, float] = (30.0, 180.0)  # size of a heading jump
    startup_burst: int = 10  # spiked frames at the very start (Fig. 9)


class Mocap:
    """``measure()`` is one capture frame: (x, y, θ, spiked)."""

    def __init__(self, truth: Callable[[], tuple[float, float, float]], noise_m: float = 0.0,
                 noise_deg: float = 0.0, spikes: SpikeModel | None = None, seed: int = 0):
        self.truth = truth
        self.noise_m, self.noise = noise_m, math.radians(noise_deg)
        self.spikes = spikes
        self.rng = random.Random(seed)
        self._burst_left = spikes.startup_burst if spikes is not None else 0
        self.spiked = 0

    def measure(self) -> tuple[float, float, float, bool]:
        x, y, th = self.truth()
        r = self.rng
        if self.noise_m:
            x += r.gauss(0.0, self.noise_m)
            y += r.gauss(0.0, self.noise_m)
        if self.noise:
            th += r.gauss(0.0, self.noise)
        s = self.spikes
        spike = False
        if s is not None:
            if self._burst_left > 0:
                self._burst_left -= 1
                spike = True
            elif r.random() < s.prob:
                self._burst_left = r.randint(*s.burst) - 1
                spike = True
        if spike:
            self.spiked += 1
            kind = r.random()
            if kind < 0.67:  # position jump (maybe with heading)
                d, a = r.uniform(*s.pos_m), r.uniform(-math.pi, math.pi)
                x, y = x + d * math.cos(a), y + d * math.sin(a)
            if kind > 0.33:
                th += math.radians(r.uniform(*s.deg)) * r.choice((-1, 1))
        return x, y, math.atan2(math.sin(th), math.cos(th)), spike

    def pose(self) -> tuple[float, float, float]:
        """One frame without the spike flag (what an emitter streams)."""
        x, y, th, _ = self.measure()
        return x, y, th
