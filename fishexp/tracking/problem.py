"""The NMPC's optimal control problem (SPEC §5, paper eqs. 33-41), apart from how it is solved
(:mod:`fishexp.tracking.options`) and from the scenario it is tested in
(:mod:`fishexp.tracking.scenario`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fishexp.constraints import InputBox, UBox
from fishexp.model import FishModel, Inputs
from fishexp.tracking.parametric import ParametricModel

Matrix = tuple[tuple[float, ...], ...]


def weight_matrix(value: Any, n: int, name: str) -> Matrix:
    """A symmetric positive semi-definite ``n x n`` weight as a hashable tuple of tuples.

    A scalar means ``value * I``, a vector a diagonal."""
    m = np.asarray(value, dtype=float)
    if m.ndim == 0:
        m = float(m) * np.eye(n)
    elif m.ndim == 1:
        m = np.diag(m)
    if m.shape != (n, n):
        raise ValueError(f"{name} must be a scalar, a length-{n} vector or {n}x{n}, got {m.shape}")
    if not np.allclose(m, m.T) or np.linalg.eigvalsh(m).min() < -1e-12:
        raise ValueError(f"{name} must be symmetric positive semi-definite")
    return tuple(tuple(float(v) for v in row) for row in m)


@dataclass(frozen=True)
class ControlProblem:
    """Finite-horizon tracking problem repeated every ``sample_time``.

    Parameters
    ----------
    controller
        Prediction model (the simplified model of the preset).
    inputs
        Input parametrisation, ``"alpha"`` (alpha0, alpha_a in rad) or ``"u"`` (u1, u2 of eq. 23).
    box
        Box and rate limits in that parametrisation.
    sample_time
        Control period ``delta`` (s); inputs are piecewise constant over it.
    horizon_steps, control_horizon_steps
        ``Np = Tp / delta`` and ``Nc <= Np``; inputs are held from ``Nc`` to ``Np`` (eq. 37).
    substeps
        RK4 steps per ``delta`` in the prediction.
    Q, R
        Weights on ``e = [X, Y, psi] - ref`` (3x3) and on ``u = (u1, u2)`` (2x2); a scalar means a
        multiple of the identity, a vector a diagonal.
    parametric
        Offset-free NMPC: predict with the parametric model whose ``theta`` is an NLP parameter
        (:mod:`fishexp.tracking.parametric`, updated by an estimator); ``None``: the paper's
        controller (the simplified model).
    u_box
        With ``alpha`` inputs, keep ``u(alpha)`` inside this box (eq. 45): stage rows.
    alpha_box
        With ``u`` inputs, keep the implied ``alpha`` inside this alpha box and its changes within
        its rate limit times ``sample_time`` (eq. 44): stage rows.

    Every field is part of the generated code, so all of them key the JIT cache.
    """

    controller: FishModel
    inputs: Inputs
    box: InputBox
    sample_time: float
    horizon_steps: int
    control_horizon_steps: int
    substeps: int
    Q: Any
    R: Any
    parametric: ParametricModel | None
    u_box: UBox | None
    alpha_box: InputBox | None

    def __post_init__(self) -> None:
        # Invariants between the pieces; value ranges are checked by the spec.
        if self.box.inputs != self.inputs:
            raise ValueError(f"box is for {self.box.inputs!r} inputs, the problem uses {self.inputs!r}")
        if self.u_box is not None and self.inputs != "alpha":
            raise ValueError("u_box is an extra constraint of the alpha parametrisation")
        if self.alpha_box is not None and (self.inputs != "u" or self.alpha_box.inputs != "alpha"):
            raise ValueError("alpha_box is an alpha InputBox, an extra constraint of the u parametrisation")
        object.__setattr__(self, "Q", weight_matrix(self.Q, 3, "Q"))
        object.__setattr__(self, "R", weight_matrix(self.R, 2, "R"))
