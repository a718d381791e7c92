# Robots on collision courses, for the safety filter (docs/formation.md): four followers start
# behind the leader on the wrong side of a line abreast and must swap sides across its track
# (two pairs meeting head-on), and the place of follower_3 runs through a static obstacle. Every
# robot's command goes through the safety filter (centres kept 0.3 m apart and clear of the
# obstacle); the simulator counts contacts from the true poses. TurtleBot3 Burger limits.
#   - reference: a straight track along x from (0, 0) at 0.15 m/s (two waypoints).
#   - places: a line abreast, 0.6 m apart ([0, +-0.6], [0, +-1.2] in the leader's frame);
#     each follower starts 0.8 m behind the leader at the mirror image of its place.
#   - graph: followers 1 and 2 hear the leader, 3 hears 1 and 4 hears 2 (two hops).
#   - obstacle: a circle of 0.25 m radius at (3, 1.2), on the path of follower_3's place.
name: crossing
duration: 40.0
world_frame: world
rates:
  physics: 200.0
  control: 50.0
  clock: 10.0
reference:
  type: waypoints
  waypoints: [[0.0, 0.0], [8.0, 0.0]]
  speed: 0.15
  closed: false
protocol: formation
leader:
  id: leader
  pose: [0.0, 0.0, 0.0]
  controller: kanayama
followers:
  - {id: follower_1, pose: [-0.8, -0.6, 0.0], leader_weight: 1.0, place: [0.0, 0.6]}
  - {id: follower_2, pose: [-0.8, 0.6, 0.0], leader_weight: 1.0, place: [0.0, -0.6]}
  - {id: follower_3, pose: [-0.8, -1.2, 0.0], neighbours: {follower_1: 1.0}, place: [0.0, 1.2]}
  - {id: follower_4, pose: [-0.8, 1.2, 0.0], neighbours: {follower_2: 1.0}, place: [0.0, -1.2]}
limits:
  v_max: 0.22
  omega_max: 2.84
safety:
  min_distance: 0.3      # m, centre to centre
  footprint: 0.178       # m, a Burger's diameter
  sensing_range: 2.0     # m
  obstacles: [[3.0, 1.2, 0.25]]   # [x, y, radius] m
