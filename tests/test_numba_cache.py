"""numba's disk cache is keyed by the compiled modules' sources (stribeck/core/numba_cache.py)."""

import os
from pathlib import Path

import numba
import numpy as np
import pytest

from stribeck.core import numba_cache


def test_the_hash_changes_with_a_numba_module_and_not_with_another(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    kernel, other = tmp_path / "sub" / "kernel.py", tmp_path / "other.py"
    kernel.write_text("import numba\n\ndef f(x):\n    return x + 1\n")
    other.write_text("def g(x):\n    return x\n")
    h0 = numba_cache.numba_sources_hash(tmp_path)
    other.write_text("def g(x):\n    return 2 * x\n")
    assert numba_cache.numba_sources_hash(tmp_path) == h0
    kernel.write_text("import numba\n\ndef f(x):\n    return x + 2\n")
    h1 = numba_cache.numba_sources_hash(tmp_path)
    assert h1 != h0
    assert numba_cache.numba_cache_dir(tmp_path).name == f"numba-{h1}"


@pytest.mark.skipif(
    os.environ.get("NUMBA_CACHE_DIR") != str(numba_cache.numba_cache_dir()), reason="NUMBA_CACHE_DIR set outside"
)
def test_the_compiled_steps_are_cached_under_the_sources_hash() -> None:
    from stribeck.core.rig import friction_A

    assert Path(numba.config.CACHE_DIR) == numba_cache.numba_cache_dir()
    assert friction_A(0.5, np.array([0.2, 0.1, 0.05, 0.01, 0.2, 0.1, 0.05, 0.01])) > 0.1
    cached = list(numba_cache.numba_cache_dir().rglob("*.nbi"))
    assert any("rig" in p.name for p in cached), cached
