"""Sweep files: a base spec plus a grid (cartesian product) and/or zipped lists of overrides of
stable keys, optionally repeated with seeds spawned from ``numpy.random.SeedSequence``. Every case
is validated before anything runs; a case is identified by a hash of its resolved config."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import ConfigDict, Field, ValidationError, field_validator

from fishexp.config import format_errors, read_yaml, set_dotted, validate_data
from fishexp.config.base import NoBoolAsNumber
from fishexp.config.loading import SPEC_SECTIONS, is_sweep_file
from fishexp.errors import InputError

Command = Literal["plan", "track", "run", "explore"]


class SweepSpec(NoBoolAsNumber):
    """A sweep file."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True, allow_inf_nan=False)

    name: str = Field("sweep", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", description="sweep name")
    base: str = Field(description="base spec, relative to the sweep file")
    command: Command = Field("run", description="what each case runs")
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="cartesian product over keys")
    zip_: dict[str, list[Any]] = Field(default_factory=dict, alias="zip",
                                       description="keys varied together (equal lengths)")
    repeats: int = Field(1, ge=1, description="repeats per case, seeds from SeedSequence(seed).spawn")
    cases_digest: str | None = Field(None, description="what fishexp writes into a sweep directory's "
                                     "sweep.yaml (a hash of its cases); ignored in a sweep file")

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
        data = self.spec.model_dump(by_alias=True, exclude={"cases_digest"})
        data["base"] = str(self.base_path)
        return data


def load_sweep(path: Path | str) -> Sweep:
    """Read and validate a sweep file and every one of its cases (InputError otherwise)."""
    path = Path(path)
    data, lines = read_yaml(path)
    if not is_sweep_file(data) and set(data) & SPEC_SECTIONS:
        raise InputError(f"{path}: an experiment spec, not a sweep file (a sweep names its base spec, "
                         "then grid / zip / repeats: README 'Sweeps')")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise InputError(format_errors(exc, str(path), data, lines)) from None
    both = [k for k in spec.zip_ if k in spec.grid]
    if both:  # (the product of the two failed later with "columns of unequal length", exit 1)
        raise InputError([f"{path}:{lines.get(('zip', k), 1)}: zip.{k}: also a key of grid (vary a key "
                          "in one of them)" for k in both])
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
                resolved = validate_data(case_data, str(base_path), base_lines, base_path.parent,
                                         command=spec.command).resolved()
            except InputError as exc:
                for problem in exc.problems:
                    bad_key = problem.split(": ")[1] if problem.count(": ") >= 2 else ""
                    owner = "grid" if bad_key in spec.grid else "zip" if bad_key in spec.zip_ else None
                    if owner is not None:
                        section = owner
                        line = lines.get((section, bad_key), 1)
                        message = problem.split(": ", 2)[2]
                        problems.append(
                            f"{path}:{line}: {section}.{bad_key}: case {index} ({where}): {message}")
                    else:
                        problems.append(f"{path}: case {index} ({where}): {problem}")
                continue
            cases.append(Case(index, overrides, resolved))
    problems += _repeated_cases(cases, spec, path, lines)
    if problems:
        raise InputError(problems)
    return Sweep(spec, path, base_path, cases)


def _repeated_cases(cases: list[Case], spec: SweepSpec, path: Path, lines: dict[Any, int]) -> list[str]:
    """Cases that are the same run as an earlier one (a value repeated in a list, or two values
    that resolve alike): two workers raced into one case directory and the summary listed it
    twice. Reported at the list that repeats a value, else at the first swept key."""
    first: dict[str, Case] = {}
    found = []
    for case in cases:
        if case.key not in first:
            first[case.key] = case
            continue
        earlier = first[case.key]
        # The key whose values differ between the two (4 and 4.0), else the list repeating a
        # value, else the first swept key.
        owner = {k: "grid" for k in spec.grid} | {k: "zip" for k in spec.zip_}
        differing = [k for k in owner if case.overrides.get(k) != earlier.overrides.get(k)
                     or type(case.overrides.get(k)) is not type(earlier.overrides.get(k))]
        lists = spec.grid | spec.zip_
        repeating = [k for k, v in lists.items() if len({repr(x) for x in v}) < len(v)]
        key = (differing or repeating or list(owner))[0]
        section = owner[key]
        found.append(f"{path}:{lines.get((section, key), 1)}: {section}.{key}: case {case.index} "
                     f"({_where(case)}) is the same run as case {earlier.index} ({_where(earlier)})")
    return found


def _where(case: Case) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in case.overrides.items())


