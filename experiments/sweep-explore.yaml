# The four strategies of SPEC §10 on 12 seeded random fields (issue 12's comparison): the fish,
# tracker, sensor, estimator and duration of explore.yaml; only the field (field.kind: random,
# drawn from the seed) and the strategy vary. A benchmark section of its own (not in the default
# `make bench`): benchmarks/bench_explore.py reads its summary (see README).
name: sweep-explore
base: explore.yaml
command: explore
grid:
  explore.strategy: [ergodic, lawnmower, static, greedy]
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
  field.kind: [random]
  report.animation: [false]
