"""CPython's ``random.Random`` for a batch of seeds at once, draw for draw.

The hardware-like plant of `robotd sim` draws its mocap noise and spikes from ``random.Random(seed)``
(robotd/plant/mocap.py). A sweep that is to agree with `robotd sim --seed N` start by start must
draw the very same numbers for start N, in the same order — without a Python call per start per
frame. Both generators are MT19937, and numpy's legacy ``RandomState`` seeded with the same key
array (``init_by_array``, as CPython seeds from an int) yields the same 32-bit words; this class
keeps a block of each start's words and turns them into ``random()``, ``gauss``, ``uniform``,
``getrandbits`` and ``randint`` exactly as CPython's ``random.py`` / ``_randommodule.c`` do
(``random()`` is genrand_res53 of two words; ``gauss`` is Box–Muller with the second value kept
for the next call; ``_randbelow`` draws ``bit_length`` bits and retries). Each start consumes only
as many words as its own draws need, so starts that draw differently stay in step with their own
single-start twin.
"""

from __future__ import annotations

import math

import numpy as np

BLOCK = 1024  # words kept per start; refilled from the start's generator when a draw runs short


def seed_key(seed: int) -> list[int]:
    """The key CPython's ``random.seed(int)`` hands to init_by_array: |seed| in 32-bit words, low first."""
    n = abs(int(seed))
    key = []
    while True:
        key.append(n & 0xFFFFFFFF)
        n >>= 32
        if n == 0:
            return key


class BatchRandom:
    def __init__(self, seeds: np.ndarray):
        self.gens = [np.random.RandomState(seed_key(int(s))) for s in seeds]
        n = len(self.gens)
        self.words = np.empty((n, BLOCK), np.uint32)
        for j, g in enumerate(self.gens):
            self.words[j] = g._bit_generator.random_raw(BLOCK)
        self.pos = np.zeros(n, np.int64)  # next unused word of each start
        self.gauss_next = np.full(n, np.nan)  # CPython's cached second Box–Muller value (NaN: none)

    def _take(self, idx: np.ndarray, k: int) -> np.ndarray:
        """The next k words of each start in ``idx`` (shape (len(idx), k)), consumed."""
        short = idx[self.pos[idx] + k > BLOCK]
        for j in short.tolist():  # move the unused words to the front, fill up from the generator
            p = int(self.pos[j])
            rest = self.words[j, p:].copy()
            self.words[j, :rest.size] = rest
            self.words[j, rest.size:] = self.gens[j]._bit_generator.random_raw(BLOCK - rest.size)
            self.pos[j] = 0
        cols = self.pos[idx, None] + np.arange(k)
        out = self.words[idx[:, None], cols]
        self.pos[idx] += k
        return out

    def random(self, idx: np.ndarray) -> np.ndarray:
        w = self._take(idx, 2).astype(np.float64)
        a, b = np.floor(w[:, 0] / 32.0), np.floor(w[:, 1] / 64.0)  # >> 5, >> 6
        return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)

    def uniform(self, idx: np.ndarray, a: float, b: float) -> np.ndarray:
        return a + (b - a) * self.random(idx)

    def gauss(self, idx: np.ndarray, mu: float, sigma: float) -> np.ndarray:
        z = self.gauss_next[idx]
        fresh = np.isnan(z)
        self.gauss_next[idx] = np.nan
        if fresh.any():
            f = idx[fresh]
            x2pi = self.random(f) * (2.0 * math.pi)
            g2rad = np.sqrt(-2.0 * np.log(1.0 - self.random(f)))
            z[fresh] = np.cos(x2pi) * g2rad
            self.gauss_next[f] = np.sin(x2pi) * g2rad
        return mu + z * sigma

    def getrandbits(self, idx: np.ndarray, k: int) -> np.ndarray:
        assert 0 < k <= 32
        return (self._take(idx, 1)[:, 0] >> np.uint32(32 - k)).astype(np.int64)

    def randbelow(self, idx: np.ndarray, n: int) -> np.ndarray:
        k = int(n).bit_length()
        r = self.getrandbits(idx, k)
        again = np.flatnonzero(r >= n)
        while again.size:  # CPython retries start by start, consuming a word each time
            r[again] = self.getrandbits(idx[again], k)
            again = again[r[again] >= n]
        return r

    def randint(self, idx: np.ndarray, a: int, b: int) -> np.ndarray:
        return a + self.randbelow(idx, b - a + 1)

    def choice(self, idx: np.ndarray, seq: tuple) -> np.ndarray:
        return np.asarray(seq)[self.randbelow(idx, len(seq))]

    def keep(self, idx: np.ndarray) -> None:
        self.gens = [self.gens[j] for j in idx.tolist()]
        self.words, self.pos, self.gauss_next = self.words[idx], self.pos[idx], self.gauss_next[idx]
