# Five followers in a formation round the leader (protocol: formation, docs/formation.md), on
# TurtleBot3 Burgers (|v| <= 0.22 m/s, |omega| <= 2.84 rad/s), every robot's command through the
# safety filter (safety.min_distance). The same mission as benchmarks/formation_targets.py "five"
# runs offline (the team offline with the same core modules).
#   - reference: the 2 m circle about (0, 0), counter-clockwise at v_r = 0.15 m/s (omega_r =
#     0.075 rad/s), starting at (0, -2) heading 0; one lap takes 83.78 s; two laps here.
#   - leader: Kanayama's law on the reference (the formation needs no convex gains).
#   - places: a circle of 0.6 m round the leader (cmas scenario generate --formation circle
#     --spacing ...), each in the leader's frame [a_x ahead, a_y to its left]; the farthest from
#     the circle's centre moves at 0.195 m/s, within 0.9 v_max (the scenario check refuses more).
#   - followers: each 0.3 m off its place in a seeded direction, heading along its place's path;
#     Fig. 4's graph: followers 1 and 2 hear the leader, 3 and 4 hear 1, 5 hears 2. Followers 3, 4
#     and 5 know the leader only through the estimates their neighbours share (the observer).
#   - safety: centres kept 0.3 m apart (a Burger is 0.178 m across), what each robot senses
#     within 2 m (the simulator's range sensor, cmas_msgs/Surroundings).
name: formation
duration: 167.55
world_frame: world
rates:
  physics: 200.0
  control: 50.0
  clock: 10.0
reference:
  type: circle
  center: [0.0, 0.0]
  radius: 2.0
  speed: 0.15
  direction: 1
  start_phase: -1.5707963267948966
protocol: formation
observer:
  gain: 5.0              # 1/s: the observer's correction rate per unit weight
leader:
  id: leader
  pose: [0.0, -2.0, 0.0]
  controller: kanayama
followers:
  - {id: follower_1, pose: [-0.8992, -2.0223, -0.2915], leader_weight: 1.0, place: [-0.6, 0.0]}
  - {id: follower_2, pose: [0.1002, -2.6625, -0.072], leader_weight: 1.0, place: [-0.1854, -0.5706]}
  - {id: follower_3, pose: [0.6705, -2.1166, 0.2035], neighbours: {follower_1: 1.0}, place: [0.4854, -0.3527]}
  - {id: follower_4, pose: [0.7699, -1.7425, 0.2866], neighbours: {follower_1: 1.0}, place: [0.4854, 0.3527]}
  - {id: follower_5, pose: [-0.299, -1.1517, -0.129], neighbours: {follower_2: 1.0}, place: [-0.1854, 0.5706]}
limits:
  v_max: 0.22
  omega_max: 2.84
safety:
  min_distance: 0.3      # m, centre to centre
  footprint: 0.178       # m, a Burger's diameter: closer centres are a collision
  sensing_range: 2.0     # m
