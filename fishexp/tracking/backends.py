"""The NMPC's solvers behind one interface (SPEC §5): ipopt and fatrop through ``nlpsol``, and a
real-time iteration (Gauss-Newton QPs solved by hpipm).

With ``jit`` the NLP (or QP-data) functions are generated as C, compiled once into the cache
directory and loaded from the shared library afterwards (:mod:`fishexp.jitcache`); the cache key
is a hash of the problem and of the options the generated code depends on.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from fishexp.jitcache import compiled_library, default_cache_dir, hash_key, is_cached
from fishexp.tracking.options import NmpcOptions
from fishexp.tracking.problem import ControlProblem
from fishexp.tracking.transcription import NP, NZ, Transcription

#: Bumped whenever the transcription changes, so stale compiled code is never loaded.
FORMULATION_VERSION = 3

#: ipopt options of a primal-dual warm start (only used when multipliers are passed).
IPOPT_WARM_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9, "warm_start_slack_bound_push": 1e-9,
}

#: fatrop starts from the shifted previous solution (it ignores multipliers): a smaller initial
#: barrier parameter (mu_init 1e-2) than its default saves ~15-30% of the iterations on the benchmark's
#: figure-eight (median 18.5 vs 22 per step; 1e-3 and 3e-2 need more, 30 and 26).
FATROP_OPTIONS: dict[str, Any] = {"mu_init": 1e-2}

_SOLVER_CACHE: dict[tuple[Any, ...], Backend] = {}


def _cache_root(options: NmpcOptions) -> Path:
    return options.cache_dir if options.cache_dir is not None else default_cache_dir()


def jit_key(problem: ControlProblem, options: NmpcOptions) -> str:
    """Hash of everything the generated code depends on: the on-disk JIT cache key."""
    import casadi as ca

    return hash_key(FORMULATION_VERSION, problem, options.codegen_key(), ca.CasadiMeta.version())


def needs_compile(problem: ControlProblem, options: NmpcOptions) -> Path | None:
    """The cache directory when building this solver will compile C code first (``jit`` and not
    cached, nor built earlier in this process); ``None`` otherwise."""
    if not options.jit or (problem, options, str(_cache_root(options))) in _SOLVER_CACHE:
        return None
    name = "rti_qp" if options.solver == "rti" else "nmpc_nlp"
    root = _cache_root(options)
    return None if is_cached(root, jit_key(problem, options), name) else root


SolveOut = tuple[np.ndarray, dict[str, np.ndarray], bool, str, int, float]


class Backend:
    """A built solver: ``solve(w0, lam, P, lbw, ubw) -> (w, lam, success, status, iters, cost)``."""

    build_time_s: float = 0.0
    compile_time_s: float = 0.0
    tr: Transcription

    def solve(
        self, w0: np.ndarray, lam: dict[str, np.ndarray] | None, P: np.ndarray,
        lbw: np.ndarray, ubw: np.ndarray,
    ) -> SolveOut:
        raise NotImplementedError


class NlpBackend(Backend):
    """ipopt or fatrop through ``nlpsol``."""

    def __init__(self, problem: ControlProblem, options: NmpcOptions) -> None:
        import casadi as ca

        t0 = time.perf_counter()
        tr = self.tr = Transcription(problem)
        nlp = {"x": tr.w, "p": tr.P, "f": tr.f, "g": tr.g}
        common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        if options.solver == "ipopt":
            plugin = "ipopt"
            opts = {
                **common,
                "ipopt": {
                    "tol": options.tol, "print_level": 0, "sb": "yes", "linear_solver": "mumps",
                    "max_iter": options.max_iterations,
                },
            }
        else:
            plugin = "fatrop"
            opts = {
                **common,
                "structure_detection": "auto",
                "equality": tr.equality,
                "fatrop": {"tol": options.tol, "print_level": 0, "max_iter": options.max_iterations,
                           **FATROP_OPTIONS},
            }
        # ipopt also gets a primal-dual warm-started twin: with the shifted multipliers and a
        # small initial barrier parameter it needs ~40% fewer iterations (9 vs 15 per step
        # measured on both presets). A cold solve (first step, no multipliers) keeps the
        # default barrier start, which is the robust choice from a poor guess.
        warm_opts = None
        if plugin == "ipopt":
            warm_opts = {**opts, "ipopt": {**opts["ipopt"], **IPOPT_WARM_OPTIONS}}
        if options.jit:
            lib, self.compile_time_s = compiled_library(
                _cache_root(options), jit_key(problem, options), "nmpc_nlp",
                # The MX NLP (not expanded): the shooting function appears once in the code.
                lambda path: _gen_deps(ca.nlpsol("proto", plugin, nlp, opts), path),
            )
            source: Any = str(lib)
        else:
            # Without compilation, the expanded SX graph evaluates ~2x faster in CasADi's VM.
            source = nlp
            opts = {**opts, "expand": True}
            warm_opts = None if warm_opts is None else {**warm_opts, "expand": True}
        self.solver = ca.nlpsol("nmpc", plugin, source, opts)
        self.warm_solver = self.solver if warm_opts is None else ca.nlpsol(
            "nmpc_warm", plugin, source, warm_opts)
        self.plugin = plugin
        self.build_time_s = time.perf_counter() - t0

    def solve(
        self, w0: np.ndarray, lam: dict[str, np.ndarray] | None, P: np.ndarray,
        lbw: np.ndarray, ubw: np.ndarray,
    ) -> SolveOut:
        tr = self.tr
        args: dict[str, Any] = {"x0": w0, "p": P, "lbx": lbw, "ubx": ubw, "lbg": tr.lbg, "ubg": tr.ubg}
        solver = self.solver
        if lam is not None:
            args["lam_x0"], args["lam_g0"] = lam["lam_x"], lam["lam_g"]
            solver = self.warm_solver
        sol = solver(**args)
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        lam_out = {"lam_x": np.asarray(sol["lam_x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel()}
        status = str(st.get("return_status", st.get("unified_return_status", "")))
        ok = bool(st.get("success", False))
        if status.lstrip("-").isdigit():  # fatrop's integer code: a word, as IPOPT's statuses
            status = f"fatrop_{'Success' if ok else 'Failed'}_{status}"
        return w, lam_out, ok, status, int(st.get("iter_count", -1)), float(sol["f"])


def _gen_deps(solver: Any, path: Path) -> None:
    """Write the C code of an nlpsol's oracle functions (whatever its plugin needs) to ``path``.

    ``generate_dependencies`` writes to the working directory; generating the same functions
    (``get_function``) with a ``CodeGenerator`` writes where we say, without changing the
    process's working directory.
    """
    import casadi as ca

    cg = ca.CodeGenerator(path.name, {"with_header": False})
    cg.add(solver.oracle())
    for name in solver.get_function():
        cg.add(solver.get_function(name))
    cg.generate(str(path.parent) + os.sep)


#: Half-width of the control-horizon hold rows ``p_k - p_{k-1}`` (``k >= Nc``) in hpipm's QP, as a
#: fraction of the rate box times ``delta``: hpipm's interior point failed on the zero-width rows
#: (physical fish, Tc = Tp / 2: 15 failed steps of 40, RMSE 9.6 cm against ipopt's 3.6 cm); with
#: 1e-8 or 1e-6, none failed and RMSE 3.5 cm. The held inputs then move by at most ~3e-6 rad per
#: predicted step (only the predictions; the applied input is p_0, inside the control horizon).
HOLD_WIDTH = 1e-6


def hold_rows_widened(tr: Transcription) -> tuple[np.ndarray, np.ndarray]:
    """``tr``'s constraint bounds with the hold rows past the control horizon widened by
    :data:`HOLD_WIDTH` (the other rows unchanged)."""
    problem, lay = tr.problem, tr.layout
    lbg, ubg = tr.lbg.copy(), tr.ubg.copy()
    half = HOLD_WIDTH * (problem.box.rate_hi - problem.box.rate_lo) * problem.sample_time
    for k in range(problem.control_horizon_steps, problem.horizon_steps):
        s = k * lay.g_stage + NZ
        lbg[s : s + NP], ubg[s : s + NP] = -half, half
    return lbg, ubg


class RtiBackend(Backend):
    """Real-time iteration: one Gauss-Newton QP per call, solved by hpipm.

    The QP in the step ``dw`` around the guess ``w``: ``min 1/2 dw^T H dw + g^T dw`` with
    ``H = 2 J_r^T J_r``, ``g = 2 J_r^T r`` (Gauss-Newton on the least-squares cost), constraints
    linearised ``lbg <= g(w) + J_g dw <= ubg`` and bounds shifted by ``w``.

    The QP data (compiled with ``jit``) and the hpipm solve are composed into one CasADi function,
    called through a ``FunctionBuffer`` on preallocated numpy arrays: the same numbers as calling
    them one after the other, without the ``DM`` conversions between them (measured ~20-30% of a
    JIT step on the paper spec).
    """

    def __init__(self, problem: ControlProblem, options: NmpcOptions) -> None:
        import casadi as ca

        t0 = time.perf_counter()
        tr = self.tr = Transcription(problem)
        self.lbg, self.ubg = hold_rows_widened(tr)
        Jr = ca.jacobian(tr.r, tr.w)
        H = 2.0 * ca.mtimes(Jr.T, Jr)
        if options.rti_regularization > 0:
            # Levenberg-Marquardt: damps the full Gauss-Newton steps (bang-bang optima).
            H = H + options.rti_regularization * ca.MX.eye(tr.w.numel())
        grad = 2.0 * ca.mtimes(Jr.T, tr.r)
        A = ca.jacobian(tr.g, tr.w)
        qp_data = ca.Function(
            "rti_qp", [tr.w, tr.P], [H, grad, A, tr.g, tr.f], ["w", "P"], ["H", "g", "A", "gval", "f"]
        )
        if options.jit:
            lib, self.compile_time_s = compiled_library(
                _cache_root(options), jit_key(problem, options), "rti_qp",
                lambda path: _gen_function(qp_data, path),
            )
            self.qp_data = ca.external("rti_qp", str(lib))
        else:
            self.qp_data = qp_data.expand()
        n = problem.horizon_steps
        # hpipm stage structure; casadi 3.8 wants nu of length N+1 (NOTES).
        self.qp = ca.conic(
            "rti", "hpipm", {"h": self.qp_data.sparsity_out(0), "a": self.qp_data.sparsity_out(2)},
            {
                "N": n, "nx": [NZ] * (n + 1), "nu": [NP] * n + [0], "ng": [NP + tr.n_extra] * n + [0],
                "hpipm": {"mode": "speed_abs", "iter_max": 100}, "error_on_fail": False,
                "print_time": False,
            },
        )
        self._buffered_step(tr)
        self.build_time_s = time.perf_counter() - t0

    def _buffered_step(self, tr: Transcription) -> None:
        """``rti_step(w, P, lbw, ubw) -> (w + dw, lam_x, lam_a, cost)`` and its buffer."""
        import casadi as ca

        nw, ng, npar = tr.w.numel(), tr.layout.ng, tr.P.numel()
        w, P = ca.MX.sym("w", nw), ca.MX.sym("P", npar)
        lbw, ubw = ca.MX.sym("lbw", nw), ca.MX.sym("ubw", nw)
        H, grad, A, gval, f0 = self.qp_data(w, P)
        # Relative bounds; an infinite bound stays infinite (hpipm replaces it by a large number).
        sol = self.qp(h=H, g=grad, a=A, lba=ca.DM(self.lbg) - gval, uba=ca.DM(self.ubg) - gval,
                      lbx=lbw - w, ubx=ubw - w)
        # The cost of the Gauss-Newton model at the new point.
        self.step_fn = ca.Function("rti_step", [w, P, lbw, ubw],
                                   [w + sol["x"], sol["lam_x"], sol["lam_a"], f0 + sol["cost"]])
        buffer: tuple[Any, Any] = self.step_fn.buffer()
        self._buf, self._eval = buffer
        self._args = [np.zeros(nw), np.zeros(npar), np.zeros(nw), np.zeros(nw)]
        self._res = [np.zeros(nw), np.zeros(nw), np.zeros(ng), np.zeros(1)]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, a.data)
        for i, a in enumerate(self._res):
            self._buf.set_res(i, a.data)

    def solve(
        self, w0: np.ndarray, lam: dict[str, np.ndarray] | None, P: np.ndarray,
        lbw: np.ndarray, ubw: np.ndarray,
    ) -> SolveOut:
        a = self._args
        a[0][:], a[1][:], a[2][:], a[3][:] = w0, P, lbw, ubw
        with np.errstate(invalid="ignore"):
            self._eval()
        st = self._buf.stats()
        w_new = self._res[0].copy()
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(w_new)))
        lam_out = {"lam_x": self._res[1].copy(), "lam_g": self._res[2].copy()}
        return w_new, lam_out, ok, _hpipm_status(st.get("return_status")), 1, float(self._res[3][0])


def _gen_function(fun: Any, path: Path) -> None:
    """Write the C code of a casadi Function to ``path``."""
    import casadi as ca

    cg = ca.CodeGenerator(path.name, {"with_header": False})
    cg.add(fun)
    cg.generate(str(path.parent) + os.sep)


def build_backend(problem: ControlProblem, options: NmpcOptions) -> Backend:
    """The solver for a problem, built once per process and configuration."""
    key = (problem, options, options.jit and str(_cache_root(options)))
    if key not in _SOLVER_CACHE:
        cls = RtiBackend if options.solver == "rti" else NlpBackend
        _SOLVER_CACHE[key] = cls(problem, options)
    return _SOLVER_CACHE[key]


#: hpipm's return codes (``hpipm_status``), named as track_solver.csv shows them.
_HPIPM = {0: "Success", 1: "Max_Iterations", 2: "Min_Step", 3: "NaN_Solution", 4: "Inconsistent_Equality"}


def _hpipm_status(code: Any) -> str:
    """``hpipm_Success`` etc. for an integer code (IPOPT's statuses are words; a bare 0 was not)."""
    if code is None:
        return ""
    try:
        return f"hpipm_{_HPIPM.get(int(code), str(int(code)))}"
    except (TypeError, ValueError):
        return f"hpipm_{code}"
