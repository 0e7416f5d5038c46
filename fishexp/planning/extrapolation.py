"""Pattern moves (Hooke and Jeeves) for a crawling PTO descent (``PtoOptions.extrapolate_every``).

Why: on long horizons the polish at all ``K`` harmonics crawls. On mixture.yaml's coarse polish
grid, from the default plan, most iterations are full Newton steps that each lower J by ~0.04%,
and consecutive steps point the same way. So every ``m`` iterations the descent also tries the
displacement of those ``m`` iterations once more, doubled while J keeps falling: a pattern move.
The move is projected like the descent's trial plans (the LQR feedback of the last
linearisation; with newton, inputs and rates saturated), so the iterate stays a trajectory of the
dynamics inside its boxes, and it is kept only when it lowers J. It is not an iteration: the
history keeps its length, and its last record takes the moved plan's values.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from fishexp.planning.options import PtoOptions
from fishexp.planning.problem import ObjectiveParts


class Projector(Protocol):
    """What a pattern move needs of PTO's context."""

    @property
    def options(self) -> PtoOptions: ...

    def trial(
        self, alpha: np.ndarray, mu: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, ObjectiveParts] | None: ...


class Moving(Protocol):
    """What :func:`move_run` reads and sets of a PTO descent (``pto._Run``)."""

    @property
    def ctx(self) -> Projector: ...

    z: np.ndarray
    w: np.ndarray
    parts: ObjectiveParts
    history: list[dict[str, float]]
    done: str | None
    gains: np.ndarray | None  # the last iteration's LQR gains
    anchor: tuple[np.ndarray, np.ndarray, int]  # plan and history length at the last move


def move_run(run: Moving) -> bool:
    """A pattern move of ``run`` when ``extrapolate_every`` iterations have passed since the
    last (its plan and anchor updated in place); whether the plan moved."""
    every = run.ctx.options.extrapolate_every
    z0, w0, n0 = run.anchor
    if not every or run.done is not None or run.gains is None or len(run.history) - n0 < every:
        return False
    moved = pattern_move(run.ctx, run.z, run.w, run.parts, z0, w0, run.gains,
                         run.ctx.options.extrapolate_tries)
    if moved is not None:
        run.z, run.w, run.parts = moved
    run.anchor = (run.z, run.w, len(run.history))
    return moved is not None


def pattern_move(
    ctx: Projector, z: np.ndarray, w: np.ndarray, parts: ObjectiveParts,
    z_from: np.ndarray, w_from: np.ndarray, K: np.ndarray, tries: int,
) -> tuple[np.ndarray, np.ndarray, ObjectiveParts] | None:
    """The plan ``(z, w)`` moved on by ``beta`` times its displacement since ``(z_from, w_from)``,
    projected with the gains ``K``: ``beta = 1, 2, 4, ...`` (at most ``tries`` projections) while
    J keeps falling; ``None`` when even ``beta = 1`` does not lower J."""
    dz, dw = z - z_from, w - w_from
    best: tuple[np.ndarray, np.ndarray, ObjectiveParts] | None = None
    beta = 1.0
    for _ in range(tries):
        t = ctx.trial(z + beta * dz, w + beta * dw, K)
        if t is None or not t[2].objective < (parts if best is None else best[2]).objective:
            break
        best, beta = t, 2.0 * beta
    return best
