"""CSV files of the run directories (SPEC §7), read and written with the standard ``csv`` module.

Cells are quoted where they need it, so text with commas, quotes or newlines (a solver's status,
an error message) round-trips; floats are written with 17 significant digits, so they round-trip
exactly; non-finite floats are written ``nan``/``inf``/``-inf``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _cell(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, float | np.floating):
        return repr(float(v))  # 'nan', 'inf', '-inf' for the non-finite ones
    if isinstance(v, np.integer):
        return str(int(v))
    return "" if v is None else str(v)


def csv_text(columns: Mapping[str, Sequence[Any] | np.ndarray]) -> str:
    """CSV with a header row, one column per entry of ``columns`` (all of equal length)."""
    names = list(columns)
    arrays = [list(columns[n]) if not isinstance(columns[n], np.ndarray) else columns[n] for n in names]
    lengths = {n: len(a) for n, a in zip(names, arrays, strict=True)}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"columns of unequal length: {lengths}")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    for row in zip(*arrays, strict=True):
        writer.writerow([_cell(v) for v in row])
    return buf.getvalue()


def _column(cells: list[str]) -> np.ndarray:
    try:
        return np.array([float(c) for c in cells], dtype=float)
    except ValueError:
        return np.array(cells, dtype=str)


def parse_csv(text: str) -> dict[str, np.ndarray]:
    """Columns of a CSV text: numeric where every cell is a number, text otherwise."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return {}
    header, body = rows[0], [r for r in rows[1:] if r]
    for i, r in enumerate(body):
        if len(r) != len(header):
            raise ValueError(f"row {i + 2} has {len(r)} cells, the header {len(header)}")
    return {name: _column([r[i] for r in body]) for i, name in enumerate(header)}


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`csv_text` into columns (``ValueError`` if it is malformed)."""
    with Path(path).open(encoding="utf-8", newline="") as fh:
        return parse_csv(fh.read())
