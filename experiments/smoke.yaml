# A small, fast version of the paper experiment for CI and sweep tests (seconds, not minutes),
# with paper.yaml's departures (alpha inputs, the u box on u(alpha), the plant's K_moment law in
# the plan): with the printed paper's u inputs the tracker could not follow the plan (final error
# 47 cm). The u-input path stays covered by the tests (tests/test_outputs.py, "smoke-u").
name: smoke
seed: 0
model:
  preset: paper_literal
domain:
  size: [6.0, 2.0]
pdf:
  kind: gaussian
  mean: [3.0, 1.0]
  cov: [[0.15, 0.0], [0.0, 0.09]]
constraints:
  u_box_in_alpha: true
plan:
  inputs: alpha
  k_moment: plant
  u_box_margin: [0.0, 0.1]
  horizon: 2.0                        # 20 samples
  dt: 0.1
  substeps: 8
  harmonics: 8                        # 81 coefficients instead of 441
  ergodic_weight: 20.0
  control_weight: 0.01
  initial_state: {X: 2.5, Y: 0.8, psi: 0.3, vx: 0.5, alpha0_deg: 0.0, alpha_a_deg: 2.0}
  max_iterations: 15
track:
  inputs: alpha
  horizon: 0.5
  sample_time: 0.1
  substeps: 10                        # fast paper-literal fish: RK4 needs h <= 0.01 s
  duration: 2.0
  initial_offset: {X: -0.03, Y: 0.03, psi: 0.05}
