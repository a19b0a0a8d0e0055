"""The orifice law both emulator kernels use (valve-controlled cylinders and EHAs)."""

from __future__ import annotations

import math

from plant_emulator.jit import FASTMATH, njit


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def orifice(dp, k, dp_lam):
    """Turbulent orifice Q = k sqrt(dp), laminar (linear) below dp_lam, so dQ/ddp stays finite
    at dp = 0 (PLANT_MODEL.md: a laminar zone of 1-5 bar); returns Q and dQ/ddp (>= 0)."""
    if dp >= dp_lam:
        s = math.sqrt(dp)
        return k * s, 0.5 * k / s
    if dp <= -dp_lam:
        s = math.sqrt(-dp)
        return -k * s, 0.5 * k / s
    kl = k / math.sqrt(dp_lam)
    return kl * dp, kl
