"""Electro-hydrostatic actuators (Paper D) in a plant file: their parameters and the drives.

A plant's ``eha:`` section puts the cylinders it lists on EHAs (``config/emulator/eha.yaml``:
main and knuckle, as Paper D's load case); the physics is ``plant_emulator.eha_kernel``.
This module reads and checks the section (errors name the file and the key), fills the
kernel's parameter blocks, and is the drives' device side above the kernel: the CiA 402 style
state (enable, fault, fault reset), the faults the drive itself detects beyond those the
kernel latches (an overspeed request; a load-holding valve whose position monitor disagrees
with its command), the DC link's bleeder (with the power stage off it discharges a capacitor
link charged above its nominal voltage, so an overvoltage trip can be reset once the link is
back under it: beyond the seed, an assumption of the plant file), and the status a drive
reports.

Values from the seed: Paper D Table 3-5 (servo drive, AM8064R motor, A10FZG018 pump, HAB20
accumulator, Sun CKCB POCV, CXAD check valve, RDDA relief valve, Parker DSH121 poppet), the
pump's efficiencies (sec. 4.2) and Eq. 19-20 (copper loss). Every other value is marked
``assumption:`` in the plant file with its reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from config import Section
from contracts.hal import (
    DRIVE_FAULT_CODES,
    DRIVE_SW_FAULT,
    DRIVE_SW_LH_OPEN,
    DRIVE_SW_OPERATION_ENABLED,
)
from plant_emulator import layout as L

LPM = 1.0 / 60000.0
RPM = 2.0 * math.pi / 60.0
P_ATM = 1.0e5

# fault codes (E_FAULT), in the words every HAL uses: 2 and 3 the kernel latches, the others
# the drive model below (7, the command timeout, is the CAN drives' own: can_face)
FAULTS = {code: text for code, text in DRIVE_FAULT_CODES.items() if 1 <= code <= 6}
OVERSPEED = 1
DRIVE_FAULT = 4
LH_OPEN_FAILED = 5
LH_CLOSE_FAILED = 6
LH_MONITOR_S = 0.2  # a poppet not where it is commanded after this long is a fault
# (assumption: 5 time constants of a 30-40 ms solenoid poppet, with margin)

# CiA 402 status word bits (object 0x6041) a drive reports
SW_READY = 1 << 0  # ready to switch on
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = DRIVE_SW_OPERATION_ENABLED
SW_FAULT = DRIVE_SW_FAULT
SW_VOLTAGE = 1 << 4  # voltage enabled
SW_LH_OPEN = DRIVE_SW_LH_OPEN  # manufacturer-specific: the load-holding poppets report open
SW_TARGET_REACHED = 1 << 10
SW_LIMIT = 1 << 11  # internal limit active (torque limit)


@dataclass
class EhaSpec:
    """The EHAs of a plant: which cylinders, and their (common) components."""

    cylinders: tuple[str, ...]
    values: dict[str, float]  # kernel parameter (H_* name without the prefix) -> value
    p_acc_initial: float  # accumulator pressure at reset (Pa gauge)
    regenerative: bool  # the DC link's supply takes regenerated power back
    bleeder_s: float = 1.0  # time constant of the bleeder's discharge toward UDC_NOM; 0: none

    @property
    def w_max(self) -> float:
        return self.values["W_MAX"]


def _pos(s: Section, key: str, default=...) -> float:
    return s.number(key, default, lo=0.0, lo_open=True)


def parse_eha(root: Section, cylinder_names: Sequence[str]) -> EhaSpec | None:
    """The plant's ``eha:`` section, checked; None when the plant has none."""
    if not root.has("eha"):
        return None
    s = root.section("eha")
    s.reject_unknown(
        ("cylinders", "drive", "pump", "accumulator", "valves", "line_volume_l", "dc_link")
    )
    names = s.raw("cylinders")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise s.error("cylinders", f"expected a list of cylinder names, got {names!r}")
    for n in names:
        if n not in cylinder_names or n == "slew":
            allowed = ", ".join(c for c in cylinder_names if c != "slew")
            raise s.error("cylinders", f"{n!r} is not a linear cylinder ({allowed})")
    if len(set(names)) != len(names):
        raise s.error("cylinders", "a cylinder is named twice")
    d = s.section("drive")
    d.reject_unknown(
        (
            "max_speed_rpm",
            "peak_torque",
            "max_power",
            "torque_constant",
            "resistance",
            "friction_torque",
            "inertia",
            "speed_time_constant",
            "inverter_efficiency",
            "dc_link_voltage",
            "dc_link_capacitance",
            "overvoltage",
            "chopper_voltage",
            "over_torque_s",
            "brake_torque",
            "bleeder_time_constant",
        )
    )
    p = s.section("pump")
    p.reject_unknown(("displacement_cc", "leakage_lpm_per_bar", "friction_nms"))
    a = s.section("accumulator")
    a.reject_unknown(("volume_l", "precharge", "initial_pressure", "polytropic"))
    v = s.section("valves")
    v.reject_unknown(
        (
            "poppet_rated_lpm",
            "poppet_rated_dp",
            "poppet_time_constant",
            "pocv_rated_lpm",
            "pocv_rated_dp",
            "pocv_crack",
            "pocv_full_open",
            "pocv_time_constant",
            "check_rated_lpm",
            "check_rated_dp",
            "check_crack",
            "relief_pressure",
            "relief_rated_lpm",
            "relief_override",
        )
    )
    u_nom = _pos(d, "dc_link_voltage")
    overvoltage = d.number("overvoltage", lo=u_nom, lo_open=True)
    chopper = d.number("chopper_voltage", 0.0, lo=0.0)
    if chopper and not u_nom < chopper < overvoltage:
        raise d.error("chopper_voltage", "must lie between dc_link_voltage and overvoltage")
    precharge = _pos(a, "precharge")
    initial = a.number("initial_pressure", lo=precharge)
    vals = {
        "ON": 1.0,
        "DISP": _pos(p, "displacement_cc") * 1e-6 / (2.0 * math.pi),
        "PUMP_LEAK": p.number("leakage_lpm_per_bar", lo=0.0) * LPM / 1e5,
        "PUMP_FRIC": p.number("friction_nms", lo=0.0),
        "J": _pos(d, "inertia"),
        "TAU_W": _pos(d, "speed_time_constant"),
        "W_MAX": _pos(d, "max_speed_rpm") * RPM,
        "T_MAX": _pos(d, "peak_torque"),
        "P_MAX": _pos(d, "max_power"),
        "KT": _pos(d, "torque_constant"),
        "R": d.number("resistance", lo=0.0),
        "T_FRIC": d.number("friction_torque", lo=0.0),
        "ETA_INV": d.number("inverter_efficiency", lo=0.5, hi=1.0),
        "V_LINE": _pos(s, "line_volume_l") * 1e-3,
        "ACC_V0": _pos(a, "volume_l") * 1e-3,
        "ACC_P0": precharge + P_ATM,
        "ACC_N": a.number("polytropic", lo=1.0, hi=1.67),
        "K_PV": _pos(v, "poppet_rated_lpm") * LPM / math.sqrt(_pos(v, "poppet_rated_dp")),
        "TAU_PV": _pos(v, "poppet_time_constant"),
        "K_POCV": _pos(v, "pocv_rated_lpm") * LPM / math.sqrt(_pos(v, "pocv_rated_dp")),
        "POCV_CRACK": v.number("pocv_crack", lo=0.0),
        "POCV_DP": _pos(v, "pocv_full_open"),
        "TAU_POCV": _pos(v, "pocv_time_constant"),
        "K_CV": _pos(v, "check_rated_lpm") * LPM / math.sqrt(_pos(v, "check_rated_dp")),
        "CV_CRACK": v.number("check_crack", lo=0.0),
        "P_RELIEF": _pos(v, "relief_pressure"),
        "K_RELIEF": _pos(v, "relief_rated_lpm") * LPM / _pos(v, "relief_override"),
        "UDC_NOM": u_nom,
        "C_DC": _pos(d, "dc_link_capacitance"),
        "UDC_MAX": overvoltage,
        "UDC_CHOPPER": chopper,
        "T_SAT_MAX": _pos(d, "over_torque_s"),
        "T_BRAKE": d.number("brake_torque", lo=0.0),
    }
    mode = s.string("dc_link", "regenerative", choices=("regenerative", "capacitor"))
    bleeder = d.number("bleeder_time_constant", 1.0, lo=0.0)
    return EhaSpec(tuple(names), vals, initial, mode == "regenerative", bleeder)


def fill(P: np.ndarray, spec: EhaSpec | None) -> None:
    """Write the EHA parameter blocks of the cylinders ``spec`` names into P."""
    if spec is None:
        return
    for name in spec.cylinders:
        base = L.P_EHA + L.CYLINDERS.index(name) * L.PEHA_STRIDE
        for key, value in spec.values.items():
            P[base + getattr(L, "H_" + key)] = value


def initial_state(y: np.ndarray, spec: EhaSpec | None) -> None:
    """At reset: shaft still, poppets shut, both lines and the accumulator at its initial
    pressure, the DC link at its nominal voltage."""
    if spec is None:
        return
    for name in spec.cylinders:
        s = L.S_EHA + L.CYLINDERS.index(name) * L.EHA_STRIDE
        y[s : s + L.EHA_STRIDE] = 0.0
        y[s + L.E_P1] = y[s + L.E_P2] = y[s + L.E_PACC] = spec.p_acc_initial
        y[s + L.E_UDC] = spec.values["UDC_NOM"]


def accumulator_energy(pacc: float, values: dict[str, float]) -> float:
    """Energy stored in the accumulator at gauge pressure pacc, counted in gauge pressure
    (as every other account of the kernel) from its precharge: the integral of p_gauge dV
    of the oil taken in, for the polytropic gas p V^n = p0 V0^n."""
    n, p0, v0 = values["ACC_N"], values["ACC_P0"], values["ACC_V0"]
    pa = max(pacc + P_ATM, p0)
    vg = v0 * (p0 / pa) ** (1.0 / n)
    return (
        (pa * vg - p0 * v0) / (n - 1.0) + P_ATM * (vg - v0)
        if n > 1.0
        else (p0 * v0 * math.log(v0 / vg) + P_ATM * (vg - v0))
    )


class Drives:
    """The drives' device side over the kernel's EHA state: commands, monitors, status.

    ``command(actuator, enable, load_holding, fault_reset)`` sets what the controller asked;
    ``before_tick()`` and ``after_tick(dt)`` are called by the emulator around the kernel's
    tick. A latched fault disables the drive (its holding brake holds the pump) and so closes
    the poppets; it clears only with a fault reset once its cause has gone.

    The bleeder of a capacitor DC link (``dc_link: capacitor``): with the power stage off (the
    drive disabled or faulted), a link above its nominal voltage U_n discharges toward it,
    U_n + (U - U_n) exp(-t / bleeder_s), through the drive's brake resistor (a regenerative
    link whose supply stopped taking power back, ``regeneration_blocked``, has none: it is
    back at U_n as soon as its supply takes power again); the energy it burns is booked with
    the brake chopper's (E_E_BRAKE). It acts on each tick the stage is off from the start:
    the kernel then neither charges nor draws the link, so the decay applied once after the
    tick is exact; a stage that goes off within a tick (a trip) bleeds from the next one, at
    most one tick late.
    """

    def __init__(self, spec: EhaSpec | None) -> None:
        self.spec = spec
        self.names = spec.cylinders if spec else ()
        self._slot = {n: L.CYLINDERS.index(n) for n in self.names}
        self._mismatch = dict.fromkeys(self.names, 0.0)
        self._stage_off = dict.fromkeys(self.names, False)  # for the whole tick: it may bleed
        # per drive, what the per-tick checks index: (name, slot, state base)
        self._where = tuple((n, c, L.S_EHA + c * L.EHA_STRIDE) for n, c in self._slot.items())
        self.faults_seen: list[tuple[str, int]] = []

    def is_eha(self, actuator: str) -> bool:
        return actuator in self._slot

    def _s(self, actuator: str) -> int:
        return L.S_EHA + self._slot[actuator] * L.EHA_STRIDE

    def reset(self, U: np.ndarray) -> None:
        for n in self.names:
            c = self._slot[n]
            U[L.U_LH + c] = 0.0
            U[L.U_DRIVE_EN + c] = 0.0
            U[L.U_LH_FAIL + c] = 0.0
            self._mismatch[n] = 0.0
            self._stage_off[n] = False
        U[L.U_REGEN_OK] = 1.0 if (self.spec is None or self.spec.regenerative) else 0.0
        self.faults_seen.clear()

    def command(
        self,
        y: np.ndarray,
        U: np.ndarray,
        actuator: str,
        enable: bool,
        load_holding: bool,
        fault_reset: bool = False,
    ) -> None:
        c = self._slot[actuator]
        if fault_reset:
            self.clear_fault(y, U, actuator)
        U[L.U_DRIVE_EN + c] = 1.0 if enable else 0.0
        U[L.U_LH + c] = 1.0 if load_holding else 0.0

    def fault(self, y: np.ndarray, actuator: str, code: int) -> None:
        """Latch ``code`` on the drive (the first fault stays the one it reports)."""
        s = self._s(actuator)
        if y[s + L.E_FAULT] == 0.0:
            y[s + L.E_FAULT] = float(code)
            self.faults_seen.append((actuator, code))

    def clear_fault(self, y: np.ndarray, U: np.ndarray, actuator: str) -> bool:
        """A fault reset (CiA 402 control word bit 7): clears the latched fault if its cause
        has gone (a poppet still stuck, a DC link still over its trip, stays)."""
        s = self._s(actuator)
        c = self._slot[actuator]
        code = int(y[s + L.E_FAULT])
        if code in (LH_OPEN_FAILED, LH_CLOSE_FAILED) and U[L.U_LH_FAIL + c] > 0.5:
            return False
        if code == 3 and y[s + L.E_UDC] > self.spec.values["UDC_MAX"]:
            return False
        y[s + L.E_FAULT] = 0.0
        y[s + L.E_T_SAT] = 0.0
        self._mismatch[actuator] = 0.0
        return True

    def before_tick(self, y: np.ndarray, U: np.ndarray, raw: Sequence[float]) -> None:
        """Check each drive's set-point as it arrives: beyond the speed limit (|u| > 1) is an
        overspeed request, refused: the drive faults rather than run a speed it cannot. Note
        which power stages are off for the tick (the bleeder's)."""
        for n, c, s in self._where:
            v = float(raw[c]) if c < len(raw) else 0.0
            if U.item(L.U_DRIVE_EN + c) > 0.5 and not abs(v) <= 1.0 + 1e-9:  # NaN too
                self.fault(y, n, OVERSPEED)
            self._stage_off[n] = U.item(L.U_DRIVE_EN + c) < 0.5 or y.item(s + L.E_FAULT) != 0.0

    def after_tick(self, y: np.ndarray, U: np.ndarray, dt: float) -> None:
        """The poppets' position monitors: open when commanded shut, or shut when commanded
        open (with the drive operational), for LH_MONITOR_S is a fault; also pick up the
        faults the kernel latched in the tick; then the bleeder (the class docstring)."""
        # .item(): a Python float, not a numpy scalar (every drive, every tick)
        bleed = 0.0  # the factor exp(-dt / bleeder_s) on the link's excess voltage; 0: none
        if self.spec is not None and not self.spec.regenerative and self.spec.bleeder_s > 0.0:
            bleed = math.exp(-dt / self.spec.bleeder_s)
            u_nom, c_dc = self.spec.values["UDC_NOM"], self.spec.values["C_DC"]
        for n, c, s in self._where:
            ok = U.item(L.U_DRIVE_EN + c) > 0.5 and y.item(s + L.E_FAULT) == 0.0
            want = ok and U.item(L.U_LH + c) > 0.5
            pva, pvb = y.item(s + L.E_PVA), y.item(s + L.E_PVB)
            opening = min(pva, pvb) if want else max(pva, pvb)
            wrong = (opening < 0.5) if want else (opening > 0.5)
            self._mismatch[n] = self._mismatch[n] + dt if wrong else 0.0
            if self._mismatch[n] > LH_MONITOR_S:
                self.fault(y, n, LH_OPEN_FAILED if want else LH_CLOSE_FAILED)
            code = int(y.item(s + L.E_FAULT))
            if code and (n, code) not in self.faults_seen:
                self.faults_seen.append((n, code))
            if bleed and self._stage_off[n]:
                u = y.item(s + L.E_UDC)
                if u > u_nom:
                    u_new = u_nom + (u - u_nom) * bleed
                    y[s + L.E_UDC] = u_new
                    y[s + L.E_E_BRAKE] += 0.5 * c_dc * (u * u - u_new * u_new)

    def status(self, y: np.ndarray, U: np.ndarray, actuator: str) -> dict:
        """What the drive reports: CiA 402 status word, speed (rpm), torque (N m), DC-link
        voltage (V), fault code (0 none) and its text, the poppets' monitored state."""
        s = self._s(actuator)
        c = self._slot[actuator]
        code = int(y[s + L.E_FAULT])
        enabled = U[L.U_DRIVE_EN + c] > 0.5 and code == 0
        lh_open = min(y[s + L.E_PVA], y[s + L.E_PVB]) > 0.5
        word = SW_VOLTAGE
        if code:
            word |= SW_FAULT
        else:
            word |= SW_READY | SW_SWITCHED_ON
            if enabled:
                word |= SW_OPERATION_ENABLED
        if lh_open:
            word |= SW_LH_OPEN
        if y[s + L.E_T_SAT] > 0.0:
            word |= SW_LIMIT
        w_ref = min(max(U[L.U_VALVE + c], -1.0), 1.0) * self.spec.w_max if enabled else 0.0
        if abs(y[s + L.E_W] - w_ref) < 0.02 * self.spec.w_max:
            word |= SW_TARGET_REACHED
        return {
            "status_word": word,
            "speed_rpm": float(y[s + L.E_W]) / RPM,
            "torque": float(y[s + L.E_TM]),
            "dc_link_v": float(y[s + L.E_UDC]),
            "fault": code,
            "fault_text": FAULTS.get(code, ""),
            "enabled": enabled,
            "lh_open": lh_open,
            "lh_commanded": U[L.U_LH + c] > 0.5,
        }
