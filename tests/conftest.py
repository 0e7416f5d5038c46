"""Shared fixtures; the shared helper functions are in ``tests/helpers.py``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The helpers' own checks (check_written_plan) report their values as a test's asserts do.
pytest.register_assert_rewrite("tests.helpers")

from tests.helpers import EXPERIMENTS  # noqa: E402

# One BLAS thread: the machines are 2 cores, and tests run side by side with their own work.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@pytest.fixture
def experiments() -> Path:
    return EXPERIMENTS
