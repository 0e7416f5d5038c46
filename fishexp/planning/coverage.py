"""Coverage patterns over the target density: the geometry of the PDF-shaped initial guesses.

Heading laws that :mod:`fishexp.planning.rollout` closes through the planner's dynamics:

``smc_heading``
    Spectral multiscale coverage (Mathew & Mezic 2011): steer along ``-B(x)``,
    ``B = sum_k Lambda_k S_k(t) grad F_k(x)`` with ``S_k(t)`` the running coverage deficit
    ``sum_{j <= i} (F_k(x_j) - phi_k)``. It covers any density (mixtures too) and needs only
    ``phi``.
``pursuit_heading``
    Pure pursuit of a polyline: a ``spiral_path`` or a density-adapted lawnmower
    (``sweep_path``) over the density's support (mean and principal axes of the density
    reconstructed from ``phi``), sized so that the pattern is as long as what the fish swims in
    ``T`` at cruise speed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np

from fishexp.planning.problem import PlanProblem

Heading = Callable[[int, np.ndarray], float]


# --------------------------------------------------------------------------- the density
def density_grid(problem: PlanProblem, n: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The target density reconstructed from ``phi`` (truncated cosine series, clipped at 0) on an
    ``n x n`` cell-centred grid: ``(x (n,), y (n,), rho (n, n) indexed [ix, iy])``, sum 1."""
    L1, L2 = problem.domain
    k = np.arange(problem.basis.K + 1)
    x = (np.arange(n) + 0.5) * L1 / n
    y = (np.arange(n) + 0.5) * L2 / n
    cx = np.cos(np.pi * np.outer(x, k) / L1)
    cy = np.cos(np.pi * np.outer(y, k) / L2)
    rho = np.maximum(cx @ (problem.phi / np.asarray(problem.basis.h)) @ cy.T, 0.0)
    if rho.sum() <= 0:
        rho = np.ones_like(rho)
    return x, y, rho / rho.sum()


def moments(problem: PlanProblem) -> tuple[np.ndarray, np.ndarray]:
    """Mean (2) and covariance (2x2) of the reconstructed density."""
    x, y, rho = density_grid(problem)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    m = np.array([np.sum(rho * gx), np.sum(rho * gy)])
    dx, dy = gx - m[0], gy - m[1]
    cov = np.array([[np.sum(rho * dx * dx), np.sum(rho * dx * dy)],
                    [np.sum(rho * dx * dy), np.sum(rho * dy * dy)]])
    return m, cov


def peaks(problem: PlanProblem, max_peaks: int, rel_height: float = 0.1, window: int = 5) -> np.ndarray:
    """Local maxima of the reconstructed density (``(k, 2)``, highest first): grid cells that
    are the largest in their ``window x window`` neighbourhood, at least ``rel_height`` of the
    highest and above the lowest cell of that neighbourhood by ``rel_height`` of the density's
    range (a plateau, e.g. a uniform density, has no peak); a peak closer than a twentieth of
    the domain to a higher one is the same peak."""
    x, y, rho = density_grid(problem)
    h = window // 2
    view = np.lib.stride_tricks.sliding_window_view
    top = view(np.pad(rho, h, constant_values=-1.0), (window, window)).max(axis=(2, 3))
    low = view(np.pad(rho, h, mode="edge"), (window, window)).min(axis=(2, 3))
    span = float(rho.max() - rho.min())
    cells = np.argwhere((rho >= top) & (rho >= rel_height * rho.max())
                        & (rho - low > rel_height * span))
    cells = cells[np.argsort(-rho[cells[:, 0], cells[:, 1]], kind="stable")]
    out: list[np.ndarray] = []
    for i, j in cells:
        pt = np.array([x[i], y[j]])
        if all(np.hypot(*(pt - q)) >= 0.05 * min(problem.domain) for q in out):
            out.append(pt)
        if len(out) == max_peaks:
            break
    return np.array(out).reshape(-1, 2)


def tour_paths(
    problem: PlanProblem, start: np.ndarray, max_peaks: int, max_tours: int
) -> list[tuple[str, np.ndarray]]:
    """Polylines from ``start`` through every peak of :func:`peaks` once, one per visiting
    order, the ``max_tours`` shortest (names ``tour-<order>``, peaks numbered highest first);
    none when the density has a single peak (the spiral covers that)."""
    P = peaks(problem, max_peaks)
    if len(P) < 2:
        return []
    tours = []
    for order in itertools.permutations(range(len(P))):
        path = np.vstack([start[None, :], P[list(order)]])
        tours.append((_path_length(path), "tour-" + "".join(map(str, order)), path))
    tours.sort(key=lambda t: t[0])
    return [(name, path) for _, name, path in tours[:max_tours]]


# --------------------------------------------------------------------------- heading laws
def wall_heading(problem: PlanProblem, pos: np.ndarray, psi_d: float, margin: float) -> float:
    """Blend the heading ``psi_d`` with an inward push within ``margin`` of a wall."""
    push = np.zeros(2)
    for ax, L in enumerate(problem.domain):
        if pos[ax] < margin:
            push[ax] += (margin - pos[ax]) / margin
        elif pos[ax] > L - margin:
            push[ax] -= (pos[ax] - (L - margin)) / margin
    if not push.any():
        return psi_d
    v = np.array([math.cos(psi_d), math.sin(psi_d)]) + 10.0 * push
    return math.atan2(v[1], v[0])


def smc_heading(problem: PlanProblem, harmonics: int | None = None) -> Heading:
    """Spectral multiscale coverage heading law over harmonics ``0..harmonics``."""
    K = problem.basis.K if harmonics is None else min(int(harmonics), problem.basis.K)
    L1, L2 = problem.domain
    k = np.arange(K + 1)
    ox, oy = np.pi * k / L1, np.pi * k / L2
    lam = np.asarray(problem.basis.lam)[: K + 1, : K + 1]
    hinv = 1.0 / np.asarray(problem.basis.h)[: K + 1, : K + 1]
    phi = problem.phi[: K + 1, : K + 1]
    S = np.zeros((K + 1, K + 1))

    def heading(i: int, z: np.ndarray) -> float:
        X, Y = z[3], z[4]
        cx, cy = np.cos(ox * X), np.cos(oy * Y)
        S[:] += np.outer(cx, cy) * hinv - phi  # running deficit (time-summed)
        G = lam * S * hinv
        bx = -(ox * np.sin(ox * X)) @ G @ cy
        by = cx @ G @ -(oy * np.sin(oy * Y))
        if bx == 0.0 and by == 0.0:
            return float(z[5])
        return math.atan2(-by, -bx)

    return heading


def pursuit_heading(path: np.ndarray, lookahead: float) -> Heading:
    """Pure pursuit of a polyline ``path`` (``(M, 2)``, densely sampled) with a look-ahead
    distance ``lookahead``; the progress index only moves forward."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    state = {"j": 0}

    def heading(i: int, z: np.ndarray) -> float:
        pos = z[3:5]
        j0 = state["j"]
        j1 = max(int(np.searchsorted(s, s[j0] + 2.0 * lookahead)), j0 + 1)  # no skipping ahead
        j = j0 + int(np.argmin(np.hypot(*(path[j0:j1] - pos).T)))
        state["j"] = j
        tgt = path[min(int(np.searchsorted(s, s[j] + lookahead)), len(path) - 1)]
        return math.atan2(tgt[1] - pos[1], tgt[0] - pos[0])

    return heading


# --------------------------------------------------------------------------- paths
def resample(points: np.ndarray, ds: float) -> np.ndarray:
    """A polyline resampled every ``ds`` along its length."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    t = np.arange(0.0, s[-1], ds)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


def _path_length(P: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(P, axis=0).T)))


def _clip_domain(problem: PlanProblem, pts: np.ndarray) -> np.ndarray:
    margin = 0.05 * min(problem.domain)
    L1, L2 = problem.domain
    return np.column_stack([np.clip(pts[:, 0], margin, L1 - margin),
                            np.clip(pts[:, 1], margin, L2 - margin)])


def spiral_path(problem: PlanProblem, length: float, start: np.ndarray) -> np.ndarray:
    """From ``start`` to the density's mean, then an Archimedean spiral in the principal-axis
    frame (out to ~2.2 sigma) whose total length is about ``length``, then back inward."""
    m, cov = moments(problem)
    lam, V = np.linalg.eigh(cov)
    sd = np.sqrt(np.maximum(lam, 1e-12))
    rmax = 2.2
    # Length of a spiral of `turns` turns out to rmax (in sigma units) ~ pi * turns * mean radius.
    budget = max(length - float(np.hypot(*(m - start))), 0.2 * length)
    turns = max(budget / (2 * math.pi * 0.5 * rmax * float(np.mean(sd))) / 2.0, 1.0)  # out, back
    th = np.linspace(0, 2 * math.pi * turns, 4000)
    rr = rmax * th / th[-1]
    out = m + (np.column_stack([rr * np.cos(th), rr * np.sin(th)]) * sd) @ V.T
    return _clip_domain(problem, np.vstack([start[None, :], m[None, :], out, out[::-1]]))


def sweep_path(
    problem: PlanProblem, length: float, start: np.ndarray, axis: int, min_spacing: float = 0.0
) -> np.ndarray:
    """A density-adapted lawnmower: rows along grid axis ``axis`` at equal-mass quantiles of the
    density's marginal across them (dense rows where the mass is), each row spanning where the
    density along it exceeds a tenth of the row's peak; two interleaved passes (out at the
    quarter quantiles, back at the three-quarter ones). As many rows as keep the pattern within
    ``length`` and the rows at least ``min_spacing`` apart; then swum back and forth."""
    x, y, rho = density_grid(problem)
    along, across = (x, y) if axis == 0 else (y, x)
    R = rho if axis == 0 else rho.T  # R[i_along, j_across]
    marg = R.sum(axis=0)
    cdf = np.cumsum(marg) / marg.sum()

    def rows_at(fracs: np.ndarray) -> list[np.ndarray]:
        out = []
        for f in fracs:
            c = float(np.interp(f, cdf, across))
            col = R[:, int(np.clip(np.searchsorted(across, c), 0, len(across) - 1))]
            idx = np.flatnonzero(col >= 0.1 * col.max()) if col.max() > 0 else np.arange(len(along))
            out.append(np.array([[along[idx[0]], c], [along[idx[-1]], c]]))
        return out

    def pattern(n_rows: int) -> np.ndarray:
        q = (np.arange(n_rows) + 0.25) / n_rows
        segs = rows_at(q) + rows_at(q[::-1] + 0.5 / n_rows)
        pts = [start[None, :] if axis == 0 else start[None, ::-1]]
        pts += [sg if k % 2 == 0 else sg[::-1] for k, sg in enumerate(segs)]
        P = np.vstack(pts)
        return P if axis == 0 else P[:, ::-1]

    def spacing(n_rows: int) -> float:
        c = np.interp((np.arange(n_rows) + 0.25) / n_rows, cdf, across)
        return float(np.min(np.diff(c))) if n_rows > 1 else np.inf

    n_rows = 1
    while (n_rows < 200 and _path_length(pattern(n_rows + 1)) <= length
           and spacing(n_rows + 1) >= min_spacing):
        n_rows += 1
    P = pattern(n_rows)
    # Too few rows fit (row spacing bounded by the turning circle): swim it back and forth.
    out, total = [P], _path_length(P)
    while total < length and len(out) < 50:
        out.append(out[-1][::-1][1:])
        total += _path_length(out[-1])
    return _clip_domain(problem, np.vstack(out))
