# The paper's experiment (SPEC §8): Castaño, Mavrommati, Murphey, Tan, Section V.
# Run it with `fishexp run experiments/paper.yaml` (or `make run`).
name: paper
seed: 0

model:
  # Eqs. 14-16 exactly as printed (L^2 in the denominator, SPEC §9 item 1): this is what makes
  # the paper's 5-second plan over a 0.4 m-wide PDF possible (the fish is ~156x faster in time).
  preset: paper_literal
  tail_frequency: 6.283185307179586   # w_a = 2 pi rad/s (1 Hz): not given in the paper (SPEC §9.8)
  k_force: 1.0                        # K_force: not given in the paper (SPEC §9.8)
  k_moment:
    offset: -0.0074                   # eq. 17, plant: K_m = -0.0074 + 0.008432 |alpha0 [deg]| (SPEC §9.5)
    slope_per_deg: 0.008432
    simplified: 0.2034                # planner/controller: mean over |alpha0| in [0, 50] deg (SPEC §9.6)
  # params: Table I defaults (m_b = 0.311 kg, ... K_D = 7.82e-4 kg m^2); override e.g. params.L

domain:
  size: [6.0, 2.0]                    # not given in the paper (SPEC §9.11)

pdf:                                  # paper Fig. 5: unimodal Gaussian
  kind: gaussian
  mean: [3.0, 1.0]
  cov: [[0.15, 0.0], [0.0, 0.09]]

constraints:
  alpha0_deg: [-50.0, 50.0]           # Section V
  alpha_a_deg: [1.2, 30.0]            # paper: [0, 30]; 1.2 deg avoids the alpha_a = 0 stationary point (SPEC §2)
  rate: 1.5707963267948966            # |d alpha/dt| <= pi/2 rad/s, eq. 44
  u1: [0.0013, 0.7038]                # eq. 45 (kept as printed, SPEC §9.7)
  u2: [-0.0006, 0.0006]               # eq. 45
  du1: [-3.0, 3.4]                    # eq. 46
  du2: [-1.1, 1.2]                    # eq. 46
  # Departure (issue 10): plan and tracker work in alpha, where eq. 44 holds exactly, and keep
  # u(alpha) inside the eq. 45 box as an extra constraint. The paper's u-mode plan moved the
  # implied alpha0 by 50 deg in one 0.1 s step (eq. 44 allows 9 deg): no tail can follow it.
  u_box_in_alpha: true

plan:
  method: pto                         # projection-based trajectory optimisation (paper Section III)
  descent: newton                     # exact ergodic Hessian condensed over the horizon (SPEC §4)
  # Departure: alpha (rates d alpha/dt as controls, eq. 44 exact) instead of the paper's (u1, u2)
  # of eq. 23; the u box of eq. 45 still holds (constraints.u_box_in_alpha). R below is then on
  # d alpha/dt. J rises 0.00296 -> 0.0135 (E 1.3e-4 -> 5.9e-4): the old plan was not swimmable.
  inputs: alpha
  # Departure: plan with the plant's K_moment law (eq. 17, affine in |alpha0|) instead of the
  # constant 0.2034. Planned with the constant, the plan turns at small |alpha0| where the plant's
  # K_m is 4x smaller: inside the u box no tracker can follow it (late RMSE 5-6 cm even with the
  # plant's exact law in the controller).
  k_moment: plant
  # Departure: the plan leaves 10% of the u2 box width free on both sides (|u2| <= 0.00048): the
  # tracker's authority to turn back onto the plan (none: the plan rides |u2| = 0.0006).
  u_box_margin: [0.0, 0.1]
  horizon: 5.0                        # T = 5 (Section V)
  dt: 0.1                             # sampling interval 0.1 (Section V)
  substeps: 8                         # RK4 sub-steps: velocity time constants are ~0.05 s here
  harmonics: 20                       # K = 20 (Section V)
  ergodic_weight: 20.0                # q = 20 (Section V, "q = 20 I_8" read as a scalar, SPEC §9.10)
  control_weight: 0.01                # R = 0.01 I_2 (Section V)
  initial_state:                      # not given in the paper (SPEC §9.11)
    X: 2.2
    Y: 0.6
    psi: 0.3
    vx: 0.5                           # already swimming at ~0.5 m/s
    alpha0_deg: 0.0
    alpha_a_deg: 2.0                  # u1 = 0.0037: ~0.7 m/s cruise inside the eq. 45 box
  max_iterations: 100
  tolerance: 1.0e-6

track:
  # Departure: the NMPC decides (alpha0, alpha_a) within the alpha box and eq. 44, with u(alpha)
  # in the eq. 45 box (constraints.u_box_in_alpha), instead of (u1, u2) within eqs. 45-46.
  inputs: alpha
  # Tp = Tc = 15 and delta = 1 read in units of the plan's samples (SPEC §9.9): 1.5 s and 0.1 s.
  horizon: 1.5
  control_horizon: 1.5
  sample_time: 0.1
  substeps: 10                        # RK4 sub-steps per delta: at 3 m/s the sway mode is ~150 1/s
  Q: 0.9                              # Q = 0.9 I_3 (Section V)
  R: 0.001                            # R = 0.001 I_2 on u = (u1, u2), eq. 43
  solver: ipopt
  # Departure: offset-free NMPC. An EKF estimates the plant's K_moment law (K_m at 25 deg and its
  # slope in |alpha0|) from the measured state every step; the NMPC predicts with it. none (the
  # paper's constant 0.2034) stays available: late RMSE 2.6 cm, final 3.6 cm on this plan.
  estimator: ekf
  ekf:
    states: [k_moment, k_moment_slope]
  reference_end: swim                 # past T the reference keeps swimming (SPEC §5)
  duration: 5.0                       # the plan's horizon
  initial_offset: {X: -0.05, Y: 0.05, psi: 0.1}   # the fish starts off the plan (paper Fig. 7)
