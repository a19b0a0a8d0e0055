"""Figures of the payload swing, pure functions of recorded columns (the anti-swing rows of
`crane reproduce` and its surveys).

A record here is anything that gives its columns by name: a SimResult, or a plain dict of
arrays in tests. Angles are the emulator's: alpha radial, beta tangential (rad).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

# TARGETS.md, C1 and C2: hold the crane still 8 s after the path's end and take the RMS of
# each swing angle over the last 3 s of that hold: what is left swinging once the crane stops
HOLD_S = 8.0
RESIDUAL_WINDOW_S = 3.0


def swing_angles(res) -> tuple[np.ndarray, np.ndarray]:
    return res["alpha_true"], res["beta_true"]


def swing_rms(res) -> tuple[float, float]:
    a, b = swing_angles(res)
    return float(np.sqrt(np.mean(a**2))), float(np.sqrt(np.mean(b**2)))


def path_end_index(res, hold_s: float, ts: float = 0.01, refs: tuple[str, ...] = ()) -> int:
    """The first tick after the path's end, in a run recorded to ``hold_s`` past that end.

    RuntimeService.run ends a run ceil(hold_s / ts) ticks after the path left RUNNING, the
    recording's last ticks; ``refs`` (reference columns, e.g. ``path.x_ref_main``), if given,
    must then stay constant over them, or the run was not a hold and this raises ValueError.
    """
    n = len(res[refs[0]] if refs else res["alpha_true"])
    k = n - math.ceil(hold_s / ts - 1e-9)
    if k < 1:
        raise ValueError(f"the run is {n} ticks long: shorter than its {hold_s:g} s hold")
    for name in refs:
        held = res[name][k:]
        if np.ptp(held) != 0.0:
            raise ValueError(f"{name} moved during the last {hold_s:g} s: no hold after the path")
    return k


def residual_swing(
    angle: np.ndarray,
    path_end: int,
    ts: float = 0.01,
    hold_s: float = HOLD_S,
    window_s: float = RESIDUAL_WINDOW_S,
) -> float:
    """RMS of ``angle`` over the last ``window_s`` of a ``hold_s`` hold that starts at tick
    ``path_end`` (the path's end): the swing left once the crane has stopped."""
    if not 0.0 < window_s <= hold_s:
        raise ValueError(f"the window {window_s:g} s must lie within the hold {hold_s:g} s")
    k0 = path_end + round((hold_s - window_s) / ts)
    k1 = path_end + round(hold_s / ts)
    if path_end < 0 or k1 > len(angle):
        raise ValueError(
            f"a {hold_s:g} s hold from tick {path_end} needs {k1} ticks; the run has {len(angle)}"
        )
    tail = np.asarray(angle[k0:k1])
    return float(np.sqrt(np.mean(tail**2)))


def cut(before: float, after: float) -> float:
    """How much of ``before`` is gone in ``after``, as a share (0.9 = cut by 90 %)."""
    return 1.0 - after / before if before > 0 else math.nan


def forced_swing_floor(
    res, zeta: float, wire_length: float, ts: float = 0.01
) -> tuple[float, float]:
    """RMS (alpha, beta) of a linear pendulum with damping ratio ``zeta`` hanging from the tip
    as it moved in ``res``. Tip velocity feedback (Eq. 3.28-3.29) adds damping but leaves the
    forced angle -a_tip/g of an accelerating tip, so this is what an anti-swing of that
    damping can at best reach on the run's tip motion: the floor under the "-80 %" rows.
    The pendulum swings in the world frame and is read in the slew frame, as the truths are
    (alpha radial, beta tangential), so a slewing tip's centripetal pull shows in alpha.
    ``res`` gives the columns tip_x, tip_y and slew_true by name (a SimResult).
    """
    tip = np.column_stack([res["tip_x"], res["tip_y"]])
    slew = res["slew_true"]
    acc = np.gradient(np.gradient(tip, ts, axis=0), ts, axis=0)
    wn = math.sqrt(9.81 / wire_length)
    theta, rate = np.zeros(2), np.zeros(2)
    world = np.empty((len(acc), 2))
    for k, a in enumerate(acc):  # semi-implicit Euler; theta[0] swings with world x, [1] with y
        rate += ts * (-2 * zeta * wn * rate - wn * wn * theta - a / wire_length)
        theta += ts * rate
        world[k] = theta
    c, s = np.cos(slew), np.sin(slew)
    radial = c * world[:, 0] + s * world[:, 1]
    tangential = -s * world[:, 0] + c * world[:, 1]
    return float(np.sqrt(np.mean(radial**2))), float(np.sqrt(np.mean(tangential**2)))


def removed_share(none: float, ours: float, floor: float) -> float:
    """Share of the removable swing (what lies above the forced floor) the controller removed."""
    return (none - ours) / (none - floor) if none > floor else math.nan


def band_rms(x: np.ndarray, lo_hz: float, hi_hz: float, ts: float = 0.01) -> float:
    """RMS of ``x`` in the band lo..hi Hz (zero-phase 4th-order Butterworth)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, [lo_hz, hi_hz], btype="band", fs=1.0 / ts, output="sos")
    return float(np.sqrt(np.mean(sosfiltfilt(sos, x) ** 2)))


def damping_from_decay(alpha: np.ndarray, ts: float, wire_length: float) -> float:
    """Damping ratio of a released swing: least-squares fit of a damped sinusoid
    A exp(-zeta wn t) sin(wn sqrt(1 - zeta^2) t + phi) over the first two pendulum periods."""
    from scipy.optimize import OptimizeWarning, curve_fit

    wn = math.sqrt(9.81 / wire_length)
    n = round(2 * 2 * math.pi / wn / ts)
    t = np.arange(min(n, len(alpha))) * ts
    y = alpha[: len(t)]

    def model(t, amp, zeta, phi):
        z = min(max(zeta, 0.0), 0.99)
        return amp * np.exp(-z * wn * t) * np.sin(wn * math.sqrt(1 - z * z) * t + phi)

    with warnings.catch_warnings():  # a point estimate: its covariance is not used
        warnings.simplefilter("ignore", OptimizeWarning)
        (_amp, zeta, _phi), _ = curve_fit(
            model, t, y, p0=(np.max(np.abs(y)), 0.2, 0.0), maxfev=20000
        )
    return float(min(max(zeta, 0.0), 0.99))


def head(res, k: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The first ``k`` ticks of the named columns (the path, without the hold after it)."""
    return {n: res[n][:k] for n in names}
