# Robustness curve (issue 12, docs/robustness.md): every follower reads its own odometry late
# (robot_defaults.odom_delay, 0 to 0.3 s in whole control steps), the leader not (leader.odom_delay
# 0: its own tracking loop is not the consensus this curve is about). One lap of the paper mission
# with every graph weight x10 (m_1 = m_2 = a_31 = a_41 = a_52 = 10; h k_i = 0.2 <= 1): the sampled
# margin is then 7 steps = 0.14 s (cmas_follower.delay_margin: spectral radius 0.9958 at 7 steps,
# 1.0068 at 8), where the paper's weights put it at 78 steps = 1.56 s and grow the error past it
# by only 1.000109 per step (x1.4 in a lap): x10 shows the onset well within a lap.
# A fixed delay and no noise draw nothing random: one run per delay (no seeds). The neighbour
# timeout is raised to 2.0 s so that a stale-state stop cannot hide the instability.
#   scripts/cmas sweep benchmarks/sweeps/odom-delay.yaml --out runs/sweeps/odom-delay --workers 2 --ros 5,8,10
scenario: paper
design: grid
parameters:
  robot_defaults.odom_delay: [0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16, 0.18, 0.2, 0.22, 0.24, 0.26, 0.28, 0.3]
  leader.odom_delay: [0.0]
  followers[0].leader_weight: [10.0]
  followers[1].leader_weight: [10.0]
  followers[2].neighbours.follower_1: [10.0]
  followers[3].neighbours.follower_1: [10.0]
  followers[4].neighbours.follower_2: [10.0]
  safety.neighbour_timeout: [2.0]
