"""Result objects: what a plan and a closed loop produce, as the files of a run hold them.

Each result owns its CSV schema (SPEC §7): :meth:`PlanResult.write` / :meth:`TrackResult.write`
write it into a run directory and :func:`read_run` reads it back, so a result computed in Python
and one read from a run directory are the same object. ``.metrics`` is the section of
``metrics.json``, ``.columns()`` the main CSV file's columns, ``.plot(ax=None)`` draws the path
figure and returns the matplotlib Axes (the python-control pattern).
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fishexp.csvio import read_csv
from fishexp.errors import InputError
from fishexp.model import Inputs, both_parametrisations
from fishexp.rundir import read_json

if TYPE_CHECKING:
    from fishexp.config import ExperimentSpec
    from fishexp.exploration import ExploreSolution
    from fishexp.planning import PlanSolution
    from fishexp.rundir import RunDirectory
    from fishexp.tracking import ClosedLoopSolution

Columns = dict[str, np.ndarray]

PLAN_COLUMNS: tuple[str, ...] = (
    "t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2", "w1", "w2",
)
ITERATION_COLUMNS: tuple[str, ...] = (
    "iteration", "objective", "ergodic_metric", "control_effort", "step", "dir_derivative",
)
TRACK_COLUMNS: tuple[str, ...] = (
    "t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2",
    "X_ref", "Y_ref", "psi_ref", "e_X", "e_Y", "e_psi",
)
SOLVER_COLUMNS: tuple[str, ...] = ("step", "t", "solve_time_s", "iterations", "status", "cost")
#: With an estimator (``track.estimator``), ``track.csv`` also has ``<name>_est`` per estimated
#: quantity (e.g. ``k_moment_est``, ``k_moment_eff_est``: the estimate the row's input was
#: computed with) and ``track_solver.csv`` the estimator's update time.
ESTIMATE_SUFFIX = "_est"
ESTIMATOR_SOLVER_COLUMNS: tuple[str, ...] = ("estimator_time_s",)
EXPLORE_COLUMNS: tuple[str, ...] = (
    "t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2", "X_ref", "Y_ref", "plan_id",
)
READING_COLUMNS: tuple[str, ...] = ("t", "X", "Y", "value")
SIMULATION_COLUMNS: tuple[str, ...] = (
    "t", "X", "Y", "psi", "vx", "vy", "omega", "alpha0", "alpha_a", "u1", "u2",
)
REPLAN_COLUMNS: tuple[str, ...] = (
    "plan_id", "t", "estimate_time_s", "target_time_s", "plan_time_s", "objective", "ergodic_metric",
    "readings", "argmax_X", "argmax_Y", "map_rmse", "hotspot_error_m",
)
MAP_KEYS: tuple[str, ...] = ("x", "y", "truth", "t", "mean", "std", "target")


#: Columns that hold text (the solver's status); every other column fishexp writes is numeric.
TEXT_COLUMNS = frozenset({"status"})


def _checked(cols: Mapping[str, np.ndarray], names: tuple[str, ...], path: Path) -> Columns:
    missing = [n for n in names if n not in cols]
    if missing or len(cols.get(names[0], ())) < 1:
        raise InputError(f"{path}: not a fishexp file (missing columns {missing} or no rows)")
    text = [n for n in names
            if n not in TEXT_COLUMNS and not np.issubdtype(np.asarray(cols[n]).dtype, np.number)]
    if text:
        raise InputError(f"{path}: cannot be read: column {text[0]} has a cell that is not a number")
    return {n: np.asarray(cols[n]) for n in cols}


def read_columns(path: Path, names: tuple[str, ...]) -> Columns:
    """A CSV of a run directory with at least the columns ``names`` (numeric but for
    :data:`TEXT_COLUMNS`); InputError naming the file otherwise."""
    try:
        return _checked(read_csv(path), names, path)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read: {exc}") from None


def _density(spec: ExperimentSpec | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    if spec is None:
        return None
    from fishexp.report import density_grid

    return density_grid(spec)


def _axes(ax: Any) -> Any:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt  # the user's backend: a library never chooses one

    return plt.subplots(figsize=(10, 4))[1]


# ----------------------------------------------------------------------------- plan
def plan_columns(t: np.ndarray, z: np.ndarray, w: np.ndarray, inputs: Inputs) -> Columns:
    """``plan.csv`` columns of a solution. Row ``i``'s rates act on ``[t_i, t_{i+1})``; the last
    row, which starts no interval, carries zero rates."""
    w_full = np.vstack([w, np.zeros((1, 2))])
    cols: Columns = {"t": t, "X": z[:, 3], "Y": z[:, 4], "psi": z[:, 5], "vx": z[:, 0],
                     "vy": z[:, 1], "omega": z[:, 2]}
    cols.update(both_parametrisations(z[:, 6:8], inputs))
    cols.update(w1=w_full[:, 0], w2=w_full[:, 1])
    return {k: np.asarray(cols[k], dtype=float) for k in PLAN_COLUMNS}


def _repr(obj: Any, rows: Columns, keys: tuple[str, ...]) -> str:
    """A short repr: the table's size, headline metrics and the spec's name (the arrays and
    the whole spec would fill a screen)."""
    n = len(next(iter(rows.values()))) if rows else 0
    parts = [f"{n} rows x {len(rows)} columns"]
    parts += [f"{k}={obj.metrics[k]:.6g}" if isinstance(obj.metrics[k], float) else f"{k}={obj.metrics[k]!r}"
              for k in keys if k in obj.metrics]
    if obj.spec is not None:
        parts.append(f"spec={obj.spec.name!r}")
    return f"{type(obj).__name__}({', '.join(parts)})"


@dataclass(frozen=True, eq=False, repr=False)
class PlanResult:
    """An ergodic plan (SPEC §4): ``plan.csv``, ``plan_iterations.csv`` and the ``plan`` metrics.

    ``spec`` is the experiment it was planned for (``None`` when unknown: the plot then has no
    PDF underneath).
    """

    data: Columns
    iterations: Columns
    metrics: dict[str, Any]
    spec: ExperimentSpec | None = None

    @classmethod
    def from_solution(cls, solution: PlanSolution, inputs: Inputs, metrics: dict[str, Any],
                      spec: ExperimentSpec | None = None) -> PlanResult:
        its: Columns = {k: np.array([h[k] for h in solution.history], dtype=float)
                        for k in ITERATION_COLUMNS}
        return cls(plan_columns(solution.t, solution.z, solution.w, inputs), its, dict(metrics), spec)

    def __repr__(self) -> str:
        return _repr(self, self.data, ("objective", "ergodic_metric", "iterations", "converged"))

    def columns(self) -> Columns:
        """The ``plan.csv`` columns, name -> array (copies)."""
        return {k: v.copy() for k, v in self.data.items()}

    def write(self, run: RunDirectory) -> None:
        """``plan.csv``, ``plan_iterations.csv`` and the ``plan`` section of ``metrics.json``."""
        run.write_csv("plan.csv", self.data)
        if len(self.iterations["iteration"]):  # (a plan read without its iterations has none)
            its: dict[str, Any] = dict(self.iterations)
            its["iteration"] = [int(i) for i in self.iterations["iteration"]]
            run.write_csv("plan_iterations.csv", its)
        if self.metrics:
            run.update_metrics("plan", self.metrics)

    @classmethod
    def read(cls, run_dir: Path, metrics: dict[str, Any], spec: ExperimentSpec | None) -> PlanResult:
        run_dir = Path(run_dir)
        its_path = run_dir / "plan_iterations.csv"
        its = read_columns(its_path, ITERATION_COLUMNS) if its_path.is_file() else {
            k: np.zeros(0) for k in ITERATION_COLUMNS}
        return cls(read_columns(run_dir / "plan.csv", PLAN_COLUMNS), its, dict(metrics), spec)

    def plot(self, ax: Any = None) -> Any:
        """The plan over the target PDF's contours (paper Fig. 6); returns the Axes."""
        from fishexp import plots

        ax = _axes(ax)
        plots.draw_plan(ax, self.data, _density(self.spec), self.metrics.get("ergodic_metric"))
        return ax

    def to_pandas(self) -> Any:
        """``plan.csv`` as a pandas DataFrame (needs pandas)."""
        return _dataframe(self.data)


# ----------------------------------------------------------------------------- track
def track_columns(sol: ClosedLoopSolution) -> Columns:
    """``track.csv`` columns of a closed-loop solution (one row per plant step): the SPEC §7
    columns, then the estimates (``<name>_est``) when there are any."""
    x = sol.x
    cols = {
        "t": sol.t, "X": x[:, 3], "Y": x[:, 4], "psi": x[:, 5],
        "vx": x[:, 0], "vy": x[:, 1], "omega": x[:, 2],
        "alpha0": sol.alpha0, "alpha_a": sol.alpha_a, "u1": sol.u1, "u2": sol.u2,
        "X_ref": sol.ref[:, 0], "Y_ref": sol.ref[:, 1], "psi_ref": sol.ref[:, 2],
        "e_X": sol.err[:, 0], "e_Y": sol.err[:, 1], "e_psi": sol.err[:, 2],
    }
    out = {k: np.asarray(cols[k], dtype=float) for k in TRACK_COLUMNS}
    out.update({f"{k}{ESTIMATE_SUFFIX}": np.asarray(v, dtype=float) for k, v in sol.estimates.items()})
    return out


def estimate_names(track: Mapping[str, np.ndarray]) -> list[str]:
    """The estimate columns of ``track.csv`` columns (empty without an estimator)."""
    return [k for k in track if k.endswith(ESTIMATE_SUFFIX)]


def solver_columns(sol: ClosedLoopSolution) -> dict[str, np.ndarray]:
    """``track_solver.csv`` columns (one row per control step), and the estimator's update time
    when there is one."""
    names = SOLVER_COLUMNS
    if sol.solver_log and ESTIMATOR_SOLVER_COLUMNS[0] in sol.solver_log[0]:
        names = (*names, *ESTIMATOR_SOLVER_COLUMNS)
    out = {k: np.array([row[k] for row in sol.solver_log]) for k in names}
    out["status"] = np.array([str(row["status"]) for row in sol.solver_log], dtype=str)
    return out


@dataclass(frozen=True, eq=False, repr=False)
class TrackResult:
    """A closed loop against the plant (SPEC §5): ``track.csv``, ``track_solver.csv`` and the
    ``track`` metrics; ``plan`` is the plan it tracked."""

    data: Columns
    solver: dict[str, np.ndarray]
    metrics: dict[str, Any]
    plan: PlanResult | None = None
    spec: ExperimentSpec | None = None

    @classmethod
    def from_solution(cls, solution: ClosedLoopSolution, metrics: dict[str, Any],
                      plan: PlanResult | None = None, spec: ExperimentSpec | None = None) -> TrackResult:
        return cls(track_columns(solution), solver_columns(solution), dict(metrics), plan, spec)

    def __repr__(self) -> str:
        return _repr(self, self.data, ("rmse_position", "rmse_position_late", "final_position_error",
                                       "solver_failures"))

    def columns(self) -> Columns:
        """The ``track.csv`` columns, name -> array (copies)."""
        return {k: v.copy() for k, v in self.data.items()}

    def write(self, run: RunDirectory) -> None:
        """``track.csv``, ``track_solver.csv`` and the ``track`` section of ``metrics.json``."""
        run.write_csv("track.csv", self.data)
        solver: dict[str, Any] = dict(self.solver)
        for k in ("step", "iterations"):
            solver[k] = [int(v) for v in self.solver[k]]
        run.write_csv("track_solver.csv", solver)
        if self.metrics:
            run.update_metrics("track", self.metrics)

    @classmethod
    def read(cls, run_dir: Path, metrics: dict[str, Any], plan: PlanResult | None,
             spec: ExperimentSpec | None) -> TrackResult:
        run_dir = Path(run_dir)
        sp = run_dir / "track_solver.csv"
        solver = (read_columns(sp, SOLVER_COLUMNS) if sp.is_file()
                  else {k: np.zeros(0) for k in SOLVER_COLUMNS})
        if "status" in solver:
            solver["status"] = solver["status"].astype(str)
        return cls(read_columns(run_dir / "track.csv", TRACK_COLUMNS), solver, dict(metrics), plan, spec)

    def plot(self, ax: Any = None) -> Any:
        """Planned versus closed-loop path over the PDF (paper Fig. 7); returns the Axes."""
        from fishexp import plots

        ax = _axes(ax)
        plan = self.plan.data if self.plan is not None else None
        plots.draw_tracking(ax, plan, self.data, _density(self.spec))
        return ax

    def to_pandas(self) -> Any:
        """``track.csv`` as a pandas DataFrame (needs pandas)."""
        return _dataframe(self.data)


# ----------------------------------------------------------------------------- explore
@dataclass(frozen=True, eq=False, repr=False)
class ExploreResult:
    """An online exploration (SPEC §10): ``explore.csv`` (one row per plant step), ``readings.csv``,
    ``replans.csv`` (one row per replan and one at the end), ``maps.npz`` (the truth, and the
    estimate's mean, std and the target density at each replan) and the ``explore`` metrics."""

    data: Columns
    readings: Columns
    replans: Columns
    maps: dict[str, np.ndarray]
    metrics: dict[str, Any]
    spec: ExperimentSpec | None = None

    @classmethod
    def from_solution(cls, solution: ExploreSolution, spec: ExperimentSpec | None = None) -> ExploreResult:
        data = {k: np.asarray(solution.columns[k]) for k in EXPLORE_COLUMNS}
        data["plan_id"] = data["plan_id"].astype(int)
        reps = {k: np.array([np.nan if r.get(k) is None else r[k] for r in solution.replans], dtype=float)
                for k in REPLAN_COLUMNS}
        for k in ("plan_id", "readings"):
            reps[k] = reps[k].astype(int)
        readings = {k: np.asarray(solution.readings[k], dtype=float) for k in READING_COLUMNS}
        maps = {k: np.asarray(solution.maps[k], dtype=float) for k in MAP_KEYS}
        return cls(data, readings, reps, maps, dict(solution.metrics), spec)

    def __repr__(self) -> str:
        return _repr(self, self.data, ("time_to_localize_s", "hotspot_error_final_m", "map_rmse_final"))

    def columns(self) -> Columns:
        """The ``explore.csv`` columns, name -> array (copies)."""
        return {k: v.copy() for k, v in self.data.items()}

    def write(self, run: RunDirectory) -> None:
        """The files of SPEC §10 and the ``explore`` section of ``metrics.json``."""
        import io

        run.write_csv("explore.csv", self.data)
        run.write_csv("readings.csv", self.readings)
        run.write_csv("replans.csv", self.replans)
        buf = io.BytesIO()
        np.savez(buf, allow_pickle=False, **self.maps)  # plain arrays: np.load needs no pickle
        run.write_bytes("maps.npz", buf.getvalue())
        run.update_metrics("explore", self.metrics)

    @classmethod
    def read(cls, run_dir: Path, metrics: dict[str, Any], spec: ExperimentSpec | None) -> ExploreResult:
        run_dir = Path(run_dir)
        data = read_columns(run_dir / "explore.csv", EXPLORE_COLUMNS)
        data["plan_id"] = data["plan_id"].astype(int)
        readings = read_columns(run_dir / "readings.csv", READING_COLUMNS)
        replans = read_columns(run_dir / "replans.csv", REPLAN_COLUMNS)
        try:
            with np.load(run_dir / "maps.npz", allow_pickle=False) as npz:
                maps = {k: np.asarray(npz[k]) for k in MAP_KEYS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"{run_dir / 'maps.npz'}: cannot be read: {exc}") from None
        return cls(data, readings, replans, maps, dict(metrics), spec)

    def plot(self, ax: Any = None) -> Any:
        """The path over the true field, the true and the estimated hotspot; returns the Axes."""
        from fishexp import plots

        ax = _axes(ax)
        plots.draw_exploration(ax, self.data, self.maps, self.metrics)
        return ax

    def to_pandas(self) -> Any:
        """``explore.csv`` as a pandas DataFrame (needs pandas)."""
        return _dataframe(self.data)


def _dataframe(cols: Columns) -> Any:
    try:
        import pandas as pd  # type: ignore[import-untyped]
    except ImportError:
        raise ImportError("to_pandas needs pandas: pip install 'fishexp[pandas]'") from None
    return pd.DataFrame(cols)


# ----------------------------------------------------------------------------- a run directory
@dataclass(frozen=True, eq=False, repr=False)
class RunData:
    """A run directory read back (:func:`read_run`)."""

    path: Path
    spec: ExperimentSpec
    info: dict[str, Any]
    metrics: dict[str, Any]
    plan: PlanResult | None = None
    track: TrackResult | None = None
    simulation: Columns | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    explore: ExploreResult | None = None

    def __repr__(self) -> str:
        parts = [repr(str(self.path)), f"status={self.info.get('status')!r}", f"spec={self.spec.name!r}"]
        parts += [f"{k}={v!r}" for k, v in (("plan", self.plan), ("track", self.track),
                                            ("explore", self.explore)) if v is not None]
        return f"RunData({', '.join(parts)})"


def read_run(path: Path | str) -> RunData:
    """Read a run directory written by fishexp (the CLI or :func:`fishexp.run`):
    ``InputError`` when it is not one."""
    from fishexp.config import load_spec

    path = Path(path)
    if not (path / "run.json").is_file() or not (path / "config.yaml").is_file():
        raise InputError(f"{path}: not a run directory (no run.json or config.yaml)")
    info = read_json(path / "run.json")
    metrics = read_json(path / "metrics.json", required=False)
    spec = load_spec(path / "config.yaml")
    plan = PlanResult.read(path, metrics.get("plan", {}), spec) if (path / "plan.csv").is_file() else None
    track = (TrackResult.read(path, metrics.get("track", {}), plan, spec)
             if (path / "track.csv").is_file() else None)
    sim_path = path / "simulation.csv"
    sim = read_columns(sim_path, SIMULATION_COLUMNS) if sim_path.is_file() else None
    explore = (ExploreResult.read(path, metrics.get("explore", {}), spec)
               if (path / "explore.csv").is_file() else None)
    return RunData(path, spec, info, metrics, plan, track, sim, explore=explore)
