"""Shared helpers of the benchmark harness: statistics, machine description, slopes."""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = ROOT / "experiments"
#: The planner benchmark's problems (experiments/<name>.yaml).
PROBLEMS = ("paper", "physical", "mixture")

#: Single-threaded numerics everywhere (set before numpy/casadi load BLAS in run.py).
THREAD_ENV = {
    "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1",
}


def pin_threads() -> None:
    for k, v in THREAD_ENV.items():
        os.environ.setdefault(k, v)


def stats(values: Iterable[float | None]) -> dict[str, float | None]:
    """median / p95 / max / min / mean of a sample (``None`` when empty)."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p95": None, "max": None, "min": None, "mean": None, "n": 0}
    return {
        "median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
        "min": float(a.min()), "mean": float(a.mean()), "n": int(a.size),
    }


def median(values: Iterable[float | None]) -> float | None:
    return stats(values)["median"]


def loglog_slope(x: Iterable[float | None], y: Iterable[float | None]) -> float | None:
    """Least-squares slope of ``log y`` against ``log x`` (``None`` with < 2 finite points)."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if a and b and a > 0 and b > 0]
    if len(pts) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


def machine() -> dict[str, Any]:
    """CPU model, core count, load, versions: printed with every table."""
    info: dict[str, Any] = {
        "python": sys.version.split()[0], "platform": platform.platform(),
        "cpus": os.cpu_count(), "hostname": platform.node(),
    }
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            key, _, val = line.partition(":")
            key, val = key.strip(), val.strip()
            if key == "Model name":
                info["cpu_model"] = val
            elif key == "Core(s) per socket":
                info["cores_per_socket"] = int(val)
            elif key == "Thread(s) per core":
                info["threads_per_core"] = int(val)
            elif key == "Socket(s)":
                info["sockets"] = int(val)
    except (OSError, subprocess.SubprocessError, ValueError):
        pass
    try:
        info["load_average_start"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    for mod in ("numpy", "casadi", "do_mpc", "scipy"):
        try:
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = __import__(mod)
            info[f"{mod}_version"] = getattr(m, "__version__", "?")
        except Exception:  # do-mpc may be missing: that section is then skipped
            info[f"{mod}_version"] = None
    try:
        info["git_commit"] = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=5,
        ).stdout.strip() or None
        dirty = subprocess.run(["git", "status", "--porcelain", "fishexp"], cwd=ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        info["fishexp_dirty"] = bool(dirty)
    except (OSError, subprocess.SubprocessError):
        pass
    info["thread_env"] = {k: os.environ.get(k) for k in THREAD_ENV}
    return info


class Clock:
    """Wall-clock stopwatch with a label, for the section timings of the run itself."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


def ms(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v * 1e3:.{digits}f}"


def fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)
