"""Second-order jets over a batch of points: the vectorised twin of :mod:`robotd.control.jet`.

Each component is a numpy array over the batch, or a plain float where it is the same for
every point (the seeds ``x``, ``y`` have constant derivatives 1 and 0; a shape's centre has
none). Keeping constants as floats is what makes the batch cheap: most of the map's
arithmetic on them is Python float arithmetic, not a pass over the arrays.

The operations and their order follow :class:`robotd.control.jet.Jet` exactly, so code written
against the scalar jet's interface (``Superellipse.level_jet``, ``StarWorldPotential.h``) runs on
batch jets unchanged and gives the scalar result to rounding.
"""

from __future__ import annotations

import numpy as np

Comp = np.ndarray | float


class BatchJet:
    __slots__ = ("v", "x", "y", "xx", "xy", "yy")

    def __init__(self, v: Comp, x: Comp = 0.0, y: Comp = 0.0, xx: Comp = 0.0, xy: Comp = 0.0, yy: Comp = 0.0):
        self.v, self.x, self.y, self.xx, self.xy, self.yy = v, x, y, xx, xy, yy

    @staticmethod
    def variables(x: np.ndarray, y: np.ndarray) -> tuple[BatchJet, BatchJet]:
        return BatchJet(x, 1.0), BatchJet(y, 0.0, 1.0)

    def chain(self, f: Comp, d1: Comp, d2: Comp) -> BatchJet:
        """g(self) where g(u) = f, g'(u) = d1, g''(u) = d2."""
        x, y = self.x, self.y
        return BatchJet(f, d1 * x, d1 * y, d2 * x * x + d1 * self.xx, d2 * x * y + d1 * self.xy,
                        d2 * y * y + d1 * self.yy)

    def __add__(self, o: BatchJet | float) -> BatchJet:
        if isinstance(o, BatchJet):
            return BatchJet(self.v + o.v, self.x + o.x, self.y + o.y, self.xx + o.xx, self.xy + o.xy,
                            self.yy + o.yy)
        # a constant shifts the value only: the derivative arrays are shared, not copied
        return BatchJet(self.v + o, self.x, self.y, self.xx, self.xy, self.yy)

    __radd__ = __add__

    def __neg__(self) -> BatchJet:
        return BatchJet(-self.v, -self.x, -self.y, -self.xx, -self.xy, -self.yy)

    def __sub__(self, o: BatchJet | float) -> BatchJet:
        return self + (-o)

    def __rsub__(self, o: float) -> BatchJet:
        return (-self) + o

    def __mul__(self, o: BatchJet | float) -> BatchJet:
        if isinstance(o, BatchJet):
            a, b = self, o
            return BatchJet(
                a.v * b.v,
                a.x * b.v + a.v * b.x,
                a.y * b.v + a.v * b.y,
                a.xx * b.v + 2.0 * a.x * b.x + a.v * b.xx,
                a.xy * b.v + a.x * b.y + a.y * b.x + a.v * b.xy,
                a.yy * b.v + 2.0 * a.y * b.y + a.v * b.yy,
            )
        return BatchJet(self.v * o, self.x * o, self.y * o, self.xx * o, self.xy * o, self.yy * o)

    __rmul__ = __mul__

    def inv(self) -> BatchJet:
        u = self.v
        return self.chain(1.0 / u, -1.0 / (u * u), 2.0 / (u * u * u))

    def __truediv__(self, o: BatchJet | float) -> BatchJet:
        if isinstance(o, BatchJet):
            return self * o.inv()
        return self * (1.0 / o)

    def __rtruediv__(self, o: float) -> BatchJet:
        return self.inv() * o

    def sqrt(self) -> BatchJet:
        r = np.sqrt(self.v)
        return self.chain(r, 0.5 / r, -0.25 / (r * self.v))

    def ipow(self, n: int) -> BatchJet:
        """self**n for an integer n ≥ 1 by products (no 0^(n−2) at u = 0)."""
        out = self
        for _ in range(n - 1):
            out = out * self
        return out
