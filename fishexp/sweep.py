"""Sweeps: many runs from one file, on a local process pool or a Dask cluster, resumable.

A sweep is a base spec plus a grid (cartesian product) and/or zipped lists of overrides of stable
keys, optionally repeated with seeds spawned from ``numpy.random.SeedSequence``. Every case is
validated before anything runs. Each case writes a full run directory ``cases/<hash>/`` (hash of
its resolved config); a case whose ``run.json`` says ``ok`` is complete, because ``ok`` is
written last, so re-running a sweep (even after ``kill -9``) skips exactly the finished cases.
Workers receive plain spec dicts and build their own solvers: CasADi objects do not travel.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fishexp.config import ExperimentSpec, format_errors, read_yaml, set_dotted, validate_data
from fishexp.errors import InputError
from fishexp.results import atomic_write_text, csv_text, read_run_status

Command = Literal["plan", "track", "run"]

#: Environment for worker processes: one BLAS/OpenMP thread each (2-core machines).
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class SweepSpec(BaseModel):
    """A sweep file."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    name: str = Field("sweep", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", description="sweep name")
    base: str = Field(description="base spec, relative to the sweep file")
    command: Command = Field("run", description="what each case runs")
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="cartesian product over keys")
    zip_: dict[str, list[Any]] = Field(default_factory=dict, alias="zip",
                                       description="keys varied together (equal lengths)")
    repeats: int = Field(1, ge=1, description="repeats per case, seeds from SeedSequence(seed).spawn")

    @field_validator("grid", "zip_")
    @classmethod
    def _non_empty(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in v.items():
            if not values:
                raise ValueError(f"[{key}] needs at least one value")
        return v

    @field_validator("zip_")
    @classmethod
    def _equal_lengths(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        lengths = {k: len(x) for k, x in v.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"zipped lists must have equal lengths, got {lengths}")
        return v


@dataclass(frozen=True)
class Case:
    """One case of a sweep: the overrides that define it and its resolved config."""

    index: int
    overrides: dict[str, Any]
    config: dict[str, Any]
    key: str = field(init=False)

    def __post_init__(self) -> None:
        blob = json.dumps(self.config, sort_keys=True, separators=(",", ":"))
        object.__setattr__(self, "key", hashlib.sha256(blob.encode()).hexdigest()[:12])


@dataclass
class Sweep:
    """A validated sweep: its spec, where it came from, and its cases."""

    spec: SweepSpec
    source: Path
    base_path: Path
    cases: list[Case]

    @property
    def swept_keys(self) -> list[str]:
        keys = [*self.spec.grid, *self.spec.zip_]
        if self.spec.repeats > 1:
            keys.append("seed")
        return keys

    def resolved(self) -> dict[str, Any]:
        data = self.spec.model_dump(by_alias=True)
        data["base"] = str(self.base_path)
        return data


def load_sweep(path: Path | str) -> Sweep:
    """Read and validate a sweep file and every one of its cases (InputError otherwise)."""
    path = Path(path)
    data, lines = read_yaml(path)
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise InputError(format_errors(exc, str(path), data, lines)) from None
    base_path = (path.parent / spec.base).resolve()
    base, base_lines = read_yaml(base_path)

    names = [*spec.grid, *spec.zip_]
    grid_product = list(itertools.product(*spec.grid.values())) if spec.grid else [()]
    zipped = list(zip(*spec.zip_.values(), strict=True)) if spec.zip_ else [()]
    combos = [g + z for g in grid_product for z in zipped]
    base_seed = base.get("seed", 0)
    if spec.repeats > 1:
        entropy = int(base_seed) if isinstance(base_seed, int) else 0
        children = np.random.SeedSequence(entropy).spawn(spec.repeats)
        seeds: list[int | None] = [int(c.generate_state(1)[0]) for c in children]
    else:
        seeds = [None]

    cases: list[Case] = []
    problems: list[str] = []
    for combo in combos:
        for seed in seeds:
            overrides = dict(zip(names, combo, strict=True))
            if seed is not None:
                overrides["seed"] = seed
            case_data = copy.deepcopy(base)
            index = len(cases) + len(problems)
            where = ", ".join(f"{k}={v!r}" for k, v in overrides.items())
            bad = []
            for key, value in overrides.items():
                try:
                    set_dotted(case_data, key, value)
                except ValueError as exc:  # a key through a value that is not a mapping
                    section = "grid" if key in spec.grid else "zip"
                    bad.append(f"{path}:{lines.get((section, key), 1)}: {section}.{key}: "
                               f"case {index} ({where}): {exc}")
            if bad:
                problems.extend(bad)
                continue
            try:
                resolved = validate_data(case_data, str(base_path), base_lines, base_path.parent).resolved()
            except InputError as exc:
                for problem in exc.problems:
                    bad_key = problem.split(": ")[1] if problem.count(": ") >= 2 else ""
                    section = "grid" if bad_key in spec.grid else "zip" if bad_key in spec.zip_ else None
                    if section is not None:
                        line = lines.get((section, bad_key), 1)
                        message = problem.split(": ", 2)[2]
                        problems.append(
                            f"{path}:{line}: {section}.{bad_key}: case {index} ({where}): {message}")
                    else:
                        problems.append(f"{path}: case {index} ({where}): {problem}")
                continue
            cases.append(Case(index, overrides, resolved))
    if problems:
        raise InputError(problems)
    return Sweep(spec, path, base_path, cases)


# ----------------------------------------------------------------------------- one case
def run_case(config: dict[str, Any], command: str, case_dir: str) -> dict[str, Any]:
    """Run one case into ``case_dir`` (a worker function: plain data in, plain data out).

    Never raises: a failed case is returned (and recorded in its ``run.json``) as failed."""
    from fishexp import commands

    for k, v in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    t0 = time.perf_counter()
    argv = ["fishexp-sweep", command, case_dir]
    try:
        spec = ExperimentSpec.model_validate(config)
        if command == "plan":
            _, metrics = commands.plan_spec(spec, case_dir, Path(case_dir), argv, quiet=True)
        else:
            _, metrics = commands.run_spec(spec, case_dir, Path(case_dir), argv, quiet=True, command=command)
        return {"status": "ok", "metrics": metrics, "error": None, "wall_time_s": time.perf_counter() - t0}
    except BaseException as exc:
        error = "; ".join(exc.problems) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
        return {"status": "failed", "metrics": {}, "error": error, "wall_time_s": time.perf_counter() - t0}


def _case_metrics(case_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((case_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return {}


def _case_error(case_dir: Path) -> str | None:
    try:
        return json.loads((case_dir / "run.json").read_text()).get("error")
    except (OSError, ValueError):
        return None


# ----------------------------------------------------------------------------- engines
def warm_worker() -> None:
    """Import what every case needs once per worker process (casadi, matplotlib: ~1 s), so the
    first case of each worker does not pay it."""
    for k, v in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    import casadi  # noqa: F401
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot



def _local_engine(workers: int) -> Any:
    import concurrent.futures as cf
    import multiprocessing as mp

    os.environ.update({k: os.environ.get(k, v) for k, v in SINGLE_THREAD_ENV.items()})
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"),
                                  initializer=warm_worker)


def _dask_client(address: str) -> Any:
    try:
        from dask.distributed import Client
    except ImportError:
        raise InputError("--scheduler needs Dask: pip install 'fishexp[dask]'") from None
    try:
        return Client(address, timeout="10s")
    except OSError as exc:
        raise InputError(f"--scheduler {address}: cannot connect: {exc}") from None


# ----------------------------------------------------------------------------- driver
def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """``{"plan": {"ergodic_metric": 1}}`` -> ``{"plan.ergodic_metric": 1.0}`` (numbers only)."""
    flat: dict[str, float] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        elif isinstance(value, bool):
            flat[name] = float(value)
        elif isinstance(value, int | float):
            flat[name] = float(value)
    return flat


def summary_columns(sweep: Sweep, rows: Mapping[str, dict[str, Any]]) -> dict[str, list[Any]]:
    """``summary.csv``: one row per case, swept values, status, every numeric metric, error."""
    metric_names = sorted({k for r in rows.values() for k in r.get("flat", {})})
    cols: dict[str, list[Any]] = {"case": [], "index": [], **{k: [] for k in sweep.swept_keys},
                                  "status": [], **{m: [] for m in metric_names}, "error": []}
    for case in sweep.cases:
        row = rows.get(case.key, {"status": "pending"})
        cols["case"].append(case.key)
        cols["index"].append(case.index)
        for k in sweep.swept_keys:
            v = case.overrides.get(k)
            cols[k].append(json.dumps(v) if isinstance(v, list | dict) else v)
        cols["status"].append(row["status"])
        for m in metric_names:
            cols[m].append(row.get("flat", {}).get(m, float("nan")))
        err = row.get("error") or ""
        cols["error"].append(json.dumps(err) if err else "")
    return cols


def _csv_safe(columns: dict[str, list[Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in columns.items():
        if all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            out[k] = np.asarray(v, dtype=float) if any(isinstance(x, float) for x in v) else v
        else:
            out[k] = [str(x).replace(",", ";").replace("\n", " ") for x in v]
    return out


def write_summary(out: Path, sweep: Sweep, rows: Mapping[str, dict[str, Any]]) -> None:
    atomic_write_text(out / "summary.csv", csv_text(_csv_safe(summary_columns(sweep, rows))))


def prepare_out(sweep: Sweep, out: Path) -> None:
    """Create the sweep directory or check that it holds the same sweep (to resume it)."""
    import yaml

    resolved = sweep.resolved()
    marker = out / "sweep.yaml"
    if marker.exists():
        try:
            previous = yaml.safe_load(marker.read_text())
        except yaml.YAMLError:
            previous = None
        if previous != resolved:
            raise InputError(f"{out}: holds a different sweep (its sweep.yaml differs); choose another --out")
    elif out.exists() and any(out.iterdir()):
        raise InputError(f"{out}: exists and is not a sweep directory; choose another --out")
    (out / "cases").mkdir(parents=True, exist_ok=True)
    if not marker.exists():
        atomic_write_text(marker, yaml.safe_dump(resolved, sort_keys=False))


def run_sweep(
    sweep: Sweep,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, int, int], None] | None = None,
    engine: Literal["serial", "pool", "dask"] | None = None,
) -> dict[str, dict[str, Any]]:
    """Run the sweep's pending cases into ``out``; returns one row per case.

    The engine is Dask when ``scheduler`` is given, else a process pool when ``workers > 1``,
    else serial in this process; ``engine`` forces one (``"pool"`` with one worker measures the
    pool's overhead). ``progress(done, failed, skipped, total)`` is called as cases finish."""
    if engine is None:
        engine = "dask" if scheduler is not None else "pool" if (workers or 1) > 1 else "serial"
    prepare_out(sweep, out)
    rows: dict[str, dict[str, Any]] = {}
    pending: list[Case] = []
    for case in sweep.cases:
        case_dir = out / "cases" / case.key
        if read_run_status(case_dir) == "ok":
            metrics = _case_metrics(case_dir)
            rows[case.key] = {"status": "ok", "flat": flatten(metrics), "error": None, "skipped": True}
            continue
        if case_dir.exists():  # interrupted or failed earlier: start the case afresh
            shutil.rmtree(case_dir)
        pending.append(case)
    skipped = len(rows)
    write_summary(out, sweep, rows)
    counts = {"done": 0, "failed": 0}
    total = len(sweep.cases)

    def record(case: Case, result: dict[str, Any]) -> None:
        case_dir = out / "cases" / case.key
        status = read_run_status(case_dir) if result["status"] == "ok" else "failed"
        flat = flatten(result.get("metrics") or _case_metrics(case_dir))
        rows[case.key] = {"status": status or "failed", "flat": flat,
                          "error": result.get("error") or _case_error(case_dir), "skipped": False,
                          "wall_time_s": result.get("wall_time_s")}
        counts["done" if status == "ok" else "failed"] += 1
        write_summary(out, sweep, rows)
        if progress is not None:
            progress(counts["done"], counts["failed"], skipped, total)

    if progress is not None:
        progress(0, 0, skipped, total)
    if not pending:
        return rows
    command = sweep.spec.command
    if engine == "dask":
        if scheduler is None:
            raise InputError("the dask engine needs a scheduler address")
        client = _dask_client(scheduler)
        try:
            from dask.distributed import as_completed

            client.run(warm_worker)
            futures = {client.submit(run_case, c.config, command, str(out / "cases" / c.key), pure=False): c
                       for c in pending}
            for future in as_completed(futures):
                record(futures[future], _future_result(future))
        finally:
            client.close()
    elif engine == "serial":
        for case in pending:
            record(case, run_case(case.config, command, str(out / "cases" / case.key)))
    else:
        import concurrent.futures as cf

        with _local_engine(workers or 1) as pool:
            futures = {pool.submit(run_case, c.config, command, str(out / "cases" / c.key)): c
                       for c in pending}
            for future in cf.as_completed(futures):
                record(futures[future], _future_result(future))
    return rows


def _future_result(future: Any) -> dict[str, Any]:
    try:
        return future.result()
    except BaseException as exc:
        return {"status": "failed", "metrics": {}, "error": f"worker failed: {type(exc).__name__}: {exc}"}


def read_summary(out: Path) -> dict[str, np.ndarray]:
    from fishexp.results import read_csv

    return read_csv(out / "summary.csv")


def numeric_values(values: Iterable[Any]) -> np.ndarray | None:
    try:
        return np.array([float(v) for v in values])
    except (TypeError, ValueError):
        return None
