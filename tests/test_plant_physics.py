"""The emulator's physics where an independent check found it wrong or ideal (issue 12), on
both plants: the flex mode's damping, friction that holds a load, the meter-out notches, the
tangential swing with the slew's compliance, and the lab plant's valve non-idealities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from config import load_crane
from contracts.signals import ACTUATORS
from plant_emulator import kernel as K
from plant_emulator import layout as L
from plant_emulator.model import CraneEmulator
from plant_emulator.params import (
    _plant_data,
    load_emulator,
    params_from_mapping,
    resolve_plant,
    viscosity,
)

TICK = 0.01
POSE = {"main": 1.35, "knuckle": 1.75}


@pytest.fixture(scope="module", params=["nominal", "lab"])
def plant(request):
    return request.param


@pytest.fixture(scope="module")
def emu(plant):
    return CraneEmulator(load_emulator(plant))


@pytest.fixture(scope="module")
def stiff_free(plant):
    """The structure alone: no cylinder friction, so the flex damper is all the damping."""
    return CraneEmulator(load_emulator(plant), friction=False)


def _log_decrement_zeta(z: np.ndarray) -> tuple[float, float]:
    """Damping ratio and frequency (rad/s) from the positive peaks of a decaying signal."""
    z = z - np.mean(z[-150:])
    peaks = [i for i in range(1, len(z) - 1) if z[i] > z[i - 1] and z[i] >= z[i + 1] and z[i] > 0]
    n = min(len(peaks) - 1, 8)
    assert n >= 4, "too few oscillation peaks to measure"
    delta = math.log(z[peaks[0]] / z[peaks[n]]) / n
    period = (peaks[n] - peaks[0]) * TICK / n
    return delta / math.sqrt(4 * math.pi**2 + delta**2), 2 * math.pi / period


@pytest.mark.parametrize("xt", [1.5, 3.5])
def test_the_flex_mode_has_its_configured_damping_ratio(stiff_free, xt):
    """Item 1: the damper was sized on 1/[M^-1]_33 (all cylinders free, ~840 kg m^2), giving
    the mode 0.002-0.005 instead of 0.03. A tip kick with 581 kg, friction off: the measured
    decay is the configured ratio within 25 %, at the frequency the modal analysis predicts."""
    emu = stiff_free
    emu.reset(pose={**POSE, "telescope": xt}, payload_mass=581.0)
    omega_mode = emu.flex_mode()[0]
    emu.payload_impulse((0.0, 0.0, -400.0))
    z = np.array([emu.step([0.0] * 5)[1].tip[2] for _ in range(600)])
    zeta, omega = _log_decrement_zeta(z)
    assert zeta == pytest.approx(emu.params.flex_damping_ratio, rel=0.25)
    assert omega == pytest.approx(omega_mode, rel=0.05)


def test_the_flex_mode_is_found_by_its_strain_energy(stiff_free):
    """The flex mode is the one loading the flex spring; at 581 kg the main and knuckle
    cylinders take part (about 0.1 m per radian), which is why 1/[M^-1]_33 was wrong."""
    stiff_free.reset(pose={**POSE, "telescope": 3.5}, payload_mass=581.0)
    omega, mass, shape = stiff_free.flex_mode()
    assert 5.0 < omega < 10.0  # Eq. 3.57 at x_t = 3.5: 6.97 rad/s
    assert shape[3] == 1.0 and 0.03 < abs(shape[1]) < 0.3 and 0.03 < abs(shape[2]) < 0.3
    assert mass > 10_000.0  # the telescope and the payload about the flex pivot


def _drift_after(emu, commands, ticks_moving, hold_ticks, payload=581.0, start=None):
    emu.reset(pose=start or {**POSE, "telescope": 2.5}, payload_mass=payload)
    for _ in range(ticks_moving):
        emu.step(commands)
    for _ in range(100):  # let the stop settle
        emu.step([0.0] * 5)
    x0 = emu.truth().actuators
    for _ in range(hold_ticks):
        emu.step([0.0] * 5)
    x1 = emu.truth().actuators
    return {a: abs(x1[a] - x0[a]) for a in ACTUATORS}


def test_a_held_telescope_does_not_creep(emu, plant):
    """Item 2: the tanh-smoothed Coulomb friction let the telescope creep 4.3 mm in 20 s after
    an in-stroke with 581 kg. The bristle model holds; what is left on the lab plant is the
    seal leakage (a real crane's drift), far below PLANT_MODEL's 1 mm in 10 s."""
    drift = _drift_after(emu, [0, 0, 0, -0.6, 0], 100, 2000)["telescope"]
    assert drift < (0.02e-3 if plant == "nominal" else 0.5e-3), drift


def test_held_booms_stay_within_a_millimetre_in_ten_seconds(emu):
    """PLANT_MODEL: closed spools -> the booms hold (CBVs), drift below 1 mm in 10 s."""
    drift = _drift_after(emu, [0.3, 0.6, -0.6, 0.5, 0], 80, 1000)
    assert max(drift[a] for a in ("main", "knuckle", "telescope")) < 1e-3, drift
    assert drift["slew"] < 1e-3


def _mass_on_bristles(force_of_t, params, name="main", mass=2000.0, seconds=2.0, h=2e-4):
    """A mass on one cylinder's friction alone, driven by force_of_t, integrated as the kernel
    does (symplectic Euler, bristles implicit): returns times, positions, velocities."""
    P = params.array()
    base = L.P_CYL + L.CYLINDERS.index(name) * L.PCYL_STRIDE
    P[base + L.K_SIGMA1] = 2.0 * math.sqrt(P[base + L.K_SIGMA0] * mass)
    x = v = z = 0.0
    out = []
    for k in range(int(seconds / h)):
        t = k * h
        zdot, dzdot = K._bristle_rate(v, z, P, base)
        fr = P[base + L.K_SIGMA0] * z + P[base + L.K_SIGMA1] * zdot + P[base + L.K_VISCOUS] * v
        c = P[base + L.K_VISCOUS] + P[base + L.K_SIGMA1] * dzdot
        v += h * (force_of_t(t) - fr) / (mass + h * c)
        x += h * v
        z = K._bristle_step(v, z, h, P, base)
        out.append((t, x, v))
    return np.array(out)


@pytest.mark.parametrize("plant_name", ["nominal", "lab"])
def test_friction_holds_below_breakaway_and_slips_above(plant_name):
    """Item 2: a force rising slowly through the breakaway force: no motion beyond the seal's
    elastic presliding until it is reached, sliding after; stable at the plant's 0.3125 ms."""
    params = load_emulator(plant_name)
    cyl = params.cylinder("main")
    fs = cyl.static_friction
    run = _mass_on_bristles(lambda t: 1.5 * fs * t / 2.0, params)  # 0 -> 1.5 Fs in 2 s
    t, x, v = run[:, 0], run[:, 1], run[:, 2]
    below = 1.5 * fs * t / 2.0 < 0.85 * fs
    presliding = fs / cyl.sigma0
    assert np.max(np.abs(x[below])) <= 1.01 * presliding  # elastic only
    assert x[-1] > 10 * presliding and v[-1] > 0  # it broke away and slides
    assert np.all(np.isfinite(run))


def test_friction_does_not_drift_under_a_vibrating_load():
    """LuGre's known flaw: a load below breakaway that vibrates walks away. The elasto-plastic
    bristles keep it: 0.7 Fc +- 0.1 Fc at 5 Hz for 10 s moves nothing beyond presliding."""
    params = load_emulator("nominal")
    cyl = params.cylinder("main")
    fc = cyl.coulomb
    run = _mass_on_bristles(
        lambda t: 0.7 * fc + 0.1 * fc * math.sin(2 * math.pi * 5 * t), params, seconds=10.0
    )
    assert np.max(np.abs(run[:, 1])) <= 1.01 * cyl.static_friction / cyl.sigma0


def _step_response(emu, name, u, payload, ticks=150):
    c = ACTUATORS.index(name)
    start = {"main": 1.25 if u > 0 else 1.6, "knuckle": 1.6 if u > 0 else 1.95}
    start["telescope"] = 2.0 if u > 0 else 4.5
    emu.reset(pose={name: start[name]} if name != "slew" else None, payload_mass=payload)
    cmd = [0.0] * 5
    cmd[c] = u
    vs, ps = [], []
    for _ in range(ticks):
        _, truth = emu.step(cmd)
        vs.append(truth.velocities[name])
        ps.append(truth.supply_pressure)
    return np.array(vs), np.array(ps)


@pytest.mark.parametrize("name", ["main", "knuckle", "telescope"])
@pytest.mark.parametrize("u", [0.6, 1.0, -0.6, -1.0])
def test_every_cylinder_reaches_its_speed_quickly_unloaded(name, u):
    """Item 3: one meter-out ratio for both ports throttled the unloaded knuckle in-stroke
    (its return flow is 1.8x the feed): 122 bar on the rod side, 76 % of the speed at 0.25 s,
    time constant 1.1 s. Now every cylinder reaches 90 % of Qmax u / A within 0.3 s."""
    emu = _nominal()
    vs, _ = _step_response(emu, name, u, 0.0)
    cyl = emu.params.cylinder(name)
    db = cyl.deadband_out if u > 0 else cyl.deadband_in
    opening = (u - db) / (1 - db) if u > 0 else (db - u) / (1 + db)
    target = cyl.qmax * opening / (cyl.area_a if u > 0 else cyl.area_b) * math.copysign(1, u)
    first = int(np.argmax(vs / target > 0.9))
    assert vs[first] / target > 0.9 and first * TICK <= 0.3, (first, vs[first] / target)
    assert np.mean(vs[100:]) / target == pytest.approx(1.0, abs=0.03)


def test_the_unloaded_knuckle_in_stroke_is_not_throttled():
    """Item 3: the supply pressure of an unloaded knuckle in-stroke at u = -0.6 (it was 143
    bar, against 50 bar out-stroke): now within 20 bar of what the CBV's pilot needs."""
    emu = _nominal()
    _, ps_in = _step_response(emu, "knuckle", -0.6, 0.0)
    _, ps_out = _step_response(emu, "knuckle", 0.6, 0.0)
    assert np.mean(ps_in[100:]) < 80e5
    assert np.mean(ps_out[100:]) < 60e5


_NOMINAL: list[CraneEmulator] = []


def _nominal() -> CraneEmulator:
    if not _NOMINAL:
        _NOMINAL.append(CraneEmulator(load_emulator("nominal")))
    return _NOMINAL[0]


def test_tangential_swing_runs_at_the_period_the_slew_compliance_gives(emu):
    """Item 5: with 581 kg the tangential swing runs slower than 2 pi sqrt(L/g): the slew's
    oil columns (and its stuck seals) let the column turn with the load. The measured period
    is the lower mode of pendulum + slew spring (an independent 2-DOF model) within 1.5 %, and
    clearly longer than the rigid pendulum's."""
    lw, m = 2.0, 581.0
    emu.reset(pose={**POSE, "telescope": 2.5}, payload_mass=m, wire_length=lw, beta=0.03)
    beta = np.array([emu.step([0.0] * 5)[1].beta for _ in range(1200)])
    zeros = [i for i in range(1, len(beta)) if beta[i - 1] > 0 >= beta[i]]
    measured = (zeros[-1] - zeros[0]) * TICK / (len(zeros) - 1)
    # the 2-DOF model: slew inertia J (the crane's, without the payload) on a spring k,
    # the payload m at the tip radius R on a wire of length L
    emu.reset(pose={**POSE, "telescope": 2.5}, payload_mass=0.0, wire_length=lw)
    j = emu._mass_matrix(emu.y)[0, 0]
    radius = math.hypot(*emu.truth().tip[:2])
    r = emu.params.crane.geometry.slew_pinion_radius
    k = emu._oil_stiffness(0, r * 0.0) * r * r  # the rack at slew 0; oil and stuck seals
    mass = np.array([[j + m * radius**2, m * radius * lw], [m * radius * lw, m * lw**2]])
    stiff = np.array([[k, 0.0], [0.0, m * 9.81 * lw]])
    w2 = np.linalg.eigvals(np.linalg.solve(mass, stiff)).real
    predicted = 2 * math.pi / math.sqrt(min(w2))
    rigid = 2 * math.pi * math.sqrt(lw / 9.81)
    assert measured == pytest.approx(predicted, rel=0.015)
    assert measured > 1.02 * rigid


def test_the_nominal_plant_has_the_controllers_deadbands():
    """Item 5: the slew deadband was 0.23 in the controller and 0.22 in the emulator. The
    nominal plant is the one the controller's model describes exactly; the lab plant's come
    from Paper A Table 5 (where the seed itself has 0.23, and Paper E Table 6 0.22)."""
    crane = load_crane()
    for plant in ("nominal", "lab"):
        params = load_emulator(plant)
        for name in ACTUATORS:
            spec, cyl = crane.actuators[name], params.cylinder(name)
            assert (cyl.deadband_out, cyl.deadband_in) == (spec.deadband_out, spec.deadband_in)


def test_the_main_cbv_holds_every_static_load_with_margin():
    """Item 5: the CBV setting against the largest static load pressure on the main cylinder
    (the comment said 128 bar; it is 207 bar with 581 kg at full reach): crack >= 1.3x, so
    the swinging load's pressure peaks do not open it."""
    emu = _nominal()
    worst = 0.0
    crane = emu.params.crane.actuators
    for xm in np.linspace(crane["main"].lower, crane["main"].upper, 5):
        for xk in np.linspace(crane["knuckle"].lower, crane["knuckle"].upper, 5):
            for xt in (1.2, 4.7):
                try:
                    emu.reset(pose={"main": xm, "knuckle": xk, "telescope": xt}, payload_mass=581.0)
                except ValueError:  # beyond the load chart: no static pressure to hold
                    continue
                worst = max(worst, emu.y[L.S_CYL + 1 * L.CYL_STRIDE + L.C_PA])
    crack = emu.params.cylinder("main").crack_a
    assert 150e5 < worst < crack / 1.3, worst


def test_a_pose_the_crane_cannot_hold_is_refused_at_reset():
    """Knuckle folded, telescope out, 581 kg: holding it needs about 600 bar on the knuckle's
    rod side. The emulator refuses to start there rather than start from an impossible state."""
    with pytest.raises(ValueError, match=r"cannot hold 581 kg.*knuckle cylinder's side b.*relief"):
        _nominal().reset(pose={"main": 1.21, "knuckle": 1.17, "telescope": 4.7}, payload_mass=581.0)


def test_the_telescope_centre_of_mass_lies_in_the_knuckle_boom():
    """Item 5: the telescope set's centre of mass was put at the knuckle joint at x_t = 1.2
    (-0.6 + 0.5 x_t): retracted, the booms lie inside the knuckle boom's outer part."""
    params = load_emulator("nominal")
    c0, gamma = params.values["c_tel0"], params.values["c_tel_gamma"]
    l5 = params.crane.geometry.l5
    lower, upper = (
        params.crane.actuators["telescope"].lower,
        params.crane.actuators["telescope"].upper,
    )
    assert 0.4 * l5 < c0 + gamma * lower < l5
    assert c0 + gamma * upper < l5 + upper  # never beyond the tip


def test_viscosity_follows_the_oil_grade_and_scales_friction_and_leakage():
    """Walther's equation through ISO VG 46's two points; cold oil raises the viscous friction
    and lowers the leakage by the same ratio."""
    assert viscosity(40.0, 46.0, 6.8) == pytest.approx(46.0, rel=1e-9)
    assert viscosity(100.0, 46.0, 6.8) == pytest.approx(6.8, rel=1e-9)
    assert 110.0 < viscosity(20.0, 46.0, 6.8) < 160.0  # VG 46 at 20 C: about 130 cSt
    warm = load_emulator("lab")
    path = resolve_plant("lab")
    data, origin = _plant_data(path)
    data["oil"] = {**data["oil"], "temperature_c": 20.0}
    cold = params_from_mapping(data, origin, path)
    ratio = viscosity(20.0, 46.0, 6.8) / 46.0
    for a, b in zip(warm.cylinders, cold.cylinders, strict=True):
        assert b.viscous == pytest.approx(a.viscous * ratio)
        assert b.leakage == pytest.approx(a.leakage / ratio)


# ---- the lab plant's valve ------------------------------------------------------------------


def _spool_trace(emu, commands):
    out = []
    for cmd in commands:
        _, truth = emu.step([0.0, 0.0, cmd, 0.0, 0.0])
        out.append(truth.spools["knuckle"])
    return np.array(out)


def test_the_lab_valve_has_dead_time_ramp_and_hysteresis():
    """Item 6: a command step reaches the spool two ticks late (the electronics' dead time),
    no faster than the ramp, and the spool settles w/2 short of the command on the way up and
    w/2 beyond it on the way down (the play of the hysteresis); none of it on nominal."""
    lab = CraneEmulator(load_emulator("lab"))
    lab.reset(pose={**POSE, "telescope": 2.5})
    w = lab.params.values["hysteresis"]
    ramp = lab.params.values["ramp_rate"]
    up = _spool_trace(lab, [0.6] * 80)
    assert abs(up[0]) < 1e-9 and abs(up[1]) < 1e-9 and up[2] > 0.0  # two ticks of dead time
    assert np.max(np.diff(up)) <= ramp * TICK + 1e-9  # the ramp bounds the rate
    assert up[-1] == pytest.approx(0.6 - w / 2, abs=2e-3)
    down = _spool_trace(lab, [0.4] * 80)
    assert down[-1] == pytest.approx(0.4 + w / 2, abs=2e-3)
    nominal = _nominal()
    nominal.reset(pose={**POSE, "telescope": 2.5})
    ideal = _spool_trace(nominal, [0.6] * 80)
    assert ideal[0] > 0.0 and ideal[-1] == pytest.approx(0.6, abs=1e-3)


@pytest.mark.parametrize("u", [0.5, 0.8, -0.6, -0.9])
def test_the_lab_valve_flow_follows_its_curve_and_gain_per_direction(u):
    """Item 6: the steady velocity is Qmax gain_dir f(o) / A with the progressive curve
    f(o) = (1 - k) o + k o^2, at the spool's settled (hysteresis-shifted) opening: the fixed
    feedforward gain A / Qmax is no longer exact, and differently so in each direction."""
    lab = CraneEmulator(load_emulator("lab"))
    vs, _ = _step_response(lab, "knuckle", u, 0.0, ticks=450)
    cyl = lab.params.cylinder("knuckle")
    half = lab.params.values["hysteresis"] / 2
    spool = u - half if u > 0 else u + half
    db = cyl.deadband_out if u > 0 else cyl.deadband_in
    o = (spool - db) / (1 - db) if u > 0 else (db - spool) / (1 + db)
    gain = cyl.flow_gain_out if u > 0 else cyl.flow_gain_in
    k = cyl.flow_progression
    expected = cyl.qmax * gain * ((1 - k) * o + k * o * o) / (cyl.area_a if u > 0 else cyl.area_b)
    assert np.mean(vs[150:]) == pytest.approx(math.copysign(expected, u), rel=0.03)
    ideal = cyl.qmax * ((u - db) / (1 - db) if u > 0 else (db - u) / (1 + db))
    assert abs(np.mean(vs[150:])) < 0.95 * ideal / (cyl.area_a if u > 0 else cyl.area_b) or u < 0


def test_the_lab_pump_lags_and_the_nominal_one_does_not():
    """Item 6: the load-sensing pump's pressure rises with its time constant on the lab plant;
    on nominal it meets the load pressure at once."""
    lab = CraneEmulator(load_emulator("lab"))
    _, ps_lab = _step_response(lab, "main", 0.8, 581.0, ticks=60)
    _, ps_nom = _step_response(_nominal(), "main", 0.8, 581.0, ticks=60)
    final = np.mean(ps_nom[40:])
    assert ps_nom[5] > 0.9 * final  # ideal: the pump is there when the spool opens
    rise = int(np.argmax(ps_lab > 0.63 * final))
    tau = lab.params.values["tau_pump"]
    assert 0.5 * tau <= (rise - 2) * TICK <= 3 * tau + 0.05  # after the dead time


@pytest.mark.parametrize("xt, payload", [(1.5, 581.0), (3.5, 0.0)])
def test_the_modal_loops_agree_with_lapack(xt, payload):
    """The flex mode and M^-1's diagonal come from plain loops (the same bits in every
    process, which LAPACK does not promise); they agree with scipy's generalised eigensolver
    and numpy's inverse to 1e-12."""
    import scipy.linalg

    emu = _nominal()
    emu.reset(pose={**POSE, "telescope": xt}, payload_mass=payload)
    omega, mass, shape = emu.flex_mode()
    m = emu._mass_matrix(emu.y)
    stiff = np.zeros(5)
    for c, coord in enumerate(L.CYL_COORD):
        k = emu._oil_stiffness(c, emu.work.wk[K.W_CYL_X + c], bristles=False)
        stiff[coord] = k * (emu.params.crane.geometry.slew_pinion_radius**2 if c == 0 else 1)
    stiff[3] = emu.P[L.P_K_FLEX]
    w2, vecs = scipy.linalg.eigh(np.diag(stiff), m)
    strain = stiff[:, None] * vecs**2
    i = int(np.argmax(strain[3] / strain.sum(axis=0)))
    assert omega == pytest.approx(math.sqrt(w2[i]), rel=1e-12)
    assert shape == pytest.approx(vecs[:, i] / vecs[3, i], abs=1e-12)
    assert mass == pytest.approx(float(shape @ m @ shape), rel=1e-12)
    inv = np.diag(np.linalg.inv(m))
    assert emu._inverse_diagonal(emu.y) == pytest.approx(inv, rel=1e-12)
