"""numba's compiled-kernel cache follows every source of the emulator, not only the file of
each compiled function (found: editing eha_kernel.py alone left kernel.py's cached advance()
running the old EHA physics, since numba stamps a cache with its own function's file)."""

import shutil
import subprocess
import sys
from pathlib import Path

from plant_emulator import jit

ROOT = Path(__file__).resolve().parents[1]


def test_the_cache_folder_changes_with_any_source_of_the_package(tmp_path):
    pkg = tmp_path / "plant_emulator"
    shutil.copytree(ROOT / "plant_emulator", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = jit.sources_digest(pkg)
    assert jit.sources_digest(pkg) == before  # deterministic
    eha = pkg / "eha_kernel.py"
    eha.write_text(eha.read_text() + "\n# an edit of a file kernel.py inlines\n")
    after = jit.sources_digest(pkg)
    assert after != before
    (pkg / "layout.py").write_text((pkg / "layout.py").read_text() + "\n")
    assert jit.sources_digest(pkg) not in (before, after)


def test_the_cache_folder_is_under_numba_cache_dir_when_set_else_the_users_cache():
    assert jit.cache_dir("abc", {"NUMBA_CACHE_DIR": "/x/y"}) == "/x/y/abc"
    assert jit.cache_dir("abc", {"XDG_CACHE_HOME": "/c"}) == "/c/crane-runtime/numba/abc"


def test_numba_compiles_into_the_digest_folder(tmp_path):
    code = (
        "import numba, plant_emulator.jit as j; "
        "print(numba.config.CACHE_DIR == j.cache_dir(j.sources_digest()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path)},
        timeout=120,
    )
    assert out.stdout.strip() == "True", out.stderr
