"""Small dense linear algebra on the 5x5 mass matrix, in plain loops (numba-compiled).

The emulator sizes its end stops, its friction bristles' damping and its flex damper from
the mass matrix. numpy's BLAS/LAPACK can give results that differ in the last bits from
process to process (their kernels depend on memory alignment and threads), and those bits
grow into different trajectories: the lockstep node, Dask workers and the process pool must
reproduce the in-process run exactly. These loops give the same bits everywhere.

Both functions take the lower Cholesky factor L of M (M = L L^T), which
``kernel.dynamics`` leaves in its M work array.
"""

from __future__ import annotations

import math

import numpy as np

from plant_emulator.jit import njit

N = 5


@njit(cache=True)
def _lower_inverse(lower, out):
    """out = L^-1 (lower triangular), by forward substitution."""
    for j in range(N):
        for i in range(N):
            out[i, j] = 0.0
        out[j, j] = 1.0 / lower[j, j]
        for i in range(j + 1, N):
            s = 0.0
            for k in range(j, i):
                s -= lower[i, k] * out[k, j]
            out[i, j] = s / lower[i, i]


@njit(cache=True)
def inverse_diagonal(lower, out):
    """The diagonal of M^-1 = L^-T L^-1: out[i] = sum_k (L^-1)[k, i]^2."""
    li = np.zeros((N, N))
    _lower_inverse(lower, li)
    for i in range(N):
        s = 0.0
        for k in range(N):
            s += li[k, i] * li[k, i]
        out[i] = s


@njit(cache=True)
def _jacobi(a, v):
    """Eigen-decomposition of the symmetric a in place (cyclic Jacobi): the eigenvalues end
    on a's diagonal, the eigenvectors in v's columns."""
    for i in range(N):
        for j in range(N):
            v[i, j] = 1.0 if i == j else 0.0
    for _ in range(100):
        off = 0.0
        scale = 0.0
        for i in range(N):
            scale += a[i, i] * a[i, i]
            for j in range(i + 1, N):
                off += a[i, j] * a[i, j]
        if off <= 1e-30 * scale:
            return
        for p in range(N - 1):
            for q in range(p + 1, N):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(N):  # a <- J^T a J, rows and columns p, q
                    akp, akq = a[k, p], a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(N):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                for k in range(N):
                    vkp, vkq = v[k, p], v[k, q]
                    v[k, p] = c * vkp - s * vkq
                    v[k, q] = s * vkp + c * vkq


@njit(cache=True)
def flex_mode(lower, stiff, flex, shape):
    """The undamped mode of M (factor ``lower``, of which only the lower triangle is read)
    and the diagonal stiffness ``stiff`` whose strain energy lies most in coordinate
    ``flex``; fills ``shape`` (normalised to 1 there) and returns (omega^2, modal mass)."""
    li = np.zeros((N, N))
    _lower_inverse(lower, li)
    a = np.zeros((N, N))  # L^-1 K L^-T, symmetric
    for i in range(N):
        for j in range(N):
            s = 0.0
            for k in range(N):
                s += li[i, k] * stiff[k] * li[j, k]
            a[i, j] = s
    v = np.zeros((N, N))
    _jacobi(a, v)
    best, best_share = 0, -1.0
    x = np.zeros(N)
    for m in range(N):
        for i in range(N):  # x = L^-T v_m: the mode in generalised coordinates
            s = 0.0
            for k in range(N):
                s += li[k, i] * v[k, m]
            x[i] = s
        total = 0.0
        for i in range(N):
            total += stiff[i] * x[i] * x[i]
        share = stiff[flex] * x[flex] * x[flex] / total if total > 0.0 else 0.0
        if share > best_share:
            best, best_share = m, share
            for i in range(N):
                shape[i] = x[i]
    norm = shape[flex]
    for i in range(N):
        shape[i] /= norm
    mass = 0.0
    for i in range(N):  # shape^T M shape = |L^T shape|^2
        s = 0.0
        for k in range(i, N):
            s += lower[k, i] * shape[k]
        mass += s * s
    return max(a[best, best], 0.0), mass
