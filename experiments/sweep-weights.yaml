# Exploration weight q against control weight R on the paper experiment (3 x 2 = 6 cases).
# fishexp sweep experiments/sweep-weights.yaml --out results/sweep-weights
name: weights
base: paper.yaml          # relative to this file
command: run
grid:
  plan.ergodic_weight: [5.0, 20.0, 80.0]   # q of eq. 20
  plan.control_weight: [0.001, 0.01]       # R of eq. 20 (scalar: R = r I)
