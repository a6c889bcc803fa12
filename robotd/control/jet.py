"""Second-order forward-mode automatic differentiation in two variables.

A :class:`Jet` carries a value with its gradient and Hessian with respect to (x, y).
The star-to-sphere map h (spec §3) is long and its second derivatives by hand
are where bugs live; jets give them exactly (to rounding) from the plain formula.
"""

from __future__ import annotations

import math


class Jet:
    __slots__ = ("v", "x", "y", "xx", "xy", "yy")

    def __init__(self, v: float, x: float = 0.0, y: float = 0.0, xx: float = 0.0, xy: float = 0.0, yy: float = 0.0):
        self.v, self.x, self.y, self.xx, self.xy, self.yy = v, x, y, xx, xy, yy

    @staticmethod
    def variables(x: float, y: float) -> tuple[Jet, Jet]:
        return Jet(x, 1.0), Jet(y, 0.0, 1.0)

    def chain(self, f: float, d1: float, d2: float) -> Jet:
        """g(self) where g(u) = f, g'(u) = d1, g''(u) = d2."""
        x, y = self.x, self.y
        return Jet(f, d1 * x, d1 * y, d2 * x * x + d1 * self.xx, d2 * x * y + d1 * self.xy, d2 * y * y + d1 * self.yy)

    def __add__(self, o: Jet | float) -> Jet:
        if isinstance(o, Jet):
            return Jet(self.v + o.v, self.x + o.x, self.y + o.y, self.xx + o.xx, self.xy + o.xy, self.yy + o.yy)
        return Jet(self.v + o, self.x, self.y, self.xx, self.xy, self.yy)

    __radd__ = __add__

    def __neg__(self) -> Jet:
        return Jet(-self.v, -self.x, -self.y, -self.xx, -self.xy, -self.yy)

    def __sub__(self, o: Jet | float) -> Jet:
        return self + (-o)

    def __rsub__(self, o: float) -> Jet:
        return (-self) + o

    def __mul__(self, o: Jet | float) -> Jet:
        if isinstance(o, Jet):
            a, b = self, o
            return Jet(
                a.v * b.v,
                a.x * b.v + a.v * b.x,
                a.y * b.v + a.v * b.y,
                a.xx * b.v + 2.0 * a.x * b.x + a.v * b.xx,
                a.xy * b.v + a.x * b.y + a.y * b.x + a.v * b.xy,
                a.yy * b.v + 2.0 * a.y * b.y + a.v * b.yy,
            )
        return Jet(self.v * o, self.x * o, self.y * o, self.xx * o, self.xy * o, self.yy * o)

    __rmul__ = __mul__

    def inv(self) -> Jet:
        u = self.v
        return self.chain(1.0 / u, -1.0 / (u * u), 2.0 / (u * u * u))

    def __truediv__(self, o: Jet | float) -> Jet:
        if isinstance(o, Jet):
            return self * o.inv()
        return self * (1.0 / o)

    def __rtruediv__(self, o: float) -> Jet:
        return self.inv() * o

    def sqrt(self) -> Jet:
        r = math.sqrt(self.v)
        return self.chain(r, 0.5 / r, -0.25 / (r * self.v))

    def ipow(self, n: int) -> Jet:
        """self**n for an integer n ≥ 1 by products (no 0^(n−2) at u = 0)."""
        out = self
        for _ in range(n - 1):
            out = out * self
        return out


def compose(f: tuple[float, float, float, float, float, float], hx: Jet, hy: Jet) -> Jet:
    """φ(h(q)) as a jet in q, from φ's (value, ∂1, ∂2, ∂11, ∂12, ∂22) at h(q) and h's jets."""
    v, p1, p2, p11, p12, p22 = f
    return Jet(
        v,
        p1 * hx.x + p2 * hy.x,
        p1 * hx.y + p2 * hy.y,
        p11 * hx.x * hx.x + 2.0 * p12 * hx.x * hy.x + p22 * hy.x * hy.x + p1 * hx.xx + p2 * hy.xx,
        p11 * hx.x * hx.y + p12 * (hx.x * hy.y + hx.y * hy.x) + p22 * hy.x * hy.y + p1 * hx.xy + p2 * hy.xy,
        p11 * hx.y * hx.y + 2.0 * p12 * hx.y * hy.y + p22 * hy.y * hy.y + p1 * hx.yy + p2 * hy.yy,
    )
