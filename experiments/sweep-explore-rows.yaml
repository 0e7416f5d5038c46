# The lawnmower at two wider row spacings on the 12 random fields of sweep-explore.yaml (the
# default spacing, 0.4 m for 10 minutes at the fish's top speed, runs there): SPEC §10's "best
# of three spacings" beside the default, read by benchmarks/bench_explore.py.
name: sweep-explore-rows
base: explore.yaml
command: explore
grid:
  explore.row_spacing: [0.5, 0.67]
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
  explore.strategy: [lawnmower]
  field.kind: [random]
  report.animation: [false]
