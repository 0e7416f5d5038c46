"""``figures/explore.gif``: the exploration as an animation, drawn from ``explore.csv``,
``readings.csv`` and ``maps.npz`` with the Pillow writer of :mod:`fishexp.report.animation`.

The estimate's mean (changing at each replan) under the true field's contours, the readings
taken so far, the path behind the fish and the fish itself (its heading, tail bias and
amplitude). The background (the axes) is drawn once; each frame blits the estimate and what
lies over it onto it. A small frame and at most :data:`MAX_FRAMES` frames keep the file small.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fishexp.report.animation import DPI, fish_artists, frame_indices, place_fish, write_gif

MAX_FRAMES = 80

Columns = Mapping[str, np.ndarray]


def write_explore_animation(path: Path, explore: Columns, readings: Columns,
                            maps: Mapping[str, np.ndarray], metrics: Mapping[str, Any]) -> Path:
    """Draw the animation into ``path`` (through a temporary file and a rename)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x, y = maps["x"], maps["y"]
    L1, L2 = float(x[-1]), float(y[-1])
    fig = Figure(figsize=(6.4, max(2.4, 6.4 * L2 / L1 + 0.6)), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    lo, hi = float(np.min(maps["truth"])), float(np.max(maps["truth"]))
    image = ax.imshow(maps["mean"][0], extent=(x[0], x[-1], y[0], y[-1]), origin="lower", cmap="inferno",
                      vmin=lo, vmax=hi, aspect="equal", interpolation="bilinear")
    contours = ax.contour(x, y, maps["truth"], levels=6, colors="cyan", linewidths=0.6, alpha=0.7)
    star, = ax.plot([float(metrics["true_argmax_X"])], [float(metrics["true_argmax_Y"])], "*", color="cyan",
                    ms=11, mec="k")
    behind, = ax.plot([], [], "-", color="white", lw=1.0)
    dots, = ax.plot([], [], ".", color="lime", ms=2)
    size = 0.035 * math.hypot(L1, L2)
    fish = fish_artists(ax)
    stamp = ax.text(0.01, 0.98, "", transform=ax.transAxes, va="top", fontsize=9, color="white")
    ax.set(xlim=(0, L1), ylim=(0, L2), xlabel="X [m]", ylabel="Y [m]",
           title="estimate (colour) under the truth (contours)")
    t = explore["t"]
    frames = frame_indices(len(t), MAX_FRAMES)
    t_maps = np.asarray(maps["t"])

    def update(k: int) -> None:
        tk = t[k]
        snap = int(np.searchsorted(t_maps, tk + 1e-9, side="right") - 1)
        image.set_data(maps["mean"][max(snap, 0)])
        behind.set_data(explore["X"][: k + 1], explore["Y"][: k + 1])
        sel = readings["t"] <= tk + 1e-9
        dots.set_data(readings["X"][sel], readings["Y"][sel])
        place_fish(fish, explore, k, size)
        stamp.set_text(f"t = {tk:.0f} s, {int(sel.sum())} readings")

    body, sweep, tail = fish
    # The image covers the axes and is redrawn every frame: the truth's contours and star must be
    # redrawn over it (in the static background they would be painted over).
    artists = [image, contours, star, behind, dots, sweep, body, tail, stamp]
    return write_gif(fig, path, artists, frames, update)
