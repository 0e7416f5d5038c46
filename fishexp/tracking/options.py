"""How the NMPC's problem is solved (SPEC §5 ``track.solver``).

The fields a spec sets are required (their defaults live in the pydantic spec); the others are
tuning constants with this module as their only home. Fields marked ``runtime`` do not change
the generated code, so they stay out of the JIT cache key (:meth:`NmpcOptions.codegen_key`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

SolverName = Literal["ipopt", "fatrop", "rti"]
SOLVERS: tuple[str, ...] = ("ipopt", "fatrop", "rti")


RUNTIME = {"runtime": True}


@dataclass(frozen=True)
class NmpcOptions:
    """Solver choice and settings.

    Parameters
    ----------
    solver
        ``"ipopt"`` (converged interior point), ``"fatrop"`` (structure-exploiting interior
        point) or ``"rti"`` (real-time iteration: Gauss-Newton QPs solved by hpipm).
    jit
        Compile the solver's functions to C (cached on disk in ``cache_dir``).
    tol
        Convergence tolerance of ipopt and fatrop.
    rti_iterations
        Gauss-Newton QPs per control step of ``rti`` (1: pure real-time iteration); more stop
        early once the step is below ``rti_step_tol``.
    rti_regularization
        Levenberg-Marquardt term ``rho I`` added to the Gauss-Newton Hessian of ``rti``: it
        damps each QP step without moving the fixed point (a KKT point of the same NLP). Under
        the plant's K_moment mismatch the optimum chatters between the bias bounds and one full
        Gauss-Newton step per period follows it badly (benchmarks/README.md).
    cache_dir
        Root of the compiled-code cache; ``None``: ``$FISHEXP_CACHE`` or ``~/.cache/fishexp``.
    max_iterations
        Iteration limit of ipopt and fatrop.
    rti_initial_iterations
        Gauss-Newton iterations of the very first RTI step, which starts from a cold guess.
    rti_step_tol
        Early stop of the Gauss-Newton iterations: largest entry of the step.
    """

    solver: SolverName
    jit: bool
    tol: float = field(metadata=RUNTIME)
    rti_iterations: int = field(metadata=RUNTIME)
    rti_regularization: float
    cache_dir: Path | None = field(default=None, metadata=RUNTIME)
    max_iterations: int = field(default=200, metadata=RUNTIME)
    rti_initial_iterations: int = field(default=10, metadata=RUNTIME)
    rti_step_tol: float = field(default=1e-6, metadata=RUNTIME)

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")

    def codegen_key(self) -> tuple[Any, ...]:
        """The options the generated code depends on (``rti_regularization`` only matters to
        ``rti``)."""
        out = []
        for f in fields(self):
            if f.metadata.get("runtime") or f.name == "jit":
                continue
            if f.name == "rti_regularization" and self.solver != "rti":
                continue
            out.append((f.name, getattr(self, f.name)))
        return tuple(out)
