"""How a planning problem is solved: the options of each method, kept apart from the problem.

The fields that a spec sets (``plan.descent``, ``plan.max_iterations``, ...) are required here:
their defaults live in one place, the pydantic spec (:mod:`fishexp.config`). The tuning constants
below have no spec key; this module is their only home.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Descent = Literal["newton", "riccati"]
Condensing = Literal["auto", "rows", "hessian", "sweep"]
Stages = tuple[tuple[int, int, int], ...]


# --------------------------------------------------------------------------- long horizons
@dataclass(frozen=True)
class StructuredOptions:
    """The ``O(N)`` Newton direction (:mod:`fishexp.planning.structured`).

    min_n
        Take it from this many intervals on (below: the dense condensed QP, which keeps hard
        bounds and is cheaper on short horizons). 0: always.
    refine, refine_tol
        At most ``refine`` refinement rounds of the low-rank multiplier, until
        ``|G E dz - lam| <= refine_tol |lam|``.
    clip_blocks
        Clip the ergodic 2x2 second-derivative blocks positive semi-definite.
    """

    min_n: int = 201
    refine: int = 3
    refine_tol: float = 1e-10
    clip_blocks: bool = True


@dataclass(frozen=True)
class GuessOptions:
    """The PDF-shaped initial guesses of the global search (:mod:`fishexp.planning.rollout`).

    thrusts
        Cruise thrusts, as fractions of the thrust input's (margin-shrunk) box (the best speed
        depends on the problem: full thrust on physical.yaml, a half on mixture.yaml). A quarter
        was dropped (here and from ``tour_thrusts``): over ten draws of mixture.yaml (five starts,
        two 1e-9 m moves) and four of physical.yaml no quarter-thrust guess won and the plans
        were the same without them (J equal to seven digits in all fourteen, plan.csv
        byte-identical at the shipped starts), in 12.4 s against 15.5 s (mixture, mean of ten)
        and 4.48 s against 4.84 s (physical, mean of eight; `benchmarks/bench_draws.py`, side by
        side after a warm-up); physical.yaml at T = 1200 s the same plan in 12.4 s against
        15.4 s, in a 1.5 m tank the same plans; with a PDF of 10 cm spread one draw better, one
        worse.
    smc_harmonics
        Harmonic cut-offs of the coverage (SMC) heading law (``None``: the problem's ``K``).
    spirals, sweeps
        Include the spiral and the two lawnmowers (along both principal axes).
    tours, max_peaks, tour_thrusts
        At most ``tours`` peak tours (:func:`fishexp.planning.coverage.tour_paths`: every peak
        once, the shortest visiting orders) over the ``max_peaks`` highest peaks, swum at each of
        ``tour_thrusts``; 0: none. (mixture.yaml: at full thrust the tours ranked 31st-37th of 38.)
        The tours at 0.4 besides 0.5: over ten draws of mixture.yaml (``bench_draws.py --five
        --reps 1`` and ``--reps 5``, side by side) geometric mean J 6.9% lower (three draws
        better by 20-24%, six the same, one 3.4% worse; 0.001039 and 0.001053 from two 1e-9 rad
        turns of the shipped start, where 0.5 alone gave 0.001335 and 0.001319; the shipped start
        itself the same plan, J 0.0010994), in 1.2-1.4x the time (12.2 s against 9.5 s, means);
        0.4, 0.5 and 0.6: 7.8% in 1.38x; 0.5 and 0.6: the same J at the shipped start's turns.
        Single-peak problems have no tours (physical.yaml: unchanged).
    lookahead
        Pure-pursuit look-ahead in turning radii (full turn, cruise thrust).
    heading_gain, rate_damping
        PD heading law: ``omega_cmd = heading_gain * omega_max * err`` (rad), plus
        ``rate_damping * (omega_cmd - omega)`` (in units of ``omega_max``).
    smoothing
        Time constant of the turn input's approach to its command (units of ``1 / omega_max``).
    wall_margin
        Inward push of the heading within this many turning radii of a wall.
    heading_filter
        Time constant (units of ``1 / omega_max``) of the first-order filter on the coverage
        law's commanded heading (pursuit: unfiltered).
    """

    thrusts: tuple[float, ...] = (1.0, 0.5)
    smc_harmonics: tuple[int | None, ...] = (4, 8, None)
    spirals: bool = True
    sweeps: bool = True
    tours: int = 6
    max_peaks: int = 4
    tour_thrusts: tuple[float, ...] = (0.4, 0.5)
    lookahead: float = 2.5
    heading_gain: float = 0.6
    rate_damping: float = 1.5
    smoothing: float = 0.3
    wall_margin: float = 2.0
    heading_filter: float = 2.0


@dataclass(frozen=True)
class SearchOptions:
    """The global search before the polish on long horizons (:mod:`fishexp.planning.search`).

    min_n
        Search from this many intervals on (shorter horizons keep the plain multi-start).
    stages
        ``(harmonics, iterations, survivors)`` per continuation stage, coarse to fine
        (harmonics capped at the problem's ``K``); the last stage's survivors, the finalists
        (four since the coarse polish halves them, ``polish_halving``; two before), are
        polished at ``K`` (on several cores when there are) and the lowest polished plan is
        kept. The stages' iterations count against ``max_iterations`` (at most
        ``budget_share`` of it). Which plan wins is a lottery that rounding decides: the
        start state of mixture.yaml moved by 1e-9 m, or another CPU's BLAS kernels, change the
        descents' line-search decisions and with them the survivors (the shipped plan was J
        0.001086 on one AMD EPYC and 0.001494 on another, at the same commit). So the stages
        are compared over draws (five start states, three 1e-9 perturbations each, one
        process): twelve, six, two survivors and no K = 20 stage (its candidates polished
        instead) gave a geometric mean J 0.0014855 against 0.0015401 with six, four, two, one
        (the previous stages, ending at K = 20), and at the shipped start a median of 0.0012151
        over eleven draws against 0.0013239 over six; twelve, eight, four, two with the K = 20
        stage: 0.0014502 but 1.28x the time. The cost, side by side in one process (the two
        schedules alternating, over ten draws: the machine's speed drifted by 1.5x within the
        hour): mixture.yaml 16.7 s against 14.8 s (1.13x) for geometric mean J 0.0015289 against
        0.0015835, six draws better (0.0014943 -> 0.0010994, 0.0017010 -> 0.0016161, ...), four
        worse by at most 2.5%; physical.yaml 4.63 s against 4.20 s (1.10x), J within 0.2%. Six,
        four, two without the K = 20 stage: as fast as the old stages but J 0.0016020 (4.8% worse).
        On one core (a sweep's workers) the second finalist's polish is not free: physical.yaml
        9.7 s against 6.8 s, mixture.yaml 25.9 s against 21.2 s (two draws each).
    constant_turns
        How many of the lowest-J constant-turn guesses join the PDF-shaped ones.
    rank_by
        Survivors by the ``"full"`` objective (all ``K`` harmonics) or the ``"stage"`` one.
    samples_per_wavelength, max_turn_per_sample, max_coarsen, min_samples
        Time coarsening of a stage: rates held over ``m`` samples (a power of two dividing
        ``N``, at most ``max_coarsen``, leaving at least ``min_samples`` intervals) while the
        fish at cruise speed covers at most ``1 / samples_per_wavelength`` of the stage's
        shortest wavelength ``2 min(L1, L2) / K_s`` per coarse sample, and turns at most
        ``max_turn_per_sample`` rad at full turn (so that a coarse plan can still circle a peak:
        mixture.yaml held rates over 4 s at 4 harmonics, 2.1 rad of heading per sample, and the
        tours that circle their last peak ranked low).
    structured
        The stages' Newton direction (the ``O(N)`` one at every horizon: a coarse stage may be
        shorter than ``StructuredOptions.min_n``).
    thrust_floor, floored
        The guesses whose names start with one of ``floored`` enter the search twice: as they
        are, and (``+floor<%>``) with the thrust input (``alpha_a`` or ``u1``) held at least
        ``thrust_floor`` of its box (never above the initial thrust; no twin when that leaves no
        floor) in every stage but the last. The twins are a track of their own, with as many
        survivors per stage as the other guesses, up to the last stage. The coarse stages' few
        harmonics reward parking near a peak (they see the time share alone), and a fish left
        coasting there (``alpha_a`` on its lower bound, where thrust ~ ``alpha_a^2`` has no
        gradient) is one the polish cannot set swimming again: mixture.yaml's plan coasted for
        60 s by its first peak (J 0.001270), with the floored track J 0.001086; from four other
        start states two better (6.8%, 7.8%), two the same. Sharing survivors' places, the twins
        crowded other guesses out (a two-peak mixture 8% worse; the same with one place per guess
        and its twin); floors 0.35 and 0.65 besides 0.5 in one pool: one start 8% better, one 5%
        worse. 0: off.
    polish_coarsen, polish_tolerance, polish_fine_iterations
        The finalists' coarse polish (:mod:`fishexp.planning.coarse`): before the polish on the
        problem's grid, each finalist descends at all ``K`` harmonics with its rates held over
        ``polish_coarsen`` samples (halved until it divides ``N`` and leaves ``min_samples``
        intervals; 1: off) to ``polish_tolerance`` times ``plan.tolerance``, with what the
        stages left of ``max_iterations`` but ``polish_fine_iterations``. Measured side by side
        (``benchmarks/bench_draws.py``, coarsen 4, tolerance 0.1 against none): mixture.yaml at
        its start J 0.0010669 against 0.0010994 in 11.1 s against 12.6 s (``max_iterations``
        100, which cut the coarse polish short; mixture.yaml's 300: 0.0010602; two draws each:
        geometric mean 0.0010917 against 0.0011100), physical.yaml 0.0007388 against 0.0007404
        in 3.7 s against 4.1 s; over the five start states of ``--five`` (``max_iterations``
        600) every mixture draw better by 1-5.5% (geometric mean 0.0013906 against 0.0014383) in
        0.95x the time. A tolerance of 0.01 in a budget of 300: mixture geometric mean 0.0013797
        in 1.1x the time. The fine polish then needs 1-7 iterations.
    polish_extrapolate_every
        The coarse polish's ``PtoOptions.extrapolate_every``: a pattern move along the last
        iterations' displacement every this many (:mod:`fishexp.planning.extrapolation`; 0:
        off). Side by side (``bench_draws.py --five --reps 2``, 5 against off): mixture.yaml
        geometric mean J 0.0014127 against 0.0014205, nine draws of ten better (0.09-2.2%; at
        its start 0.0010364 against 0.0010602), one worse by 1.0%, time within the noise;
        physical.yaml 0.0046251 against 0.0046261 (five better, five worse, all within 1%).
        Every 3: mixture 0.0014133 (seven better, two worse).
    polish_halving
        Successive halving in the coarse polish: ``(iterations, survivors)`` rounds; after each
        round's coarse iterations only the lowest ``survivors`` finalists (by the coarse
        objective) go on, and the last round's survivors descend to the end and are polished on
        the problem's grid. The same number of survivors without the coarse polish (coarsening
        1, or no room in the budget): the first by the last stage's ranking. Why: that ranking is a
        poor guide to where a finalist's polish ends, the coarse descent's first iterations a
        good one. Four finalists each polished to the end, over 13 mixture.yaml draws: the best
        was third or fourth after the stages in 5 (the old two finalists missed it by 1.8-33%),
        first or second after 10 coarse iterations in 12 (fourth in one). Four finalists and
        ``((10, 2),)`` against two and none, side by side (``bench_draws.py``): mixture.yaml at
        its start (three 1e-9 rad turns) geometric mean J 0.0010622 against 0.0012082 in 13.0 s
        against 10.6 s; over ``--five --reps 2`` 0.0013913 against 0.0013975 (one draw better,
        nine the same) in 13.8 s against 12.7 s; physical.yaml (three turns) 0.0007586 against
        0.0007664 in 4.5 s against 3.3 s. Halving after 20 iterations: the same plans, slower.
    """

    min_n: int = 200
    stages: Stages = ((4, 16, 12), (8, 16, 6), (12, 8, 4))
    constant_turns: int = 2
    guesses: GuessOptions = GuessOptions()
    rank_by: Literal["full", "stage"] = "full"
    samples_per_wavelength: float = 4.0
    max_turn_per_sample: float = 1.1
    max_coarsen: int = 8
    min_samples: int = 60
    budget_share: float = 0.8
    structured: StructuredOptions = StructuredOptions(min_n=0)
    thrust_floor: float = 0.5
    floored: tuple[str, ...] = ("tour-",)
    polish_coarsen: int = 4
    polish_extrapolate_every: int = 5
    polish_tolerance: float = 0.1
    polish_fine_iterations: int = 10
    polish_halving: tuple[tuple[int, int], ...] = ((10, 2),)

    def __post_init__(self) -> None:
        if not 0.0 <= self.thrust_floor < 1.0:  # 1: a box of zero width (the barrier divides by it)
            raise ValueError(f"thrust_floor must be in [0, 1), got {self.thrust_floor}")
        if self.polish_extrapolate_every < 0:
            raise ValueError(f"polish_extrapolate_every must be at least 0, "
                             f"got {self.polish_extrapolate_every}")
        if any(it < 1 or keep < 1 for it, keep in self.polish_halving):
            raise ValueError(f"polish_halving rounds need at least one iteration and one "
                             f"survivor, got {self.polish_halving}")
        if self.polish_coarsen < 1 or not self.polish_tolerance > 0 or self.polish_fine_iterations < 1:
            raise ValueError(f"polish_coarsen and polish_fine_iterations must be at least 1 and "
                             f"polish_tolerance positive, got {self.polish_coarsen}, "
                             f"{self.polish_fine_iterations}, {self.polish_tolerance}")


@dataclass(frozen=True)
class RiccatiOptions:
    """The first-order ``riccati`` descent metric (:mod:`fishexp.planning.firstorder`).

    metric
        ``"scaled"`` (per-sample ergodic curvature, box-normalised inputs and rates, adaptive
        scale) or ``"paper"`` (``Q = dt I``, ``R = dt R_control``: the original).
    saturate
        Saturate rates in the projection (off: the metric ignores the bounds, a saturated
        projection would leave the direction; the barrier keeps them, and the plan ends with one
        saturated projection when it crossed them, ``pto._into_boxes``). Measured with it on:
        physical.yaml T = 60 s J 0.0126 against 0.0663 (100 iterations), mixture.yaml 0.00258
        against 0.00281, but physical.yaml in 500 iterations 0.001062 against 0.000929 (1.39x
        newton against 1.21x), paper.yaml the same.
    input_weight, rate_weight, state_floor
        Box-normalised weights on the inputs, the rates and (a floor) velocities and heading,
        relative to the ergodic curvature of a sample moved by ``min(L1, L2)``;
        ``input_weight=None``: 1 for ``u``, 0.3 for ``alpha`` (physical.yaml: J 1.27x newton
        with 0.1, 1.21x with 0.3, 1.58x with 1; paper.yaml: 0.96x, 0.96x, 0.97x).
    u_weight
        With a u box on ``alpha`` inputs: the weight of an input move measured in u-box widths
        through the Jacobian of ``u(alpha)`` (``None``: ``input_weight``). Without it the metric
        cannot see that the box ``|u2| <= 6e-4`` is thin in alpha: riccati reached J 0.0222 on
        paper.yaml in 500 iterations (newton 0.0135); with it 0.0130.
    sigma_min, sigma_max
        Bounds of the adaptive metric scale.
    multi_start
        Successive halving over the candidate guesses (longer rounds than ``newton``'s).
    search_stages
        Long horizons: the global search with these stages before the polish. Two finalists,
        polished side by side, and 30 iterations a stage (was 40, one finalist): on
        physical.yaml in 500 iterations, over three 1e-9 rad turns of the start heading (the
        winner is a lottery that rounding decides, SearchOptions.stages), J 0.0009268,
        0.0009210, 0.0009285 against 0.0009962, 0.0009345, 0.0010012 (two finalists and 40
        iterations: 0.0009323, 0.0009345, 0.0010012; 20 iterations: 0.000933, 0.000936,
        0.000932).
    search_polish_coarsen
        The search's ``SearchOptions.polish_coarsen`` under this metric: 4, as newton's (its
        two finalists, ``search_stages``, are not halved). Off (1) until commit b1f9415: then
        coarsening 4 gave physical.yaml in 500 iterations J 0.0009411 in 7.1 s against
        0.0009268 in 14.0 s, 1.5% worse. Measured again at b1f9415 (the coarse polish now makes
        pattern moves; ``bench_draws.py --set plan.descent=riccati --set
        plan.max_iterations=500``, side by side): at the shipped start (two 1e-9 rad turns)
        0.0008957 and 0.0008964 against 0.0009268 and 0.0009363 in 7.6 s against 13.7 s; over
        ``--five --reps 1`` geometric mean 0.0050289 against 0.0050658 (one start 6.3% better,
        four 0.2-1.0% worse) in 7.95 s against 14.3 s.
    """

    metric: Literal["scaled", "paper"] = "scaled"
    saturate: bool = False
    input_weight: float | None = None
    rate_weight: float = 0.01
    state_floor: float = 1e-6
    u_weight: float | None = None
    sigma_min: float = 1e-6
    sigma_max: float = 1e6
    multi_start: tuple[tuple[int, int], ...] = ((40, 4), (40, 1))
    search_stages: Stages = ((4, 30, 4), (8, 30, 2), (12, 30, 2))
    search_polish_coarsen: int = 4


@dataclass(frozen=True)
class LiftedOptions:
    """IPOPT settings of the lifted direct method (:mod:`fishexp.planning.lifted`).

    max_iter
        IPOPT ``max_iter``; ``None``: ``max(500, 10 * max_iterations)`` (an interior point
        method from a cold start needs more iterations than PTO).
    tol, acceptable_tol, acceptable_iter, mu_strategy, print_level
        IPOPT's options of those names.
    max_wall_s
        IPOPT ``max_wall_time`` per solve (a hard cap for multi-starts).
    gauss_newton
        Leave the constraints' curvature out of the Lagrangian Hessian (PSD, no inertia
        correction, linear convergence).
    """

    max_iter: int | None = None
    tol: float = 1e-8
    acceptable_tol: float = 1e-6
    acceptable_iter: int = 10
    mu_strategy: str = "adaptive"
    max_wall_s: float = 600.0
    print_level: int = 0
    gauss_newton: bool = False


# --------------------------------------------------------------------------- the methods


@dataclass(frozen=True, eq=False)
class PtoOptions:
    """Projection-based trajectory optimisation (SPEC §4 ``pto``).

    Parameters
    ----------
    descent
        ``"newton"`` (exact ergodic Hessian condensed over the horizon) or ``"riccati"`` (the
        paper's LQ descent metric).
    max_iterations, tolerance
        Iteration budget; stop when ``|DJ . zeta|`` falls below ``tolerance``.
    starts
        ``newton`` multi-start: how many candidate guesses to start from (1: the lowest-J guess
        only, as ``riccati`` and ``direct``); ``None``: up to ``multi_start_max``, fewer on long
        horizons.
    jit
        Compile the step functions to C (cached on disk; any failure falls back to CasADi's VM).
    initial_rates
        Optional ``(N, 2)`` initial guess of the rates (default: the candidate guesses).
    projection_q, projection_r
        Optional diagonal weights (8 and 2 entries) of the LQR that defines the projection
        operator; default: scaled by the box widths and the domain.
    workers
        Processes the multi-start's and the global search's candidates run on
        (:mod:`fishexp.planning.parallel`; the plan is the same for any count). ``None``: the
        cores of this process, but one inside a sweep's or Dask's worker and off the main thread.
    """

    descent: Descent
    max_iterations: int
    tolerance: float
    starts: int | None
    jit: bool
    initial_rates: np.ndarray | None = None
    projection_q: np.ndarray | None = None
    projection_r: np.ndarray | None = None
    workers: int | None = None
    #: Longest step of the expanding line search: ``2^expand``.
    expand: int = 4
    #: Condensing of the Gauss-Newton term; ``"auto"`` picks by flop count, and by adjoint
    #: sweeps from ``sweep_min_n`` intervals on (2.3x faster at N = 600, slower below ~200).
    condensing: Condensing = "auto"
    sweep_min_n: int = 300
    #: Hard input, rate and domain bounds in the Newton direction (a dense QP) up to this many
    #: variables; above it the barrier alone keeps them (a ~1200-variable QP costs ~1 s).
    qp_max_variables: int = 400
    #: Rows whose slack is below this fraction of their range join the QP's first working set.
    qp_near: float = 0.2
    qp_rounds: int = 6
    #: One BLAS thread up to this horizon (small products: threads cost more than they save).
    single_thread_max_n: int = 200
    #: Multi-start by successive halving: ``(iterations, survivors)`` rounds, then the survivor
    #: runs to convergence; at most ``max(multi_start_min, multi_start_max * 50 / N)`` starts.
    multi_start: tuple[tuple[int, int], ...] = ((6, 4), (6, 1))
    multi_start_max: int = 8
    multi_start_min: int = 1
    armijo_slope: float = 1e-4
    armijo_shrink: float = 0.5
    max_backtracks: int = 40
    #: Converged once ``|J_k - J_{k+1}| <= rel_change_tol |J_k|`` after a full step.
    rel_change_tol: float = 1e-10
    #: Levenberg-Marquardt weight of ``newton``: start, floor, ceiling, and how many failed line
    #: searches in a row (each raising it) end the run.
    lm_initial: float = 1e-3
    lm_min: float = 1e-12
    lm_max: float = 1e12
    lm_retries: int = 4
    #: Every this many iterations a pattern move along their displacement, at most
    #: ``extrapolate_tries`` projections (:mod:`fishexp.planning.extrapolation`); 0: off.
    extrapolate_every: int = 0
    extrapolate_tries: int = 6
    #: Long horizons: the O(N) Newton direction, the global search, the first-order metric.
    structured: StructuredOptions = StructuredOptions()
    search: SearchOptions = SearchOptions()
    riccati: RiccatiOptions = RiccatiOptions()

    def __post_init__(self) -> None:
        if self.descent not in ("newton", "riccati"):
            raise ValueError(f"unknown descent metric {self.descent!r}")
        if self.condensing not in ("auto", "rows", "hessian", "sweep"):
            raise ValueError(f"unknown condensing {self.condensing!r}")
        if self.extrapolate_every < 0 or self.extrapolate_tries < 1:
            raise ValueError(f"extrapolate_every must be at least 0 and extrapolate_tries at least 1, "
                             f"got {self.extrapolate_every}, {self.extrapolate_tries}")
        if self.initial_rates is not None:
            object.__setattr__(self, "initial_rates", np.asarray(self.initial_rates, float))

    def n_starts(self, n_intervals: int) -> int:
        """Starts of the multi-start for a horizon of ``n_intervals``."""
        if self.starts is not None:
            return self.starts
        return min(self.multi_start_max,
                   max(self.multi_start_min, round(self.multi_start_max * 50 / n_intervals)))


@dataclass(frozen=True, eq=False)
class DirectOptions:
    """The direct transcription (SPEC §4 ``direct``): CasADi multiple shooting, IPOPT.

    ``formulation``: ``"lifted"`` (the Fourier coefficients as NLP variables: sparse, build
    linear in ``N``; IPOPT settings in ``lifted``) or ``"dense"`` (the plain transcription,
    whose build grows like ``N^3.6``). ``tolerance`` is the dense IPOPT's ``tol`` (clipped to
    ``[1e-10, 1e-6]``); ``jit`` compiles the shared step function as for PTO;
    ``initial_rates`` as for PTO (default: PTO's lowest-J guess; lifted: on long horizons
    PTO's plan (global search and polish), on short ones IPOPT from each of PTO's multi-start
    candidates, ``starts`` of them as ``PtoOptions.starts``, the best feasible plan kept: from
    the lowest-J guess alone IPOPT stopped at a stationary point with J 0.245 on paper.yaml,
    18x newton's, while the best of 8 starts reached 0.01281). ``workers``: processes those
    starts (and the PTO that finds long-horizon starts) run on, as ``PtoOptions.workers``.
    """

    max_iterations: int
    tolerance: float
    jit: bool
    initial_rates: np.ndarray | None = None
    starts: int | None = None
    formulation: Literal["lifted", "dense"] = "lifted"
    lifted: LiftedOptions = LiftedOptions()
    workers: int | None = None


SolverOptions = PtoOptions | DirectOptions
