"""The plant emulator against PLANT_MODEL.md's "checks that say the model is right".

Each test states its tolerance. One emulator instance is shared (the start-up stability scan
and the kernel compile take a few seconds) and reset before each use.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from config import ConfigError
from plant_emulator import layout as L
from plant_emulator.model import CraneEmulator, StabilityError, energy_terms
from plant_emulator.params import DEFAULT_EMULATOR, load_emulator
from plant_emulator.reference import reference_trajectory

TICK = 0.01


@pytest.fixture(scope="module")
def emu():
    return CraneEmulator()


@pytest.fixture(scope="module", params=["nominal", "lab"])
def any_emu(request):
    """Each shipped plant, for the PLANT_MODEL.md checks that apply to both (the lab plant's
    valve is not Qmax u: its velocity checks are in test_plant_physics.py)."""
    return CraneEmulator(load_emulator(request.param))


def expected_velocity(emu, name, u):
    cyl = emu.params.cylinder(name)
    if u > 0:
        v = cyl.qmax * (u - cyl.deadband_out) / (1 - cyl.deadband_out) / cyl.area_a
    else:
        v = -cyl.qmax * (cyl.deadband_in - u) / (1 + cyl.deadband_in) / cyl.area_b
    return v / emu.params.crane.geometry.slew_pinion_radius if name == "slew" else v


def mean_velocity(emu, name, index, u, pose, payload, ticks=500, window=284):
    """Mean velocity over the last ``window`` ticks (two pendulum periods at Lw = 2 m)."""
    emu.reset(pose=pose, payload_mass=payload)
    cmd = [0.0] * 5
    cmd[index] = u
    xs = [emu.step(cmd)[1].actuators[name] for _ in range(ticks)]
    return (xs[-1] - xs[-1 - window]) / (window * TICK)


CASES = [  # actuator, command index, start pose keeping the run inside the stroke
    ("main", 1, {"main": 1.25}),
    ("knuckle", 2, {"knuckle": 1.60}),
    ("telescope", 3, {"telescope": 2.0}),
]


@pytest.mark.parametrize("payload", [0.0, 581.0])
@pytest.mark.parametrize("name, index, pose", CASES)
@pytest.mark.parametrize("u", [0.6, -0.6])
def test_velocity_is_load_independent_in_both_directions(emu, name, index, pose, payload, u):
    """Constant spool opening -> Qmax u_eff / A within 2 %, for 0 and 581 kg (Eq. 2.5)."""
    start = dict(pose)
    if name == "telescope" and u < 0:
        start["telescope"] = 4.5
    if u < 0 and name != "telescope":
        start[name] = pose[name] + 0.35
    v = mean_velocity(emu, name, index, u, start, payload)
    assert v == pytest.approx(expected_velocity(emu, name, u), rel=0.02)


@pytest.mark.parametrize("u", [0.5, -0.8])
def test_slew_velocity_follows_the_valve(emu, u):
    """Slew (no gravity load): the same law through the rack and pinion, within 2 %."""
    v = mean_velocity(emu, "slew", 0, u, {"slew": -0.6 if u > 0 else 0.6}, 0.0)
    assert v == pytest.approx(expected_velocity(emu, "slew", u), rel=0.02)


def test_booms_hold_with_closed_spools(any_emu):
    """Counterbalance valves hold 581 kg: drift below 1 mm in 10 s on every cylinder."""
    any_emu.reset(pose={"main": 1.40, "knuckle": 1.70, "telescope": 3.5}, payload_mass=581.0)
    start = dict(any_emu.truth().actuators)
    for _ in range(1000):
        truth = any_emu.step([0, 0, 0, 0, 0])[1]
    for name in ("main", "knuckle", "telescope"):
        assert abs(truth.actuators[name] - start[name]) < 1e-3
    # and after a motion the valves close and the load is held again
    for _ in range(200):
        any_emu.step([0, -0.6, 0, 0, 0])
    for _ in range(50):
        any_emu.step([0, 0, 0, 0, 0])
    held = any_emu.truth().actuators["main"]
    for _ in range(1000):
        truth = any_emu.step([0, 0, 0, 0, 0])[1]
    assert abs(truth.actuators["main"] - held) < 1e-3


def test_pendulum_period(any_emu):
    """Released at 0.1 rad with the booms held: period 2 pi sqrt(Lw / g) within 0.5 %."""
    any_emu.reset(payload_mass=62.5, wire_length=2.0, alpha=0.1)
    alpha = np.array([any_emu.step([0, 0, 0, 0, 0])[1].alpha for _ in range(1500)])
    t = np.arange(1, 1501) * TICK
    ups = [
        t[i] - alpha[i] * TICK / (alpha[i + 1] - alpha[i])
        for i in range(len(alpha) - 1)
        if alpha[i] < 0 <= alpha[i + 1]
    ]
    assert np.mean(np.diff(ups)) == pytest.approx(2 * math.pi * math.sqrt(2.0 / 9.81), rel=0.005)


def test_energy_is_conserved_without_damping_and_with_blocked_valves():
    """Crane + payload + spring + oil energy constant within 1 % of the kinetic energy."""
    emu = CraneEmulator(friction=False, flex_damping=False)
    emu.reset(
        pose={"slew": 0.2, "main": 1.4, "knuckle": 1.7, "telescope": 3.0},
        payload_mass=300.0,
        alpha=0.2,
        beta=0.1,
    )
    emu.y[L.S_V] = 0.05  # slew, main and knuckle start moving against the oil springs
    emu.y[L.S_V + 1] = 0.01
    emu.y[L.S_V + 2] = -0.01
    total, kinetic = [], []
    for _ in range(1000):
        e = energy_terms(emu)
        total.append(sum(e.values()))
        kinetic.append(e["crane_kinetic"] + e["payload_kinetic"])
        emu.step([0, 0, 0, 0, 0])
    total = np.array(total)
    assert max(kinetic) > 50.0  # there is energy moving between the forms
    assert np.max(np.abs(total - total[0])) < 0.01 * max(kinetic)


@pytest.mark.parametrize("xt", [1.5, 2.5, 3.5, 4.5])
def test_tip_eigenfrequency_follows_eq_3_57(any_emu, xt):
    """Load impulse with 581 kg: the tip frequency within 20 % of Eq. 3.57 (6-9 rad/s)."""
    any_emu.reset(
        pose={"main": 1.35, "knuckle": 1.75, "telescope": xt}, payload_mass=581.0, wire_length=1.0
    )
    any_emu.wind_gust([0.0, 0.0, -3000.0], 0.05)
    z = np.array([any_emu.step([0, 0, 0, 0, 0])[1].tip[2] for _ in range(400)])
    z = z[50:] - np.mean(z[200:])
    spec = np.abs(np.fft.rfft(z * np.hanning(len(z)), 8192))
    w = np.fft.rfftfreq(8192, TICK) * 2 * math.pi
    band = (w > 3) & (w < 30)
    measured = w[band][np.argmax(spec[band])]
    assert measured == pytest.approx(0.11 * xt**2 - 1.716 * xt + 11.63, rel=0.20)


def test_static_tip_deflection_with_581_kg_is_a_few_centimetres(any_emu):
    pose = {"main": 1.43, "knuckle": 1.85, "telescope": 2.0}  # end of the Paper F path
    any_emu.reset(pose=pose, payload_mass=0.0)
    t0 = any_emu.truth()
    any_emu.reset(pose=pose, payload_mass=581.0)
    t1 = any_emu.truth()
    sag = (t1.tip_rigid[2] - t1.tip[2]) - (t0.tip_rigid[2] - t0.tip[2])
    assert 0.02 < sag < 0.10  # the seed measured 56.8 mm there


def test_fixed_step_agrees_with_the_tight_tolerance_reference(emu):
    """The plant's fixed step (0.3125 ms) against Radau at rtol 1e-9 over a 1.2 s manoeuvre
    of all four cylinders: positions within 0.1 mm (0.1 mrad), pressures within 1 bar, swing
    within 0.2 mrad."""
    emu.reset(pose={"main": 1.35, "knuckle": 1.75, "telescope": 2.5}, payload_mass=200.0)
    cmds = [[0.6, 0.7, -0.6, 0.5, 0.0] if k < 60 else [0.0] * 5 for k in range(120)]
    ref = reference_trajectory(emu, cmds)
    fixed = np.array([(emu.step(c), emu.y.copy())[1] for c in cmds])
    for i in range(5):
        assert np.max(np.abs(fixed[:, i] - ref[:, i])) < 1e-4
    assert np.max(np.abs(fixed[:, L.S_ALPHA] - ref[:, L.S_ALPHA])) < 2e-4
    for c in range(4):
        for side in (L.C_PA, L.C_PB):
            idx = L.S_CYL + c * L.CYL_STRIDE + side
            assert np.max(np.abs(fixed[:, idx] - ref[:, idx])) < 1e5
    # it is a real comparison: the manoeuvre moved every cylinder by centimetres
    assert np.min(np.ptp(ref[:, [0, 1, 2, 4]], axis=0)) > 0.01


_UNCOMPILED = """
import json, sys
from plant_emulator.model import CraneEmulator
from plant_emulator.params import load_emulator
emu = CraneEmulator(load_emulator(sys.argv[1]), payload_range=(200.0, 200.0))
emu.reset(pose={"main": 1.35, "knuckle": 1.75, "telescope": 2.5}, payload_mass=200.0, alpha=0.05)
for k in range(40):
    emu.step([0.6, 0.7, -0.6, 0.5, 0.2] if k < 25 else [0.0] * 5)
print(json.dumps(emu.y.tolist()))
"""


@pytest.mark.parametrize("plant", ["nominal", "lab"])
def test_compiled_and_uncompiled_kernels_agree(plant):
    """The same code with numba disabled gives the same state after 40 ticks (rtol 1e-7)."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", _UNCOMPILED, plant],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    plain = np.array(json.loads(proc.stdout))
    emu = CraneEmulator(load_emulator(plant), payload_range=(200.0, 200.0))
    emu.reset(
        pose={"main": 1.35, "knuckle": 1.75, "telescope": 2.5}, payload_mass=200.0, alpha=0.05
    )
    for k in range(40):
        emu.step([0.6, 0.7, -0.6, 0.5, 0.2] if k < 25 else [0.0] * 5)
    assert np.allclose(emu.y, plain, rtol=1e-7, atol=1e-9)
    assert emu.y[L.S_Q + 1] > 1.351  # it moved


def test_too_large_a_step_is_refused_with_a_clear_message():
    with pytest.raises(StabilityError, match=r"too large.*stiffest oil-column mode.*rad/s"):
        CraneEmulator(step_s=0.005)


def test_supply_loss_stops_motion_and_the_load_is_held(any_emu):
    any_emu.reset(pose={"main": 1.3}, payload_mass=581.0)
    for _ in range(100):
        any_emu.step([0, 0.8, 0, 0, 0])
    any_emu.supply_loss(True)
    for _ in range(50):
        any_emu.step([0, 0.8, 0, 0, 0])
    x = any_emu.truth().actuators["main"]
    for _ in range(300):
        truth = any_emu.step([0, 0.8, 0, 0, 0])[1]
    assert abs(truth.actuators["main"] - x) < 1e-3
    any_emu.supply_loss(False)


def test_stuck_valve_ignores_commands(any_emu):
    any_emu.reset()
    for _ in range(30):
        any_emu.step([0, 0.6, 0, 0, 0])
    any_emu.valve_stuck("main")
    spool = any_emu.truth().spools["main"]
    for _ in range(30):
        truth = any_emu.step([0, -0.6, 0, 0, 0])[1]
    assert truth.spools["main"] == spool
    any_emu.valve_stuck("main", False)


def test_sensors_are_seeded_and_faults_switch_at_run_time():
    a, b = CraneEmulator(), CraneEmulator()
    for e in (a, b):
        e.reset(seed=3)
    sa = [a.step([0, 0.5, 0, 0, 0])[0].values for _ in range(20)]
    sb = [b.step([0, 0.5, 0, 0, 0])[0].values for _ in range(20)]
    assert sa == sb
    a.sensors.freeze("main_stroke")
    frozen = a.step([0, 0.5, 0, 0, 0])[0].values["main_stroke"]
    assert a.step([0, 0.5, 0, 0, 0])[0].values["main_stroke"] == frozen
    a.sensors.dropout("imu_alpha")
    s = a.step([0, 0, 0, 0, 0])[0]
    assert not s.valid["imu_alpha"] and math.isnan(s.values["imu_alpha"])
    with pytest.raises(ValueError, match="unknown sensor channel 'lidar'"):
        a.sensors.freeze("lidar")


def test_reset_refuses_a_pose_outside_the_strokes(emu):
    with pytest.raises(ValueError, match=r"main = 2.5 is outside \[1.06, 1.81\]"):
        emu.reset(pose={"main": 2.5})


def test_malformed_emulator_config_is_refused(tmp_path):
    text = DEFAULT_EMULATOR.read_text().replace("bulk_modulus: 1.0e9", "bulk_modulus: -5")
    p = tmp_path / "emu.yaml"
    p.write_text(text)
    (tmp_path / "crane_hmf2020k4.yaml").write_text(
        (DEFAULT_EMULATOR.parent.parent / "crane_hmf2020k4.yaml").read_text()
    )
    with pytest.raises(ConfigError, match=r"emu.yaml: oil.bulk_modulus: expected a number in \(0"):
        load_emulator(p)


def test_a_plant_on_a_base_names_both_files_in_its_errors(tmp_path):
    """A plant file that overrides a shipped plant: its values win, and a bad value is reported
    with the file it came from and the base it stands on."""
    p = tmp_path / "mine.yaml"
    p.write_text("base: nominal.yaml\npayload: {mass: 100.0}\n")
    assert load_emulator(p).payload_mass == 100.0
    assert load_emulator(p).wire_length == load_emulator("nominal").wire_length
    p.write_text("base: nominal.yaml\noil: {bulk_modulus: -1}\n")
    where = r"mine.yaml \(on base .*nominal.yaml\): oil.bulk_modulus"
    with pytest.raises(ConfigError, match=where):
        load_emulator(p)
    p.write_text("base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=r"mine.yaml: base: base plant 'nowhere.yaml' not found"):
        load_emulator(p)
    with pytest.raises(ConfigError, match=r"no such plant: not one of lab, nominal"):
        load_emulator("labb")


def test_emulator_kff_follows_from_its_own_parameters(emu):
    """Feedforward gains derived from area and flow match the crane file's (Paper C Table 5)."""
    crane = emu.params.crane
    for name in ("main", "knuckle"):
        cyl = emu.params.cylinder(name)
        assert cyl.kff_out == pytest.approx(crane.actuators[name].kff_out, rel=0.002)
        assert cyl.kff_in == pytest.approx(crane.actuators[name].kff_in, rel=0.002)
    slew = emu.params.cylinder("slew")
    r = crane.geometry.slew_pinion_radius
    assert slew.kff_out * r == pytest.approx(crane.actuators["slew"].kff_out, rel=0.002)


def test_winch_moves_the_wire_at_the_commanded_rate(emu):
    emu.reset(wire_length=2.0)
    rate = emu.params.values["winch_rate"]
    for _ in range(200):  # 2 s at half speed
        truth = emu.step([0, 0, 0, 0, 0.5])[1]
    tau = emu.params.values["winch_tau"]
    expected = 2.0 + 0.5 * rate * (2.0 - tau * (1 - math.exp(-2.0 / tau)))
    assert truth.wire_length == pytest.approx(expected, rel=1e-3)
    for _ in range(100):
        truth = emu.step([0, 0, 0, 0, 0.0])[1]
    held = truth.wire_length
    assert emu.step([0, 0, 0, 0, 0.0])[1].wire_length == pytest.approx(held, abs=1e-5)


def test_payload_impulse_and_slow_valve(emu):
    emu.reset(payload_mass=62.5, wire_length=2.0)
    emu.payload_impulse([20.0, 0.0, 0.0])  # 20 N s on 62.5 kg: 0.32 m/s
    swing = max(abs(emu.step([0] * 5)[1].alpha) for _ in range(150))
    assert swing == pytest.approx(0.32 / math.sqrt(9.81 * 2.0), rel=0.15)  # v / sqrt(g Lw)
    emu.reset()
    emu.valve_slow("knuckle", 5.0)
    for _ in range(4):
        truth = emu.step([0, 0, 0.5, 0, 0])[1]
    slow = truth.spools["knuckle"]
    emu.reset()
    emu.valve_slow("knuckle", 1.0)
    for _ in range(4):
        truth = emu.step([0, 0, 0.5, 0, 0])[1]
    assert truth.spools["knuckle"] > 2.5 * slow
