"""Single-threaded BLAS for the planner's small dense products.

The condensed Newton system is built from many ~100-1000-sized matrix products; OpenBLAS's
threads cost more than they save there (measured 10x slower on a loaded 2-core machine). numpy
exposes no thread control, so this calls the bundled OpenBLAS's own setter through ctypes when
it can be found, and does nothing otherwise.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Iterator
from typing import Any

_LIB: Any = None
_LOOKED = False
_NAMES = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)


def _openblas() -> tuple[Any, Any] | None:
    global _LIB, _LOOKED
    if not _LOOKED:
        _LOOKED = True
        try:
            import numpy as np

            root = os.path.dirname(os.path.dirname(np.__file__))
            libs = glob.glob(os.path.join(root, "numpy.libs", "*openblas*"))
            libs += glob.glob(os.path.join(os.path.dirname(np.__file__), ".dylibs", "*openblas*"))
            for path in libs:
                lib = ctypes.CDLL(path)
                for s, g in _NAMES:
                    if hasattr(lib, s) and hasattr(lib, g):
                        _LIB = (getattr(lib, s), getattr(lib, g))
                        break
                if _LIB is not None:
                    break
        except OSError:
            _LIB = None
    return _LIB


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run the block with one BLAS thread (restored afterwards)."""
    fns = _openblas()
    if fns is None:
        yield
        return
    setter, getter = fns
    old = int(getter())
    setter(1)
    try:
        yield
    finally:
        setter(old)
