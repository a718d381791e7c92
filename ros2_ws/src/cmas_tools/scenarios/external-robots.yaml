# A small team beside an external simulator or real robots: cmas run --scenario external-robots
# --external-robots (docs/real-robots.md). No cmas simulator: each robot's driver publishes its
# odometry and listens on cmd_vel; cmas run starts the mission once every robot's odometry flows.
#   - three TurtleBot3 Burgers (the limits below are enforced by the agents themselves: no cmas
#     simulator clips for them), starting near the paper's reference circle, bounded gains;
#   - each robot's odometry starts at zero where it stands (odom_origin: pose, the default): the
#     agents take it into the shared world frame `world` with the robot's pose below;
#   - topics: /<namespace>/odom and /<namespace>/cmd_vel (TurtleBot3's and Gazebo's names inside a
#     namespace); for one TurtleBot3 of the turtlebot3_gazebo world, unnamespaced, use
#     `leader: {odom: /odom, cmd_vel: /cmd_vel}`.
name: external-robots
duration: 60.0           # s of wall-clock time
world_frame: world       # the team's shared fixed frame (REP 105: map, if a map server provides it)
rates:
  physics: 200.0         # Hz: unused without cmas_sim (the robots integrate themselves)
  control: 50.0          # Hz: every controller's rate (the odometry must come at least this fast)
reference:
  type: circle
  center: [0.0, 0.0]     # m
  radius: 2.0            # m
  speed: 0.2             # m/s
  direction: 1
  start_phase: 0.0
leader:
  id: leader
  pose: [2.1, 0.05, 1.5707963267948966]
  controller: convex
  gains: package://cmas_leader/gains/bounded.json
  synthesis: package://cmas_leader/config/synthesis/bounded.yaml
followers:
  - {id: follower_1, pose: [2.6, -0.5, 1.5707963267948966], speed: 0.0, leader_weight: 1.0}
  - {id: follower_2, pose: [1.6, -0.5, 1.5707963267948966], speed: 0.0, neighbours: {follower_1: 1.0}}
limits:
  v_max: 0.22            # m/s (TurtleBot3 Burger)
  omega_max: 2.84        # rad/s
safety:
  odom_timeout: 0.5      # s (wall): an agent without fresh odometry sends its robot a zero command
  neighbour_timeout: 0.5 # s: a follower whose neighbour's state is older stops
external:
  odom_wait: 30.0        # s (wall): how long cmas run waits for every robot's odometry to flow
  odom_loss: 2.0         # s (wall): any robot's odometry silent this long ends the run failed
  robots:                # per robot, every key optional (defaults shown for the leader)
    leader: {namespace: leader, odom: odom, cmd_vel: cmd_vel, odom_origin: pose}
