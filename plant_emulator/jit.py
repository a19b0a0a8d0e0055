"""numba's njit (or a stand-in that runs the same code as plain Python) and the emulator's
fast-math flags, for both kernels."""

from __future__ import annotations

try:
    from numba import njit
except ImportError:  # pragma: no cover - the same code runs as plain Python

    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


# Fast-math without the flags that change results (contraction into FMAs, reassociation,
# approximate reciprocals): with those, the machine code, and so the last bits of a
# trajectory, depended on which functions a process compiled and which it loaded from numba's
# cache (a callee from the cache cannot be inlined), and the lockstep node, the process pool
# and Dask workers drifted apart from the in-process run. These flags only assume finite math.
FASTMATH = {"nnan", "ninf", "nsz"}

__all__ = ["FASTMATH", "njit"]
