"""``figures/tracking.gif``: the closed loop as an animation, drawn from ``plan.csv`` and
``track.csv`` with matplotlib's animation writer for Pillow.

The fish is an oriented marker with its tail: the bias ``alpha0`` as the tail's direction and
the amplitude ``alpha_a`` as the wedge it sweeps; the plan ahead is dashed, the path behind
solid, over the target PDF. The static background is drawn once and each frame only blits the
moving artists onto it (:class:`BlitPillowWriter`): a full redraw per frame, as
``Animation.save`` does, costs ten times more. A small frame (80 dpi) and at most
:data:`MAX_FRAMES` frames keep the file well under a few MB.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

Columns = Mapping[str, np.ndarray]

MAX_FRAMES = 60
FPS = 10
DPI = 80


def _fish_shapes(x: float, y: float, psi: float, a0: float, aa: float, size: float) -> tuple[Any, ...]:
    """Body triangle, tail line and tail-sweep wedge of a fish of length ``size`` at a pose."""
    c, s = math.cos(psi), math.sin(psi)
    nose = (x + 0.6 * size * c, y + 0.6 * size * s)
    left = (x - 0.4 * size * c - 0.18 * size * s, y - 0.4 * size * s + 0.18 * size * c)
    right = (x - 0.4 * size * c + 0.18 * size * s, y - 0.4 * size * s - 0.18 * size * c)
    joint = (x - 0.4 * size * c, y - 0.4 * size * s)
    tail_len = 0.6 * size
    back = psi + math.pi + a0  # the tail points backwards, turned by the bias

    def tip(angle: float) -> tuple[float, float]:
        return joint[0] + tail_len * math.cos(angle), joint[1] + tail_len * math.sin(angle)

    wedge = [joint, *(tip(back + f * aa) for f in np.linspace(-1.0, 1.0, 9)), joint]
    return [nose, left, right], [joint, tip(back)], wedge


def fish_artists(ax: Any) -> tuple[Any, Any, Any]:
    """The fish marker's artists on ``ax``, empty until :func:`place_fish` fills them: the body
    triangle, the tail's swept wedge (its amplitude) and the tail line (its bias)."""
    from matplotlib.patches import Polygon

    body = Polygon(np.zeros((3, 2)), closed=True, color="tab:orange", zorder=5)
    sweep = Polygon(np.zeros((3, 2)), closed=True, color="tab:orange", alpha=0.35, zorder=4)
    ax.add_patch(body)
    ax.add_patch(sweep)
    tail, = ax.plot([], [], color="tab:orange", lw=2.0, zorder=5)
    return body, sweep, tail


def place_fish(artists: tuple[Any, Any, Any], data: Mapping[str, np.ndarray], k: int, size: float) -> None:
    """Move the fish marker of :func:`fish_artists` to sample ``k`` of ``data`` (columns ``X``,
    ``Y``, ``psi``, ``alpha0``, ``alpha_a``)."""
    body, sweep, tail = artists
    tri, line, wedge = _fish_shapes(data["X"][k], data["Y"][k], data["psi"][k],
                                    data["alpha0"][k], data["alpha_a"][k], size)
    body.set_xy(tri)
    sweep.set_xy(wedge)
    tail.set_data(*zip(*line, strict=True))


def frame_indices(n: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` sample indices spread evenly over ``n`` samples, first and last kept."""
    return np.unique(np.linspace(0, n - 1, min(max_frames, n)).round().astype(int))


def _blit_writer() -> Any:
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class BlitPillowWriter(PillowWriter):
        """A Pillow GIF writer that grabs each frame by blitting the given artists onto a
        background rendered once, instead of redrawing the whole figure."""

        _frames: list[Any]

        def setup_blit(self, artists: list[Any]) -> None:
            canvas: Any = self.fig.canvas  # an Agg canvas (FigureCanvasAgg)
            for a in artists:
                a.set_visible(False)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
            for a in artists:
                a.set_visible(True)
            self._artists = artists

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            canvas: Any = self.fig.canvas
            canvas.restore_region(self._background)
            for a in self._artists:
                a.axes.draw_artist(a)
            w, h = canvas.get_width_height()
            self._frames.append(Image.frombuffer("RGBA", (w, h), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
                                .convert("RGB"))

    return BlitPillowWriter


def write_tracking_animation(path: Path, plan: Columns | None, track: Columns,
                             density: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                             domain: tuple[float, float]) -> Path:
    """Draw the animation into ``path`` (written through a temporary file and a rename)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    L1, L2 = domain
    fig = Figure(figsize=(6.4, max(2.4, 6.4 * L2 / L1 + 0.5)), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    if density is not None:
        xg, yg, dens = density
        ax.imshow(dens, extent=(xg[0], xg[-1], yg[0], yg[-1]), origin="lower", cmap="Greys",
                  alpha=0.6, aspect="equal", interpolation="bilinear")
    t = track["t"]
    ref_x, ref_y = (plan["X"], plan["Y"]) if plan is not None else (track["X_ref"], track["Y_ref"])
    ref_t = plan["t"] if plan is not None else t
    ax.plot(ref_x, ref_y, color="tab:red", lw=0.8, alpha=0.3)
    ahead, = ax.plot([], [], "--", color="tab:red", lw=1.4, label="plan ahead")
    behind, = ax.plot([], [], "-", color="tab:blue", lw=1.4, label="closed loop")
    size = 0.035 * math.hypot(L1, L2)
    fish = fish_artists(ax)
    stamp = ax.text(0.01, 0.98, "", transform=ax.transAxes, va="top", fontsize=9)
    ax.set(xlim=(0, L1), ylim=(0, L2), xlabel="X [m]", ylabel="Y [m]")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    frames = frame_indices(len(t), MAX_FRAMES)
    lookahead = 0.2 * (ref_t[-1] - ref_t[0])

    def update(k: int) -> None:
        tk = t[k]
        behind.set_data(track["X"][: k + 1], track["Y"][: k + 1])
        sel = (ref_t >= tk) & (ref_t <= tk + lookahead)
        ahead.set_data(ref_x[sel], ref_y[sel])
        place_fish(fish, track, k, size)
        stamp.set_text(f"t = {tk:.1f} s")

    body, sweep, tail = fish
    return write_gif(fig, path, [behind, ahead, sweep, body, tail, stamp], frames, update)


def write_gif(fig: Any, path: Path, artists: list[Any], frames: Any,
              update: Any) -> Path:
    """Draw ``fig`` once, then blit ``artists`` after ``update(k)`` for each frame ``k`` into a
    GIF at ``path``, written to a temporary file and renamed (never a half-written GIF)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".gif")
    os.close(fd)
    writer = _blit_writer()(fps=FPS)
    try:
        writer.setup(fig, tmp, dpi=DPI)
        writer.setup_blit(artists)
        for k in frames:
            update(int(k))
            writer.grab_frame()
        writer.finish()
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
