"""Sweeps: many runs from one file, on a local process pool or a Dask cluster, resumable."""

from __future__ import annotations

from fishexp.sweep.engines import run_case, warm_worker
from fishexp.sweep.runner import prepare_out, run_sweep
from fishexp.sweep.spec import Case, Sweep, SweepSpec, load_sweep
from fishexp.sweep.summary import flatten, summary_columns

__all__ = [
    "Case",
    "Sweep",
    "SweepSpec",
    "flatten",
    "load_sweep",
    "prepare_out",
    "run_case",
    "run_sweep",
    "summary_columns",
    "warm_worker",
]
