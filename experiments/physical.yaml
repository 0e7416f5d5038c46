# The paper's scenario with dimensionally consistent equations (SPEC §8, §9.1): the same PDF and
# domain, a fish that swims at most 6.3 cm/s, so plan and NMPC horizons are read in seconds.
name: physical
seed: 0

model:
  preset: corrected                   # L^2 in the numerator, 1/J3 on the Munk term (SPEC §9.1, §9.3)
  tail_frequency: 6.283185307179586   # 1 Hz (SPEC §9.8)
  k_force: 1.0
  k_moment: {offset: -0.0074, slope_per_deg: 0.008432, simplified: 0.2034}   # eq. 17, SPEC §9.5-6

domain:
  size: [6.0, 2.0]

pdf:
  kind: gaussian
  mean: [3.0, 1.0]
  cov: [[0.15, 0.0], [0.0, 0.09]]

constraints:
  alpha0_deg: [-50.0, 50.0]
  alpha_a_deg: [1.2, 30.0]
  rate: 1.5707963267948966            # eq. 44

plan:
  method: pto
  descent: newton
  inputs: alpha                       # exact box and rate limits on (alpha0, alpha_a)
  horizon: 300.0                      # 5 minutes: ~15 m of swimming at 5 cm/s, enough to cover the PDF
  dt: 0.5
  substeps: 2
  harmonics: 20
  ergodic_weight: 20.0
  control_weight: 0.01
  initial_state:
    X: 2.2
    Y: 0.6
    psi: 0.3
    vx: 0.04
    alpha0_deg: 0.0
    alpha_a_deg: 20.0
  max_iterations: 100
  tolerance: 1.0e-6

track:
  inputs: alpha
  horizon: 15.0                       # Tp = 15 s (paper's 15, read in seconds)
  control_horizon: 15.0               # Tc = Tp
  sample_time: 1.0                    # delta = 1 s
  substeps: 4                         # RK4 sub-steps per delta (2 is as accurate and half the cost, but
                                      # ipopt hit its iteration limit once in the start-up transient)
  # Q = 0.9 I3 as in the paper. (Before the offset-free NMPC this spec weighted the heading by a
  # tenth, [0.9, 0.9, 0.09]: with equal weights and the plant's K_moment mismatch the controller
  # settled for 5 cm offsets. With the estimator Q = 0.9 I3 converges.)
  Q: 0.9
  R: 0.001
  solver: ipopt
  # Departure: offset-free NMPC, an EKF of the plant's K_moment law (K_m at 25 deg, slope in
  # |alpha0|) that the NMPC predicts with; none is the paper's controller.
  estimator: ekf
  ekf:
    states: [k_moment, k_moment_slope]
  reference_end: swim                 # past T the reference keeps swimming (SPEC §5)
  duration: 300.0
  initial_offset: {X: -0.05, Y: 0.05, psi: 0.2}
