"""CasADi functions called on numpy arrays without ``DM`` conversions."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np


class BufferedFunction:
    """A CasADi ``Function`` called on numpy arrays through a ``FunctionBuffer``.

    The arguments are copied into preallocated numpy arrays that CasADi reads through
    ``memoryview`` (and writes the results likewise), so a call converts nothing to ``DM``: the
    usual ``numpy -> DM -> numpy`` round trip costs ~50 ns per entry, about as much as
    evaluating the (compiled) RK4 horizon itself. Arguments and results are dense 2-D arrays as
    ``np.asarray(DM)`` would give (structural zeros of a result are filled in; an argument of
    one map step's size is repeated over the map, as CasADi does). A lock keeps
    concurrent callers of one cached function apart.
    """

    def __init__(self, f: Any) -> None:
        self.f = f
        self.buf, self.eval = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {i} is not dense")
            self.buf.set_arg(i, self.args[i].data)
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self.shape_out: list[tuple[int, int]] = []
        self.index_out: list[np.ndarray | None] = []
        for i in range(f.n_out()):
            self.buf.set_res(i, self.res[i].data)
            sp = f.sparsity_out(i)
            self.shape_out.append((sp.size1(), sp.size2()))
            if sp.is_dense():
                self.index_out.append(None)
            else:  # column-major positions of the nonzeros
                rows, cols = sp.get_triplet()
                self.index_out.append(np.asarray(cols) * sp.size1() + np.asarray(rows))
        self.lock = threading.Lock()

    def __call__(self, *args: Any) -> list[np.ndarray]:
        with self.lock:
            for dst, a in zip(self.args, args, strict=True):
                a = np.asarray(a, dtype=float)
                if a.size != dst.size:  # CasADi repeats a matrix across the map
                    a = np.tile(a.reshape(a.shape[0], -1), (1, dst.size // max(a.size, 1)))
                dst[:] = a.ravel(order="F")
            self.eval()
            out = []
            for r, (m, k), idx in zip(self.res, self.shape_out, self.index_out, strict=True):
                if idx is None:
                    full = r.copy()
                else:
                    full = np.zeros(m * k)
                    full[idx] = r
                out.append(full.reshape(k, m).T)
            return out
