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


# ---- the anti-swing's valves at small openings (a plant's own identification) -------------------
# The chain commands (before its deadband compensation) the anti-swing gives near standstill
# and just above: a tip speed of ka x 0.5-5 mrad is 0.002-0.03 m/s, 0.01-0.3 of each valve
VALVE_AMPLITUDES = (0.02, 0.03, 0.04, 0.06, 0.08, 0.12, 0.2, 0.3, 0.5)
VALVE_AXES = ("slew", "main", "knuckle")
VALVE_POSE = {"slew": 0.0, "main": 1.30, "knuckle": 1.75, "telescope": 2.0}  # C1 / C2 start
VALVE_PAYLOAD = 62.5  # kg on a 2 m wire (Paper C/E)
VALVE_WIRE = 2.0


def identify_valves(plant="nominal", axes=VALVE_AXES, ts: float = 0.01) -> dict:
    """What the anti-swing's commands become on this plant's valves, measured as the seed
    identified its deadbands (Paper F Table 6, sec. 7) and as `crane deflection identify`
    does for the main valve (runtime/experiments/deflection.py, identify_valve), here at the
    anti-swing scenarios' start pose with their payload: from rest, a 0.3 s move the other way
    (the valve's play reversed, as it is every half-period of a swing), 0.3 s of neutral, then a
    command u through the chain's deadband compensation (the crane file's deadbands, transition
    0.002) for 0.6 s; the actuator's rate over the last 0.3 s times its kff (A/Qmax) is the
    command an ideal valve (Q = Qmax u) would have needed for it. Per axis and direction:
    ``points`` [u, delivered], ``threshold`` and ``gain`` of the line delivered = gain
    (u - threshold) through the small openings that moved (u <= 0.08) and the ``progression``
    k of the curve delivered = gain0 o (1 - k + k o), o = u - threshold, through all of them
    (``gain0`` its gain at o -> 0)."""
    from control_blocks.deadband import ContinuousDeadbandCompensation
    from plant_emulator.model import CraneEmulator
    from plant_emulator.params import load_emulator, resolve_plant

    params = plant.params() if hasattr(plant, "params") else load_emulator(resolve_plant(plant))
    emu = CraneEmulator(params)
    names = ("slew", "main", "knuckle", "telescope")
    out: dict = {"plant": str(params.plant)}
    for axis in axes:
        act = params.crane.actuators[axis]
        j = names.index(axis)
        key = "slew_angle" if axis == "slew" else f"{axis}_stroke"
        res: dict = {}
        for name, sign, kff in (("out", 1.0, act.kff_out), ("in", -1.0, act.kff_in)):
            pts = []
            for amp in VALVE_AMPLITUDES:
                db = ContinuousDeadbandCompensation(act.deadband_out, act.deadband_in, 0.002)
                emu.reset(pose=VALVE_POSE, payload_mass=VALVE_PAYLOAD, wire_length=VALVE_WIRE)
                x = []
                for u, n in ((0.0, 20), (-sign * 0.05, 30), (0.0, 30), (sign * amp, 60)):
                    for _ in range(n):
                        cmd = [0.0] * 5
                        cmd[j] = db.step(u)
                        x.append(emu.step(cmd)[0].values[key])
                rate = np.polyfit(np.arange(30) * ts, np.array(x[-30:]), 1)[0]
                pts.append((amp, sign * rate * kff))
            p = np.array(pts)
            small = p[(p[:, 0] <= 0.08) & (p[:, 1] > 0.003)]  # moved: 0.3 % of the full flow
            if len(small) < 2:
                raise ValueError(f"the {axis} valve barely moved its actuator {name}-stroke")
            gain, icpt = np.polyfit(small[:, 0], small[:, 1], 1)
            thr = float(-icpt / gain)
            moved = p[p[:, 1] > 0.003]
            o = moved[:, 0] - thr
            # delivered = a o + b o^2: gain0 = a, k = b / (a + b) (f(1) = gain0 / (1 - k))
            (b, a), *_ = np.linalg.lstsq(np.column_stack([o**2, o]), moved[:, 1], rcond=None)
            res[name] = {
                "gain": float(gain),
                "threshold": thr,
                "gain0": float(a),
                "progression": float(b / (a + b)) if a + b > 0 else 0.0,
                "points": [[float(u), float(d)] for u, d in p],
            }
        out[axis] = res
    return out


def _delivered_curve(ident: dict) -> tuple[np.ndarray, np.ndarray]:
    """An identified direction's curve as (u, delivered), from (threshold, 0) on through the
    points that moved, made non-decreasing (a point that delivered less than the one before
    it is taken at the one before it's flow)."""
    p = np.array(ident["points"])
    p = p[p[:, 1] > 0.003]
    u = np.concatenate([[ident["threshold"]], p[:, 0]])
    q = np.maximum.accumulate(np.concatenate([[0.0], p[:, 1]]))
    return u, q


def linearisation_table(reference: dict, plant: dict) -> list[list[float]]:
    """[u, u_valve] pairs for one axis and direction: the command ``plant``'s valve needs to
    deliver what ``reference``'s delivers at u (both identify_valves entries), at each
    amplitude the test used: the inverse of the plant's identified flow curve after the
    reference's, its threshold included (the valve_linearisation block's table)."""
    ur, qr = _delivered_curve(reference)
    up, qp = _delivered_curve(plant)
    rows = []
    for u in VALVE_AMPLITUDES:
        q = float(np.interp(u, ur, qr))
        # the plant's command for that flow; beyond its last point on the last segment's slope
        if q <= qp[-1]:
            v = float(np.interp(q, qp, up))
        else:
            slope = (up[-1] - up[-2]) / max(qp[-1] - qp[-2], 1e-9)
            v = float(up[-1] + slope * (q - qp[-1]))
        rows.append([u, round(max(v, rows[-1][1] if rows else 0.0), 4)])
    return rows
