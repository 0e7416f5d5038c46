"""On-disk cache of compiled CasADi code (SPEC §5: only the first run of a configuration compiles).

A cache entry is a directory ``<cache_dir>/<key>/`` holding the generated C source and the shared
library built from it with the system C compiler. The key is a hash of everything the generated
code depends on (problem formulation, casadi version), chosen by the caller. Builds go to a
temporary directory first and are renamed into place, so a crash or a concurrent build never
leaves a half-written library behind under the final name.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

#: Flags for the shared library. ``-O1`` is the sweet spot here: ``-O2``/``-O3`` roughly double
#: the compile time of the generated NMPC code for a few percent of run time.
CFLAGS: tuple[str, ...] = ("-O1", "-fPIC", "-shared")


def hash_key(*parts: object) -> str:
    """A short, stable hex digest of the ``repr`` of ``parts`` (frozen dataclasses and tuples
    have deterministic reprs, floats are printed round-trip exactly)."""
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:20]


def default_cache_dir() -> Path:
    """``$FISHEXP_CACHE`` or ``~/.cache/fishexp``."""
    env = os.environ.get("FISHEXP_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fishexp"


def is_cached(cache_dir: Path, key: str, name: str) -> bool:
    """Whether :func:`compiled_library` would load ``name.so`` for ``key`` without compiling."""
    return (Path(cache_dir) / key / f"{name}.so").exists()


def compiled_library(
    cache_dir: Path, key: str, name: str, generate: Callable[[Path], None]
) -> tuple[Path, float]:
    """Path of the compiled library ``name.so`` for ``key``, building it when missing.

    Parameters
    ----------
    cache_dir
        Root of the cache.
    key
        Hash identifying the generated code.
    name
        Base name of the C file and library.
    generate
        Called with the path of the C file to write (e.g. a CasADi ``generate`` call).

    Returns
    -------
    path, compile_seconds
        The library, and the time spent generating and compiling (0 when it was cached).
    """
    final_dir = Path(cache_dir) / key
    lib = final_dir / f"{name}.so"
    if lib.exists():
        return lib, 0.0
    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=cache_dir))
    tmp.chmod(0o755)  # mkdtemp makes it private; the cache may be shared by other users
    try:
        src = tmp / f"{name}.c"
        generate(src)
        compiler = os.environ.get("CC", "gcc")
        subprocess.run(
            [compiler, *CFLAGS, str(src), "-o", str(tmp / f"{name}.so"), "-lm"],
            check=True, capture_output=True, text=True,
        )
        try:
            tmp.rename(final_dir)
        except OSError:
            # Another process finished the same build first: use its library.
            if not lib.exists():
                raise
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"compiling {src} failed: {exc.stderr.strip()[-2000:]}") from exc
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return lib, time.perf_counter() - t0
