# Robustness curve (issue 12, docs/robustness.md): independent (Bernoulli) loss of every state
# message of the graph, 0 to 80 %, no delay, one lap of the paper mission; 5 network seeds per
# loss rate (each edge's draws come from (seed, source, target)), so each point shows a spread.
# safety.neighbour_timeout stays the paper's 0.5 s: a run of 25 lost messages in a row stops
# the follower (the "stale neighbour" rule), which is part of what loss does (unhealthy_steps).
#   scripts/cmas sweep benchmarks/sweeps/loss-bernoulli.yaml --out runs/sweeps/loss-bernoulli --workers 2 --ros 10,25,40
scenario: paper
design: grid
parameters:
  network.default.loss.p: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
  network.seed: [1, 2, 3, 4, 5]
  network.default.loss.model: [bernoulli]
