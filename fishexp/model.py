"""Averaged dynamic model of a tail-actuated robotic fish (SPEC §1, §2).

The equations are written once and evaluated either with numpy (simulation, element-wise over
arrays of any shape) or with CasADi symbols (optimisation, exact derivatives). The backend is
chosen from the argument types, and CasADi is only touched when a CasADi object is passed in, so
importing this module stays cheap.

State ``x = [vx, vy, omega, X, Y, psi]``; the augmented state of the planner (paper eqs. 24-31)
appends the two inputs of the chosen parametrisation, whose rates ``w`` are then the controls.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np

Preset = Literal["paper_literal", "corrected"]
Inputs = Literal["alpha", "u"]

@dataclass(frozen=True)
class TableI:
    """Physical parameters of the fish (paper Table I; the values are the spec's defaults,
    :class:`fishexp.config.ParamsSpec`). Added masses use the hydrodynamic derivative sign
    convention (negative numbers), SI units."""

    m_b: float
    m_ax: float
    m_ay: float
    J_bz: float
    J_az: float
    L: float
    d: float
    c: float
    rho: float
    S: float
    C_D: float
    C_L: float
    K_D: float

    def scaled(self, factors: dict[str, float]) -> TableI:
        """A copy with some parameters multiplied by factors (model mismatch)."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


@dataclass(frozen=True)
class Constants:
    """Derived constants (SPEC §1)."""

    m: float
    m1: float
    m2: float
    J3: float
    c1: float
    c2: float
    c4: float
    G: float
    b1: float
    b2: float
    b3: float


class _Ops:
    """The handful of elementary functions the model needs, from one backend."""

    def __init__(self, mod: Any, stack: Any) -> None:
        self.sqrt = mod.sqrt
        self.atan = mod.atan if hasattr(mod, "atan") else mod.arctan
        self.sin = mod.sin
        self.cos = mod.cos
        self.stack = stack


_NUMPY_OPS = _Ops(np, lambda items: np.stack(np.broadcast_arrays(*items)))


def _ops(*args: Any) -> _Ops:
    """numpy ops unless one argument is a CasADi object (casadi is never imported here)."""
    ca = sys.modules.get("casadi")
    if ca is not None and any(isinstance(a, ca.SX | ca.MX | ca.DM) for a in args):
        return _Ops(ca, lambda items: ca.vertcat(*items))
    return _NUMPY_OPS


def alpha_to_u(alpha0: Any, alpha_a: Any) -> tuple[Any, Any]:
    """Paper eq. 23: ``u1 = alpha_a^2 (3 - 3/2 alpha0^2 - 3/8 alpha_a^2)``, ``u2 = alpha_a^2 alpha0``."""
    s = alpha_a * alpha_a
    return s * (3.0 - 1.5 * alpha0 * alpha0 - 0.375 * s), s * alpha0


def u_to_alpha(u1: Any, u2: Any) -> tuple[np.ndarray, np.ndarray]:
    """Exact inverse of eq. 23 (SPEC §2), element-wise with numpy.

    ``s = alpha_a^2`` is the smallest positive root of ``3/8 s^3 - 3 s^2 + u1 s + 3/2 u2^2``.
    For ``u2 != 0`` the cubic has one small negative root, the physical root and a large one
    (near 8); for ``u2 = 0`` the small root is 0. The physical root is therefore always the
    middle one, which we take from the trigonometric solution and polish by Newton steps.
    """
    u1 = np.asarray(u1, dtype=float)
    u2 = np.asarray(u2, dtype=float)
    # Monic form s^3 + B s^2 + C s + D, then s = t + 8/3 gives t^3 + p t + q = 0.
    p = 8.0 * u1 / 3.0 - 64.0 / 3.0
    q = -1024.0 / 27.0 + 64.0 * u1 / 9.0 + 4.0 * u2 * u2
    r = np.sqrt(-p / 3.0)
    arg = np.clip(3.0 * q / (2.0 * p) * np.sqrt(-3.0 / p), -1.0, 1.0)
    theta = np.arccos(arg) / 3.0
    roots = np.stack([2.0 * r * np.cos(theta - 2.0 * np.pi * k / 3.0) + 8.0 / 3.0 for k in range(3)])
    s = np.sort(roots, axis=0)[1]
    for _ in range(3):
        f = 0.375 * s**3 - 3.0 * s**2 + u1 * s + 1.5 * u2 * u2
        df = 1.125 * s**2 - 6.0 * s + u1
        s = s - np.where(df != 0.0, f / np.where(df != 0.0, df, 1.0), 0.0)
    s = np.maximum(s, 0.0)
    alpha_a = np.sqrt(s)
    alpha0 = np.where(s > 0.0, u2 / np.where(s > 0.0, s, 1.0), 0.0)
    return alpha0, alpha_a


def both_parametrisations(p: Any, inputs: Inputs) -> dict[str, np.ndarray]:
    """``alpha0, alpha_a, u1, u2`` from inputs ``p`` (shape ``(n, 2)``) of one parametrisation."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    if inputs == "alpha":
        a0, aa = p[:, 0], p[:, 1]
        u1, u2 = alpha_to_u(a0, aa)
    else:
        u1, u2 = p[:, 0], p[:, 1]
        a0, aa = u_to_alpha(u1, u2)
    return {"alpha0": a0, "alpha_a": aa, "u1": u1, "u2": u2}


@dataclass(frozen=True)
class FishModel:
    """The averaged fish model of one preset.

    ``simplified=True`` is the model of planner and controller (constant ``K_moment``);
    ``simplified=False`` is the plant (``K_moment`` affine in ``|alpha0|`` in degrees, eq. 17).
    Instances are immutable and hashable, so compiled CasADi functions can be cached per model.
    The parameters are required: their defaults live in the spec (:class:`fishexp.config.ModelSpec`,
    built by :func:`fishexp.build.fish_model`).
    """

    params: TableI
    preset: Preset
    tail_frequency: float
    k_force: float
    k_moment_offset: float
    k_moment_slope_per_deg: float
    k_moment_simplified: float
    eps_v: float
    eps_w: float
    simplified: bool = True
    #: Smoothing of |alpha0| in the plant's K_moment (rad); not a spec key.
    eps_alpha0: float = 1e-4

    def plant(self) -> FishModel:
        """The non-simplified model of the same preset and parameters."""
        return replace(self, simplified=False)

    @cached_property
    def constants(self) -> Constants:
        p = self.params
        m = math.pi / 4.0 * p.rho * p.d**2
        m1 = p.m_b - p.m_ax
        m2 = p.m_b - p.m_ay
        J3 = p.J_bz - p.J_az
        if self.preset == "paper_literal":
            # Eqs. 14-16 exactly as printed: L^2 in the denominator, no 1/J3 on the Munk term.
            G, b1, b2, b3 = 1.0, m / (12 * m1 * p.L**2), m / (4 * m2 * p.L**2), m * p.c / (4 * J3 * p.L**2)
        elif self.preset == "corrected":
            mL2 = m * p.L**2
            G, b1, b2, b3 = 1.0 / J3, mL2 / (12 * m1), mL2 / (4 * m2), mL2 * p.c / (4 * J3)
        else:
            raise ValueError(f"unknown preset {self.preset!r}")
        return Constants(
            m=m, m1=m1, m2=m2, J3=J3, c1=p.rho * p.S * p.C_D / 2, c2=p.rho * p.S * p.C_L / 2,
            c4=p.K_D / J3, G=G, b1=b1, b2=b2, b3=b3,
        )

    # ------------------------------------------------------------------ pieces of the equations
    def k_moment(self, alpha0: Any) -> Any:
        """``K_moment``: the constant of the simplified model, or eq. 17 with a smoothed |alpha0|."""
        if self.simplified:
            return self.k_moment_simplified + 0.0 * alpha0
        ops = _ops(alpha0)
        abs_deg = ops.sqrt(alpha0 * alpha0 + self.eps_alpha0**2) * (180.0 / math.pi)
        return self.k_moment_offset + self.k_moment_slope_per_deg * abs_deg

    def body(self, x: Any) -> tuple[Any, Any, Any]:
        """Hydrodynamic body terms ``f1, f2, f3`` (eqs. 11-13, smooth forms of SPEC §1)."""
        k = self.constants
        ops = _ops(x)
        vx, vy, om = x[0], x[1], x[2]
        V = ops.sqrt(vx * vx + vy * vy + self.eps_v**2)
        beta = 2.0 * ops.atan(vy / (V + vx))
        f1 = (k.m2 / k.m1) * vy * om - (k.c1 / k.m1) * vx * V + (k.c2 / k.m1) * vy * V * beta
        f2 = -(k.m1 / k.m2) * vx * om - (k.c1 / k.m2) * vy * V - (k.c2 / k.m2) * vx * V * beta
        f3 = k.G * (k.m1 - k.m2) * vx * vy - k.c4 * om * ops.sqrt(om * om + self.eps_w**2)
        return f1, f2, f3

    def rhs_u(self, x: Any, u1: Any, u2: Any, alpha0: Any = None) -> Any:
        """``dx/dt`` for inputs ``(u1, u2)``. The plant needs ``alpha0`` for ``K_moment``: it is
        recovered from ``u`` by the exact inverse map when not given (numpy only)."""
        k = self.constants
        if not self.simplified and alpha0 is None:
            alpha0, _ = u_to_alpha(u1, u2)
        km = self.k_moment(0.0 if alpha0 is None else alpha0)
        ops = _ops(x, u1, u2)
        f1, f2, f3 = self.body(x)
        w2 = self.tail_frequency**2
        psi = x[5]
        return ops.stack([
            f1 + self.k_force * k.b1 * w2 * u1,
            f2 + self.k_force * k.b2 * w2 * u2,
            f3 - km * k.b3 * w2 * u2,
            x[0] * ops.cos(psi) - x[1] * ops.sin(psi),
            x[0] * ops.sin(psi) + x[1] * ops.cos(psi),
            x[2],
        ])

    def rhs(self, x: Any, alpha0: Any, alpha_a: Any) -> Any:
        """``dx/dt`` for tail-beat bias ``alpha0`` and amplitude ``alpha_a`` (radians)."""
        u1, u2 = alpha_to_u(alpha0, alpha_a)
        return self.rhs_u(x, u1, u2, alpha0=alpha0)

    def rhs_inputs(self, x: Any, p: Any, inputs: Inputs) -> Any:
        """``dx/dt`` with the inputs ``p = (p1, p2)`` in the named parametrisation."""
        if inputs == "alpha":
            return self.rhs(x, p[0], p[1])
        if inputs == "u":
            return self.rhs_u(x, p[0], p[1])
        raise ValueError(f"unknown input parametrisation {inputs!r}")

    def augmented_rhs(self, z: Any, w: Any, inputs: Inputs) -> Any:
        """Paper eqs. 24-31: state ``z = [x, p1, p2]`` whose last two entries are the inputs,
        control ``w`` = their rates."""
        ops = _ops(z, w)
        dx = self.rhs_inputs(z[:6], (z[6], z[7]), inputs)
        if ops is _NUMPY_OPS:
            return np.concatenate([dx, np.stack(np.broadcast_arrays(w[0], w[1]))])
        return ops.stack([dx, w[0], w[1]])

    # ------------------------------------------------------------------ CasADi functions
    def casadi_rhs(self, inputs: Inputs, augmented: bool = False) -> Any:
        """A cached ``casadi.Function`` ``(x, p) -> dx/dt`` (or ``(z, w)`` when augmented)."""
        return _casadi_rhs(self, inputs, augmented)


_CASADI_CACHE: dict[tuple[FishModel, str, bool], Any] = {}


def _casadi_rhs(model: FishModel, inputs: Inputs, augmented: bool) -> Any:
    key = (model, inputs, augmented)
    if key not in _CASADI_CACHE:
        import casadi as ca

        if augmented:
            z, w = ca.SX.sym("z", 8), ca.SX.sym("w", 2)
            f = ca.Function("fish_aug", [z, w], [model.augmented_rhs(z, w, inputs)], ["z", "w"], ["dz"])
        else:
            if not model.simplified and inputs == "u":
                raise ValueError("the non-simplified model needs alpha inputs symbolically")
            x, p = ca.SX.sym("x", 6), ca.SX.sym("p", 2)
            f = ca.Function("fish", [x, p], [model.rhs_inputs(x, (p[0], p[1]), inputs)], ["x", "p"], ["dx"])
        _CASADI_CACHE[key] = f
    return _CASADI_CACHE[key]


def rk4_step(f: Any, x: Any, u: Any, h: float, substeps: int = 1) -> Any:
    """``substeps`` classical Runge-Kutta steps of ``dx/dt = f(x, u)`` over ``h``, ``u`` held.

    Works with numpy arrays and CasADi symbols alike."""
    hs = h / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + hs / 2 * k1, u)
        k3 = f(x + hs / 2 * k2, u)
        k4 = f(x + hs * k3, u)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
