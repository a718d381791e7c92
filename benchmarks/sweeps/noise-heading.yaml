# Robustness curve (issue 12, docs/robustness.md): Gaussian noise on every robot's published
# odometry heading (std 0 to 0.05 rad), one lap of the paper mission, 5 noise seeds per level.
# A follower's own heading is its odometry: the noise enters the heading consensus directly.
#   scripts/cmas sweep benchmarks/sweeps/noise-heading.yaml --out runs/sweeps/noise-heading --workers 2 --ros 5,15,25
scenario: paper
design: grid
parameters:
  noise.heading_std: [0.0, 0.002, 0.005, 0.01, 0.02, 0.05]   # rad
  noise.seed: [0, 1, 2, 3, 4]
