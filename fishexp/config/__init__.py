"""Experiment specs: Pydantic models of every stable key (SPEC §6), the one home of every default
and validation rule, and their YAML loading.

Specs are plain YAML mappings, read with safe-loader semantics only (no python tags) and with
duplicate keys refused. Validation problems come out one per line as ``FILE:LINE: key.path:
message``: line numbers are recovered from the YAML node tree. Keys ending in ``_deg`` are in
degrees.
"""

from __future__ import annotations

from fishexp.config.errors import format_errors
from fishexp.config.experiment import ExperimentSpec
from fishexp.config.grids import load_grid
from fishexp.config.loading import dump_spec, load_spec, validate_data
from fishexp.config.overrides import apply_overrides, set_dotted
from fishexp.config.physics import (
    ConstraintsSpec,
    DomainSpec,
    GaussianSpec,
    GridSpec,
    MixtureSpec,
    ModelSpec,
    ParamsSpec,
    UniformSpec,
)
from fishexp.config.plan import InitialStateSpec, PlanSpec
from fishexp.config.track import TrackSpec
from fishexp.config.yamlio import read_yaml

__all__ = [
    "ConstraintsSpec",
    "DomainSpec",
    "ExperimentSpec",
    "GaussianSpec",
    "GridSpec",
    "InitialStateSpec",
    "MixtureSpec",
    "ModelSpec",
    "ParamsSpec",
    "PlanSpec",
    "TrackSpec",
    "UniformSpec",
    "apply_overrides",
    "dump_spec",
    "format_errors",
    "load_grid",
    "load_spec",
    "read_yaml",
    "set_dotted",
    "validate_data",
]
