# A small, fast version of the paper experiment for CI and sweep tests (seconds, not minutes).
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
plan:
  inputs: u
  horizon: 2.0                        # 20 samples
  dt: 0.1
  substeps: 8
  harmonics: 8                        # 81 coefficients instead of 441
  ergodic_weight: 20.0
  control_weight: 0.01
  initial_state: {X: 2.5, Y: 0.8, psi: 0.3, vx: 0.5, alpha0_deg: 0.0, alpha_a_deg: 2.0}
  max_iterations: 15
track:
  inputs: u
  horizon: 0.5
  sample_time: 0.1
  substeps: 10                        # fast paper-literal fish: RK4 needs h <= 0.01 s
  duration: 2.0
  initial_offset: {X: -0.03, Y: 0.03, psi: 0.05}
