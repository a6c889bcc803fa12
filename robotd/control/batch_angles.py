"""Angle wrap over arrays: the vectorised twin of :func:`robotd.control.angles.wrap`."""

from __future__ import annotations

import numpy as np

from robotd.control.angles import TWO_PI


def wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (−π, π], element by element as :func:`robotd.control.angles.wrap` does."""
    w = np.fmod(a + np.pi, TWO_PI)
    w = np.where(w <= 0.0, w + TWO_PI, w)
    return w - np.pi
