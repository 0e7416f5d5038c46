"""The NMPC backends (fishexp/tracking/backends.py): the Gauss-Newton SQP (rti) against IPOPT,
JIT keys and the compile cache, and how a backend's failures surface."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fishexp.tracking import NMPC
from tests.helpers import Case
from tests.tracking.scenarios import physical


# ---------------------------------------------------------------------------- Gauss-Newton SQP
def _first_step(case: Case):
    nmpc, ref = case.nmpc(), case.ref
    x0 = ref.initial_state()
    x0[3:6] += np.asarray(case.scenario.initial_offset)
    return nmpc.step(x0, np.asarray(ref.p0), ref.pose(np.arange(1, case.problem.horizon_steps + 1.0)))


def test_jit_key_follows_what_the_generated_code_depends_on():
    from fishexp.tracking.backends import jit_key

    rti = physical(solver="rti")
    key = jit_key(rti.problem, rti.options)
    # The regularisation is compiled into the QP data; it is irrelevant to ipopt; iteration counts
    # and tolerances are run-time settings; the weights are part of the problem.
    assert jit_key(rti.problem, replace(rti.options, rti_regularization=0.2)) != key
    ip = physical(solver="ipopt")
    assert jit_key(ip.problem, replace(ip.options, rti_regularization=0.2)) == jit_key(ip.problem, ip.options)
    assert jit_key(rti.problem, replace(rti.options, rti_iterations=3, tol=1e-3)) == key
    assert jit_key(replace(rti.problem, Q=1.0), rti.options) != key
    assert jit_key(rti.problem, replace(rti.options, solver="fatrop")) != key


def test_rti_holds_the_inputs_past_a_shorter_control_horizon():
    """Tc = Tp / 2 with hpipm: every step solves (zero-width hold rows failed 8 of 20 steps,
    RMSE 5.6 cm), the closed loop is as good as ipopt's on the same OCP, and the planned inputs
    past Tc stay held (to ``HOLD_WIDTH`` of a rate step per stage)."""
    from fishexp.tracking.backends import HOLD_WIDTH

    rmse = {}
    for solver in ("rti", "ipopt"):
        case = physical(solver=solver, duration=20.0).with_(control_horizon_steps=4)
        m = case.metrics(case.run())
        assert m["solver_failures"] == 0
        rmse[solver] = m["rmse_position"]
    assert rmse["rti"] <= 1.2 * rmse["ipopt"]
    step = _first_step(case.with_(solver="rti"))
    held = np.abs(np.diff(step.plan[3:], axis=0))
    box = case.problem.box
    half = HOLD_WIDTH * (box.rate_hi - box.rate_lo) * case.problem.sample_time
    assert step.success and np.all(held <= 1.01 * half)


@pytest.mark.parametrize(("solver", "library"), [("rti", "rti_qp"), ("ipopt", "nmpc_nlp")])
def test_a_jit_solver_says_it_will_compile_until_its_library_is_cached(solver, library, tmp_path: Path):
    """The CLI prints a notice before a silent, minute-long compile (``pipeline.Hooks.note``)."""
    from fishexp.tracking import needs_compile
    from fishexp.tracking.backends import jit_key

    case = physical(solver=solver)
    assert needs_compile(case.problem, case.options) is None  # no jit: nothing to compile
    jit = case.with_(jit=True, cache_dir=tmp_path)
    assert needs_compile(jit.problem, jit.options) == tmp_path
    (tmp_path / jit_key(jit.problem, jit.options)).mkdir()
    (tmp_path / jit_key(jit.problem, jit.options) / f"{library}.so").write_bytes(b"")
    assert needs_compile(jit.problem, jit.options) is None


@pytest.mark.parametrize("rho", [0.0, 0.01])
def test_gauss_newton_iterations_converge_to_the_ipopt_solution(rho):
    """Iterated (and Levenberg-Marquardt damped) Gauss-Newton QPs have the NLP's KKT point as
    their fixed point: the same first input and cost as ipopt on the same OCP."""
    case = physical(solver="ipopt", tol=1e-10)
    ip = _first_step(case)
    sqp = _first_step(case.with_(solver="rti", rti_initial_iterations=1, rti_iterations=200,
                                 rti_step_tol=1e-9, rti_regularization=rho))
    one = _first_step(case.with_(solver="rti", rti_initial_iterations=1))
    assert ip.success and sqp.success and one.success
    if rho == 0.0:
        assert 1 < sqp.iterations < 200  # stopped by the step test (damped steps converge slower)
    assert sqp.cost == pytest.approx(ip.cost, rel=1e-3)
    assert np.allclose(sqp.p, ip.p, atol=5e-3)
    assert one.iterations == 1 and abs(one.cost - ip.cost) > 1e-3 * ip.cost


def test_rti_iterations_per_step_in_closed_loop():
    case = physical(solver="rti", duration=10.0, rti_iterations=3, rti_regularization=0.2)
    res = case.run()
    iters = [row["iterations"] for row in res.solver_log]
    assert res.n_failures == 0
    assert max(iters[1:]) <= 3 and min(iters[1:]) >= 1
    m = case.metrics(res)
    assert m["max_rate_violation"] <= 1e-9 and m["max_input_violation"] <= 1e-9
    assert m["rmse_position"] < 0.06


@pytest.mark.parametrize("solver", ["ipopt", "rti"])
def test_jit_compiled_solver_solves_what_the_vm_solves(solver, tmp_path: Path):
    """The generated C code (a short horizon keeps the compile to seconds) gives the same first
    step as CasADi's VM, and a second build loads the library from the cache without compiling."""
    from fishexp.tracking import backends

    case = physical(solver=solver, horizon_steps=2, control_horizon_steps=2, substeps=1)
    vm = _first_step(case)
    jit = case.with_(jit=True, cache_dir=tmp_path)
    compiled = _first_step(jit)
    assert compiled.success and vm.success
    np.testing.assert_allclose(compiled.p, vm.p, rtol=1e-7, atol=1e-9)
    backends._SOLVER_CACHE.clear()
    again = NMPC(jit.problem, jit.options)
    assert again.backend.compile_time_s == 0.0


def test_an_rti_step_that_lands_where_the_model_diverges_stops_there_quietly(experiments: Path, capfd):
    """smoke.yaml 1.5 m off the plan: the cold start's second Gauss-Newton step was linearised
    where the prediction diverged; hpipm got NaN bounds and CasADi printed ~300 lines of its
    inputs on stderr, and the step's status in track_solver.csv spanned several lines."""
    import fishexp

    spec = fishexp.load_spec(experiments / "smoke.yaml", [
        "track.solver=rti", "track.initial_offset.X=-1.5", "track.duration=1.0"])
    plan = fishexp.plan(spec)
    capfd.readouterr()
    result = fishexp.track(spec, plan)
    assert capfd.readouterr().err == ""
    status = result.solver["status"]
    assert all("\n" not in s for s in status) and status[0] == "hpipm_Success"


def test_a_solver_exception_is_a_failed_step_with_a_one_line_status(monkeypatch):
    case = physical(solver="ipopt")
    nmpc = case.nmpc()

    def crash(*args, **kwargs):
        raise RuntimeError("Error in Function::operator() for 'nmpc'\n  at .../function.cpp:1736:\n"
                           '.../conic.cpp:539: Assertion "lb <= ub" failed')

    monkeypatch.setattr(nmpc.backend, "solve", crash)
    ref = case.ref
    x0 = ref.initial_state()
    step = nmpc.step(x0, np.asarray(ref.p0), ref.pose(np.arange(1, case.problem.horizon_steps + 1.0)))
    assert not step.success and step.status == 'exception: .../conic.cpp:539: Assertion "lb <= ub" failed'
    assert np.all(np.isfinite(step.p))  # the fallback input is still applied
