# Robustness curve (issue 12, docs/robustness.md): a fixed delay of every state message of the
# graph (leader -> followers 1, 2; 1 -> 3, 4; 2 -> 5), 0 to 1 s, one lap of the paper mission.
# A fixed delay and no loss or noise draw nothing random: one run per delay (no seeds).
# safety.neighbour_timeout is set to 2.0 s for every point (the paper's 0.5 s would stop the
# followers past 0.48 s; the scenario refuses a timeout under delay + one control period), so the
# curve shows what the delay does to the consensus, not the safety stop.
#   scripts/cmas sweep benchmarks/sweeps/message-delay.yaml --out runs/sweeps/message-delay --workers 2 --ros 2,10,20
scenario: paper
design: grid
parameters:
  network.default.delay.value: {from: 0.0, to: 1.0, num: 21}   # s: 0, 0.05, ..., 1.0
  network.default.delay.model: [fixed]
  safety.neighbour_timeout: [2.0]
