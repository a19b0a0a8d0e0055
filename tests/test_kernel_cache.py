"""numba's compiled-kernel cache follows every source the kernels are made of, not only the
file of each compiled function (found: editing eha_kernel.py alone left kernel.py's cached
advance() running the old EHA physics, since numba stamps a cache with its own function's
file), and it is a folder numba can write (else numba silently falls back to that per-file
cache beside the sources)."""

import shutil
import subprocess
import sys
from pathlib import Path

from plant_emulator import jit

ROOT = Path(__file__).resolve().parents[1]


def test_the_digest_changes_with_any_source_the_kernels_are_made_of(tmp_path):
    pkg, contracts = tmp_path / "plant_emulator", tmp_path / "contracts"
    shutil.copytree(ROOT / "plant_emulator", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "contracts", contracts, ignore=shutil.ignore_patterns("__pycache__"))
    seen = {jit.sources_digest((pkg, contracts))}
    assert jit.sources_digest((pkg, contracts)) in seen  # deterministic
    for f in (pkg / "eha_kernel.py", pkg / "layout.py", contracts / "signals.py"):
        f.write_text(f.read_text() + "\n# an edit\n")  # a file kernel.py inlines or reads
        digest = jit.sources_digest((pkg, contracts))
        assert digest not in seen, f.name
        seen.add(digest)


def test_the_cache_folder_is_the_first_writable_of_numba_cache_dir_the_users_and_tmp(tmp_path):
    assert jit.cache_dir("d", {"NUMBA_CACHE_DIR": str(tmp_path / "n")}) == str(tmp_path / "n/d")
    blocked = tmp_path / "file"
    blocked.write_text("")  # a folder cannot be made under a file
    env = {"NUMBA_CACHE_DIR": str(blocked / "n"), "XDG_CACHE_HOME": str(tmp_path / "x")}
    assert jit.cache_dir("d", env) == str(tmp_path / "x/crane-runtime/numba/d")
    env = {"XDG_CACHE_HOME": "relative", "HOME": str(tmp_path / "h")}
    assert jit.cache_dir("d", env) == str(tmp_path / "h/.cache/crane-runtime/numba/d")
    fallback = jit.cache_dir("d", {"HOME": str(blocked)})
    assert fallback.endswith("/d") and "crane-runtime-numba-" in fallback


def test_numba_really_caches_the_kernels_in_the_digest_folder(tmp_path):
    """What numba's own locator uses, with a home that cannot be written (a service with a
    read-only home): the digest folder, never the per-file cache beside the sources."""
    code = (
        "import plant_emulator.kernel as K, plant_emulator.jit as j; "
        "f = K.advance; "
        "print(f._cache._impl._locator._cache_path.startswith(j.cache_dir(j.sources_digest())))"
    )
    for env in ({"NUMBA_CACHE_DIR": str(tmp_path)}, {"HOME": "/proc/no-such-home"}):
        out = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env={"PATH": "/usr/bin:/bin", **env},
            timeout=120,
        )
        assert out.stdout.strip() == "True", (env, out.stdout, out.stderr)
