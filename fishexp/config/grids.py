"""Grid files of a spec (a measured PDF, a known field): a regular grid over the domain, rows Y
(row 0 at Y = 0), columns X, nodes on the domain's edges, as ``.npy`` or ``.csv``."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_grid_file(path: Path) -> np.ndarray:
    """The 2-D float array of a grid file (at least 2x2); ValueError says what is wrong."""
    if path.is_dir():
        raise ValueError(f"grid file {path} is a directory")
    if not path.is_file():
        raise ValueError(f"grid file {path} does not exist")
    try:
        if path.suffix == ".npy":
            with path.open("rb") as f:
                magic = f.read(6)
            if magic != b"\x93NUMPY":  # np.load would call a text file "pickled data"
                raise ValueError("not a NumPy .npy file (np.save writes one)")
            values = np.load(path, allow_pickle=False)
        elif path.suffix == ".csv":
            values = np.loadtxt(path, delimiter=",", ndmin=2)
        else:
            raise ValueError(f"grid file {path}: expected a .npy or .csv file")
    except (OSError, ValueError) as exc:
        raise ValueError(f"grid file {path} cannot be read: {exc}") from None
    try:
        values = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:  # a structured or text array
        raise ValueError(f"grid file {path}: not an array of numbers ({exc})") from None
    if values.ndim != 2 or min(values.shape) < 2:
        raise ValueError(f"grid file {path}: expected a 2-D array of at least 2x2 (rows Y, columns X), "
                         f"got shape {values.shape}")
    return values


def load_grid(path: Path) -> np.ndarray:
    """A PDF grid file: non-negative, finite, not all zero (the PDF's own rule)."""
    from fishexp.pdfs import check_grid_values

    values = read_grid_file(path)
    try:
        return check_grid_values(values)
    except ValueError as exc:
        raise ValueError(f"grid file {path}: {exc}") from None


def load_field_grid(path: Path) -> np.ndarray:
    """A field grid file (any finite values: a temperature map)."""
    values = read_grid_file(path)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"grid file {path}: values must be finite")
    return values
