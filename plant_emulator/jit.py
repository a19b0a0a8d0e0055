"""numba's njit (or a stand-in that runs the same code as plain Python) and the emulator's
fast-math flags, for both kernels."""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

# Two optional probes numba makes when it first loads a compiled function: scipy's BLAS (for
# np.dot and np.linalg in compiled code; 0.12 s of start-up) and cffi (0.05 s). No kernel uses
# either (plain loops, no LAPACK: plant_emulator.modal), so the modules that probe are imported
# with the two hidden, and the probes find nothing; both import normally afterwards.
_SKIPPED_PROBES = ("scipy.linalg.cython_blas", "cffi")


def _import_numba_without_probes() -> None:
    hidden = [m for m in _SKIPPED_PROBES if m not in sys.modules]
    for m in hidden:
        sys.modules[m] = None  # type: ignore[assignment]  # "import m" raises ImportError
    try:
        import numba.core.typing.cffi_utils
        import numba.np.arraymath  # noqa: F401
    finally:
        for m in hidden:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]


try:
    from numba import njit
except ImportError:  # pragma: no cover - the same code runs as plain Python

    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

else:
    _import_numba_without_probes()


_PACKAGE = Path(__file__).parent
# what the compiled kernels are made of: this package's sources, and the contracts they take
# constants from (layout.py's offsets are built from contracts.signals.ACTUATORS)
SOURCES = (_PACKAGE, _PACKAGE.parent / "contracts")


def sources_digest(folders: tuple[Path, ...] | Path = SOURCES) -> str:
    """A digest of every source file (names and bytes) in ``folders``."""
    h = hashlib.sha256()
    for folder in (folders,) if isinstance(folders, Path) else folders:
        for f in sorted(folder.glob("*.py")):
            h.update(f"{folder.name}/{f.name}".encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _absolute(path: str | None) -> str | None:
    return path if path and os.path.isabs(path) else None


def cache_dir(digest: str, environ: dict | None = None) -> str:
    """Where numba keeps the compiled kernels of sources with ``digest``: under
    NUMBA_CACHE_DIR when the user sets one, else the user's cache folder (XDG_CACHE_HOME or
    ~/.cache, when absolute), else the temporary folder; the first that can be written."""
    env = os.environ if environ is None else environ
    home = _absolute(env.get("HOME"))
    user = _absolute(env.get("XDG_CACHE_HOME")) or (home and os.path.join(home, ".cache"))
    bases = [
        env.get("NUMBA_CACHE_DIR"),
        user and os.path.join(user, "crane-runtime", "numba"),
        os.path.join(tempfile.gettempdir(), f"crane-runtime-numba-{os.getuid()}"),
    ]
    for base in filter(None, bases):
        folder = os.path.join(os.path.abspath(base), digest)
        if _writable(folder):
            return folder
    return os.path.join(os.path.abspath(bases[-1]), digest)  # numba then warns and compiles


def _writable(folder: str) -> bool:
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


if "numba" in sys.modules and sys.modules["numba"] is not None:
    # numba's cache of a function is invalidated by its own file's time stamp only, not by
    # the files of the functions it inlines or the layout constants it compiles in: editing
    # eha_kernel.py alone left kernel.py's cached advance() running the old EHA physics. So
    # the cache lives in a folder named by the digest of every source the kernels are made
    # of: any edit compiles afresh (about 17 s), and unchanged sources load from the cache.
    # The folder is checked writable here: numba would otherwise fall back, silently, to the
    # per-file cache beside the sources.
    import numba

    numba.config.CACHE_DIR = cache_dir(sources_digest())


# Fast-math without the flags that change results (contraction into FMAs, reassociation,
# approximate reciprocals): with those, the machine code, and so the last bits of a
# trajectory, depended on which functions a process compiled and which it loaded from numba's
# cache (a callee from the cache cannot be inlined), and the lockstep node, the process pool
# and Dask workers drifted apart from the in-process run. These flags only assume finite math.
FASTMATH = {"nnan", "ninf", "nsz"}

__all__ = ["FASTMATH", "cache_dir", "njit", "sources_digest"]
