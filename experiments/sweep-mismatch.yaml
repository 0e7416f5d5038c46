# Tracking under model mismatch on the physical experiment: the plant's K_force and K_moment
# scaled against the controller's (3 x 3 = 9 cases; each plans once and tracks for 300 s).
name: mismatch
base: physical.yaml
command: run
grid:
  track.mismatch.k_force: [0.8, 1.0, 1.2]
  track.mismatch.k_moment: [0.8, 1.0, 1.2]
