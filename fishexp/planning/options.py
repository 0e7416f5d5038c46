"""How a planning problem is solved: the options of each method, kept apart from the problem.

The fields that a spec sets (``plan.descent``, ``plan.max_iterations``, ...) are required here:
their defaults live in one place, the pydantic spec (:mod:`fishexp.config`). The tuning constants
below have no spec key; this module is their only home.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Descent = Literal["newton", "riccati"]
Condensing = Literal["auto", "rows", "hessian", "sweep"]


@dataclass(frozen=True, eq=False)
class PtoOptions:
    """Projection-based trajectory optimisation (SPEC §4 ``pto``).

    Parameters
    ----------
    descent
        ``"newton"`` (exact ergodic Hessian condensed over the horizon) or ``"riccati"`` (the
        paper's LQ descent metric).
    max_iterations, tolerance
        Iteration budget; stop when ``|DJ . zeta|`` falls below ``tolerance``.
    starts
        ``newton`` multi-start: how many candidate guesses to start from (1: the lowest-J guess
        only, as ``riccati`` and ``direct``); ``None``: up to ``multi_start_max``, fewer on long
        horizons.
    jit
        Compile the step functions to C (cached on disk; any failure falls back to CasADi's VM).
    initial_rates
        Optional ``(N, 2)`` initial guess of the rates (default: the candidate guesses).
    projection_q, projection_r
        Optional diagonal weights (8 and 2 entries) of the LQR that defines the projection
        operator; default: scaled by the box widths and the domain.
    """

    descent: Descent
    max_iterations: int
    tolerance: float
    starts: int | None
    jit: bool
    initial_rates: np.ndarray | None = None
    projection_q: np.ndarray | None = None
    projection_r: np.ndarray | None = None
    #: Longest step of the expanding line search: ``2^expand``.
    expand: int = 4
    #: Condensing of the Gauss-Newton term; ``"auto"`` picks by flop count, and by adjoint
    #: sweeps from ``sweep_min_n`` intervals on (2.3x faster at N = 600, slower below ~200).
    condensing: Condensing = "auto"
    sweep_min_n: int = 300
    #: Hard input, rate and domain bounds in the Newton direction (a dense QP) up to this many
    #: variables; above it the barrier alone keeps them (a ~1200-variable QP costs ~1 s).
    qp_max_variables: int = 400
    #: Rows whose slack is below this fraction of their range join the QP's first working set.
    qp_near: float = 0.2
    qp_rounds: int = 6
    #: One BLAS thread up to this horizon (small products: threads cost more than they save).
    single_thread_max_n: int = 200
    #: Multi-start by successive halving: ``(iterations, survivors)`` rounds, then the survivor
    #: runs to convergence; at most ``max(multi_start_min, multi_start_max * 50 / N)`` starts.
    multi_start: tuple[tuple[int, int], ...] = ((6, 4), (6, 1))
    multi_start_max: int = 8
    multi_start_min: int = 1
    armijo_slope: float = 1e-4
    armijo_shrink: float = 0.5
    max_backtracks: int = 40
    #: Converged once ``|J_k - J_{k+1}| <= rel_change_tol |J_k|`` after a full step.
    rel_change_tol: float = 1e-10
    #: Levenberg-Marquardt weight of ``newton``: start, floor, ceiling, and how many failed line
    #: searches in a row (each raising it) end the run.
    lm_initial: float = 1e-3
    lm_min: float = 1e-12
    lm_max: float = 1e12
    lm_retries: int = 4

    def __post_init__(self) -> None:
        if self.descent not in ("newton", "riccati"):
            raise ValueError(f"unknown descent metric {self.descent!r}")
        if self.condensing not in ("auto", "rows", "hessian", "sweep"):
            raise ValueError(f"unknown condensing {self.condensing!r}")
        if self.initial_rates is not None:
            object.__setattr__(self, "initial_rates", np.asarray(self.initial_rates, float))

    def n_starts(self, n_intervals: int) -> int:
        """Starts of the multi-start for a horizon of ``n_intervals``."""
        if self.starts is not None:
            return self.starts
        return min(self.multi_start_max,
                   max(self.multi_start_min, round(self.multi_start_max * 50 / n_intervals)))


@dataclass(frozen=True, eq=False)
class DirectOptions:
    """The direct transcription (SPEC §4 ``direct``): CasADi multiple shooting, IPOPT.

    ``tolerance`` is IPOPT's ``tol`` (clipped to ``[1e-10, 1e-6]``); ``jit`` compiles the shared
    step function as for PTO; ``initial_rates`` as for PTO (default: PTO's lowest-J guess).
    """

    max_iterations: int
    tolerance: float
    jit: bool
    initial_rates: np.ndarray | None = None


SolverOptions = PtoOptions | DirectOptions
