"""The mocap of robotd/plant/mocap.py for a batch of robots: one frame of every robot at once.

Each robot draws from its own CPython-identical stream (:class:`BatchRandom`), in the order
:meth:`Mocap.measure` draws (noise x, y, θ, then the spike decision and the spike's size), so
robot j of a sweep sees exactly the frames `robotd sim --seed` of its seed sees.
"""

from __future__ import annotations

import math

import numpy as np

from robotd.plant.batch_random import BatchRandom
from robotd.plant.mocap import SpikeModel


class BatchMocap:
    def __init__(self, seeds: np.ndarray, noise_m: float = 0.0, noise_deg: float = 0.0,
                 spikes: SpikeModel | None = None):
        self.rng = BatchRandom(seeds)
        self.noise_m, self.noise = noise_m, math.radians(noise_deg)
        self.spikes = spikes
        self.burst_left = np.full(len(seeds), spikes.startup_burst if spikes is not None else 0, np.int64)

    def measure(self, idx: np.ndarray, x: np.ndarray, y: np.ndarray,
                th: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One frame of the robots ``idx`` whose true poses are (x, y, θ): the measured (x, y, θ)."""
        r = self.rng
        if self.noise_m:
            x = x + r.gauss(idx, 0.0, self.noise_m)
            y = y + r.gauss(idx, 0.0, self.noise_m)
        if self.noise:
            th = th + r.gauss(idx, 0.0, self.noise)
        s = self.spikes
        if s is not None:
            left = self.burst_left[idx]
            spike = left > 0
            self.burst_left[idx[spike]] -= 1
            ask = np.flatnonzero(~spike)
            if ask.size:
                hit = r.random(idx[ask]) < s.prob
                new = ask[hit]
                if new.size:
                    self.burst_left[idx[new]] = r.randint(idx[new], *s.burst) - 1
                spike[new] = True
            k = np.flatnonzero(spike)
            if k.size:
                x, y, th = x.copy(), y.copy(), th.copy()
                kind = r.random(idx[k])
                pos, head = k[kind < 0.67], k[kind > 0.33]
                # draws in the scalar order: a position jump's two numbers come before the heading's two
                # for a robot with both, and each robot's stream is its own, so the split is exact
                if pos.size:
                    d = r.uniform(idx[pos], *s.pos_m)
                    a = r.uniform(idx[pos], -math.pi, math.pi)
                    x[pos], y[pos] = x[pos] + d * np.cos(a), y[pos] + d * np.sin(a)
                if head.size:
                    deg = r.uniform(idx[head], *s.deg)
                    th[head] = th[head] + np.radians(deg) * r.choice(idx[head], (-1, 1))
        return x, y, np.arctan2(np.sin(th), np.cos(th))

    def keep(self, idx: np.ndarray) -> None:
        self.rng.keep(idx)
        self.burst_left = self.burst_left[idx]
