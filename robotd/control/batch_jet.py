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


def _mul(a: Comp, b: Comp) -> Comp:
    """a·b with an exact-zero constant folded: 0·array would cost a pass over the batch to
    produce zeros (the scalar jet adds those zeros; adding 0.0 changes no bit)."""
    if (isinstance(a, float) and a == 0.0) or (isinstance(b, float) and b == 0.0):
        return 0.0
    return a * b


def _add(a: Comp, b: Comp) -> Comp:
    if isinstance(a, float) and a == 0.0:
        return b
    if isinstance(b, float) and b == 0.0:
        return a
    return a + b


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
        return BatchJet(f, _mul(d1, x), _mul(d1, y), _add(_mul(_mul(d2, x), x), _mul(d1, self.xx)),
                        _add(_mul(_mul(d2, x), y), _mul(d1, self.xy)), _add(_mul(_mul(d2, y), y), _mul(d1, self.yy)))

    def __add__(self, o: BatchJet | float) -> BatchJet:
        if isinstance(o, BatchJet):
            return BatchJet(self.v + o.v, _add(self.x, o.x), _add(self.y, o.y), _add(self.xx, o.xx),
                            _add(self.xy, o.xy), _add(self.yy, o.yy))
        # a constant shifts the value only: the derivative arrays are shared, not copied
        return BatchJet(self.v + o, self.x, self.y, self.xx, self.xy, self.yy)

    __radd__ = __add__

    def __neg__(self) -> BatchJet:
        return BatchJet(-self.v, _mul(-1.0, self.x), _mul(-1.0, self.y), _mul(-1.0, self.xx), _mul(-1.0, self.xy),
                        _mul(-1.0, self.yy))

    def __sub__(self, o: BatchJet | float) -> BatchJet:
        return self + (-o)

    def __rsub__(self, o: float) -> BatchJet:
        return (-self) + o

    def __mul__(self, o: BatchJet | float) -> BatchJet:
        if isinstance(o, BatchJet):
            a, b = self, o
            return BatchJet(
                a.v * b.v,
                _add(_mul(a.x, b.v), _mul(a.v, b.x)),
                _add(_mul(a.y, b.v), _mul(a.v, b.y)),
                _add(_add(_mul(a.xx, b.v), _mul(_mul(2.0, a.x), b.x)), _mul(a.v, b.xx)),
                _add(_add(_add(_mul(a.xy, b.v), _mul(a.x, b.y)), _mul(a.y, b.x)), _mul(a.v, b.xy)),
                _add(_add(_mul(a.yy, b.v), _mul(_mul(2.0, a.y), b.y)), _mul(a.v, b.yy)),
            )
        return BatchJet(self.v * o, _mul(self.x, o), _mul(self.y, o), _mul(self.xx, o), _mul(self.xy, o),
                        _mul(self.yy, o))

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
