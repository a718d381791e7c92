# Robustness curve (issue 12, docs/robustness.md): Gaussian noise on every robot's published
# odometry position (std 0 to 5 cm, each axis), one lap of the paper mission, 5 noise seeds per
# level. The followers' consensus uses headings only; position noise reaches them through the
# leader's commands (its speed) and shows first in the leader's RMS.
#   scripts/cmas sweep benchmarks/sweeps/noise-position.yaml --out runs/sweeps/noise-position --workers 2 --ros 5,15,25
scenario: paper
design: grid
parameters:
  noise.position_std: [0.0, 0.002, 0.005, 0.01, 0.02, 0.05]   # m
  noise.seed: [0, 1, 2, 3, 4]
