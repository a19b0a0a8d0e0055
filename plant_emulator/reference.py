"""Offline tight-tolerance reference for the emulator (tests only).

Integrates the same physics as the kernel (``kernel.rates``, the continuous-time form of
every equation the sub-step discretises) with scipy's Radau at tight tolerances, restarting
at each 10 ms tick because the inputs are held piecewise constant. Slow, and only used to
bound the fixed-step scheme's error.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp

from plant_emulator import kernel as K
from plant_emulator import layout as L
from plant_emulator.model import CraneEmulator, _Work


def reference_trajectory(
    emu: CraneEmulator, commands: Sequence[Sequence[float]], rtol: float = 1e-9
) -> np.ndarray:
    """States after each tick for the given per-tick commands, from the emulator's state now."""
    y = emu.y.copy()
    P = emu.P
    U = emu.U.copy()
    w = _Work()
    dy = np.zeros(L.N_STATE)
    atol = np.full(L.N_STATE, 1e-11)
    for c in range(L.N_CYL):
        sb = L.S_CYL + c * L.CYL_STRIDE
        atol[sb + L.C_PA] = atol[sb + L.C_PB] = 1.0  # Pa
    atol[L.S_E_SUPPLY] = atol[L.S_E_FRICTION] = 1e-6

    def f(_t, state):
        K.rates(state, P, U, dy, *w.args())
        return dy.copy()

    out = np.zeros((len(commands), L.N_STATE))
    tick = emu.params.tick_s
    for k, cmd in enumerate(commands):
        U[L.U_VALVE : L.U_VALVE + len(cmd)] = np.clip(cmd, -1.0, 1.0)
        with warnings.catch_warnings():
            # scipy's finite-difference Jacobian step control overflows harmlessly on the
            # states nothing depends on (time, energy counters)
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = solve_ivp(f, (0.0, tick), y, method="Radau", rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"reference solver failed at tick {k}: {sol.message}")
        y = sol.y[:, -1].copy()
        out[k] = y
    return out
