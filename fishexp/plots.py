"""Figures drawn from the columns of the result files (plotting never computes the science).

Every ``*_figure`` function takes plain column dicts (as read back from the CSV files) and
returns a new :class:`matplotlib.figure.Figure`, so ``fishexp plot RUN_DIR`` redraws exactly
what a run drew; the ``draw_*`` functions draw on the Axes they are given (the results'
``.plot(ax)``). Figures are made without ``pyplot``: no backend is chosen and no global figure
state is touched, so a library user's backend stays theirs. matplotlib is imported lazily.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

Columns = Mapping[str, np.ndarray]


def _figure(figsize: tuple[float, float]) -> Any:
    from matplotlib.figure import Figure

    # Constrained layout: tight margins in a single draw (bbox_inches="tight" draws twice).
    return Figure(figsize=figsize, layout="constrained")


def _subplots(nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = (8, 4), **kw: Any) -> Any:
    fig = _figure(figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def save(fig: Any, path: Path) -> Path:
    """Save ``fig`` to ``path`` atomically (a PNG)."""
    import io

    from fishexp.rundir import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(path, buf.getvalue())
    return path


def simulation_figure(sim: Columns, title: str = "") -> Any:
    """Open-loop path, speed and yaw rate."""
    fig, axes = _subplots(1, 3, figsize=(13, 4))
    ax = axes[0]
    ax.plot(sim["X"], sim["Y"], lw=1.2)
    ax.plot(sim["X"][0], sim["Y"][0], "o", color="tab:red", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="path")
    ax.legend()
    speed = np.hypot(sim["vx"], sim["vy"])
    axes[1].plot(sim["t"], speed)
    axes[1].set(xlabel="t [s]", ylabel="speed [m/s]", title="speed")
    axes[2].plot(sim["t"], sim["omega"])
    axes[2].set(xlabel="t [s]", ylabel="yaw rate [rad/s]", title="yaw rate")
    for a in axes:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def pdf_surface_figure(xg: np.ndarray, yg: np.ndarray, density: np.ndarray) -> Any:
    """The target PDF as a 3-D surface (paper Fig. 5). ``density[i_y, i_x]``."""
    fig = _figure((8, 5))
    ax = fig.add_subplot(projection="3d")
    # At most ~80 facets per side, each drawn (rcount/ccount): matplotlib's own resampling of the
    # fine contour grid, antialiased, drew moire rings on the slopes.
    ix = np.unique(np.linspace(0, len(xg) - 1, min(len(xg), 81)).round().astype(int))
    iy = np.unique(np.linspace(0, len(yg) - 1, min(len(yg), 81)).round().astype(int))
    xg, yg, density = xg[ix], yg[iy], density[np.ix_(iy, ix)]  # (the grid's edges kept)
    gx, gy = np.meshgrid(xg, yg)
    ax.plot_surface(gx, gy, density, cmap="viridis", linewidth=0, antialiased=False,
                    rcount=len(yg), ccount=len(xg))
    ax.set(xlabel="X [m]", ylabel="Y [m]", zlabel="PDF [1/m^2]", title="target PDF")
    return fig


def _pdf_contours(ax: Any, xg: np.ndarray, yg: np.ndarray, density: np.ndarray) -> None:
    ax.contourf(xg, yg, density, levels=12, cmap="Greys", alpha=0.8)
    ax.set_xlim(xg[0], xg[-1])
    ax.set_ylim(yg[0], yg[-1])
    ax.set_aspect("equal")


Density = tuple[np.ndarray, np.ndarray, np.ndarray]  # xg, yg, density[i_y, i_x]


def draw_plan(ax: Any, plan: Columns, density: Density | None = None,
              ergodic_metric: float | None = None) -> Any:
    """The plan over the PDF contours, start and end marked (paper Fig. 6)."""
    if density is not None:
        _pdf_contours(ax, *density)
    ax.plot(plan["X"], plan["Y"], color="tab:red", lw=1.5, label="plan")
    ax.plot(plan["X"][0], plan["Y"][0], "s", color="tab:green", ms=8, label="start")
    ax.plot(plan["X"][-1], plan["Y"][-1], "^", color="tab:blue", ms=8, label="end")
    title = "ergodic plan"
    if ergodic_metric is not None:
        title += f" (E = {ergodic_metric:.4g})"
    ax.set(xlabel="X [m]", ylabel="Y [m]", title=title)
    _legend_beside(ax)
    return ax


def _legend_beside(ax: Any) -> None:
    """The legend right of the (square, equal-aspect) axes: inside, it hid the start marker or
    the path in a corner."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=9)


def _show_all(ax: Any, *paths: tuple[np.ndarray, np.ndarray]) -> None:
    """Widen the domain's limits to every path (a closed loop may leave the tank)."""
    x = np.concatenate([np.asarray(p[0], float) for p in paths])
    y = np.concatenate([np.asarray(p[1], float) for p in paths])
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    pad = 0.03 * max(x1 - x0, y1 - y0)
    if np.nanmin(x) < x0 or np.nanmax(x) > x1:
        ax.set_xlim(min(x0, np.nanmin(x) - pad), max(x1, np.nanmax(x) + pad))
    if np.nanmin(y) < y0 or np.nanmax(y) > y1:
        ax.set_ylim(min(y0, np.nanmin(y) - pad), max(y1, np.nanmax(y) + pad))


def draw_tracking(ax: Any, plan: Columns | None, track: Columns, density: Density | None = None) -> Any:
    """Planned (else the reference) versus closed-loop path over the PDF, starts marked (paper
    Fig. 7)."""
    if density is not None:
        _pdf_contours(ax, *density)
    X, Y = (plan["X"], plan["Y"]) if plan is not None else (track["X_ref"], track["Y_ref"])
    ax.plot(X, Y, color="tab:red", lw=1.5, label="plan")
    if plan is not None and len(plan["t"]) and track["t"][-1] > plan["t"][-1]:
        # Past T the reference is the plan's continuation (SPEC §5): what the fish then tracks.
        past = track["t"] >= plan["t"][-1]
        ax.plot(track["X_ref"][past], track["Y_ref"][past], "--", color="tab:orange", lw=1.2,
                label="reference past T")
    ax.plot(track["X"], track["Y"], ":", color="tab:blue", lw=1.8, label="closed loop")
    ax.plot(X[0], Y[0], "s", color="tab:green", ms=8, label="plan start")
    ax.plot(track["X"][0], track["Y"][0], "o", color="tab:red", ms=7, label="fish start")
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="trajectory tracking")
    _show_all(ax, (X, Y), (track["X"], track["Y"]), (track["X_ref"], track["Y_ref"]))
    _legend_beside(ax)
    return ax


def plan_over_pdf_figure(plan: Columns, xg: np.ndarray, yg: np.ndarray, density: np.ndarray,
                         ergodic_metric: float | None = None) -> Any:
    """The plan over the PDF contours (paper Fig. 6)."""
    fig, ax = _subplots(figsize=(10, 4))
    draw_plan(ax, plan, (xg, yg, density), ergodic_metric)
    return fig


def tracking_figure(plan: Columns, track: Columns, xg: np.ndarray, yg: np.ndarray,
                    density: np.ndarray) -> Any:
    """Planned versus closed-loop path over the PDF (paper Fig. 7)."""
    fig, ax = _subplots(figsize=(10, 4))
    draw_tracking(ax, plan, track, (xg, yg, density))
    return fig


def inputs_figure(cols: Columns, bounds: Mapping[str, Sequence[float]], title: str,
                  step: bool = False) -> Any:
    """Both parametrisations of the inputs over time with their box bounds.

    ``bounds`` maps column names (``alpha0``, ``alpha_a``, ``u1``, ``u2``) to ``(lo, hi)``."""
    fig, axes = _subplots(2, 2, figsize=(12, 6), sharex=True)
    labels = {"alpha0": "alpha0 [deg]", "alpha_a": "alpha_a [deg]", "u1": "u1", "u2": "u2"}
    for ax, name in zip(axes.ravel(), ("alpha0", "alpha_a", "u1", "u2"), strict=True):
        scale = 180 / np.pi if name.startswith("alpha") else 1.0
        kw = {"where": "post"} if step else {}
        (ax.step if step else ax.plot)(cols["t"], cols[name] * scale, **kw)
        if name in bounds:
            for b in bounds[name]:
                ax.axhline(b * scale, color="tab:red", ls="--", lw=0.8)
        ax.set(ylabel=labels[name])
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set(xlabel="t [s]")
    fig.suptitle(title)
    return fig


def rates_figure(cols: Columns, names: Sequence[str], bounds: Mapping[str, Sequence[float]],
                 title: str) -> Any:
    """Input rates over time with their limits."""
    fig, axes = _subplots(len(names), 1, figsize=(10, 2.5 * len(names)), sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        ax.step(cols["t"], cols[name], where="post")
        for b in bounds.get(name, ()):
            ax.axhline(b, color="tab:red", ls="--", lw=0.8)
        ax.set(ylabel=name)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set(xlabel="t [s]")
    fig.suptitle(title)
    return fig


def convergence_figure(iterations: Columns) -> Any:
    """Objective and ergodic metric per planner iteration."""
    fig, ax = _subplots(figsize=(7, 4))
    it = iterations["iteration"]
    ax.semilogy(it, iterations["objective"], "o-", ms=3, label="objective J")
    ax.semilogy(it, iterations["ergodic_metric"], "s-", ms=3, label="ergodic metric E")
    ax.set(xlabel="iteration", title="planner convergence")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return fig


def errors_figure(track: Columns, t_end: float | None = None) -> Any:
    """Position and heading errors over time, and the position error on a log scale (the
    convergence); ``t_end`` (the plan's T) is marked when the run goes past it."""
    fig, axes = _subplots(3, 1, figsize=(10, 7), sharex=True)
    t = track["t"]
    pos = np.hypot(track["e_X"], track["e_Y"])
    axes[0].plot(t, track["e_X"], label="e_X")
    axes[0].plot(t, track["e_Y"], label="e_Y")
    axes[0].plot(t, pos, "k", lw=1, label="|e_pos|")
    axes[0].set(ylabel="position error [m]")
    axes[0].legend()
    axes[1].plot(t, track["e_psi"])
    axes[1].set(ylabel="heading error [rad]")
    axes[2].semilogy(t, np.maximum(pos, 1e-6), "k", lw=1)
    axes[2].set(xlabel="t [s]", ylabel="|e_pos| [m] (log)")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        if t_end is not None and t[-1] > t_end + 1e-9:
            ax.axvline(t_end, color="0.5", ls="--", lw=1)
    fig.suptitle("tracking errors")
    return fig


def estimates_figure(track: Columns, names: Sequence[str], plant_k_moment: Any = None) -> Any:
    """The offset-free NMPC's estimates (the ``names`` columns of track.csv, ``*_est``) over time;
    with ``plant_k_moment(alpha0)`` the plant's ``K_m`` at the applied bias is drawn beside the
    estimated one (``k_moment_eff_est``)."""
    fig, axes = _subplots(len(names), 1, figsize=(10, 1.9 * len(names) + 0.8), sharex=True, squeeze=False)
    t = track["t"]
    for ax, name in zip(axes[:, 0], names, strict=True):
        ax.plot(t, track[name], lw=1.2, label="estimate")
        if name == "k_moment_eff_est" and plant_k_moment is not None:
            ax.plot(t, plant_k_moment(np.asarray(track["alpha0"])), "k--", lw=0.8,
                    label="plant K_m(|alpha0|)")
            ax.legend(fontsize=8)
        ax.set(ylabel=name.removesuffix("_est"))
        ax.grid(alpha=0.3)
    axes[-1, 0].set(xlabel="t [s]")
    fig.suptitle("offset-free NMPC: estimated plant mismatch")
    return fig


def solve_time_figure(solver: Columns, period: float | None = None) -> Any:
    """NMPC solve time per control step, and the control ``period`` [s] it must stay under (log
    scale: a period 100x the solve would flatten the solve times on a linear one)."""
    fig, ax = _subplots(figsize=(8, 3.5))
    ax.semilogy(solver["t"], np.maximum(np.asarray(solver["solve_time_s"]) * 1e3, 1e-3), ".-", ms=3,
                label="solve time")
    if period is not None:
        ax.axhline(period * 1e3, color="tab:red", ls="--", lw=1, label=f"control period {period:g} s")
        ax.legend(fontsize=8)
    ax.set(xlabel="t [s]", ylabel="solve time [ms] (log)", title="NMPC solve time per step")
    ax.grid(alpha=0.3, which="both")
    return fig


def sweep_figure(metric: str, xlabel: str, series: Mapping[str, tuple[Sequence[Any], Sequence[float]]],
                 categorical: bool = False, ylabel: str | None = None) -> Any:
    """One metric against the first swept key, a line per value of the other keys (markers
    only for a categorical key: nothing lies between ``ipopt`` and ``fatrop``)."""
    fig, ax = _subplots(figsize=(7, 4))
    for label, (x, y) in series.items():
        xs = range(len(x)) if categorical else x
        ax.plot(list(xs), y, "o" if categorical else "o-", label=label or None)
        if categorical:
            ax.set_xticks(list(xs), [str(v) for v in x])
    ax.set(xlabel=xlabel, ylabel=ylabel or metric, title=metric)
    ax.grid(alpha=0.3)
    # A legend of many lines (e.g. 12 seeds) would squeeze the axes to nothing: beside the axes
    # in columns up to 24 lines, none beyond (the summary table names them).
    if any(series) and len(series) <= 6:
        ax.legend(fontsize=8)
    elif any(series) and len(series) <= 24:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  ncol=1 + (len(series) - 1) // 12, frameon=False)
    return fig


def draw_exploration(ax: Any, explore: Columns, maps: Mapping[str, np.ndarray],
                     metrics: Mapping[str, Any]) -> Any:
    """The exploration's path over the true field (:mod:`fishexp.explore_plots`)."""
    from fishexp.explore_plots import draw_exploration as draw

    return draw(ax, explore, maps, metrics)
