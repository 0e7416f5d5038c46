# Online exploration (SPEC §10, issue 12): the physical preset's fish (experiments/physical.yaml,
# the corrected model and its offset-free NMPC) explores a 6 m x 2 m tank with two heaters of
# different strength for 10 minutes, estimating the temperature map online (GP) and re-planning
# every 30 s on the posterior probability of where the hottest spot is.
name: explore
seed: 0

model:
  preset: corrected
  tail_frequency: 6.283185307179586
  k_force: 1.0
  k_moment: {offset: -0.0074, slope_per_deg: 0.008432, simplified: 0.2034}

domain:
  size: [6.0, 2.0]

constraints:
  alpha0_deg: [-50.0, 50.0]
  alpha_a_deg: [1.2, 30.0]
  rate: 1.5707963267948966

plan:
  method: pto
  descent: newton
  inputs: alpha
  horizon: 90.0                       # replaced by explore.horizon
  dt: 0.5
  substeps: 2
  harmonics: 20
  ergodic_weight: 20.0
  control_weight: 0.01
  initial_state: {X: 0.25, Y: 0.2, psi: 0.0, vx: 0.04, alpha0_deg: 0.0, alpha_a_deg: 20.0}
  max_iterations: 100                 # the first, cold plan; warm replans: explore.replan_iterations
  tolerance: 1.0e-6

track:                                # physical.yaml's tracker
  inputs: alpha
  horizon: 15.0
  control_horizon: 15.0
  sample_time: 1.0
  substeps: 4
  Q: 0.9
  R: 0.001
  solver: ipopt
  estimator: ekf
  ekf:
    states: [k_moment, k_moment_slope]
  reference_end: swim

field:                                # two heaters in 15 C water: the right one is hotter
  kind: peaks
  background: 15.0
  peaks:
    - {amplitude: 5.0, centre: [4.5, 1.4], scale: 0.3}
    - {amplitude: 3.0, centre: [1.5, 0.6], scale: 0.4}

sensor: {noise: 0.05, period: 1.0}

# fit: the kernel's length scale and amplitude refitted (marginal likelihood) at every replan, for
# every strategy alike. On the 12 fields of sweep-explore.yaml fixed hyperparameters left the
# ergodic map 2.34x the lawnmower's RMSE (issue 12 allows 2x); fitted, with the variance share
# below, all five goals of issue 12 held (README, "Online exploration").
estimate: {kernel: rbf, length_scale: 0.4, fit: true, grid: [60, 20], thin: 0.1, max_readings: 400}

target:                               # issue 12's design: where the hotspot may be, and the unknown
  kind: argmax
  floor: 0.05
  variance_share: 0.6                 # 0.5: map 3.5x the lawnmower's; 0.7: localises 0.83x its time
  samples: 256
  smooth: 0.1

explore:
  strategy: ergodic
  duration: 600.0
  replan_period: 30.0
  horizon: 90.0
  memory: true
  localize_radius: 0.2
  replan_iterations: 20
