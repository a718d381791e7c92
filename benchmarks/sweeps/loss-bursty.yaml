# Robustness curve (issue 12, docs/robustness.md): bursty (Gilbert–Elliott) loss of every state
# message of the graph, no delay, one lap of the paper mission; 5 network seeds per point.
# Every message is lost in the bad state, none in the good one; bad -> good with probability 0.2
# per message (bursts of 5 messages = 0.1 s on average); good -> bad p_gb sets the stationary loss
# p_gb / (p_gb + 0.2): the values below give 0, 10, ..., 80 % (p_gb = 0.2 pi / (1 - pi)).
# safety.neighbour_timeout stays the paper's 0.5 s (see loss-bernoulli.yaml).
#   scripts/cmas sweep benchmarks/sweeps/loss-bursty.yaml --out runs/sweeps/loss-bursty --workers 2 --ros 10,25,40
scenario: paper
design: grid
parameters:
  network.default.loss.p_good_to_bad: [0.0, 0.022222222222222223, 0.05, 0.08571428571428572, 0.13333333333333333, 0.2, 0.3, 0.4666666666666667, 0.8]
  network.seed: [1, 2, 3, 4, 5]
  network.default.loss.model: [gilbert_elliott]
  network.default.loss.p_bad_to_good: [0.2]
  network.default.loss.loss_in_good: [0.0]
  network.default.loss.loss_in_bad: [1.0]
