"""Figures of an exploration run (SPEC §10), drawn from its files (``explore.csv``,
``readings.csv``, ``replans.csv``, ``maps.npz`` and ``metrics.json``), as :mod:`fishexp.plots`
draws the others: plain column dicts in, a new :class:`matplotlib.figure.Figure` out, no pyplot."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fishexp.plots import _subplots

Columns = Mapping[str, np.ndarray]

#: The field's values are in the user's units (SPEC §10: a temperature, e.g. degC).
FIELD_LABEL = "field [field units]"


def _extent(maps: Mapping[str, np.ndarray]) -> tuple[float, float, float, float]:
    x, y = maps["x"], maps["y"]
    return (float(x[0]), float(x[-1]), float(y[0]), float(y[-1]))


def _image(ax: Any, values: np.ndarray, maps: Mapping[str, np.ndarray], cmap: str = "inferno",
           **kw: Any) -> Any:
    im = ax.imshow(values, extent=_extent(maps), origin="lower", cmap=cmap, aspect="equal",
                   interpolation="bilinear", **kw)
    ax.set(xlabel="X [m]", ylabel="Y [m]")
    return im


def _hotspots(ax: Any, metrics: Mapping[str, Any], est: tuple[float, float] | None) -> None:
    ax.plot(metrics["true_argmax_X"], metrics["true_argmax_Y"], "*", color="cyan", ms=13, mec="k",
            label="true hotspot")
    if est is not None:
        ax.plot(est[0], est[1], "X", color="lime", ms=9, mec="k", label="estimated")


def draw_exploration(ax: Any, explore: Columns, maps: Mapping[str, np.ndarray],
                     metrics: Mapping[str, Any]) -> Any:
    """The path over the true field, the start, the true and the final estimated hotspot."""
    im = _image(ax, maps["truth"], maps)
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label=FIELD_LABEL)
    ax.plot(explore["X"], explore["Y"], color="white", lw=0.9, label="fish")
    ax.plot(explore["X"][0], explore["Y"][0], "s", color="tab:green", ms=7, label="start")
    mean = maps["mean"][-1]
    j, i = np.unravel_index(int(np.argmax(mean)), mean.shape)
    _hotspots(ax, metrics, (float(maps["x"][i]), float(maps["y"][j])))
    t = metrics.get("time_to_localize_s")
    ax.set_title(f"path over the true field (localised at {t:.0f} s)" if t is not None
                 else "path over the true field (not localised)")
    ax.legend(loc="upper left", fontsize=7)
    return ax


def path_figure(explore: Columns, maps: Mapping[str, np.ndarray], metrics: Mapping[str, Any]) -> Any:
    fig, ax = _subplots(figsize=(10, 4))
    draw_exploration(ax, explore, maps, metrics)
    return fig


def snapshot_indices(n: int, count: int = 3) -> list[int]:
    """Which of ``n`` map snapshots (replans and the end) a figure shows: spread, the last included."""
    return sorted({round(v) for v in np.linspace(min(1, n - 1), n - 1, count)})


def snapshots_figure(maps: Mapping[str, np.ndarray], readings: Columns, replans: Columns,
                     metrics: Mapping[str, Any]) -> Any:
    """The truth beside the estimate (mean) and the target density at a few replan times, with the
    readings taken so far."""
    idx = snapshot_indices(len(maps["t"]))
    fig, axes = _subplots(len(idx) + 1, 2, figsize=(12, 2.3 * (len(idx) + 1) + 0.6), squeeze=False)
    lo, hi = float(np.min(maps["truth"])), float(np.max(maps["truth"]))
    bar = {"shrink": 0.85, "pad": 0.02}
    im = _image(axes[0, 0], maps["truth"], maps, vmin=lo, vmax=hi)
    fig.colorbar(im, ax=axes[0, 0], label=FIELD_LABEL, **bar)
    _hotspots(axes[0, 0], metrics, None)
    axes[0, 0].set_title("truth", fontsize=9)
    im = _image(axes[0, 1], maps["std"][idx[-1]], maps, cmap="viridis")
    fig.colorbar(im, ax=axes[0, 1], label="std [field units]", **bar)
    axes[0, 1].set_title(f"posterior std at t = {maps['t'][idx[-1]]:.0f} s", fontsize=9)
    for row, k in enumerate(idx, start=1):
        t = float(maps["t"][k])
        # The readings this estimate was fitted on (the one taken at t goes into the next).
        sel = np.arange(readings["t"].size) < int(replans["readings"][k])
        im = _image(axes[row, 0], maps["mean"][k], maps, vmin=lo, vmax=hi)
        fig.colorbar(im, ax=axes[row, 0], label="estimate [field units]", **bar)
        axes[row, 0].plot(readings["X"][sel], readings["Y"][sel], ".", color="white", ms=1.5)
        est = (float(replans["argmax_X"][k]), float(replans["argmax_Y"][k]))
        _hotspots(axes[row, 0], metrics, est)
        axes[row, 0].set_title(f"estimate at t = {t:.0f} s ({int(sel.sum())} readings)", fontsize=9)
        im = _image(axes[row, 1], maps["target"][k], maps, cmap="Greens")
        fig.colorbar(im, ax=axes[row, 1], label="density [1/m^2]", **bar)
        axes[row, 1].set_title(f"target density at t = {t:.0f} s", fontsize=9)
    return fig


def errors_figure(replans: Columns, metrics: Mapping[str, Any], localize_radius: float) -> Any:
    """Hotspot error and map RMSE at each replan time, the localisation radius and time marked."""
    fig, axes = _subplots(2, 1, figsize=(10, 5.5), sharex=True)
    t = replans["t"]
    axes[0].semilogy(t, np.maximum(replans["hotspot_error_m"], 1e-4), "o-", ms=3)
    axes[0].axhline(localize_radius, color="tab:red", ls="--", lw=1, label="localize_radius")
    axes[0].set(ylabel="hotspot error [m]")
    axes[1].plot(t, replans["map_rmse"], "o-", ms=3, color="tab:purple")
    axes[1].set(xlabel="t [s]", ylabel="map RMSE [field units]")
    tl = metrics.get("time_to_localize_s")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        if tl is not None:
            ax.axvline(tl, color="tab:green", ls=":", lw=1.2, label="localised")
    axes[0].legend(fontsize=8)
    fig.suptitle("exploration errors against time")
    return fig
