# The sweep benchmark (benchmarks/bench_sweep.py, docs/benchmarks.md "Sweep on Dask"): 1000 points
# of a random design over a fixed delay of every state message (0-0.3 s), Bernoulli loss of every
# state message (0-50 %) and the network seed (1-10), 10 s of the paper mission each (the start-up
# transient, where the followers' consensus does its work). The paper's neighbour timeout (0.5 s)
# exceeds every delay + one control period.
#   scripts/cmas sweep benchmarks/sweeps/bench-delay-loss.yaml --out runs/sweeps/bench-delay-loss --workers 2
scenario: paper
duration: 10
design: random
samples: 1000
seed: 0
parameters:
  network.default.delay.value: {from: 0.0, to: 0.3}
  network.default.loss.p: {from: 0.0, to: 0.5}
  network.seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
  network.default.delay.model: [fixed]
  network.default.loss.model: [bernoulli]
