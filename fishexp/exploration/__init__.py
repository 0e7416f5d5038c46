"""Online exploration of an unknown scalar field (SPEC §10, issue 12). Pure computation, no I/O.

Modules, one job each: :mod:`.field` (true field, sensor), :mod:`.gp` (GP estimate),
:mod:`.target` (target density), :mod:`.paths` (timed paths), :mod:`.kinematics` and
:mod:`.lawnmower` (the baselines' references), :mod:`.strategies` (ergodic, static, lawnmower,
greedy), :mod:`.loop` (the simulation loop), :mod:`.metrics`, :mod:`.adapters` (the only place
that calls :mod:`fishexp.planning` and :mod:`fishexp.tracking`).
"""

from __future__ import annotations

from fishexp.exploration.loop import ExplorationOptions, ExploreOptions, ExploreSolution, explore

__all__ = ["ExplorationOptions", "ExploreOptions", "ExploreSolution", "explore"]
