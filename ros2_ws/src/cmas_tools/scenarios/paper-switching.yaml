# The paper mission (see paper.yaml for every assumption) over a SWITCHING graph (issue 12;
# cmas_follower.topology): the followers' links take turns, and no graph but the first is connected
# on its own. Everything but the `graph_schedule:` section at the end is paper.yaml's.
#
#
# The paper leaves much of the scenario unspecified (errata 8). Every choice below is ours and is
# stated here and in the README; the paper's RMS figures (0.0145 m in x, 0.0261 m in y) are to be
# compared against, not assumed.
#   - reference: the "circle of four meters in diameter" centred at (0, 0), radius 2 m, counter-
#     clockwise at v_r = 0.2 m/s (so omega_r = 0.1 rad/s), at (2, 0) heading pi/2 at t = 0; one lap
#     takes 2*pi*2/0.2 = 62.83 s. omega_r is the true turn rate, not eq. (7) (errata 1).
#   - leader: (2, 2, pi/2) as in Section 6.1, convex controller with the REPAIRED gains (Theorem 1
#     as printed is infeasible, errata 4; the repair is errata 5, see docs/synthesis.md).
#   - followers: poses of Section 6.2, heading pi/2, initial speed 0 (the paper gives no speeds).
#   - graph (Fig. 4 as the text describes it; its matrices are missing from the text): followers 1
#     and 2 hear the leader (m_1 = m_2 = 1); 3 and 4 hear 1 (a_31 = a_41 = 1); 5 hears 2 (a_52 = 1).
#     Here it is the graph of the first 4 s only: see graph_schedule below.
#   - no actuator limits, as in the paper (the repaired gains then ask for large start-up commands;
#     see paper-limited.yaml for a TurtleBot3's limits).
name: paper-switching
duration: 62.83          # s of simulated time: one lap
world_frame: world       # frame_id of every odometry message and agent state
rates:
  physics: 200.0         # Hz: RK4 steps of the simulator
  control: 50.0          # Hz: odometry publication and every controller's rate
  clock: 10.0            # Hz: /clock, with every 5th odometry (the nodes take time from message stamps)
reference:
  type: circle
  center: [0.0, 0.0]     # m
  radius: 2.0            # m
  speed: 0.2             # m/s (v_r)
  direction: 1           # +1 counter-clockwise, -1 clockwise
  start_phase: 0.0       # rad: angle of the start point seen from the centre
leader:
  id: leader
  pose: [2.0, 2.0, 1.5707963267948966]   # x (m), y (m), heading (rad)
  controller: convex                      # convex | kanayama
  gains: package://cmas_leader/gains/repaired.json   # installed data, or a path relative to this file
  kanayama: {kx: 4.555, ky: 8.0, ktheta: 2.954}   # for --controller kanayama: tuned at the convex design's peak input (docs/results.md)
  synthesis: package://cmas_leader/config/synthesis/repaired.yaml   # used to synthesize the gains when the file is missing
followers:
  - {id: follower_1, pose: [4.0, 0.0, 1.5707963267948966], speed: 0.0, leader_weight: 1.0}
  - {id: follower_2, pose: [0.0, 0.0, 1.5707963267948966], speed: 0.0, leader_weight: 1.0}
  - {id: follower_3, pose: [5.0, -1.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_1: 1.0}}
  - {id: follower_4, pose: [2.0, -2.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_1: 1.0}}
  - {id: follower_5, pose: [-2.0, -2.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_2: 1.0}}
limits:
  v_max: null            # m/s; null = unlimited (the paper's assumption)
  omega_max: null        # rad/s
noise:
  position_std: 0.0      # m, Gaussian noise added to published odometry positions
  heading_std: 0.0       # rad, Gaussian noise added to published odometry headings
  seed: 0
safety:
  odom_timeout: 0.5      # s (wall): an agent without fresh odometry stops (publishes zero cmd_vel)
  neighbour_timeout: 0.5 # s (simulated): a follower whose neighbour state is older stops
  cmd_timeout: 0.25      # s (simulated): the simulator stops a robot whose last cmd_vel is older
  command_wait: 2.0      # s (wall): how long the simulator waits for a control step's commands
# Switching topology: the graph in force changes at simulated times; every follower applies, at each
# decision, the graph in force at the decision's time (its speed state v_i carries over a switch).
# The `followers` entries above are the graph from t = 0 until the first entry's `at`.
graph_schedule:
  window: 8.0            # s: the union of the graphs in force over EVERY 8 s window [t, t + 8) of the
                         # mission must give each follower a path from the leader (jointly connected: the
                         # condition under which switching consensus converges). Without `window`, every
                         # graph must be connected on its own. Checked before the run; a window that
                         # fails is named (graph_schedule.window: over [a, b) s the union ... leaves ...).
  graphs:                # each entry: `at` (s, increasing, at least one control period apart) and EVERY
                         # follower's leader_weight / neighbours, as in the followers' entries; {} = hears
                         # nobody. A follower cut off holds its speed and heading (omega = 0) until it
                         # hears someone again (at most one window: the window's union gives it a source).
    - at: 4.0            # graph A: the leader talks to follower_1, which talks to follower_3
      followers: &A
        follower_1: {leader_weight: 1.0}
        follower_2: {}
        follower_3: {neighbours: {follower_1: 1.0}}
        follower_4: {}
        follower_5: {neighbours: {follower_2: 1.0}}
    - at: 8.0            # graph B: the leader talks to follower_2; follower_1 talks to follower_4
      followers: &B
        follower_1: {}
        follower_2: {leader_weight: 1.0}
        follower_3: {}
        follower_4: {neighbours: {follower_1: 1.0}}
        follower_5: {neighbours: {follower_2: 1.0}}
    - {at: 12.0, followers: *A}
    - {at: 16.0, followers: *B}
    - {at: 20.0, followers: *A}
    - {at: 24.0, followers: *B}
    - {at: 28.0, followers: *A}
    - {at: 32.0, followers: *B}
    - {at: 36.0, followers: *A}
    - {at: 40.0, followers: *B}
    - {at: 44.0, followers: *A}
    - {at: 48.0, followers: *B}
    - {at: 52.0, followers: *A}
    - {at: 56.0, followers: *B}
    - {at: 60.0, followers: *A}
# A and B alone leave followers without a path from the leader; their union is Fig. 4, and every
# 8 s window holds one A and one B in full. The nodes subscribe once to every source they hear in
# some graph (follower_3: follower_1; follower_4: follower_1), so a switch loses no message. The
# team offline (cmas offline --team, cmas sweep) simulates the schedule as the nodes apply it.
