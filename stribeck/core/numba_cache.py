"""numba's disk cache in a folder named by a hash of the compiled modules' sources
(``numba_cache_dir``). numba checks only the file of the function it compiled, so an edit to a
callee inlined from another file (``stribeck/core/step.py`` in the stand-in's kernel) would leave
the old machine code running from ``__pycache__``. The entry points call
``use_numba_cache_dir`` before they import a compiled module: numba picks a function's cache
folder when the function is decorated. A ``NUMBA_CACHE_DIR`` already set is left as it is."""

import hashlib
import os
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def numba_sources_hash(root: Path = ROOT) -> str:
    """A hash of every ``.py`` file under ``root`` that uses numba (its path and its bytes)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"numba" in text:
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + text + b"\0")
    return h.hexdigest()[:16]


def numba_cache_dir(root: Path = ROOT) -> Path:
    """Where numba's cache goes for the sources as they are now."""
    return root / "__pycache__" / f"numba-{numba_sources_hash(root)}"


def use_numba_cache_dir() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    folder = numba_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # an installation we cannot write: numba's own default
        return
    if not os.access(folder, os.W_OK):
        return
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    for old in folder.parent.glob("numba-*"):  # the caches of earlier sources
        if old != folder:
            shutil.rmtree(old, ignore_errors=True)
