# The state one agent shares with the agents downstream of it in the communication graph.
# Published by the leader and by every follower on the relative topic `state`
# (e.g. /leader/state, /follower_3/state). Followers subscribe only to their neighbours' topics.
#
# Frames and units: positions in the common world frame (header.frame_id, "world" by default),
# metres; angles in radians, counter-clockwise from the world x axis; speeds in m/s and rad/s.

std_msgs/Header header        # stamp: the time (simulated, under use_sim_time) the state refers to

string agent_id               # "leader", "follower_1", ... (the robot's namespace without the slash)
uint32 agent_index            # 0 for the leader, i for follower i (the row of L + M)

# Measured pose, from the agent's own odometry.
float64 x                     # m
float64 y                     # m
float64 heading               # rad, unwrapped (continuous over laps, not folded into [-pi, pi])

# Body velocity the agent is commanding (what it sent on cmd_vel after saturation).
float64 speed                 # m/s, forward
float64 turn_rate             # rad/s, counter-clockwise

# Consensus states of Section 5 (eqs. 30-34): the values neighbours use in their protocols.
# For the leader these are its own heading and speed (phi_0, v_0).
float64 consensus_heading     # rad, unwrapped
float64 consensus_speed       # m/s

# The agent's estimate of the leader's state at the stamp (Hong, Hu and Gao's distributed
# observer, cmas_follower.leader_observer): what a neighbour that does not hear the leader uses.
# For the leader its own pose and command; NaN where the agent runs no observer.
float64 leader_x              # m
float64 leader_y              # m
float64 leader_heading        # rad, unwrapped
float64 leader_speed          # m/s
float64 leader_turn_rate      # rad/s

# False while the agent is not driving on fresh inputs (stale odometry or neighbour messages,
# NaN detected); a stopped agent still publishes, with speed = turn_rate = 0.
bool healthy
string status                 # "ok", or a short reason such as "stale odom", "stale neighbour follower_1"
