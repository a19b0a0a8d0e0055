"""The electro-hydrostatic actuator of Paper D in the emulator's kernel: one per cylinder.

Circuit (Paper D Fig. 1 and 8, sec. 3.4 Fig. 3.24): a PMSM servo drive turns a
four-quadrant fixed-displacement pump between line 1 (to the piston side a) and line 2 (to
the rod side b); an electrically actuated 2/2 poppet valve in each line holds the load when
closed (Eq. 10 opens them); pilot-operated check valves (POCV) connect the low-pressure line
to the accumulator, each piloted open by the other line, and a check valve lets the
accumulator feed a line that falls below it: together they take up the difference of the
areas; relief valves protect each chamber and each line (to the accumulator). When the load
drives the pump (quadrants 2 and 4) the motor brakes it and the drive regenerates into its DC
link.

- Servo drive (ch. 2.2, Paper D sec. 4.1, Eq. 3-5): field-oriented control with i_d = 0, so
  the torque is k_T i_q; the closed speed loop is taken as the seed linearises it (sec. 5.1,
  Fig. 14): the speed follows its reference with the motor's time constant L_L / R_L
  (9.7 ms), within the torque curve (peak torque, then constant power) and the speed limit.
  Losses: copper I^2 R (Eq. 19), the motor's friction torque, an inverter efficiency.
- Pump (Paper D sec. 4.2): flow D w less laminar leakage port to port; torque D dp plus
  viscous friction (the seed's loss model, eta_v 0.94, eta_hm 0.93 at nominal conditions).
- Accumulator: polytropic gas p V^n = const; lines: oil compressibility over their volume.
- DC link: a supply that takes regenerated power back (grid-tied active front end or a
  battery, as the seed counts regenerated energy back), or - with U[U_REGEN_OK] = 0 - a
  capacitor behind a diode rectifier, which regeneration charges until the brake chopper or
  the overvoltage trip (fault 3); with the power stage off a bleeder discharges it toward its
  nominal voltage (beyond the seed: plant_emulator.eha, once per tick).
- With the drive disabled (or faulted) the motor's holding brake holds the pump and the
  poppets close: the poppets are supplied through the drive's brake output, so a drive fault
  closes them in the same sub-step (assumption: how a servo drive switches a holding brake).

Numerics as the kernel's: exact or backward-Euler lags for the valves; the pressures the
kernel's linearly implicit Euler step, p+ = p + h (beta/V) (Q(p) - A v+) per volume, taken
with the full Jacobian of the flows between connected volumes: each EHA's two chambers, two
lines and accumulator in one solve (C/h - dQ/dp) dp = Q(p) - A v+ (C = V/beta, the
accumulator's dV/dp), every linearised flow leaving one volume and entering the other, so the
closed circuit keeps its oil (to the gas law's curvature within a step).
"""

from __future__ import annotations

import math

from plant_emulator.jit import FASTMATH, njit
from plant_emulator.layout import (
    C_PA,
    C_PB,
    CYL_STRIDE,
    E_E_BRAKE,
    E_E_DRIVE_LOSS,
    E_E_EL,
    E_E_PUMP_LOSS,
    E_E_REGEN,
    E_E_VALVE_LOSS,
    E_FAULT,
    E_P1,
    E_P2,
    E_PACC,
    E_POCV1,
    E_POCV2,
    E_PVA,
    E_PVB,
    E_T_SAT,
    E_TM,
    E_UDC,
    E_W,
    EHA_STRIDE,
    H_ACC_N,
    H_ACC_P0,
    H_ACC_V0,
    H_C_DC,
    H_CV_CRACK,
    H_DISP,
    H_ETA_INV,
    H_J,
    H_K_CV,
    H_K_POCV,
    H_K_PV,
    H_K_RELIEF,
    H_KT,
    H_P_MAX,
    H_P_RELIEF,
    H_POCV_CRACK,
    H_POCV_DP,
    H_PUMP_FRIC,
    H_PUMP_LEAK,
    H_R,
    H_T_BRAKE,
    H_T_FRIC,
    H_T_MAX,
    H_T_SAT_MAX,
    H_TAU_POCV,
    H_TAU_PV,
    H_TAU_W,
    H_UDC_CHOPPER,
    H_UDC_MAX,
    H_UDC_NOM,
    H_V_LINE,
    H_W_MAX,
    P_BETA,
    P_DP_LAM,
    P_EHA,
    P_P_MIN,
    PEHA_STRIDE,
    S_CYL,
    S_EHA,
    U_DRIVE_EN,
    U_LH,
    U_LH_FAIL,
    U_REGEN_OK,
    U_VALVE,
)
from plant_emulator.orifice import orifice

P_ATM = 1.0e5  # Pa: gauge to absolute for the accumulator's gas
W_FRICTION_SMOOTH = 1.0  # rad/s: the motor's friction torque is smoothed over this speed
# fault codes the kernel latches (the drive model in plant_emulator.eha adds its own)
FAULT_OVER_TORQUE = 2
FAULT_OVERVOLTAGE = 3
# work slots per EHA (offset W_EHA + X_STRIDE c in the kernel's work array): net flows into
# line 1, line 2 and the accumulator with their derivatives by their own pressure, the valve
# loss, and the derivatives of each flow between two volumes by its pressure drop: poppets
# (line 1 -> a, line 2 -> b), POCV + check valve (accumulator -> line 1, -> line 2), relief
# valves (a, b, line 1, line 2 -> accumulator)
X_Q1, X_DQ1, X_Q2, X_DQ2, X_QACC, X_DQACC, X_VALVE_LOSS = 0, 1, 2, 3, 4, 5, 6
X_GA, X_GB, X_G1, X_G2, X_RA, X_RB, X_R1, X_R2 = 7, 8, 9, 10, 11, 12, 13, 14
X_STRIDE = 16


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def _relief(p, p_rv, k_rv, pacc):
    """A relief valve from pressure p to the accumulator, linear above its setting p_rv:
    the flow, its derivative by p and the power it dissipates."""
    if p <= p_rv:
        return 0.0, 0.0, 0.0
    q = k_rv * (p - p_rv)
    return q, k_rv, q * (p - pacc)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def torque_limit(w, P, e):
    """The motor's torque curve: peak torque up to the corner speed, constant power above."""
    aw = abs(w)
    t = P[e + H_T_MAX]
    if aw * t > P[e + H_P_MAX]:
        t = P[e + H_P_MAX] / aw
    return t


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def eha_drive(y, P, U, c, h):
    """One sub-step of the drive, motor, pump shaft and valve positions of cylinder c's EHA,
    at the line pressures of the step's start; books the drive's and pump's energies.

    Seed: the speed loop of Paper D sec. 5.1 (Fig. 14), the torque curve, copper loss I^2 R
    (Eq. 19). Beyond the seed: the inverter's efficiency eta (an assumption of the plant
    file), taken in the direction the power flows: the DC link supplies p_motor / eta to a
    motoring drive and gets eta |p_motor| back from a regenerating one. The faults it
    latches (over-torque 2, DC-link overvoltage 3) are a drive's; a drive latches the first
    fault it detects and keeps it until a fault reset, so neither overwrites a fault already
    latched (by this sub-step or before it). The holding brake (engaged while the drive is
    disabled or faulted) and the bound of the shaft's speed to 1.2 w_max (a load driving the
    pump) dissipate what they take from the shaft: booked with the drive's losses, so that
    electrical energy in = work + losses + stored closes with either acting.
    """
    e = P_EHA + c * PEHA_STRIDE
    s = S_EHA + c * EHA_STRIDE
    w = y[s + E_W]
    dp = y[s + E_P1] - y[s + E_P2]
    disp = P[e + H_DISP]
    jm = P[e + H_J]
    ok = U[U_DRIVE_EN + c] > 0.5 and y[s + E_FAULT] == 0.0
    t_fric = P[e + H_T_FRIC] * math.tanh(w / W_FRICTION_SMOOTH)
    t_pump = disp * dp + P[e + H_PUMP_FRIC] * w  # what the pump's shaft needs
    t_m = 0.0
    if ok:
        w_max = P[e + H_W_MAX]
        w_ref = min(max(U[U_VALVE + c], -1.0), 1.0) * w_max
        # the closed speed loop: the speed follows its reference with time constant tau_w
        w_des = w + (w_ref - w) * h / (P[e + H_TAU_W] + h)
        t_need = jm * (w_des - w) / h + t_pump + t_fric
        t_lim = torque_limit(w, P, e)
        if t_need > t_lim or t_need < -t_lim:
            t_m = t_lim if t_need > 0.0 else -t_lim
            y[s + E_T_SAT] += h
            if y[s + E_T_SAT] > P[e + H_T_SAT_MAX]:
                y[s + E_FAULT] = FAULT_OVER_TORQUE
        else:
            t_m = t_need
            y[s + E_T_SAT] = 0.0
        free = w + h * (t_m - t_pump - t_fric) / jm
        w_new = free
    else:
        # disabled: no torque, the holding brake holds the shaft up to its torque
        free = w - h * (t_pump + t_fric) / jm
        grip = h * P[e + H_T_BRAKE] / jm
        w_new = 0.0
        if abs(free) > grip:
            w_new = free - grip if free > 0.0 else free + grip
    if w_new > 1.2 * P[e + H_W_MAX]:  # the pump's own speed (a load driving it) is bounded
        w_new = 1.2 * P[e + H_W_MAX]
    elif w_new < -1.2 * P[e + H_W_MAX]:
        w_new = -1.2 * P[e + H_W_MAX]
    y[s + E_W] = w_new
    # what the holding brake and the speed bound took from the shaft: the torque
    # jm (free - w_new) / h they applied, at the speed every other torque is booked at
    # (w_new), booked with the drive's losses (0 while neither acts: free = w_new)
    p_held = jm * (free - w_new) * w_new / h
    y[s + E_TM] = t_m
    # electrical side: copper (Eq. 19), inverter; the DC link
    i_q = t_m / P[e + H_KT]
    p_cu = i_q * i_q * P[e + H_R]
    p_motor = t_m * w_new + p_cu
    # the inverter's efficiency in the direction the power flows: motoring, the DC link gives
    # p_motor / eta; regenerating, it gets eta |p_motor| back (the loss p_el - p_motor >= 0)
    eta = P[e + H_ETA_INV]
    p_el = p_motor / eta if p_motor > 0.0 else p_motor * eta
    p_inv = p_el - p_motor
    supplied = p_el
    if U[U_REGEN_OK] < 0.5:
        # a capacitor behind a diode rectifier: regeneration charges it, the rectifier only
        # supplies once it is back at the nominal voltage
        c_dc = P[e + H_C_DC]
        u_nom = P[e + H_UDC_NOM]
        energy = 0.5 * c_dc * y[s + E_UDC] * y[s + E_UDC] - p_el * h
        e_nom = 0.5 * c_dc * u_nom * u_nom
        supplied = 0.0
        if energy < e_nom:
            supplied = (e_nom - energy) / h
            energy = e_nom
        u_ch = P[e + H_UDC_CHOPPER]
        if u_ch > 0.0:
            e_ch = 0.5 * c_dc * u_ch * u_ch
            if energy > e_ch:
                y[s + E_E_BRAKE] += energy - e_ch
                energy = e_ch
        y[s + E_UDC] = math.sqrt(2.0 * energy / c_dc)
        # the first fault wins: a latched fault (an over-torque in this very sub-step, or one
        # the drive model latched before the tick) keeps its cause until a fault reset
        if y[s + E_UDC] > P[e + H_UDC_MAX] and y[s + E_FAULT] == 0.0:
            y[s + E_FAULT] = FAULT_OVERVOLTAGE
    else:
        y[s + E_UDC] = P[e + H_UDC_NOM]
    y[s + E_E_EL] += h * supplied
    if supplied < 0.0:
        y[s + E_E_REGEN] -= h * supplied
    y[s + E_E_DRIVE_LOSS] += h * (p_cu + p_inv + t_fric * w_new + p_held)
    y[s + E_E_PUMP_LOSS] += h * (P[e + H_PUMP_LEAK] * dp * dp + P[e + H_PUMP_FRIC] * w_new * w_new)
    # poppet valves: open while commanded and the drive is operational (their supply is the
    # drive's brake output); a failed poppet stays where its fault holds it
    ok = U[U_DRIVE_EN + c] > 0.5 and y[s + E_FAULT] == 0.0
    target = 1.0 if (ok and U[U_LH + c] > 0.5) else 0.0
    fail = U[U_LH_FAIL + c]
    if fail > 1.5:
        target = 1.0
    elif fail > 0.5:
        target = 0.0
    k = h / (P[e + H_TAU_PV] + h)
    y[s + E_PVA] += (target - y[s + E_PVA]) * k
    y[s + E_PVB] += (target - y[s + E_PVB]) * k
    # POCVs: each piloted open by the other line's pressure
    k = h / (P[e + H_TAU_POCV] + h)
    d1 = y[s + E_P2] - y[s + E_P1] - P[e + H_POCV_CRACK]
    t1 = min(max(d1 / P[e + H_POCV_DP], 0.0), 1.0)
    t2 = min(max((-d1 - 2.0 * P[e + H_POCV_CRACK]) / P[e + H_POCV_DP], 0.0), 1.0)
    y[s + E_POCV1] += (t1 - y[s + E_POCV1]) * k
    y[s + E_POCV2] += (t2 - y[s + E_POCV2]) * k
    return supplied


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def eha_flows(y, P, wk, c, w_flows, w_eha):
    """Flows into cylinder c's chambers (wk[w_flows + 2c + side], derivatives 8 further on)
    and into its lines and accumulator (wk[w_eha + X_*]); returns the throttling power."""
    e = P_EHA + c * PEHA_STRIDE
    s = S_EHA + c * EHA_STRIDE
    sb = S_CYL + c * CYL_STRIDE
    x = w_eha + c * X_STRIDE
    dp_lam = P[P_DP_LAM]
    pa, pb = y[sb + C_PA], y[sb + C_PB]
    p1, p2, pacc = y[s + E_P1], y[s + E_P2], y[s + E_PACC]
    loss = 0.0
    # poppet valves: line 1 <-> chamber a, line 2 <-> chamber b
    q_a, d_a = orifice(p1 - pa, y[s + E_PVA] * P[e + H_K_PV], dp_lam)
    q_b, d_b = orifice(p2 - pb, y[s + E_PVB] * P[e + H_K_PV], dp_lam)
    loss += q_a * (p1 - pa) + q_b * (p2 - pb)
    qa_in, dqa = q_a, -d_a
    qb_in, dqb = q_b, -d_b
    q1, dq1 = -q_a, -d_a
    q2, dq2 = -q_b, -d_b
    qacc = 0.0
    dqacc = 0.0
    # the pump: D w from line 2 into line 1, less its laminar leakage back
    leak = P[e + H_PUMP_LEAK]
    qp = P[e + H_DISP] * y[s + E_W] - leak * (p1 - p2)
    q1 += qp
    q2 -= qp
    dq1 -= leak
    dq2 -= leak
    # relief valves: each chamber and each line to the accumulator, linear above the setting
    p_rv = P[e + H_P_RELIEF]
    k_rv = P[e + H_K_RELIEF]
    q, d, lost = _relief(pa, p_rv, k_rv, pacc)
    qa_in -= q
    dqa -= d
    qacc += q
    loss += lost
    wk[x + X_RA] = d
    q, d, lost = _relief(pb, p_rv, k_rv, pacc)
    qb_in -= q
    dqb -= d
    qacc += q
    loss += lost
    wk[x + X_RB] = d
    q, d, lost = _relief(p1, p_rv, k_rv, pacc)
    q1 -= q
    dq1 -= d
    qacc += q
    loss += lost
    wk[x + X_R1] = d
    q, d, lost = _relief(p2, p_rv, k_rv, pacc)
    q2 -= q
    dq2 -= d
    qacc += q
    loss += lost
    wk[x + X_R2] = d
    # POCVs (both ways once piloted open) and check valves (accumulator -> line only)
    k_cv = P[e + H_K_CV]
    cv_crack = P[e + H_CV_CRACK]
    for j in range(2):
        pj = p1 if j == 0 else p2
        o = y[s + (E_POCV1 if j == 0 else E_POCV2)]
        q, d = orifice(pacc - pj, o * P[e + H_K_POCV], dp_lam)
        if pacc - pj > cv_crack:
            qc, dc = orifice(pacc - pj - cv_crack, k_cv, dp_lam)
            q += qc
            d += dc
        loss += q * (pacc - pj)
        wk[x + X_G1 + j] = d
        if j == 0:
            q1 += q
            dq1 -= d
        else:
            q2 += q
            dq2 -= d
        qacc -= q
        dqacc -= d
    wk[x + X_GA] = d_a
    wk[x + X_GB] = d_b
    wk[w_flows + 2 * c] = qa_in
    wk[w_flows + 8 + 2 * c] = dqa
    wk[w_flows + 2 * c + 1] = qb_in
    wk[w_flows + 8 + 2 * c + 1] = dqb
    wk[x + X_Q1] = q1
    wk[x + X_DQ1] = dq1
    wk[x + X_Q2] = q2
    wk[x + X_DQ2] = dq2
    wk[x + X_QACC] = qacc
    wk[x + X_DQACC] = dqacc
    wk[x + X_VALVE_LOSS] = loss
    return loss


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def accumulator_capacity(pacc, P, e):
    """dV/dp of the accumulator's oil at gauge pressure pacc (polytropic gas), m^3/Pa."""
    pabs = max(pacc + P_ATM, P[e + H_ACC_P0])
    vg = P[e + H_ACC_V0] * (P[e + H_ACC_P0] / pabs) ** (1.0 / P[e + H_ACC_N])
    return vg / (P[e + H_ACC_N] * pabs)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def eha_pressures(y, P, wk, c, h, w_eha, fa, ga, gb, rate_a, rate_b, k_leak):
    """Chamber, line and accumulator pressures of cylinder c's EHA after a step h, in one
    linearly implicit solve (C/h - dQ/dp) dp = Q(p) - A v+ over the five connected volumes.

    wk[fa], wk[fa + 1]: the chamber flows, wk[fa + 8], wk[fa + 9] their derivatives (seal
    leakage k_leak a -> b included); ga, gb = h beta / V of the chambers; rate_a, rate_b = the
    rates A v+ the piston takes up. Each flow between two volumes enters both rows with its
    derivative, so the solve moves the same oil out of one volume as into the other. The
    matrix is column diagonally dominant (the capacities on the diagonal, every flow's
    derivative once positive on its source's diagonal and once negative below or above it),
    so the elimination below needs no pivoting: the chambers first (a 2x2 block), then the
    accumulator, then the two lines.
    """
    e = P_EHA + c * PEHA_STRIDE
    s = S_EHA + c * EHA_STRIDE
    sb = S_CYL + c * CYL_STRIDE
    x = w_eha + c * X_STRIDE
    g = h * P[P_BETA] / P[e + H_V_LINE]
    gacc = h / accumulator_capacity(y[s + E_PACC], P, e)
    leak = P[e + H_PUMP_LEAK]
    d_a, d_b = wk[x + X_GA], wk[x + X_GB]  # poppets
    d_1, d_2 = wk[x + X_G1], wk[x + X_G2]  # POCV + check valve, accumulator -> line
    r_a, r_b = wk[x + X_RA], wk[x + X_RB]  # relief valves -> accumulator
    e_1 = wk[x + X_R1] + d_1  # what line 1's pressure does to the accumulator's inflow
    e_2 = wk[x + X_R2] + d_2
    # rows: (C/h - dQ/dp) dp = F; chambers a, b
    a_aa = 1.0 / ga - wk[fa + 8]
    a_bb = 1.0 / gb - wk[fa + 9]
    f_a = wk[fa] - rate_a
    f_b = wk[fa + 1] - rate_b
    # the chambers from the lines: dp_a = a0 + a1 dp_1 + a2 dp_2 (b alike)
    det = a_aa * a_bb - k_leak * k_leak
    a0 = (a_bb * f_a + k_leak * f_b) / det
    a1 = a_bb * d_a / det
    a2 = k_leak * d_b / det
    b0 = (k_leak * f_a + a_aa * f_b) / det
    b1 = k_leak * d_a / det
    b2 = a_aa * d_b / det
    # lines 1, 2 and the accumulator with the chambers substituted
    m11 = 1.0 / g - wk[x + X_DQ1] - d_a * a1
    m12 = -leak - d_a * a2
    f_1 = wk[x + X_Q1] + d_a * a0
    m21 = -leak - d_b * b1
    m22 = 1.0 / g - wk[x + X_DQ2] - d_b * b2
    f_2 = wk[x + X_Q2] + d_b * b0
    m31 = -e_1 - r_a * a1 - r_b * b1
    m32 = -e_2 - r_a * a2 - r_b * b2
    m33 = 1.0 / gacc - wk[x + X_DQACC]
    f_3 = wk[x + X_QACC] + r_a * a0 + r_b * b0
    # the accumulator: dp_acc = (f_3 - m31 dp_1 - m32 dp_2) / m33; then the lines (2x2)
    k1 = d_1 / m33
    k2 = d_2 / m33
    n11 = m11 + k1 * m31
    n12 = m12 + k1 * m32
    g_1 = f_1 + k1 * f_3
    n21 = m21 + k2 * m31
    n22 = m22 + k2 * m32
    g_2 = f_2 + k2 * f_3
    det = n11 * n22 - n12 * n21
    dp1 = (n22 * g_1 - n12 * g_2) / det
    dp2 = (n11 * g_2 - n21 * g_1) / det
    dpacc = (f_3 - m31 * dp1 - m32 * dp2) / m33
    p_min = P[P_P_MIN]
    pa = y[sb + C_PA] + a0 + a1 * dp1 + a2 * dp2
    pb = y[sb + C_PB] + b0 + b1 * dp1 + b2 * dp2
    p1 = y[s + E_P1] + dp1
    p2 = y[s + E_P2] + dp2
    y[sb + C_PA] = pa if pa > p_min else p_min
    y[sb + C_PB] = pb if pb > p_min else p_min
    y[s + E_P1] = p1 if p1 > p_min else p_min
    y[s + E_P2] = p2 if p2 > p_min else p_min
    # the gas cannot expand beyond its precharge volume: the accumulator is empty there
    y[s + E_PACC] = max(y[s + E_PACC] + dpacc, P[e + H_ACC_P0] - P_ATM)
    y[s + E_E_VALVE_LOSS] += h * wk[x + X_VALVE_LOSS]
