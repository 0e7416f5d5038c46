# A real mission (issue 11): ten minutes of swimming over three hot spots in a 3 m x 3 m tank.
# The fish of physical.yaml (corrected preset, alpha inputs, at most 6.3 cm/s: ~35 m in 600 s);
# the target is a three-component Gaussian mixture with unequal weights and spreads, so a plan
# must split its time between the peaks (about 45 / 35 / 20 %) and travel between them.
name: mixture
seed: 0

model:
  preset: corrected                   # L^2 in the numerator, 1/J3 on the Munk term (SPEC §9.1, §9.3)
  tail_frequency: 6.283185307179586   # 1 Hz (SPEC §9.8)
  k_force: 1.0
  k_moment: {offset: -0.0074, slope_per_deg: 0.008432, simplified: 0.2034}   # eq. 17, SPEC §9.5-6

domain:
  size: [3.0, 3.0]

pdf:
  kind: mixture
  components:
    - {weight: 0.45, mean: [0.9, 0.9], cov: [[0.05, 0.01], [0.01, 0.04]]}
    - {weight: 0.35, mean: [2.1, 1.3], cov: [[0.03, 0.0], [0.0, 0.06]]}
    - {weight: 0.20, mean: [1.4, 2.3], cov: [[0.04, -0.01], [-0.01, 0.03]]}

constraints:
  alpha0_deg: [-50.0, 50.0]
  alpha_a_deg: [1.2, 30.0]
  rate: 1.5707963267948966            # eq. 44

plan:
  method: pto
  descent: newton
  inputs: alpha
  horizon: 600.0                      # 10 minutes (N = 1200 samples at dt = 0.5 s)
  dt: 0.5
  substeps: 2
  harmonics: 20
  ergodic_weight: 20.0
  control_weight: 0.01
  initial_state:                      # near the tank's corner, already swimming
    X: 0.4
    Y: 0.3
    psi: 0.6
    vx: 0.04
    alpha0_deg: 0.0
    alpha_a_deg: 20.0
  max_iterations: 300                 # the coarse polish's (SearchOptions.polish_coarsen) too: 100 cut it short
  tolerance: 1.0e-6

track:
  inputs: alpha
  horizon: 15.0
  control_horizon: 15.0
  sample_time: 1.0
  substeps: 4
  Q: [0.9, 0.9, 0.09]
  R: 0.001
  solver: ipopt
  duration: 600.0
  initial_offset: {X: -0.05, Y: 0.05, psi: 0.2}
