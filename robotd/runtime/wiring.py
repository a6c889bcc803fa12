"""Which wiring and wheel geometry explain the motion a drive produced: the fit shared by
`robotd calibrate` (robotd/offline/calibrate.py) and the motion monitor's diagnosis.

On a differential drive every wiring of the two channels is a signed permutation A of the wheel
speeds; with the true ticks-per-metre t and half-track h the map from commanded to observed body
velocities is

    [v_obs, ω_obs]ᵀ = T(u, g) · A · W · [v, ω]ᵀ,   W = t_c [[1, −h_c], [1, h_c]],   T = [[u/2, u/2], [−g/2, g/2]]

(t_c, h_c the configured values, u = 1/t, g = 1/(h t)): v_obs depends on u only and ω_obs on g
only, so for each of the 8 wirings the fit over any set of (command, observation) pairs is two
one-dimensional least squares. With only some directions commanded (a robot told to drive
straight), wirings that agree on them tie: the fit says so (``runner_up``) rather than guess.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

WIRINGS = [np.array(m) for m in ([[1, 0], [0, 1]], [[0, 1], [1, 0]], [[-1, 0], [0, 1]], [[1, 0], [0, -1]],
                                  [[-1, 0], [0, -1]], [[0, -1], [1, 0]], [[0, 1], [-1, 0]], [[0, -1], [-1, 0]])]


@dataclass
class Fit:
    M: np.ndarray  # commanded → observed (v, ω)
    wiring: np.ndarray  # A: what the board does to the (left, right) ticks the config computes
    ticks_per_m: float
    half_track_m: float
    residual: float  # relative RMS of the best wiring's fit
    runner_up: float  # the same for the second-best wiring that differs from it
    lag_s: float | None


def fit_rows(C: np.ndarray, O: np.ndarray, tpm_c: float, half_c: float,
             plausible: tuple[float, float] | None = None) -> Fit:
    """Fit the 8 wirings to commanded rows C (n × 2: v, ω) and observed rows O (n × 2).
    ``plausible`` (lo, hi): only wirings whose fitted scales u and g lie within lo…hi × the
    configured ones compete (a wiring explaining a few noisy windows with 4× smaller wheels is
    not an explanation); None: every wiring (calibrate's fit of a full pattern)."""
    C, O = np.asarray(C, float), np.asarray(O, float)
    W = tpm_c * np.array([[1.0, -half_c], [1.0, half_c]])
    scale = np.linalg.norm(O) or 1.0
    scores = []
    for A in WIRINGS:
        r0 = np.array([0.5, 0.5]) @ A @ W
        r1 = np.array([-0.5, 0.5]) @ A @ W
        p0, p1 = C @ r0, C @ r1  # what each command does to v and ω per unit u and g
        # ticks per metre and half-track are positive: a wiring that needs either negative is
        # the mirror image of another one, not an explanation
        u = max(0.0, float(O[:, 0] @ p0 / (p0 @ p0))) if p0 @ p0 > 0 else 0.0
        g = max(0.0, float(O[:, 1] @ p1 / (p1 @ p1))) if p1 @ p1 > 0 else 0.0
        pred = np.stack([u * p0, g * p1], axis=1)
        score = float(np.linalg.norm(O - pred)) / scale
        if plausible is not None:
            lo, hi = plausible
            # u·t_c and g·t_c·h_c are 1 for the configured wheels and track
            for k, used in ((u * tpm_c, p0 @ p0 > 0), (g * tpm_c * half_c, p1 @ p1 > 0)):
                if used and not lo <= k <= hi:
                    score = math.inf
        scores.append((score, A, u, g))
    scores.sort(key=lambda s: s[0])
    res, A, u, g = scores[0]
    tpm = 1.0 / u if u > 0 else math.inf
    half = u / g if g > 0 else math.inf
    M = np.linalg.lstsq(C, O, rcond=None)[0].T
    return Fit(M, A, tpm, half, res, scores[1][0], None)


def fit_drive(M: np.ndarray, tpm_c: float, half_c: float) -> Fit:
    """The fit of a measured 2×2 map M (calibrate's): its columns are the responses to unit v and ω."""
    fit = fit_rows(np.eye(2), np.asarray(M, float).T, tpm_c, half_c)
    fit.M = np.asarray(M, float)
    return fit


def corrected_channels(A: np.ndarray, left_c: int, s1_c: int, s2_c: int) -> tuple[int, int, int]:
    """The (left_channel, sign_1, sign_2) with which the board's real wiring turns the computed
    (left, right) back into themselves."""

    def encode(left: int, s1: int, s2: int) -> np.ndarray:  # (L, R) → (c1, c2)
        P = np.eye(2) if left == 1 else np.array([[0, 1], [1, 0]])
        return np.diag([s1, s2]) @ P

    board = A @ np.linalg.inv(encode(left_c, s1_c, s2_c))  # what the board does to (c1, c2)
    for left, s1, s2 in itertools.product((1, 2), (1, -1), (1, -1)):
        if np.allclose(board @ encode(left, s1, s2), np.eye(2)):
            return left, s1, s2
    raise ValueError("wiring is not a signed permutation")


def fitted_drive(fit: Fit, kin) -> dict:  # noqa: ANN001 — plant.wheels.Kinematics (the configured drive's)
    """The drive fields a fit says the board really has: left_channel, sign_1, sign_2,
    wheel_diameter_m (from the fitted ticks per metre) and track_multiplier (from the fitted half-track)."""
    left, s1, s2 = corrected_channels(fit.wiring, kin.left_channel, kin.sign_1, kin.sign_2)
    wheel = kin.ticks_per_rev * kin.pid_period_s / (math.pi * fit.ticks_per_m) if math.isfinite(fit.ticks_per_m) \
        else math.nan
    mult = 2.0 * fit.half_track_m / kin.track_width_m if math.isfinite(fit.half_track_m) else math.nan
    return {"left_channel": left, "sign_1": s1, "sign_2": s2, "wheel_diameter_m": wheel, "track_multiplier": mult}


def differing_fields(fit: Fit, kin, wheel_tolerance: float, track_range: tuple[float, float],  # noqa: ANN001
                     scales: tuple[bool, bool] = (True, True)) -> list[str]:
    """"drive.FIELD old → new" for every field whose fitted value contradicts the configured one:
    the wiring fields exactly, the wheel diameter beyond ``wheel_tolerance`` (relative), the track
    multiplier outside ``track_range`` × the configured one. ``scales`` (wheel, track): whether the
    motion fitted excited what each scale is judged from (forward motion; forward and turning)."""
    got = fitted_drive(fit, kin)
    fields = []
    if got["left_channel"] != kin.left_channel:
        fields.append(f"drive.left_channel {kin.left_channel} → {got['left_channel']}")
    for name in ("sign_1", "sign_2"):
        if got[name] != getattr(kin, name):
            fields.append(f"drive.{name} {getattr(kin, name):+d} → {got[name]:+d}")
    wheel, mult = got["wheel_diameter_m"], got["track_multiplier"]
    if scales[0] and math.isfinite(wheel) and abs(wheel / kin.wheel_diameter_m - 1.0) > wheel_tolerance:
        fields.append(f"drive.wheel_diameter_m {kin.wheel_diameter_m:g} → ~{wheel:.3g}")
    lo, hi = track_range
    if scales[1] and math.isfinite(mult) and not lo <= mult / kin.track_multiplier <= hi:
        fields.append(f"drive.track_multiplier {kin.track_multiplier:g} → ~{mult:.3g}")
    return fields
