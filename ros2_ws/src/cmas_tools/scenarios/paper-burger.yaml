# The paper mission on TurtleBot3 Burgers with physics: everything is paper-limited.yaml's (see
# there and paper.yaml for every assumption) but the drives' accelerations in `limits:` and
# `simulator: mujoco` at the end.
#   - the drives: each robot's speed ramps towards its command at most 2.5 m/s^2 and 3.2 rad/s^2,
#     Nav2's velocity smoother defaults. From the
#     paper's start 2 m off, a command that steps to 2.84 rad/s would slip the Burger's wheels in
#     yaw (docs/physics.md); ramped, they roll. The controllers do not know of the ramp, and
#     `cmas certify` does not cover it: its proof is for paper-limited's saturated unicycle.
#   - simulator: mujoco (cmas run --simulator kinematic gives the same robots without physics,
#     ramped alike, for the comparison of docs/physics.md).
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
#   - no actuator limits, as in the paper (the repaired gains then ask for large start-up commands;
#     see paper-limited.yaml for a TurtleBot3's limits).
name: paper-burger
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
  gains: package://cmas_leader/gains/bounded.json   # installed data, or a path relative to this file
  kanayama: {kx: 2.378, ky: 16.71, ktheta: 7.179}  # for --controller kanayama: tuned under these limits (docs/results.md)
  synthesis: package://cmas_leader/config/synthesis/bounded.yaml   # used to synthesize the gains when the file is missing
followers:
  - {id: follower_1, pose: [4.0, 0.0, 1.5707963267948966], speed: 0.0, leader_weight: 1.0}
  - {id: follower_2, pose: [0.0, 0.0, 1.5707963267948966], speed: 0.0, leader_weight: 1.0}
  - {id: follower_3, pose: [5.0, -1.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_1: 1.0}}
  - {id: follower_4, pose: [2.0, -2.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_1: 1.0}}
  - {id: follower_5, pose: [-2.0, -2.0, 1.5707963267948966], speed: 0.0, neighbours: {follower_2: 1.0}}
limits:
  v_max: 0.22            # m/s (TurtleBot3 Burger)
  omega_max: 2.84        # rad/s (TurtleBot3 Burger)
  v_accel_max: 2.5       # m/s^2: each drive ramps its speed at most this fast (Nav2's velocity smoother)
  omega_accel_max: 3.2   # rad/s^2
noise:
  position_std: 0.0      # m, Gaussian noise added to published odometry positions
  heading_std: 0.0       # rad, Gaussian noise added to published odometry headings
  seed: 0
safety:
  odom_timeout: 0.5      # s (wall): an agent without fresh odometry stops (publishes zero cmd_vel)
  neighbour_timeout: 0.5 # s (simulated): a follower whose neighbour state is older stops
  cmd_timeout: 0.25      # s (simulated): the simulator stops a robot whose last cmd_vel is older
  command_wait: 2.0      # s (wall): how long the simulator waits for a control step's commands
simulator: mujoco        # TurtleBot3 Burgers in MuJoCo (docs/physics.md)
